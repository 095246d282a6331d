"""`python -m dexroam_train.convert source=human_capture` end to end on recorder files: read back
with stock LeRobotDataset, the stage lists, task/demonstrator metadata, on_error, workers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexroam_train.convert import run
from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
from dexroam_train.data_adapters.human_capture import HumanCaptureReader
from dexroam_train.data_adapters.lerobot_records import read_episode_metadata
from dexroam_train.data_adapters.reader import EpisodeReadError
from dexroam_train.core.layout import ACTION_KEY, IMAGE_KEYS, STATE_KEY


@pytest.fixture(scope="session")
def convert(compose_convert):
    """Factory `convert(input, output, *overrides)`: `source=human_capture`, 64x48 frames."""

    def convert(inp, out, *extra: str):
        return run(
            compose_convert(
                [
                    "source=human_capture",
                    f"input={inp}",
                    f"output={out}",
                    "progress=false",
                    "source.reader.image_size=[64,48]",
                    *extra,
                ]
            )
        )

    return convert


def read_back(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/human", root=root)
    frames = ds.hf_dataset.with_format("numpy")
    return ds, np.stack(frames[STATE_KEY]), np.stack(frames[ACTION_KEY])


@pytest.fixture(scope="module")
def converted(tmp_path_factory, convert, capture_dir):
    tmp = tmp_path_factory.mktemp("human")
    mapping = tmp / "tasks.yaml"
    mapping.write_text(f"{capture_dir}/episode0002.h5: {{task: pour water, demonstrator: bob}}\n")
    out = tmp / "ds"
    summary = convert(
        capture_dir,
        out,
        'task="walk and reach"',
        "source.reader.temporal.target_length=30",
        f"source.reader.task_map={mapping}",
    )
    return summary, out, mapping


def test_converted_dataset_reads_back_with_stock_lerobot(converted, capture_dir):
    summary, out, mapping = converted
    assert summary.episodes == 3 and summary.frames == 90 and summary.sources == {"human": 3}
    assert [s[0].rsplit("/", 1)[-1] for s in summary.skipped] == ["episode0004.error.h5"]
    ds, state, action = read_back(out)
    assert ds.num_episodes == 3 and len(ds) == 90
    item = ds[0]
    assert tuple(item[IMAGE_KEYS[0]].shape) == (3, 48, 64)
    # what was written is what the reader + action-semantic stage give
    reader = HumanCaptureReader(
        default_task="walk and reach",
        temporal={"target_length": 30},
        image_size=(64, 48),
        task_map=str(mapping),
    )
    (ep,) = reader.read(capture_dir / "episode0001.h5")
    s, a = episode_to_arrays(ep)
    assert np.abs(state[:30] - s).max() < 1e-6 and np.abs(action[:30] - a).max() < 1e-6
    rows = read_episode_metadata(out)
    assert [r["source"] for r in rows] == ["human"] * 3
    assert [r["task"] for r in rows] == ["walk and reach", "pour water", "walk and reach"]
    assert rows[1]["demonstrator_id"] == "bob"
    align = rows[0]["alignment"]
    assert align["stages"] == ["embodiment", "hands", "temporal", "action_semantic"]
    assert align["temporal"]["original_length"] == 40 and rows[0]["original_length"] == 40
    info = json.loads((out / "meta" / "dexroam.json").read_text())
    assert info["action_mode"] == "relative"
    assert [s[0].rsplit("/", 1)[-1] for s in info["skipped"]] == ["episode0004.error.h5"]


def test_retargeted_absolute_is_a_shorter_stage_list(tmp_path, convert, capture_dir):
    out = tmp_path / "ds"
    summary = convert(
        capture_dir / "episode0003.h5", out, 'task="walk"', "stage=retargeted_absolute"
    )
    assert summary.episodes == 1 and summary.frames == 36  # not resampled
    row = read_episode_metadata(out)[0]
    assert row["alignment"]["stages"] == ["embodiment", "hands", "action_semantic"]
    assert json.loads((out / "meta" / "dexroam.json").read_text())["action_mode"] == "absolute"


def test_bad_file_stops_everything_or_is_skipped(tmp_path, convert, copy_capture, edit_capture):
    inp = tmp_path / "in"
    copy_capture("episode0001", inp)
    bad = copy_capture("episode0002", inp)

    def truncate(f):
        f["zed/frame_jpeg_bytes"][20] = f["zed/frame_jpeg_bytes"][20][:200]

    edit_capture(bad, truncate)
    out = tmp_path / "ds"
    with pytest.raises(EpisodeReadError, match=r"episode0002\.h5.*zed/frame_jpeg_bytes.*frame 20"):
        convert(inp, out, 'task="t"', "stage=retargeted_absolute")
    assert not out.exists() and not list(tmp_path.glob("ds.tmp-*"))  # nothing written
    summary = convert(inp, out, 'task="t"', "stage=retargeted_absolute", "on_error=skip")
    assert summary.episodes == 1
    assert summary.skipped[0][0].endswith("episode0002.h5") and "frame 20" in summary.skipped[0][1]


def test_parallel_workers_write_the_same_dataset(tmp_path, convert, capture_dir):
    args = ('task="t"', "stage=retargeted_absolute")
    serial = convert(capture_dir, tmp_path / "serial", *args)
    parallel = convert(capture_dir, tmp_path / "parallel", *args, "workers=2")
    assert serial.frames == parallel.frames == 124
    _, s1, a1 = read_back(tmp_path / "serial")
    _, s2, a2 = read_back(tmp_path / "parallel")
    assert np.array_equal(s1, s2) and np.array_equal(a1, a2)
    assert not list(tmp_path.glob("**/encode-*"))


def test_lerobot_frames_are_true_rgb(tmp_path, convert):
    """Synthetic scene: red grows to the right, green downwards, blue is 0 at frame 0. Through the
    recorder's swapped-channel JPEG, the reader and the video encoder, LeRobot decodes it so."""
    from dexroam_train.data_adapters.synthetic.motion import simulate_task_motion
    from dexroam_train.data_adapters.synthetic.recorder import write_recorder_capture

    m = simulate_task_motion("pick_place", duration_s=0.5, fps=10.0, rng=0)
    write_recorder_capture(tmp_path / "in" / "episode0001.h5", m, rng=0, image_size=(384, 108))
    convert(tmp_path / "in", tmp_path / "ds", 'task="t"', "stage=retargeted_absolute")
    ds, _, _ = read_back(tmp_path / "ds")
    img = ds[0][IMAGE_KEYS[0]].numpy()  # (3, H, W) float in [0, 1], RGB
    red, green, blue = img
    assert red[:, -8:].mean() > red[:, :8].mean() + 0.3
    assert green[-8:].mean() > green[:8].mean() + 0.3
    assert blue.mean() < 0.15
