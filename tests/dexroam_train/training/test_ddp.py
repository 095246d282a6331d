"""Two-process DDP on CPU (gloo) through `accelerate launch --config_file <accelerate config>
-m dexroam_train device=cpu ...` (accelerate's multi-GPU launcher, which starts the ranks with
torch.distributed.run): the global stream is split across ranks, only rank 0 writes, the run
completes."""

from __future__ import annotations

import json

import torch


def test_accelerate_launch_two_cpu_processes(tmp_path, launch_two_processes, make_dataset):
    root = make_dataset(tmp_path / "mixed", ["robot"] * 3 + ["human"] * 2, length=8)
    out = tmp_path / "run"
    proc = launch_two_processes(
        "policy=groot_tiny",
        "recipe=cotrain",
        f"data.mixed_roots=[{root}]",
        "data.robot.num_val_episodes=1",
        "train.steps=2",
        "train.log_every=1",
        f"output_dir={out}",
        f"pretrain.cache_dir={tmp_path / 'cache'}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.count("[dexroam_train] cotrain done") == 1  # one summary, from rank 0
    # the entry point's console filters (dexroam_train/console.py) hold in every rank
    console = proc.stdout + proc.stderr
    assert "torchvision are deprecated" not in console and "Using video codec" not in console
    result = json.loads((out / "results.json").read_text())
    assert result["status"] == "ok" and result["steps"] == 2
    lines = [
        json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines() if '"loss"' in x
    ]
    assert [x["step"] for x in lines] == [1, 2]  # written once (rank 0), not once per rank
    # global batch = 2 per rank x 2 ranks
    assert all(abs(x["samples_per_s"] / x["steps_per_s"] - 4) < 1e-6 for x in lines)
    state = json.loads(
        (out / "checkpoints" / "last" / "training_state" / "sampler_state.json").read_text()
    )
    assert state["consumed"] == 8
    # one set of random generators per rank, and they differ (seed + rank): a resumed rank 1
    # continues its own noise stream instead of rank 0's
    rng = torch.load(
        out / "checkpoints" / "last" / "training_state" / "rng_state.pt", weights_only=False
    )
    assert len(rng["per_rank"]) == 2
    assert not torch.equal(rng["per_rank"][0]["torch"], rng["per_rank"][1]["torch"])


def test_pi05_ddp_needs_no_unused_parameter_detection(tmp_path, launch_two_processes, make_dataset):
    """Every trainable pi0.5 parameter reaches the loss (the prefix-output-only ones are frozen),
    so DDP with find_unused_parameters=false, PyTorch's default and the fast path, runs."""
    root = make_dataset(tmp_path / "mixed", ["robot"] * 3 + ["human"] * 2, length=8)
    out = tmp_path / "run"
    proc = launch_two_processes(
        "policy=pi05_tiny",
        "recipe=cotrain",
        "train.find_unused_parameters=false",
        f"data.mixed_roots=[{root}]",
        "data.robot.num_val_episodes=1",
        "train.steps=2",
        f"output_dir={out}",
        f"pretrain.cache_dir={tmp_path / 'cache'}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "results.json").read_text())
    assert result["status"] == "ok" and result["steps"] == 2
