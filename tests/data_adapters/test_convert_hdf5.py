"""DexRoam HDF5 -> LeRobot v3.0, read back with stock LeRobotDataset (pyav) and compared."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core import layout
from dexroam_train.core.dataset_meta import DexroamDatasetMetadata
from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader
from dexroam_train.data_adapters.lerobot_records import read_episode_metadata
from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset

LEFT_IMG = "/images_dict/stereo_left/rgb"
RIGHT_IMG = "/images_dict/stereo_right/rgb"
FPS = 30
HORIZON = 32
TASK = "pick up the red cup"
REPO = "local/dexroam_test"
LENGTHS = (30, 40)
# Isaac-GR00T's RotationType values (gr00t/data/schema.py); null = not a rotation-only field
GR00T_ROTATION_TYPES = {
    None,
    "axis_angle",
    "quaternion",
    "rotation_6d",
    "matrix",
    "euler_angles_rpy",
    "euler_angles_ryp",
    "euler_angles_pry",
    "euler_angles_pyr",
    "euler_angles_yrp",
    "euler_angles_ypr",
}


def _load(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(
        REPO,
        root=root,
        video_backend="pyav",
        delta_timestamps={"action": [k / FPS for k in range(HORIZON)]},
    )


@pytest.fixture(scope="module")
def cli_dataset(tmp_path_factory, raw_arrays, write_h5):
    """Two robot episodes converted through the CLI, run from an empty working directory."""
    base = tmp_path_factory.mktemp("cli")
    raws = []
    for i, T in enumerate(LENGTHS):
        a = raw_arrays(T=T, seed=i)
        if i == 0:  # a pure-blue BGR frame sequence on the left view: must decode as RGB blue
            a[LEFT_IMG] = np.zeros_like(a[LEFT_IMG])
            a[LEFT_IMG][..., 0] = 255
        write_h5(base / "in" / f"ep{i}.hdf5", a)
        raws.append(a)
    out = base / "out"
    cwd = base / "cwd"
    cwd.mkdir()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "dexroam_train.convert",
            "source=dexroam_hdf5",
            f"input={base / 'in'}",
            f"output={out}",
            f"task={TASK}",
            f"repo_id={REPO}",
            f"fps={FPS}",
            "progress=false",
        ],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {"out": out, "raws": raws, "cwd": cwd, "stdout": proc.stdout}


def test_cli_writes_nothing_into_cwd_and_prints_summary(cli_dataset, leftovers):
    assert list(cli_dataset["cwd"].iterdir()) == []  # no outputs/, .hydra/ or log files
    assert "wrote 2 episodes, 70 frames" in cli_dataset["stdout"]
    assert str(cli_dataset["out"]) in cli_dataset["stdout"]
    assert leftovers(cli_dataset["out"].parent) == []


def test_state_action_equal_hdf5_values(cli_dataset, expected_state_action):
    ds = _load(cli_dataset["out"])
    assert ds.num_episodes == 2 and ds.num_frames == sum(LENGTHS)
    assert ds.fps == FPS
    hf = ds.hf_dataset.with_format("numpy")
    offset = 0
    for a, T in zip(cli_dataset["raws"], LENGTHS):
        exp_state, exp_action = expected_state_action(a)
        got_state = np.stack(hf["observation.state"][offset : offset + T])
        got_action = np.stack(hf["action"][offset : offset + T])
        np.testing.assert_allclose(got_state, exp_state, rtol=0, atol=1e-6)
        np.testing.assert_allclose(got_action, exp_action, rtol=0, atol=1e-6)
        offset += T
    # the action chunk through delta_timestamps: frames t..t+31, padded past the episode end
    exp_state, exp_action = expected_state_action(cli_dataset["raws"][1])
    item = ds[LENGTHS[0] + 20]  # episode 1, frame 20
    chunk = item["action"].numpy()
    valid = ~item["action_is_pad"].numpy()
    assert chunk.shape == (HORIZON, layout.ACTION_DIM) and valid.sum() == LENGTHS[1] - 20
    np.testing.assert_allclose(chunk[valid], exp_action[20:], atol=1e-6)
    np.testing.assert_allclose(item["observation.state"].numpy(), exp_state[20], atol=1e-6)
    assert item["task"] == TASK
    assert float(item["timestamp"]) == pytest.approx(20 / FPS)


def test_images_decode_to_rgb_source(cli_dataset):
    ds = _load(cli_dataset["out"])
    left, right = layout.IMAGE_KEYS
    # episode 0, left view: stored BGR (255, 0, 0) = blue -> RGB (0, 0, 1)
    img = ds[5][left].numpy()
    assert img.shape == (3, 48, 64)
    np.testing.assert_allclose(img.mean(axis=(1, 2)), [0.0, 0.0, 1.0], atol=0.03)
    # episode 1, both views: close to the source frames flipped BGR -> RGB
    a = cli_dataset["raws"][1]
    for k in (0, 17, LENGTHS[1] - 1):
        item = ds[LENGTHS[0] + k]
        for key, h5key in ((left, LEFT_IMG), (right, RIGHT_IMG)):
            got = item[key].numpy().transpose(1, 2, 0) * 255.0
            want = a[h5key][k][..., ::-1].astype(np.float64)
            assert np.abs(got - want).mean() < 12.0, (key, k, np.abs(got - want).mean())
            # and clearly not the unflipped (BGR) image
            assert np.abs(got - a[h5key][k]).mean() > np.abs(got - want).mean() + 10


def test_metadata_files(cli_dataset):
    root = cli_dataset["out"]
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["features"]["observation.state"]["names"] == layout.state_names()
    assert info["features"]["action"]["names"] == layout.action_names()
    for key in layout.IMAGE_KEYS:
        assert info["features"][key]["dtype"] == "video"
        assert info["features"][key]["info"]["video.fps"] == FPS
    stats = json.loads((root / "meta/stats.json").read_text())
    for key in ("observation.state", "action"):
        for q in ("q01", "q10", "q50", "q90", "q99", "mean", "std", "min", "max"):
            assert q in stats[key], (key, q)
        assert len(stats[key]["q01"]) == info["features"][key]["shape"][0]
        assert np.all(np.array(stats[key]["q01"]) <= np.array(stats[key]["q99"]) + 1e-9)
    assert "q99" in stats[layout.IMAGE_KEYS[0]]

    modality = json.loads((root / "meta/modality.json").read_text())
    # a pose component is two GR00T fields: xyz and the rot6d rotation (rotation_type rotation_6d)
    assert modality["state"]["arm_left_pos"] == {
        **modality["state"]["arm_left_pos"],
        "start": 0,
        "end": 3,
        "rotation_type": None,
    }
    assert modality["state"]["arm_left_rot6d"] == {
        **modality["state"]["arm_left_rot6d"],
        "start": 3,
        "end": 9,
        "rotation_type": "rotation_6d",
    }
    assert [k for k, v in modality["action"].items() if v["rotation_type"] == "rotation_6d"] == [
        "arm_left_rot6d",
        "arm_right_rot6d",
        "torso_rot6d",
    ]
    assert modality["state"]["head"] == {**modality["state"]["head"], "start": 51, "end": 53}
    assert modality["action"]["hand_left"]["start"] == 0
    assert (modality["action"]["base"]["start"], modality["action"]["base"]["end"]) == (53, 56)
    assert modality["action"]["arm_left_pos"]["absolute"] is False
    assert modality["action"]["arm_left_rot6d"]["absolute"] is False
    assert modality["video"]["head_stereo_left"]["original_key"] == layout.IMAGE_KEYS[0]
    assert modality["annotation"]["human.task_description"]["original_key"] == "task_index"
    for part, comps in (("state", layout.STATE_COMPONENTS), ("action", layout.ACTION_COMPONENTS)):
        slices = [(v["start"], v["end"]) for v in modality[part].values()]
        assert slices == sorted(slices) and slices[0][0] == 0 and slices[-1][1] == comps[-1].stop
        assert all(a[1] == b[0] for a, b in zip(slices, slices[1:]))  # contiguous, no overlap
        for v in modality[part].values():  # Isaac-GR00T's LeRobotStateActionMetadata fields
            assert set(v) <= {
                "start",
                "end",
                "original_key",
                "absolute",
                "rotation_type",
                "dtype",
                "range",
            }
            assert v["rotation_type"] in GR00T_ROTATION_TYPES, v
            # a rotation_type describes a rotation-only field of matching width
            width = {None: None, "rotation_6d": 6, "quaternion": 4, "axis_angle": 3}
            assert width.get(v["rotation_type"]) in (None, v["end"] - v["start"]), v

    dex = json.loads((root / "meta/dexroam.json").read_text())
    assert dex["action_mode"] == "relative" and dex["layout"] == json.loads(
        json.dumps(ActionSpace().describe())
    )
    assert dex["converter_version"]

    rows = read_episode_metadata(root)
    assert [r["episode_index"] for r in rows] == [0, 1]
    assert [r["source"] for r in rows] == ["robot", "robot"]
    assert [r["original_length"] for r in rows] == list(LENGTHS)
    assert rows[1]["source_file"].endswith("ep1.hdf5") and rows[1]["task"] == TASK
    assert (
        rows[0]["resample_factor"] == 1.0 and rows[0]["alignment"]["temporal_resampling"] is False
    )
    episodes = pd.read_parquet(root / "meta/episodes/chunk-000/file-000.parquet")
    assert list(episodes["dexroam/source"]) == ["robot", "robot"]
    assert list(episodes["length"]) == list(LENGTHS)


def test_human_tag_absolute_actions_and_resize(
    tmp_path, write_h5, expected_state_action, raw_arrays
):
    """An already-aligned human episode in the same schema converts the same way, tagged human;
    action_mode=absolute puts next absolute poses in the arm/torso slots; resize applies."""
    robot_raw, human_raw = raw_arrays(T=20, seed=3), raw_arrays(T=25, seed=4)
    robot_path = write_h5(tmp_path / "robot" / "r.hdf5", robot_raw)
    human_path = write_h5(tmp_path / "human" / "h.h5", human_raw, compress_images=True)
    episodes = [
        *DexRoamHDF5Reader("robot").read(robot_path),
        *DexRoamHDF5Reader("human", demonstrator_id="p07").read(human_path),
    ]
    out = tmp_path / "mixed"
    summary = write_lerobot_dataset(
        episodes,
        out,
        repo_id=REPO,
        fps=FPS,
        task=TASK,
        action_mode="absolute",
        image_size=(24, 32),
        show_progress=False,
    )
    assert summary.episodes == 2 and summary.frames == 45
    assert summary.sources == {"robot": 1, "human": 1}
    rows = read_episode_metadata(out)
    assert [r["source"] for r in rows] == ["robot", "human"]
    assert DexroamDatasetMetadata(out).episodes_by_source() == {"robot": [0], "human": [1]}
    assert rows[1]["demonstrator_id"] == "p07"
    assert rows[1]["alignment"]["embodiment"] == "pre-aligned"

    ds = _load(out)
    assert ds[0][layout.IMAGE_KEYS[0]].shape == (3, 24, 32)
    # the gzip-chunked human views decode to the (resized) RGB source
    import cv2

    want = cv2.resize(human_raw[LEFT_IMG][10][..., ::-1], (32, 24), interpolation=cv2.INTER_AREA)
    got = ds[20 + 10][layout.IMAGE_KEYS[0]].numpy().transpose(1, 2, 0) * 255.0
    assert np.abs(got - want).mean() < 15.0
    hf = ds.hf_dataset.with_format("numpy")
    _, exp_action = expected_state_action(human_raw, action_mode="absolute")
    got = np.stack(hf["action"][20:45])
    np.testing.assert_allclose(got, exp_action, atol=1e-6)
    modality = json.loads((out / "meta/modality.json").read_text())
    assert modality["action"]["arm_left_pos"]["absolute"] is True
    assert modality["action"]["arm_left_rot6d"]["absolute"] is True
    assert json.loads((out / "meta/dexroam.json").read_text())["action_mode"] == "absolute"


def test_cli_help_and_cfg_job(tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    run = [sys.executable, "-m", "dexroam_train.convert"]
    help_out = subprocess.run(
        run + ["--help"], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=300
    )
    assert help_out.returncode == 0 and "source=dexroam_hdf5" in help_out.stdout
    cfg = subprocess.run(
        run
        + [
            "--cfg",
            "job",
            "input=a.hdf5",
            "output=out",
            "fps=15",
            "action_mode=absolute",
            "source.reader.source_tag=human",
            "resize=[480,640]",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert cfg.returncode == 0, cfg.stderr
    assert "DexRoamHDF5Reader" in cfg.stdout and "source_tag: human" in cfg.stdout
    assert "fps: 15" in cfg.stdout and "action_mode: absolute" in cfg.stdout
    # forgetting input/output: one clear line, no traceback
    bare = subprocess.run(
        run + [f"input={tmp_path / 'x'}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert bare.returncode == 2 and "missing output=" in bare.stderr
    assert "Traceback" not in bare.stderr
    assert list(tmp_path.iterdir()) == []
