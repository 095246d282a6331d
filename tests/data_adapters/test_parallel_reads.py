"""Episodes read and encoded in worker processes (`data_adapters.pool`, `workers=2`) give the
same dataset as one process, for the robot sources too (human captures:
test_human_capture_convert.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dexroam_train.convert import run
from dexroam_train.core.layout import ACTION_KEY, STATE_KEY
from dexroam_train.data_adapters.frames import read_video
from dexroam_train.data_adapters.synthetic import teleop_log


def _teleop_logs(tmp: Path, write_h5, raw_arrays) -> tuple[Path, list[str]]:
    raw = tmp / "teleop"
    teleop_log.generate_teleop_dataset(
        raw, ("pick_place",), episodes_per_task=3, sim=teleop_log.tiny_sim(duration_s=1.0)
    )
    return raw, [
        "source=robot_teleop",
        "source.reader.sbs_width=128",
        "source.reader.sbs_height=48",
        "source.reader.view_width=null",
        "source.reader.view_height=null",
    ]


def _hdf5_files(tmp: Path, write_h5, raw_arrays) -> tuple[Path, list[str]]:
    raw = tmp / "hdf5"
    for i in range(3):
        write_h5(raw / f"ep{i}.hdf5", raw_arrays(T=12 + 4 * i, seed=i))
    return raw, ["source=dexroam_hdf5", 'task="t"']


def _dataset(root: Path) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    frames = LeRobotDataset("local/dexroam", root=root).hf_dataset.with_format("numpy")
    videos = [read_video(p) for p in sorted(root.glob("videos/**/*.mp4"))]
    return np.stack(frames[STATE_KEY]), np.stack(frames[ACTION_KEY]), videos


@pytest.mark.parametrize("source", [_teleop_logs, _hdf5_files], ids=["robot_teleop", "hdf5"])
def test_parallel_workers_write_the_same_dataset(
    tmp_path, compose_convert, write_h5, raw_arrays, source
):
    raw, overrides = source(tmp_path, write_h5, raw_arrays)

    def convert(out: Path, *extra: str):
        return run(
            compose_convert([f"input={raw}", f"output={out}", "progress=false", *overrides, *extra])
        )

    serial = convert(tmp_path / "serial")
    parallel = convert(tmp_path / "parallel", "workers=2")
    assert serial.episodes == parallel.episodes == 3 and serial.frames == parallel.frames
    s1, a1, v1 = _dataset(tmp_path / "serial")
    s2, a2, v2 = _dataset(tmp_path / "parallel")
    assert np.array_equal(s1, s2) and np.array_equal(a1, a2)
    assert len(v1) == len(v2) == 2 and all(np.array_equal(x, y) for x, y in zip(v1, v2))
    assert not list(tmp_path.glob("**/encode-*"))
