"""Benchmark: what serving adds on top of inference, per transport.

    python bench/serve.py          # tiny pi0.5-style bundle, 640x480 stereo, 20 requests
    python bench/serve.py --policy dexroam_groot --requests 50 --height 240 --width 320

Measured in one run, on the same bundle and observation:
1. direct `BundlePolicy.infer` (the baseline: preprocessing, sampling, postprocessing, decoding);
2. the wire codec alone: packing a request (two uint8 stereo images + state + task) and
   unpacking the reply, ms per round;
3. websocket and ZMQ loopback round trips through `PolicyClient`, ms per request, and the ratio
   round trip / direct (1.0 = serving is free).
Fixed seeds, so every path computes the same chunk.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np


def build_bundle(policy_type: str, out: Path, height: int, width: int) -> Path:
    """A tiny real policy with synthetic stats, saved as training saves it, then exported."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature

    from dexroam_train import layout
    from dexroam_train.export import export_bundle
    from dexroam_train.policies.factory import make_policy_and_processors
    from dexroam_train.training.checkpoints import save_checkpoint

    torch.manual_seed(0)
    rng = np.random.default_rng(0)

    def stats(dim: int) -> dict:
        lo, hi = -1 - rng.random(dim), 1 + rng.random(dim)
        return {
            "min": lo,
            "max": hi,
            "mean": (lo + hi) / 2,
            "std": (hi - lo) / 4,
            "q01": lo,
            "q99": hi,
        }

    feats = {
        k: PolicyFeature(type=FeatureType.VISUAL, shape=(3, height, width))
        for k in layout.IMAGE_KEYS
    }
    feats[layout.STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(layout.STATE_DIM,))
    out_feats = {
        layout.ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(layout.ACTION_DIM,))
    }
    common = dict(input_features=feats, output_features=out_feats, device="cpu")
    if policy_type == "dexroam_pi05":
        from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config

        cfg = DexroamPi05Config.tiny(**common)
    else:
        from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig

        cfg = DexroamGrootConfig(preset="tiny", **common)
    policy, pre, post = make_policy_and_processors(
        cfg,
        {layout.STATE_KEY: stats(layout.STATE_DIM), layout.ACTION_KEY: stats(layout.ACTION_DIM)},
    )
    run = out / "run"
    save_checkpoint(run, 1, 1, policy, pre, post, None, None, None)
    return export_bundle(run, out / "bundle").bundle


def timed(fn, n: int) -> list[float]:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return times


def summary(name: str, ms: list[float], baseline: float | None = None) -> str:
    med = statistics.median(ms)
    ratio = f"  ratio vs direct {med / baseline:5.3f}" if baseline else ""
    return f"  {name:28s} median {med:8.2f} ms  p90 {np.percentile(ms, 90):8.2f} ms{ratio}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="dexroam_pi05", choices=["dexroam_pi05", "dexroam_groot"])
    ap.add_argument("--requests", type=int, default=20)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads (default 1: on a loaded 2-core machine OpenMP spin-waits "
        "make the main thread's multi-threaded timings meaningless)",
    )
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)

    from dexroam_train import layout
    from dexroam_train.export import load_bundle
    from dexroam_train.serve import PolicyClient, PolicyServer, packb, unpackb

    with tempfile.TemporaryDirectory() as tmp:
        bundle_dir = build_bundle(args.policy, Path(tmp), args.height, args.width)
        policy = load_bundle(bundle_dir, device="cpu")
        obs = policy.dummy_observation(args.height, args.width)
        rng = np.random.default_rng(1)
        for k in layout.IMAGE_KEYS:
            obs[k] = rng.integers(0, 256, size=(args.height, args.width, 3), dtype=np.uint8)
        policy.infer(obs, seed=0)  # warm-up
        n = args.requests
        print(
            f"{args.policy} tiny, {args.width}x{args.height} stereo, {n} requests, torch threads "
            f"{__import__('torch').get_num_threads()}"
        )

        direct = timed(lambda: policy.infer(obs, seed=0), n)
        base = statistics.median(direct)
        print(summary("direct BundlePolicy.infer", direct))
        reply = {"status": "ok", "endpoint": "infer", "data": policy.infer(obs, seed=0)}
        request = {"endpoint": "infer", "data": obs, "seed": 0}
        codec = timed(lambda: (unpackb(packb(request)), unpackb(packb(reply))), n)
        size = len(packb(request)) / 2**20
        print(summary(f"codec only ({size:.2f} MiB req)", codec, base))
        for transport in ("websocket", "zmq"):
            with PolicyServer(policy, "127.0.0.1", 0, transport) as server:
                with PolicyClient("127.0.0.1", server.port, transport, timeout_s=300) as client:
                    client.infer(obs, seed=0)
                    remote = timed(lambda: client.infer(obs, seed=0), n)
            print(summary(f"{transport} round trip", remote, base))
        again = timed(lambda: policy.infer(obs, seed=0), n)  # load drift check on a shared machine
        print(summary("direct again (drift check)", again, base))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
