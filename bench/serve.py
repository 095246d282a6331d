"""Benchmark: what serving adds on top of inference, per transport (target: 2 ms per request).

    python bench/serve.py          # tiny pi0.5-style bundle, 640x480 stereo, 30 requests
    python bench/serve.py --requests 100 --height 240 --width 320
    python bench/serve.py --smoke  # every path, a few requests: CI runs it so that it cannot rot

Measured in one run, on the same bundle and a two-view observation, over loopback:
1. direct in-process `DeployedPolicy.infer` (the baseline: preprocessing, sampling,
   postprocessing, decoding);
2. the wire codec alone (pack the request, unpack it, pack the reply, unpack it), per layout;
3. the libraries alone: a websocket / ZMQ echo of the same request bytes (no codec, no server
   code), the floor this machine sets;
4. per transport, through the light client (`dexroam_client`: openpi protocol over websocket,
   Isaac-GR00T protocol over ZMQ), with (a) a policy that returns a precomputed result (the whole
   serving path, no inference) and (b) the real policy: the round trip, and the transport
   overhead of each request = its round trip minus the in-process inference time the server
   measured for that very request, against the target.
Fixed seeds, so every path computes the same chunk. On a small busy machine (b) also contains
the scheduling delays of waking the I/O threads after a burst of inference: compare with (a).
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

TARGET_MS = 2.0
# --smoke: every path of the benchmark with a few small requests (its figures mean nothing there)
SMOKE = {"requests": 3, "height": 48, "width": 64}


def build_bundle(policy_type: str, out: Path, height: int, width: int) -> Path:
    """A tiny real policy with synthetic stats, saved as training saves it, then exported."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature

    from dexroam_train.core import layout
    from dexroam_train.deploy.export import export_bundle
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


def line(name: str, ms: list[float], extra: str = "") -> str:
    med = statistics.median(ms)
    return f"  {name:44s} median {med:8.2f} ms  p90 {np.percentile(ms, 90):8.2f} ms{extra}"


def verdict(overhead: list[float]) -> str:
    med = statistics.median(overhead)
    state = "within" if med <= TARGET_MS else "OVER"
    return f"  ratio to target {med / TARGET_MS:5.2f} ({state} the {TARGET_MS:.0f} ms target)"


class PrecomputedPolicy:
    """Serves one precomputed result: the serving path without inference."""

    def __init__(self, policy, result: dict):
        self.metadata, self.horizon, self.action_mode = (
            policy.metadata,
            policy.horizon,
            policy.action_mode,
        )
        self._result = result

    def infer(self, observation: dict, seed: int | None = None) -> dict:
        return dict(self._result)

    def reset(self) -> None:
        pass


def echo_round_trips(payload: bytes, n: int) -> dict[str, list[float]]:
    """Websocket and ZMQ REQ/REP echo of `payload` over loopback (a small reply), ms each."""
    import threading

    import zmq
    from websockets.sync.client import connect
    from websockets.sync.server import serve

    out: dict[str, list[float]] = {}

    def ws_handler(ws) -> None:
        for _ in ws:
            ws.send(b"ok")

    with serve(ws_handler, "127.0.0.1", 0, compression=None, max_size=None) as srv:
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        with connect(
            f"ws://127.0.0.1:{srv.socket.getsockname()[1]}", compression=None, max_size=None
        ) as ws:
            ws.send(payload)
            ws.recv()
            out["websocket"] = timed(lambda: (ws.send(payload), ws.recv()), n)
        srv.shutdown()
    ctx = zmq.Context()
    rep, req = ctx.socket(zmq.REP), ctx.socket(zmq.REQ)
    port = rep.bind_to_random_port("tcp://127.0.0.1")
    req.connect(f"tcp://127.0.0.1:{port}")

    def rep_loop() -> None:
        for _ in range(n + 1):
            rep.recv()
            rep.send(b"ok")

    thread = threading.Thread(target=rep_loop, daemon=True)
    thread.start()
    req.send(payload)
    req.recv()
    out["zmq"] = timed(lambda: (req.send(payload), req.recv()), n)
    thread.join()
    rep.close(0)
    req.close(0)
    ctx.term()
    return out


def _echo_child(kind: str, conn) -> None:
    """A bare library echo server (small reply) in this process, for the floor."""
    import threading

    if kind == "websocket":
        from websockets.sync.server import serve

        def handler(ws) -> None:
            for _ in ws:
                ws.send(b"ok")

        with serve(handler, "127.0.0.1", 0, compression=None, max_size=None) as srv:
            threading.Thread(target=srv.serve_forever, daemon=True).start()
            conn.send(srv.socket.getsockname()[1])
            conn.recv()
            srv.shutdown()
        return
    import zmq

    ctx = zmq.Context()
    rep = ctx.socket(zmq.REP)
    conn.send(rep.bind_to_random_port("tcp://127.0.0.1"))
    while not conn.poll(0):
        if rep.poll(50):
            rep.recv()
            rep.send(b"ok")
    rep.close(0)
    ctx.term()


