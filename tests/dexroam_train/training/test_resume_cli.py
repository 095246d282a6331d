"""`resume=true output_dir=...` alone continues a run with its saved settings; a contradicting
override is refused naming each key and both values; Ctrl-C stops at a step boundary with the
step, the last checkpoint and the exact resume command (exit 130, no traceback)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _train(cwd: Path, *overrides: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dexroam_train", *overrides],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"},
    )


def _settings(robot: Path, out: Path, steps: int) -> list[str]:
    return [
        "policy=pi05_tiny",
        "recipe=robot_only",
        f"data.robot.roots=[{robot}]",
        "data.robot.num_val_episodes=1",
        f"train.steps={steps}",
        "train.batch_size=2",
        "train.save_every=2",
        "train.progress=false",
        "policy.chunk_size=4",
        "validation.every=0",
        "validation.max_batches=1",
        "validation.batch_size=2",
        "wandb.mode=disabled",
        "device=cpu",
        f"output_dir={out}",
    ]


def _step_of_last(out: Path) -> int:
    try:
        path = out / "checkpoints" / "last" / "training_state" / "training_step.json"
        return json.loads(path.read_text())["step"]
    except (OSError, ValueError):
        return -1


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, make_dataset):
    base = tmp_path_factory.mktemp("resume_cli")
    robot = make_dataset(base / "robot", ["robot"] * 3, length=8, seed=1)
    out = base / "run"
    proc = _train(base, *_settings(robot, out, steps=4))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return base, robot, out


def test_resume_alone_continues_the_run_with_its_saved_settings(finished_run):
    base, _, out = finished_run
    saved = (out / "train_config.yaml").read_text()
    assert "batch_size: 2" in saved
    # everything of the run is under output_dir, Hydra's own files included
    assert (out / ".hydra" / "config.yaml").is_file() and not (base / "outputs").exists()
    # extending the run: train.steps is one of the settings a resumed run may change
    proc = _train(base, "resume=true", f"output_dir={out}", "train.steps=6")
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    assert results["steps"] == 6 and _step_of_last(out) == 6
    events = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert any(e.get("event") == "resumed" and e["step"] == 4 for e in events)


def test_resume_refuses_what_contradicts_the_run(finished_run):
    base, robot, out = finished_run
    before = sorted(p.name for p in (out / "checkpoints").iterdir())
    proc = _train(
        base, "resume=true", f"output_dir={out}", "train.batch_size=4", "optimizer.lr=1e-2"
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "train.batch_size: expected the run's own value 2" in proc.stderr
    assert "found 4" in proc.stderr and "optimizer.lr" in proc.stderr
    # another recipe or dataset list: refused before any training
    proc = _train(base, "resume=true", f"output_dir={out}", "recipe=cotrain")
    assert proc.returncode == 2 and "recipe: expected the run's own value" in proc.stderr
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == before
    proc = _train(base, "resume=true")
    assert proc.returncode == 2 and "output_dir: expected the directory of the run" in (proc.stderr)


def test_ctrl_c_stops_at_a_step_boundary_and_says_how_to_resume(tmp_path, make_dataset):
    robot = make_dataset(tmp_path / "robot", ["robot"] * 3, length=8, seed=3)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "dexroam_train", *_settings(robot, out, steps=400)]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    deadline = time.monotonic() + 600  # only against a hung run
    while _step_of_last(out) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr[-3000:]
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    assert "interrupted (SIGINT): main stopped at step" in stderr
    assert "last checkpoint" in stderr
    resume = f"python -m dexroam_train resume=true output_dir={out}"
    assert resume in stderr
    stopped = _step_of_last(out)
    assert 2 <= stopped < 400 and not (out / "results.json").exists()
    # the printed command (extended to finish quickly) continues from that checkpoint
    done = _train(tmp_path, "resume=true", f"output_dir={out}", f"train.steps={stopped + 2}")
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads((out / "results.json").read_text())["steps"] == stopped + 2
