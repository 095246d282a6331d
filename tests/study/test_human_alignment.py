"""A simulated human's recorder capture, converted by the real human_capture reader (embodiment
alignment, hand retargeting), gives back what the human's body did, and at zero gap what the
robot does in the same scene."""

from __future__ import annotations

import numpy as np
import pytest

from dexroam_train.core import geometry as geo

SEED = 1003  # a box_lift scene (the robot's demonstration seeds start at 1000)
SIZE = (24, 32)


@pytest.fixture(scope="module")
def zero_gap(tmp_path_factory):
    """The zero-gap human's episode, its capture (no tracking noise) and the converted episode
    (every stage but temporal resampling, absolute actions: frame-by-frame comparable)."""
    from dexroam_train.data_adapters.human_capture import HumanCaptureReader
    from dexroam_train.sim.human import HumanGap, run_human_episode
    from dexroam_train.study.human_captures import write_human_capture

    ep = run_human_episode("box_lift", seed=SEED, gap=HumanGap.robot_like(), image_size=SIZE)
    assert ep.success, ep.milestones
    path = write_human_capture(
        tmp_path_factory.mktemp("capture") / "episode0001.h5", ep, tracking_noise=False
    )
    reader = HumanCaptureReader(
        task="lift the box with both hands",
        stage="retargeted_absolute",
        crop_size=None,
        image_size=(SIZE[1], SIZE[0]),
    )
    (converted,) = reader.read(path)
    return ep, converted


def _in_root(ep, poses):
    from dexroam_train.study.human_captures import root_frames

    return geo.relative(root_frames(ep.pelvis), poses)


def test_alignment_recovers_the_humans_own_trajectory(zero_gap):
    ep, converted = zero_gap
    assert converted.source == "human" and len(converted) == len(ep.timestamps)
    for side in ("left", "right"):
        truth = _in_root(ep, ep.flange[side])
        got = getattr(converted, f"arm_{side}")
        # float32 storage of world poses metres away: ~1e-5 m
        assert np.abs(got[:, :3, 3] - truth[:, :3, 3]).max() < 1e-4
        assert np.abs(got[:, :3, :3] - truth[:, :3, :3]).max() < 1e-4
    np.testing.assert_allclose(converted.torso, _in_root(ep, ep.chest), atol=1e-4)
    np.testing.assert_allclose(converted.head, ep.head_yaw_pitch, atol=1e-4)


def test_retargeted_hands_close_when_the_human_grasps(zero_gap):
    ep, converted = zero_gap
    from dexroam_train.core import layout

    long_fingers = [layout.XHAND_JOINTS.index(j) for j in layout.XHAND_JOINTS if "joint" in j]
    for side in ("left", "right"):
        q = getattr(converted, f"hand_{side}")
        start, held = q[:5, long_fingers].mean(), q[-5:, long_fingers].mean()
        assert held > start + 0.5, (side, start, held)  # rad: the fingers wrapped the bar


def test_at_zero_gap_the_human_grasps_where_the_robot_does(zero_gap):
    """The robot's scripted teleoperator in the same scene (seed): both hands end on the same
    handles, so the aligned human flanges at the hold are where the robot's flanges are."""
    from dexroam_train.sim.env import DexRoamSimEnv
    from dexroam_train.sim.teleop import run_episode

    ep, converted = zero_gap
    env = DexRoamSimEnv(task="box_lift", image_size=SIZE)
    try:
        result, recorder = run_episode(env, SEED)
        assert result.success
        robot_flanges = {k: recorder.frames[-1][k] for k in ("arm_left", "arm_right")}
    finally:
        env.close()
    for side in ("left", "right"):
        human_hold = getattr(converted, f"arm_{side}")[-1, :3, 3]
        robot_hold = robot_flanges[f"arm_{side}"][:3, 3]  # base frame, last frame
        # measured 11 mm (seed 1003): the hands differ (a human hand is not an XHand)
        assert np.linalg.norm(human_hold - robot_hold) < 0.03, (side, human_hold, robot_hold)
