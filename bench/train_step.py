"""Train steps/s per policy through the project's training loop pieces (policy + processors +
AdamW + backward), on synthetic batches in the training batch contract.

    python bench/train_step.py [--policies groot_tiny,pi05_tiny] [--steps 10] [--batch-size 4]
    python bench/train_step.py --policies groot,pi05 --batch-size 2 --bf16   # real size, CUDA
    python bench/train_step.py --smoke     # seconds: CI runs it so that it cannot rot

Tiny configs run on CPU; real-size configs are only attempted on CUDA (bf16 autocast). Data
loading is excluded (bench/loader.py measures it); the baseline printed alongside is a pure
forward pass of the same policy, so the backward + optimizer overhead is visible as a ratio.
"""

from __future__ import annotations

import argparse
import time

import torch

from dexroam_train.core import layout

# --smoke: every tiny policy at a size that runs in seconds (its figures mean nothing there)
SMOKE = {"steps": 1, "batch_size": 1, "horizon": 8}


def _compose_policy(name: str, horizon: int):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.utils import instantiate

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="dexroam_train.conf", version_base="1.3"):
        cfg = compose(
            config_name="train",
            overrides=[
                f"policy={name}",
                f"policy.chunk_size={horizon}",
                "policy.per_source_stats=false",
            ],
        )
    # an explicit device: LeRobot otherwise warns that it auto-selects one
    config = instantiate(
        cfg.policy, _convert_="all", device="cuda" if torch.cuda.is_available() else "cpu"
    )
    return config


def _stats() -> dict:
    def s(d):
        return {
            "mean": torch.zeros(d).numpy(),
            "std": torch.ones(d).numpy(),
            "min": -torch.ones(d).numpy(),
            "max": torch.ones(d).numpy(),
            "q01": -torch.ones(d).numpy(),
            "q99": torch.ones(d).numpy(),
            "count": torch.tensor([1000]).numpy(),
        }

    return {layout.STATE_KEY: s(layout.STATE_DIM), layout.ACTION_KEY: s(layout.ACTION_DIM)}


def _batch(b: int, horizon: int, h: int, w: int) -> dict:
    batch = {k: torch.rand(b, 3, h, w) for k in layout.IMAGE_KEYS}
    batch[layout.STATE_KEY] = torch.randn(b, layout.STATE_DIM) * 0.3
    batch[layout.ACTION_KEY] = torch.randn(b, horizon, layout.ACTION_DIM) * 0.3
    batch["action_is_pad"] = torch.zeros(b, horizon, dtype=torch.bool)
    batch["task"] = ["pick up the chips can and place it on the table"] * b
    batch[layout.SOURCE_ID_KEY] = torch.arange(b) % 2
    return batch


def bench_policy(
    name: str, steps: int, batch_size: int, horizon: int, device: str, bf16: bool
) -> dict:
    from dexroam_train.policies.factory import make_policy_and_processors

    config = _compose_policy(name, horizon)
    config.device = device
    policy, pre, _ = make_policy_and_processors(config, _stats())
    policy.to(device).train()
    params = [p for p in policy.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=1e-4)
    ctx = (
        (lambda: torch.autocast(device_type=device, dtype=torch.bfloat16))
        if bf16
        else torch.no_grad.__class__
    )
    raw = _batch(
        batch_size,
        horizon,
        480 if not name.endswith("_tiny") else 48,
        640 if not name.endswith("_tiny") else 64,
    )

    def sync():
        if device == "cuda":
            torch.cuda.synchronize()

    def train_step():
        batch = pre(dict(raw))
        with (
            torch.autocast(device_type=device, dtype=torch.bfloat16)
            if bf16
            else torch.enable_grad()
        ):
            loss, _ = policy(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)

    def forward_only():
        batch = pre(dict(raw))
        with (
            torch.no_grad(),
            (
                torch.autocast(device_type=device, dtype=torch.bfloat16)
                if bf16
                else torch.enable_grad()
            ),
        ):
            policy(batch)

    del ctx
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    for fn in (train_step, forward_only):
        fn()  # warm-up
    sync()
    t = time.perf_counter()
    for _ in range(steps):
        train_step()
    sync()
    train_s = (time.perf_counter() - t) / steps
    t = time.perf_counter()
    for _ in range(steps):
        forward_only()
    sync()
    fwd_s = (time.perf_counter() - t) / steps
    out = {
        "policy": name,
        "device": device,
        "batch": batch_size,
        "horizon": horizon,
        "params_M": sum(p.numel() for p in policy.parameters()) / 1e6,
        "trainable_M": sum(p.numel() for p in params) / 1e6,
        "train_steps_per_s": 1 / train_s,
        "forward_per_s": 1 / fwd_s,
    }
    if device == "cuda":
        out["peak_mem_GiB"] = torch.cuda.max_memory_allocated() / 2**30
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--policies", default=None, help="comma list; default tiny on CPU, + real on CUDA"
    )
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--horizon", type=int, default=32)
    ap.add_argument("--bf16", action="store_true")
    ap.add_argument("--smoke", action="store_true", help=f"a seconds-long run: {SMOKE}")
    a = ap.parse_args(argv)
    if a.smoke:
        vars(a).update(SMOKE)
    cuda = torch.cuda.is_available()
    names = (
        a.policies.split(",")
        if a.policies
        else (["groot_tiny", "pi05_tiny"] + (["groot", "pi05"] if cuda else []))
    )
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, cuda {cuda}")
    failed = []
    for name in names:
        device = "cuda" if cuda else "cpu"
        if not name.endswith("_tiny") and not cuda:
            print(f"{name:12s} skipped (real size needs CUDA)")
            continue
        try:
            r = bench_policy(
                name,
                a.steps,
                a.batch_size,
                a.horizon,
                device,
                a.bf16 or (device == "cuda" and not name.endswith("_tiny")),
            )
        except Exception as e:  # report and continue with the next policy; exit 1 at the end
            print(f"{name:12s} failed: {type(e).__name__}: {e}")
            failed.append(name)
            continue
        mem = f", peak {r['peak_mem_GiB']:.1f} GiB" if "peak_mem_GiB" in r else ""
        print(
            f"{name:12s} {device}: {r['train_steps_per_s']:7.2f} train steps/s "
            f"({r['train_steps_per_s'] * a.batch_size:7.1f} samples/s), forward-only {r['forward_per_s']:7.2f}/s, "
            f"train/forward ratio {r['train_steps_per_s'] / r['forward_per_s']:.2f}; "
            f"{r['params_M']:.1f}M params ({r['trainable_M']:.1f}M trainable){mem}"
        )
    if failed:
        raise SystemExit(f"failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
