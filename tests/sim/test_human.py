"""The simulated human demonstrator (sim/human.py, sim/human_model.py): success in its own scene,
the robot env's initial conditions per seed, the hand-link frame of the keypoints, the flange
relation, the gap's named errors, the walk-in, and the head views."""

from __future__ import annotations

import numpy as np
import pytest

from dexroam_train.core import geometry as geo
from dexroam_train.sim import SimSettingError
from dexroam_train.sim import human as H

SMALL = (24, 32)
TIP = [4, 9, 14, 19, 24]  # WebXR fingertips (thumb, index, middle, ring, little)
PIP = [7, 12, 17, 22]  # the long fingers' intermediate phalanx joints
DIP = [8, 13, 18, 23]


@pytest.fixture(scope="module")
def demo():
    d = H.HumanDemonstrator(gap=H.HumanGap(), image_size=SMALL)
    yield d
    d.close()


@pytest.fixture(scope="module")
def episode(demo):
    """The default gap, seed 1000, with (small) head views."""
    return demo.run(1000, render=True)


@pytest.fixture(scope="module")
def robot_like_episode():
    return H.run_human_episode(seed=1001, gap=H.HumanGap.robot_like(), render=False)


def test_success_in_its_own_scene(demo, episode, robot_like_episode):
    other = demo.run(1003, render=False)  # a second seed, the same compiled model
    for ep in (episode, other, robot_like_episode):
        assert ep.success, (ep.seed, ep.milestones)
        assert all(ep.milestones.values())
        assert ep.max_arm_stretch <= 1.0 + 1e-6  # the arms reach the hands


def test_episode_arrays(episode):
    T = len(episode)
    assert T > 100 and episode.fps == 30.0
    np.testing.assert_allclose(episode.timestamps, np.arange(T) / 30.0)
    for name in ("pelvis", "chest", "head"):
        arr = getattr(episode, name)
        assert arr.shape == (T, 4, 4) and arr.dtype == np.float64
    assert episode.head_yaw_pitch.shape == (T, 2)
    for side in ("left", "right"):
        assert episode.hand_link[side].shape == (T, 4, 4)
        assert episode.hand_keypoints[side].shape == (T, 25, 3)
    # the pelvis is upright, heading = its x axis
    np.testing.assert_allclose(episode.pelvis[:, :3, 2], np.tile([0, 0, 1.0], (T, 1)), atol=1e-9)
    # head_yaw_pitch describes the head's view direction relative to the pelvis heading
    heading = np.arctan2(episode.pelvis[:, 1, 0], episode.pelvis[:, 0, 0])
    yaw, pitch = episode.head_yaw_pitch.T
    view = np.stack(
        [
            np.cos(pitch) * np.cos(heading + yaw),
            np.cos(pitch) * np.sin(heading + yaw),
            -np.sin(pitch),
        ],
        axis=1,
    )
    np.testing.assert_allclose(episode.head[:, :3, 0], view, atol=1e-9)
    gap = episode.gap.head_pitch  # the default: the box in view; a little less while lifting
    assert gap - 0.15 < pitch[-40:].mean() < gap


def test_seed_gives_the_robot_envs_initial_conditions(make_env, episode):
    env = make_env(task="box_lift")
    env.reset(seed=1000)
    robot = env.initial_conditions
    np.testing.assert_array_equal(episode.initial_conditions.base, robot.base)
    np.testing.assert_array_equal(episode.initial_conditions.objects["box"], robot.objects["box"])
    # the human starts at the robot's base pose, walk_in behind it, same heading
    x, y, yaw = robot.base
    expected = np.array([x - 0.4 * np.cos(yaw), y - 0.4 * np.sin(yaw), yaw])
    np.testing.assert_allclose(episode.start_point, expected, atol=1e-12)
    np.testing.assert_allclose(episode.pelvis[0, :2, 3], expected[:2], atol=1e-9)


