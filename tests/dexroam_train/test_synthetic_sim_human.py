"""`python -m dexroam_train.synthetic sim-human` as a user runs it: the simulated human's recorder
captures, then the convert command it prints (placeholders filled), read back with stock
LeRobotDataset; its gap flags are the simulator's; a gap or scene spread outside its range exits 2
naming it."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ENV = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL="egl", OMP_NUM_THREADS="1")


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, capture_output=True, text=True, env=ENV, timeout=900
    )


def test_the_gap_flags_and_tasks_are_the_simulators():
    from dexroam_train.sim.human import HUMAN_GAP_RANGES, HUMAN_TASKS, HumanGap
    from dexroam_train.sim.tasks import TASKS
    from dexroam_train.synthetic import HUMAN_GAP, SIM_TASKS

    assert {k: (lo, hi) for k, (_, lo, hi) in HUMAN_GAP.items()} == HUMAN_GAP_RANGES
    assert set(HUMAN_GAP) == set(HumanGap.__dataclass_fields__)
    assert SIM_TASKS == HUMAN_TASKS and set(SIM_TASKS) == set(TASKS)  # the robot's tasks, all


def test_sim_human_writes_captures_the_converter_reads(tmp_path):
    """pick_place here (the study's end-to-end test runs box_lift)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexroam_train.cli import quoted_value
    from dexroam_train.core.dataset_meta import DexroamDatasetMetadata
    from dexroam_train.sim.tasks import PickPlace

    captures, robot = tmp_path / "captures", tmp_path / "robot"
    made = _run(
        [
            "-m",
            "dexroam_train.synthetic",
            "sim-human",
            str(captures),
            "--task=pick_place",
            "--episodes=1",
            "--seed=5000",
            "--view-size=32x24",
            "--height=1.85",  # a gap of its own: taller, slower, no walk
            "--speed=1.2",
            "--walk-in=0",
            "--scene-spread=0.5",  # half the task's initial-condition ranges
            "--no-progress",
        ],
        tmp_path,
    )
    assert made.returncode == 0, made.stderr[-2000:]
    assert sorted(p.name for p in captures.glob("*.h5")) == ["episode0001.h5"]
    assert "'height': 1.85" in made.stdout and "'speed': 1.2" in made.stdout
    summary = json.loads((captures / "human_summary.json").read_text())
    assert summary["scene_spread"] == 0.5
    # a robot dataset of the task for temporal alignment: the scripted teleoperator's, converted
    teleop = _run(
        ["-m", "dexroam_train.sim.teleop", str(tmp_path / "robot_hdf5"), "--episodes", "1",
         "--task", "pick_place", "--image-size", "24", "32", "--no-progress"],
        tmp_path,
    )  # fmt: skip
    assert teleop.returncode == 0, teleop.stderr[-2000:]
    conv = _run(
        ["-m", "dexroam_train.convert", "source=dexroam_hdf5", f"input={tmp_path / 'robot_hdf5'}",
         f"output={robot}", f"task={quoted_value(PickPlace.language)}", "fps=10", "progress=false"],
        tmp_path,
    )  # fmt: skip
    assert conv.returncode == 0, conv.stderr[-2000:]
    (line,) = [ln.strip() for ln in made.stdout.splitlines() if "dexroam_train.convert" in ln]
    line = line.replace("<human dataset>", str(tmp_path / "human"))
    line = line.replace("<robot dataset>", str(robot))
    args = shlex.split(line)
    assert args[:3] == ["python", "-m", "dexroam_train.convert"] and "<" not in line
    human = _run([*args[1:], "progress=false"], tmp_path)
    assert human.returncode == 0, human.stderr[-2000:]
    ds = LeRobotDataset("local/dexroam", root=tmp_path / "human", video_backend="pyav")
    (episode,) = DexroamDatasetMetadata(tmp_path / "human").episodes
    assert ds.num_episodes == 1 and episode.source == "human"
    assert episode.task == PickPlace.language  # from the tasks.yaml it wrote
    # resampled to the robot episode's length (temporal alignment), at the robot's view size
    robot_ds = LeRobotDataset("local/dexroam", root=robot, video_backend="pyav")
    assert ds.num_frames == robot_ds.num_frames
    assert tuple(ds[0]["observation.images.head_stereo_left"].shape) == (3, 24, 32)


@pytest.mark.parametrize(
    "flag, setting", [("--arm-scale=2", "human.arm_scale"), ("--scene-spread=3", "scene_spread")]
)
def test_a_gap_outside_its_range_is_one_named_error(tmp_path, flag, setting):
    bad = _run(["-m", "dexroam_train.synthetic", "sim-human", str(tmp_path / "x"), flag], tmp_path)
    assert bad.returncode == 2
    assert f"{setting}:" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "x" / "human_summary.json").exists()
