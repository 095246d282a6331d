"""`python -m dexroam_train.convert source=robot_teleop` end to end: synthetic raw teleop logs ->
LeRobot v3.0 dataset -> read back with stock LeRobotDataset(video_backend="pyav")."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace, encode_state
from dexroam_train.data_adapters import robot_teleop as rt
from dexroam_train.data_adapters.synthetic import teleop_log as st
from dexroam_train.data_adapters.lerobot_records import read_episode_metadata


def test_convert_robot_teleop_and_read_back(tmp_path: Path):
    raw = tmp_path / "raw"
    paths = st.generate_teleop_dataset(
        raw,
        ("pick_place", "pour_water"),
        episodes_per_task=1,
        seed=2,
        sim=st.tiny_sim(duration_s=2.0),
    )
    out = tmp_path / "dataset"
    cmd = [
        sys.executable,
        "-m",
        "dexroam_train.convert",
        "source=robot_teleop",
        f"input={raw}",
        f"output={out}",
        "progress=false",
        "source.reader.sbs_width=128",
        "source.reader.sbs_height=48",
        "source.reader.view_width=null",
        "source.reader.view_height=null",
    ]
    res = subprocess.run(
        cmd, capture_output=True, text=True, env=dict(os.environ, HF_HUB_OFFLINE="1")
    )
    assert res.returncode == 0, res.stdout + res.stderr

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(
        "local/dexroam",
        root=out,
        video_backend="pyav",
        delta_timestamps={"action": [k / 30 for k in range(4)]},
    )
    reader = rt.RobotTeleopReader(sbs_width=128, sbs_height=48, view_width=None, view_height=None)
    episodes = [reader.read(p)[0] for p in sorted(paths)]
    assert ds.num_episodes == 2 and len(ds) == sum(len(e) for e in episodes)
    states = np.concatenate([encode_state(e) for e in episodes])
    actions = np.concatenate([ActionSpace().encode(e, dtype=np.float32) for e in episodes])
    for i in (0, 7, len(ds) - 1):
        item = ds[i]
        np.testing.assert_allclose(item[layout.STATE_KEY].numpy(), states[i], rtol=0, atol=1e-6)
        np.testing.assert_allclose(
            item[layout.ACTION_KEY][0].numpy(), actions[i], rtol=0, atol=1e-6
        )
        assert item[layout.IMAGE_KEYS[0]].shape == (3, 48, 64)
        assert item[layout.IMAGE_KEYS[1]].shape == (3, 48, 64)
    # decoded video is close to the JPEG's left half (lossy twice: JPEG then h264)
    left = ds[3][layout.IMAGE_KEYS[0]].numpy().transpose(1, 2, 0) * 255.0
    assert np.abs(left - episodes[0].images[layout.IMAGE_KEYS[0]][3]).mean() < 20.0
    meta = read_episode_metadata(out)
    assert [m["source"] for m in meta] == ["robot", "robot"]
    assert meta[0]["demonstrator_id"] == "sim_operator"
    assert meta[0]["alignment"]["input_format"] == "robot_teleop"
