"""SIGKILL mid-run, `resume=true`, and the final weights equal an uninterrupted run's."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
from safetensors.torch import load_file

STEPS = 10


def _overrides(robot: Path, human: Path, out: Path, cache: Path) -> list[str]:
    return [
        "policy=pi05_tiny",
        "recipe=cotrain",
        f"data.robot.roots=[{robot}]",
        f"data.human.roots=[{human}]",
        f"train.steps={STEPS}",
        "train.save_every=2",
        "train.keep_last=null",
        "train.log_every=1",
        "validation.every=3",
        "wandb.mode=disabled",
        "policy.chunk_size=4",
        "train.batch_size=2",
        "validation.max_batches=1",
        "validation.batch_size=2",
        "train.progress=false",
        "data.robot.num_val_episodes=1",
        "optimizer.lr=3e-3",
        "scheduler.warmup_steps=2",
        f"output_dir={out}",
        f"pretrain.cache_dir={cache}",
    ]


def _last_step(out: Path) -> int:
    """The step of the checkpoint `last` points at (-1 while there is none)."""
    try:
        return json.loads(
            (out / "checkpoints" / "last" / "training_state" / "training_step.json").read_text()
        )["step"]
    except (OSError, ValueError):
        return -1


def test_sigkill_resume_matches_uninterrupted(tmp_path, make_dataset, compose_train):
    from dexroam_train.training.recipes import run

    robot = make_dataset(tmp_path / "robot", ["robot"] * 3, length=8, seed=1)
    human = make_dataset(tmp_path / "human", ["human"] * 2, length=8, seed=2)

    # the run that gets killed, in its own process
    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "dexroam_train", *_overrides(robot, human, killed, tmp_path / "c")]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    target = killed / "checkpoints" / "000004"
    # Kill once the step-4 checkpoint is complete, i.e. once `last` points at it (or later): its
    # directory appears at a rename and `last` follows only after an fsync, so a kill on the
    # directory alone could still find `last` at step 2 on a busy machine. The bound is only
    # against a hung run (an unloaded run gets there in seconds).
    deadline = time.monotonic() + 900
    while _last_step(killed) < 4 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert target.exists(), "the run ended before its step-4 checkpoint"
    assert not (killed / "results.json").exists()
    assert not (killed / "checkpoints" / f"{STEPS:06d}").exists()  # really interrupted mid-way
    step_killed = json.loads(
        (killed / "checkpoints" / "last" / "training_state" / "training_step.json").read_text()
    )["step"]
    assert 4 <= step_killed < STEPS

    resumed = run(compose_train(_overrides(robot, human, killed, tmp_path / "c") + ["resume=true"]))
    reference = run(compose_train(_overrides(robot, human, tmp_path / "straight", tmp_path / "c")))
    assert resumed["steps"] == reference["steps"] == STEPS

    a = load_file(str(killed / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"))
    b = load_file(
        str(
            tmp_path
            / "straight"
            / "checkpoints"
            / "last"
            / "pretrained_model"
            / "model.safetensors"
        )
    )
    init = load_file(
        str(killed / "checkpoints" / "000002" / "pretrained_model" / "model.safetensors")
    )
    assert set(a) == set(b)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-6, msg=f"{k} differs after resume")
    assert any(
        not torch.equal(a[k], init[k]) for k in a
    )  # training after the kill changed the weights
    assert abs(resumed["final_loss"] - reference["final_loss"]) < 1e-5
    events = [json.loads(x) for x in (killed / "metrics.jsonl").read_text().splitlines()]
    assert any(e.get("event") == "resumed" and e["step"] == step_killed for e in events)


def test_dangling_last_falls_back_and_stale_files_are_removed(tmp_path):
    """A kill between the two renames of a re-save leaves `last` dangling: resume then takes the
    newest complete step (not step 0); `.tmp-*`/`.old-*` leftovers are removed before training."""
    from dexroam_train.training import checkpoints as ck

    root = tmp_path / "checkpoints"
    for step in (2, 4):
        d = root / f"{step:06d}" / "training_state"
        d.mkdir(parents=True)
        (d / "training_step.json").write_text(json.dumps({"step": step}))
    (root / "000006").mkdir()  # no training_state: incomplete, never chosen
    (root / "last").symlink_to("000008")  # dangling
    (root / ".tmp-000008-123" / "pretrained_model").mkdir(parents=True)
    (root / ".old-000008-123").mkdir()
    assert ck.last_checkpoint(tmp_path) == (root / "000004").resolve()
    assert ck.remove_stale(tmp_path) == [".old-000008-123", ".tmp-000008-123"]
    assert sorted(p.name for p in root.iterdir()) == ["000002", "000004", "000006", "last"]
    assert ck.last_checkpoint(tmp_path / "nowhere") is None


def test_each_rank_gets_its_own_generators_back():
    from dexroam_train.training import checkpoints as ck

    torch.manual_seed(0)
    r0 = ck.rng_state()
    torch.manual_seed(1)
    r1 = ck.rng_state()
    saved = {"per_rank": [r0, r1]}
    assert ck.rng_state_of_rank(saved, 1, 2) is r1 and ck.rng_state_of_rank(saved, 0, 2) is r0
    assert ck.rng_state_of_rank(saved, 0, 4) is None  # another world size: not restored
    ck.set_rng_state(r1)
    a = torch.rand(3)
    ck.set_rng_state(r1)
    torch.testing.assert_close(torch.rand(3), a)