def test_keypoints_are_in_the_hand_link_frame(episode):
    for side, thumb_sign in (("left", -1.0), ("right", 1.0)):
        kp = episode.hand_keypoints[side]
        np.testing.assert_allclose(kp[:, 0], 0.0, atol=1e-9)  # the wrist is the origin
        open_ = kp[0]  # frame 0: the relaxed hand hanging
        assert (open_[TIP[1:], 2] > 0.13).all()  # long fingertips along +z
        assert (np.abs(open_[TIP[1:], 0]) < 0.04).all()
        assert thumb_sign * open_[4, 1] > 0.04  # the thumb on -y (left) / +y (right)
        closed = kp[-1]  # holding the box: fingers wrapped around the bar
        # PIP and DIP joints move toward +x (the palm's side), the tips curl back toward the
        # wrist around the bar (and stop on it: they are the measured finger angles)
        for joint, by in ((PIP, 0.015), (DIP, 0.008)):
            assert (closed[joint, 0] > open_[joint, 0] + by).all(), (side, joint)
        assert (closed[TIP[1:], 2] < open_[TIP[1:], 2] - 0.05).all()
        assert (closed[TIP[1:], 0] > 0.0).all()
        # the palm normal (+x) faces the box's side; the fingers (z) point forward
        T = episode.hand_link[side][-1]
        box = episode.initial_conditions.objects["box"]
        to_box = np.array([box[0], box[1]]) - T[:2, 3]
        assert T[:2, 0] @ to_box > 0
        assert T[0, 2] > 0.9


def test_flange_is_hand_link_times_the_inverse_mount(episode):
    for side in ("left", "right"):
        hand, flange = episode.hand_link[side], episode.flange[side]
        np.testing.assert_allclose(flange, hand @ H.FLANGE_FROM_HAND, atol=1e-12)
        # the XHand hangs on the flange with rpy (0, pi, 0): fingers along the flange's -z,
        # the palm along its -x, the origins together
        np.testing.assert_allclose(flange[:, :3, 2], -hand[:, :3, 2], atol=1e-9)
        np.testing.assert_allclose(flange[:, :3, 0], -hand[:, :3, 0], atol=1e-9)
        np.testing.assert_allclose(flange[:, :3, 3], hand[:, :3, 3], atol=1e-12)
        np.testing.assert_allclose(geo.inverse(flange[0]) @ flange[0], np.eye(4), atol=1e-9)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("height", 2.5),
        ("arm_scale", 0.5),
        ("shoulder_width", 0.6),
        ("hand_scale", 1.5),
        ("speed", 0.1),
        ("walk_in", -0.1),
        ("head_pitch", 1.2),
        ("speed", float("nan")),
    ],
)
def test_a_gap_outside_its_range_is_one_named_error(field, value):
    lo, hi = H.HUMAN_GAP_RANGES[field]
    with pytest.raises(SimSettingError) as err:
        H.HumanDemonstrator(gap=H.HumanGap(**{field: value}))
    message = str(err.value)
    assert message.startswith(f"human.{field}:")
    assert repr(value) in message and f"[{lo}, {hi}]" in message
    assert err.value.setting == f"human.{field}"


def test_robot_like_is_the_zero_gap():
    ref = H.robot_reference()
    gap = H.HumanGap.robot_like().check()
    assert gap.speed == 1.0 and gap.walk_in == 0.0
    assert gap.shoulder_width == pytest.approx(ref["shoulder_width"])
    assert gap.dims.reach == pytest.approx(ref["reach"])  # shoulder to wrist = to the flange
    eye = H._eye_height(gap.dims, gap.head_pitch, H.WORK_LEAN, 0.0)
    assert eye == pytest.approx(ref["eye_height"], abs=1e-6)
    assert abs(gap.height - H.HumanGap().height) > 0.05  # the default is a real gap


def test_walking_in(episode, robot_like_episode):
    ep = episode
    walk = [t for name, t in ep.phases if name == "walk"]
    end = dict(ep.phases)["raise"]
    frames = ep.timestamps < end
    heading = ep.start_point[2]
    forward = np.array([np.cos(heading), np.sin(heading)])
    moved = (ep.pelvis[frames][-1, :2, 3] - ep.pelvis[0, :2, 3]) @ forward
    assert walk == [0.0]
    assert moved == pytest.approx(np.linalg.norm(ep.stand_point[:2] - ep.start_point[:2]), abs=0.01)
    assert abs(moved - 0.4) < 0.2  # ~walk_in (the stand point is the human's own, not the base)
    z = ep.pelvis[frames, 2, 3]
    assert 0.015 < z.max() - z.min() < 0.03  # the pelvis bobs ~2 cm
    dips = np.sum((z[1:-1] < z[:-2]) & (z[1:-1] <= z[2:]))
    duration = ep.timestamps[frames][-1]
    assert 1.4 < dips / duration < 2.2  # one bob per step, ~1.8 steps/s
    lateral = (ep.pelvis[frames, :2, 3] - ep.pelvis[0, :2, 3]) @ np.array([-forward[1], forward[0]])
    assert np.ptp(lateral - np.linspace(lateral[0], lateral[-1], len(lateral))) > 0.01  # sway
    # the robot-like human starts at the robot's base pose: no walk-in to speak of
    rl = robot_like_episode
    assert np.linalg.norm(rl.pelvis[-1, :2, 3] - rl.initial_conditions.base[:2]) < 0.15


