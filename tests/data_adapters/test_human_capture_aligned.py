"""The public alignment's output files (absolute poses only) read by `source=dexroam_hdf5` as
human episodes: converting a raw capture directly and converting the public alignment's output
of it give the same state and action."""

from __future__ import annotations

import numpy as np
import pytest

from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
from dexroam_train.data_adapters.dexroam_hdf5 import (
    ABSOLUTE_BASE_KEY,
    DexRoamHDF5Reader,
    aligned_arrays,
    write_dexroam_hdf5,
)
from dexroam_train.data_adapters.human_capture import HumanCaptureReader
from dexroam_train.core.layout import ACTION, IMAGE_KEYS, STATE

EPISODES = ("episode0001", "episode0002", "episode0003")  # tests/fixtures/dexroam_capture
BODY = [STATE[c].slice for c in ("arm_left", "arm_right", "torso", "head")]
BODY_ACTION = [ACTION[c].slice for c in ("arm_left", "arm_right", "torso", "head", "base")]


def bgr_images(episode) -> dict[str, np.ndarray]:
    """The public alignment stores its `rgb` frames in BGR order."""
    names = ("/images_dict/stereo_left/rgb", "/images_dict/stereo_right/rgb")
    return {
        name: np.stack([episode.images[k][i][..., ::-1] for i in range(len(episode))])
        for name, k in zip(names, IMAGE_KEYS)
    }


def public_aligned_arrays(public_alignment, name: str, run: str, episode) -> dict[str, np.ndarray]:
    """The public alignment's output file of `name` for `run`, rebuilt from the fixture npz."""
    ref = public_alignment(name)
    return {
        "/time": ref[f"{run}__frame_times_s"],
        "/fk_poses_dict_from_state/astribot_arm_left": ref[f"{run}__arm_left_pose7"],
        "/fk_poses_dict_from_state/astribot_arm_right": ref[f"{run}__arm_right_pose7"],
        "/fk_poses_dict_from_state/astribot_torso": ref[f"{run}__torso_pose7"],
        "/dex_hand_dict/left/state": ref[f"{run}__xhand_left_deg"],
        "/dex_hand_dict/right/state": ref[f"{run}__xhand_right_deg"],
        "/joints_dict/joints_position_command": ref[f"{run}__head_cmd_yaw_pitch"],
        ABSOLUTE_BASE_KEY: ref[f"{run}__chassis_xyyaw"],
        "/human_hand_dict/left/raw_data": ref[f"{run}__human_hand_left_pose7x25"],
        **bgr_images(episode),
    }


@pytest.fixture(scope="module")
def direct(capture):
    """Each fixture converted directly (this project's alignment, resampled to 30 frames)."""
    reader = HumanCaptureReader(
        default_task="t", temporal={"target_length": 30}, image_size=(32, 24)
    )
    return {name: reader.read(capture(name))[0] for name in EPISODES}


def test_own_aligned_output_converts_to_the_same_state_and_action(direct, tmp_path):
    for name, ep in direct.items():
        path = write_dexroam_hdf5(
            tmp_path / f"{name}_astribot_retargeted.hdf5",
            {**aligned_arrays(ep, time_start=1.76e9), **bgr_images(ep)},
            attrs={"resample_source_episode_length": 40, "resample_target_episode_length": 30},
        )
        (back,) = DexRoamHDF5Reader(task="t").read(path)
        assert back.source == "human" and back.metadata["alignment"]["schema"] == "aligned"
        assert back.metadata["original_length"] == 40 and back.recorded_relative is None
        s1, a1 = episode_to_arrays(ep)
        s2, a2 = episode_to_arrays(back)
        assert np.abs(s1 - s2).max() < 1e-6 and np.abs(a1 - a2).max() < 1e-6, name
        assert np.array_equal(back.images[IMAGE_KEYS[0]][3], ep.images[IMAGE_KEYS[0]][3])


@pytest.mark.parametrize("name", EPISODES)
def test_public_output_converts_like_the_raw_capture(direct, tmp_path, name, public_alignment):
    """The public alignment's own output (target30 run): body state and body/base actions equal
    the direct conversion's to 1e-6; hands agree within the hand tolerance on episode0001."""
    ep = direct[name]
    path = write_dexroam_hdf5(
        tmp_path / f"{name}_astribot_retargeted.hdf5",
        public_aligned_arrays(public_alignment, name, "target30", ep),
    )
    (back,) = DexRoamHDF5Reader(task="t").read(path)
    assert back.source == "human"  # detected from the schema, never silently robot
    s1, a1 = episode_to_arrays(ep)
    s2, a2 = episode_to_arrays(back)
    for sl in BODY:
        assert np.abs(s1[:, sl] - s2[:, sl]).max() < 1e-6
    for sl in BODY_ACTION:
        assert np.abs(a1[:, sl] - a2[:, sl]).max() < 1e-6
    if name == "episode0001":
        hands = np.rad2deg(np.abs(s1[:, 27:51] - s2[:, 27:51]))
        assert hands.mean() <= 0.5 and hands.max() <= 3.0
    # the config can still set the tag, e.g. for robot episodes written in this schema
    (robot,) = DexRoamHDF5Reader(task="t", source_tag="robot").read(path)
    assert robot.source == "robot" and robot.metadata["alignment"]["source_tag"] == "config"


def test_cli_tags_public_outputs_human(direct, tmp_path, public_alignment, compose_convert):
    from dexroam_train.convert import run
    from dexroam_train.data_adapters.lerobot_records import read_episode_metadata

    ep = direct["episode0003"]
    write_dexroam_hdf5(
        tmp_path / "in" / "episode0003_astribot_retargeted.hdf5",
        public_aligned_arrays(public_alignment, "episode0003", "target30", ep),
    )
    summary = run(
        compose_convert(
            [
                "source=dexroam_hdf5",
                f"input={tmp_path / 'in'}",
                f"output={tmp_path / 'ds'}",
                'task="walk"',
                "progress=false",
            ]
        )
    )
    assert summary.sources == {"human": 1}
    row = read_episode_metadata(tmp_path / "ds")[0]
    assert row["alignment"]["relative_actions"] == "derived from the absolute poses"
