"""`python -m dexroam_train.synthetic` as a user runs it: generate robot HDF5 episodes and recorder
captures at tiny sizes, run the convert commands the generator prints, read the datasets back
with stock LeRobotDataset; the bad command lines exit 2 with one line."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

GENERATE = [sys.executable, "-m", "dexroam_train.synthetic"]
ENV = dict(os.environ, HF_HUB_OFFLINE="1")


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, env=ENV, timeout=600)


def _convert_command(stdout: str, **placeholders: Path) -> list[str]:
    """The `python -m dexroam_train.convert ...` line the generator printed, placeholders filled."""
    (line,) = [ln.strip() for ln in stdout.splitlines() if "dexroam_train.convert" in ln]
    for name, path in placeholders.items():
        line = line.replace(f"<{name.replace('_', ' ')}>", str(path))
    assert "<" not in line, line
    args = shlex.split(line)
    assert args[:3] == ["python", "-m", "dexroam_train.convert"]
    return [sys.executable, *args[1:], "progress=false"]


def _episodes(root: Path) -> tuple[int, list[int], set[str], set[str]]:
    """(episodes LeRobot reads, their lengths, tasks, sources)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexroam_train.core.dataset_meta import DexroamDatasetMetadata

    ds = LeRobotDataset("local/dexroam", root=root, video_backend="pyav")
    episodes = DexroamDatasetMetadata(root).episodes
    return (
        ds.num_episodes,
        [e.length for e in episodes],
        {e.task for e in episodes},
        {e.source for e in episodes},
    )


def test_generate_and_convert_robot_and_human_data(tmp_path):
    robot_raw, human_raw = tmp_path / "robot_hdf5", tmp_path / "captures"
    robot_ds, human_ds = tmp_path / "robot_ds", tmp_path / "human_ds"
    robot = _run(
        GENERATE
        + ["robot-hdf5", str(robot_raw), "--episodes", "2", "--seconds", "1"]
        + ["--view-size", "64x48", "--task", "pour_water"],
        tmp_path,
    )
    assert robot.returncode == 0, robot.stderr
    assert sorted(p.name for p in robot_raw.iterdir()) == [
        "pour_water_000.hdf5",
        "pour_water_001.hdf5",
    ]
    assert f"to {robot_raw}" in robot.stdout and "31 frames each" in robot.stdout
    assert "robot-hdf5" in robot.stderr  # the progress bar
    res = _run(_convert_command(robot.stdout, robot_dataset=robot_ds), tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    n, lengths, tasks, sources = _episodes(robot_ds)
    assert n == 2 and lengths == [31, 31] and sources == {"robot"}
    assert tasks == {"pour water from the bottle into the cup"}

    human = _run(
        GENERATE
        + ["recorder", str(human_raw), "--episodes", "2", "--seconds", "0.6"]
        + ["--image-size", "256x72", "--task", "pour_water"],
        tmp_path,
    )
    assert human.returncode == 0, human.stderr
    assert {p.name for p in human_raw.glob("*.h5")} == {"episode0001.h5", "episode0002.h5"}
    assert (human_raw / "tasks.yaml").is_file() and "tasks.yaml" in human.stdout
    command = _convert_command(human.stdout, human_dataset=human_ds, robot_dataset=robot_ds)
    res = _run(command + ["source.reader.image_size=[64,48]"], tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    n, lengths, tasks, sources = _episodes(human_ds)
    # resampled to the mean length of the robot episodes of the same task (matched by its text)
    assert n == 2 and lengths == [31, 31] and sources == {"human"}
    assert tasks == {"pour water from the bottle into the cup"}


def test_robot_teleop_logs_and_their_convert_command(tmp_path):
    out = tmp_path / "teleop"
    res = _run(
        GENERATE
        + ["robot-teleop", str(out), "--episodes", "1", "--seconds", "0.5"]
        # a side-by-side size the reader must be told about
        + ["--sbs-size", "128x48"],
        tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert (out / "pick_place_000" / "meta.json").is_file()
    assert 10 <= len(list((out / "pick_place_000" / "camera").glob("*.jpg"))) <= 20  # ~30 Hz
    command = _convert_command(res.stdout, robot_dataset=tmp_path / "ds")
    assert "source=robot_teleop" in command
    assert "source.reader.sbs_width=128" in command and "source.reader.sbs_height=48" in command


@pytest.mark.parametrize(
    "args, message",
    [
        ([], "the following arguments are required: COMMAND"),
        (["robot-hdf5"], "the following arguments are required: OUT"),
        (["recorder", "{tmp}/x", "--task", "juggle"], "invalid choice: 'juggle'"),
        (["robot-hdf5", "{tmp}/x", "--episodes", "0"], "must be > 0"),
        (["recorder", "{tmp}/x", "--image-size", "640"], "expected WxH"),
        (["robot-hdf5", "{tmp}/full"], "is not an empty folder"),
        (["robot-teleop", "{tmp}/x", "--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_usage_errors_are_one_line_and_exit_2(tmp_path, args, message):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    res = _run(GENERATE + [a.format(tmp=tmp_path) for a in args], tmp_path)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and message in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("command", ["robot-hdf5", "recorder", "robot-teleop"])
def test_help_of_every_command(tmp_path, command):
    res = _run(GENERATE + [command, "--help"], tmp_path)
    assert res.returncode == 0 and "--episodes" in res.stdout and "--seed" in res.stdout
    assert "--task" in res.stdout and "--seconds" in res.stdout


def test_task_names_are_the_task_scripts():
    from dexroam_train import synthetic
    from dexroam_train.data_adapters.synthetic.tasks import TASKS

    assert synthetic.TASKS == tuple(sorted(TASKS))


def test_no_data_adapter_module_runs_silently(tmp_path):
    """The generators' old module paths are no commands: running one fails loudly."""
    res = _run([sys.executable, "-m", "dexroam_train.data_adapters.synthetic", "--help"], tmp_path)
    assert res.returncode != 0 and "cannot be directly executed" in res.stderr


def test_no_data_adapter_module_has_a_main_block(repo_root):
    """Generators are run through `dexroam_train.synthetic`; a data_adapters module run with -m
    would otherwise import and exit 0 without a word."""
    for path in (repo_root / "data_adapters").rglob("*.py"):
        assert path.name != "__main__.py", path
        assert '__name__ == "__main__"' not in path.read_text(), path


def test_help_imports_no_heavy_library(tmp_path):
    res = _run([sys.executable, "-X", "importtime", *GENERATE[1:], "--help"], tmp_path)
    assert res.returncode == 0 and "robot-hdf5" in res.stdout and "recorder" in res.stdout
    imported = {ln.rsplit("|", 1)[-1].strip() for ln in res.stderr.splitlines() if "|" in ln}
    assert "dexroam_train.cli" in imported  # -X importtime did report the imports
    assert not imported & {"torch", "lerobot", "transformers", "scipy", "h5py"}