def test_without_walk_in_a_human_who_cannot_reach_from_the_start_steps_closer():
    """walk_in 0 works from the robot's start (the robot-like human above stays there) unless
    the arms do not reach the bars from it: then it steps up to its own stand point."""
    short = H.HumanGap(height=1.5, arm_scale=0.8, shoulder_width=0.3, hand_scale=0.8, walk_in=0.0)
    ep = H.run_human_episode(seed=1000, gap=short, render=False)
    assert ep.success, ep.milestones
    assert ep.max_arm_stretch <= 1.0 + 1e-6  # the arms reach the hands
    assert 0.05 < np.linalg.norm(ep.stand_point[:2] - ep.start_point[:2]) < 0.3


def test_head_views(make_env, episode):
    T = len(episode)
    for images in (episode.images_left, episode.images_right):
        assert images.shape == (T, *SMALL, 3) and images.dtype == np.uint8
        assert images[0].std() > 0
    assert not np.array_equal(episode.images_left[0], episode.images_right[0])
    env = make_env(task="box_lift")
    obs, _ = env.reset(seed=1000)
    robot = obs["observation.images.head_stereo_left"].astype(float)
    # another viewpoint of the same scene (height, pitch, standing point)
    for k in (0, T // 2, T - 1):
        assert np.abs(episode.images_left[k].astype(float) - robot).mean() > 10


def test_no_render_has_no_images(robot_like_episode):
    assert robot_like_episode.images_left.shape == (len(robot_like_episode), 0, 0, 3)
    assert robot_like_episode.images_right.shape == (len(robot_like_episode), 0, 0, 3)


# ---------------------------------------------------------------------- pick_place
@pytest.fixture(scope="module")
def pick_demo():
    d = H.HumanDemonstrator("pick_place", gap=H.HumanGap(), image_size=SMALL)
    yield d
    d.close()


def test_pick_place_in_its_own_scene(make_env, pick_demo):
    """The robot's other task: walk to the counter, a top grasp with the right hand (its thumb
    counts in the task's grasp check), lift, a side step carrying the block over the bin, place,
    let go; the seed draws the robot env's block, bin and base."""
    env = make_env(task="pick_place")
    for seed in (1000, 1005):
        ep = pick_demo.run(seed, render=False)
        assert ep.success and all(ep.milestones.values()), (seed, ep.milestones)
        assert ep.max_arm_stretch <= 1.0 + 1e-6
        env.reset(seed=seed)
        robot = env.initial_conditions
        np.testing.assert_array_equal(ep.initial_conditions.base, robot.base)
        for name in ("block", "bin"):
            np.testing.assert_array_equal(ep.initial_conditions.objects[name], robot.objects[name])
        starts = dict(ep.phases)
        assert list(starts)[:2] == ["walk", "raise"] and "carry" in starts
        # it walks to the counter, then steps left with the block toward the bin
        heading = ep.start_point[2]
        left = np.array([-np.sin(heading), np.cos(heading)])
        at = {name: ep.pelvis[int(round(t * ep.fps)), :2, 3] for name, t in starts.items()}
        assert np.linalg.norm(at["raise"] - ep.pelvis[0, :2, 3]) > 0.5
        bin_y, block_y = (
            ep.initial_conditions.objects["bin"][1],
            ep.initial_conditions.objects["block"][1],
        )
        assert (at["lower"] - at["carry"]) @ left == pytest.approx(bin_y - block_y, abs=0.08)
        # the left hand stays down at the side; the right one does the task
        assert ep.hand_link["left"][:, 2, 3].max() < ep.hand_link["right"][:, 2, 3].max() - 0.1


def test_pick_place_robot_like_walks_to_the_counter_as_the_robot_drives():
    ep = H.run_human_episode("pick_place", seed=1002, gap=H.HumanGap.robot_like(), render=False)
    assert ep.success, ep.milestones
    assert ep.max_arm_stretch <= 1.0 + 1e-6  # walk_in 0 still walks: the counter is ~1 m away
    assert np.linalg.norm(ep.stand_point[:2] - ep.start_point[:2]) > 0.5


def test_an_unscripted_task_is_one_named_error():
    with pytest.raises(SimSettingError) as err:
        H.HumanDemonstrator("pour_water")
    assert err.value.setting == "task" and "box_lift, pick_place" in str(err.value)