def _policy_child(kind: str, bundle_dir: str, precomputed: bool, hw: tuple, threads: int, conn):
    """A policy server in this process, as deployed (the client runs in another process)."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    import torch

    torch.set_num_threads(threads)
    from dexroam_train.policies.runtime import load_policy
    from dexroam_train.deploy.websocket_server import WebsocketPolicyServer
    from dexroam_train.deploy.zmq_server import ZmqPolicyServer

    policy = load_policy(bundle_dir, device="cpu")
    policy.infer(policy.dummy_observation(*hw), seed=0)  # warm-up
    served = policy
    if precomputed:
        served = PrecomputedPolicy(policy, policy.infer(policy.dummy_observation(*hw), seed=0))
    server_cls = WebsocketPolicyServer if kind == "websocket" else ZmqPolicyServer
    with server_cls(served, "127.0.0.1", 0) as server:
        conn.send(server.port)
        conn.recv()  # until the bench is done with it


class ChildServer:
    """Runs `target(*args, conn)` in a spawned process; `port` is what it reports."""

    def __init__(self, target, *args):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # no fork after torch/OpenMP ran in this process
        self._conn, child_conn = ctx.Pipe()
        self._proc = ctx.Process(target=target, args=(*args, child_conn), daemon=True)

    def __enter__(self) -> int:
        self._proc.start()
        if not self._conn.poll(300):
            raise RuntimeError("benchmark server process did not start")
        return self._conn.recv()

    def __exit__(self, *exc) -> None:
        self._conn.send("stop")
        self._proc.join(30)
        if self._proc.is_alive():
            self._proc.kill()


def measure_transport(client_call, n: int) -> tuple[list[float], list[float]]:
    """(round trips, overheads) in ms; client_call() -> server-measured inference ms."""
    client_call()  # warm the connection
    rtts, overheads = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        infer_ms = client_call()
        rtt = (time.perf_counter() - t0) * 1e3
        rtts.append(rtt)
        overheads.append(rtt - infer_ms)
    return rtts, overheads


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="dexroam_pi05", choices=["dexroam_pi05", "dexroam_groot"])
    ap.add_argument("--requests", type=int, default=30)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads (default 1: on a loaded 2-core machine OpenMP "
        "spin-waits make multi-threaded timings meaningless)",
    )
    ap.add_argument("--smoke", action="store_true", help=f"a short run: {SMOKE}")
    args = ap.parse_args(argv)
    if args.smoke:
        vars(args).update(SMOKE)
    # before torch loads: OpenMP's thread count is per thread, and the servers infer on their own
    # threads (torch.set_num_threads in the main thread would not reach them)
    os.environ["OMP_NUM_THREADS"] = str(args.threads)
    import torch

    torch.set_num_threads(args.threads)

    from dexroam_train.core import layout
    from dexroam_train.client import Gr00tClient, OpenpiClient, codec
    from dexroam_train.policies.runtime import load_policy
    from dexroam_train.deploy.websocket_server import WebsocketPolicyServer
    from dexroam_train.deploy.zmq_server import ZmqPolicyServer

    with tempfile.TemporaryDirectory() as tmp:
        bundle_dir = build_bundle(args.policy, Path(tmp), args.height, args.width)
        policy = load_policy(bundle_dir, device="cpu")
        obs = policy.dummy_observation(args.height, args.width)
        rng = np.random.default_rng(1)
        for k in layout.IMAGE_KEYS:
            obs[k] = rng.integers(0, 256, size=(args.height, args.width, 3), dtype=np.uint8)
        left, right = (obs[k] for k in layout.IMAGE_KEYS)
        state = obs[layout.STATE_KEY]
        openpi_obs = {
            "observation/images/head_stereo_left": left,
            "observation/images/head_stereo_right": right,
            "observation/state": state,
            "prompt": obs["task"],
            "seed": 0,
        }
        parts, start = {}, 0
        for key, dim in zip(
            codec_keys().GR00T_STATE_KEYS, codec_keys().GR00T_STATE_DIMS, strict=True
        ):
            parts[key] = state[None, None, start : start + dim]
            start += dim
        gr00t_obs = {
            "video": {"head_stereo_left": left[None, None], "head_stereo_right": right[None, None]},
            "state": parts,
            "language": {codec_keys().GR00T_LANGUAGE_KEY: [[obs["task"]]]},
        }
        policy.infer(obs, seed=0)  # warm-up
        n = args.requests
        req_mib = len(codec.packb(openpi_obs)) / 2**20
        print(
            f"{args.policy} tiny, {args.width}x{args.height} stereo ({req_mib:.2f} MiB per request), "
            f"{n} requests, torch threads {torch.get_num_threads()}, loopback"
        )

        direct = timed(lambda: policy.infer(obs, seed=0), n)
        print(line("direct in-process infer", direct))
        reply = policy.infer(obs, seed=0)
        for layout_name, request in (("openpi", openpi_obs), ("msgpack_numpy", gr00t_obs)):
            codec_ms = timed(
                lambda r=request, ln=layout_name: codec.unpackb(
                    codec.packb(codec.unpackb(codec.packb(r, ln)) and reply, ln)
                ),
                n,
            )
            print(line(f"codec only ({layout_name})", codec_ms))

        # As deployed: the server in its own process, the client here (no shared GIL).
        print("  -- server in its own process (as deployed) --")
        for kind in ("websocket", "zmq"):
            with ChildServer(_echo_child, kind) as port:
                if kind == "websocket":
                    from websockets.sync.client import connect

                    payload = codec.packb(openpi_obs)
                    with connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None) as ws:
                        ws.send(payload)
                        ws.recv()
                        floor = timed(lambda: (ws.send(payload), ws.recv()), n)
                else:
                    import zmq

                    payload = codec.packb(gr00t_obs, "msgpack_numpy")
                    zctx = zmq.Context()
                    req = zctx.socket(zmq.REQ)
                    req.connect(f"tcp://127.0.0.1:{port}")
                    req.send(payload)
                    req.recv()
                    floor = timed(lambda: (req.send(payload), req.recv()), n)
                    req.close(0)
                    zctx.term()
            print(line(f"{kind} library echo (floor)", floor))
        hw = (args.height, args.width)
        # --smoke: one server process, the real policy over websocket (each process loads torch
        # and the policy; the precomputed result and ZMQ are served in one process below)
        deployed = [("no inference", True)] * (not args.smoke) + [("real policy", False)]
        for label, precomputed in deployed:
            with ChildServer(
                _policy_child, "websocket", str(bundle_dir), precomputed, hw, args.threads
            ) as port:
                client = OpenpiClient("127.0.0.1", port, timeout_s=300)
                rtts, over = measure_transport(
                    lambda c=client: c.infer(openpi_obs)["policy_timing"]["infer_ms"], n
                )
                client.close()
            print(line(f"websocket (openpi), {label}: overhead", over, verdict(over)))
            if args.smoke:
                continue
            with ChildServer(
                _policy_child, "zmq", str(bundle_dir), precomputed, hw, args.threads
            ) as port:
                gr00t = Gr00tClient("127.0.0.1", port, timeout_ms=300_000)
                rtts, over = measure_transport(
                    lambda g=gr00t: g.get_action(gr00t_obs, {"seed": 0})[1]["server_timing"][
                        "infer_ms"
                    ],
                    n,
                )
                gr00t.close()
            print(line(f"zmq (Isaac-GR00T), {label}: overhead", over, verdict(over)))

        # In one process (client and server threads share the GIL): the serving code's own cost
        # under the worst scheduling, for comparison.
        print("  -- server and client in one process --")
        echo = echo_round_trips(codec.packb(openpi_obs), n)
        print(line("websocket library echo (floor)", echo["websocket"]))
        print(line("zmq library echo (floor)", echo["zmq"]))
        cached = PrecomputedPolicy(policy, reply)
        for label, served in (("no inference", cached), ("real policy", policy)):
            with WebsocketPolicyServer(served, "127.0.0.1", 0) as server:
                client = OpenpiClient("127.0.0.1", server.port, timeout_s=300)
                rtts, over = measure_transport(
                    lambda c=client: c.infer(openpi_obs)["policy_timing"]["infer_ms"], n
                )
                client.close()
            print(line(f"websocket (openpi), {label}: rtt", rtts))
            print(line(f"websocket (openpi), {label}: overhead", over, verdict(over)))
            with ZmqPolicyServer(served, "127.0.0.1", 0) as server:
                gr00t = Gr00tClient("127.0.0.1", server.port, timeout_ms=300_000)
                rtts, over = measure_transport(
                    lambda g=gr00t: g.get_action(gr00t_obs, {"seed": 0})[1]["server_timing"][
                        "infer_ms"
                    ],
                    n,
                )
                gr00t.close()
            print(line(f"zmq (Isaac-GR00T), {label}: rtt", rtts))
            print(line(f"zmq (Isaac-GR00T), {label}: overhead", over, verdict(over)))
        again = timed(lambda: policy.infer(obs, seed=0), n)  # load drift check on a busy machine
        print(
            line(
                "direct again (drift check)",
                again,
                f"  ratio to first {statistics.median(again) / statistics.median(direct):5.3f}",
            )
        )
    sys.stdout.flush()


def codec_keys():
    from dexroam_train.client import keys

    return keys


if __name__ == "__main__":
    main()
