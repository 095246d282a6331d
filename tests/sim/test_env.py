"""DexRoamSimEnv: its spaces and keys, the state's frames, seeding, how actions move the robot,
and the one named error of a bad setting."""

from __future__ import annotations

import numpy as np
import pytest

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.sim import SimSettingError
from dexroam_train.sim.operator import Target, encode_action
from dexroam_train.sim.tasks import MilestoneTracker

LEFT, RIGHT = layout.IMAGE_KEYS


def current_target(env) -> Target:
    state = layout.split_state(env.exact_state())
    return Target(
        arms=env.ee_poses(),
        torso=env.torso_pose(),
        hands={h: state[h] for h in ("hand_left", "hand_right")},
        head=state["head"],
        base=env.base_pose(),
    )


@pytest.fixture(scope="module")
def box_env(make_env):
    return make_env(task="box_lift")


def test_observation_and_action_spaces(box_env):
    obs, info = box_env.reset(seed=0)
    assert set(obs) == {layout.STATE_KEY, LEFT, RIGHT}
    assert obs[layout.STATE_KEY].shape == (layout.STATE_DIM,)
    assert obs[layout.STATE_KEY].dtype == np.float32
    for key in (LEFT, RIGHT):
        assert obs[key].shape == (24, 32, 3) and obs[key].dtype == np.uint8
        assert obs[key].std() > 0  # something is in view
    assert not np.array_equal(obs[LEFT], obs[RIGHT])  # two viewpoints, 63 mm apart
    assert box_env.observation_space.contains(obs)
    assert box_env.action_space.shape == (layout.ACTION_DIM,)
    assert info["is_success"] is False
    assert list(info["milestones"]) == ["reached", "grasped", "lifted", "held"]
    assert info["progress"] == 0.0


def test_state_is_the_flange_and_torso_poses_in_the_base_frame(box_env):
    obs, _ = box_env.reset(seed=1)
    state = layout.split_state(obs[layout.STATE_KEY].astype(np.float64))
    ee = box_env.ee_poses()
    for arm in ("arm_left", "arm_right"):
        np.testing.assert_allclose(state[arm], geo.matrix_to_pose9(ee[arm]), atol=1e-6)
    np.testing.assert_allclose(state["torso"], geo.matrix_to_pose9(box_env.torso_pose()), atol=1e-6)
    # the base moved to its seeded start: the world pose of a flange is base @ flange(base frame)
    b, d = box_env.binding, box_env.data
    world = b.site_pose(d, b.ee_site["arm_left"])
    np.testing.assert_allclose(world, b.base_pose(d) @ ee["arm_left"], atol=1e-9)
    assert np.abs(box_env.base_pose()).max() > 0
    for hand in ("hand_left", "hand_right"):
        lo, hi = layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1]
        assert np.all(state[hand] >= lo - 1e-6) and np.all(state[hand] <= hi + 1e-6)


def test_reset_is_seeded(box_env):
    first, _ = box_env.reset(seed=7)
    box_a = box_env.initial_conditions.objects["box"]
    again, _ = box_env.reset(seed=7)
    np.testing.assert_array_equal(first[layout.STATE_KEY], again[layout.STATE_KEY])
    np.testing.assert_array_equal(first[LEFT], again[LEFT])
    np.testing.assert_array_equal(box_a, box_env.initial_conditions.objects["box"])
    box_env.reset(seed=8)
    assert not np.allclose(box_a, box_env.initial_conditions.objects["box"])


@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_holding_the_current_targets_keeps_the_robot_still(make_env, mode):
    env = make_env(task="box_lift", action_mode=mode)
    env.reset(seed=2)
    start = env.exact_state()
    target = current_target(env)
    for _ in range(5):
        action = encode_action(ActionSpace(mode), env.exact_state(), target, np.zeros(3))
        env.step(action)
    drift = np.abs(env.exact_state() - start)
    assert drift.max() < 1e-4


@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_an_action_moves_the_flange_and_base_as_it_says(make_env, mode):
    env = make_env(task="pick_place", action_mode=mode)
    env.reset(seed=0)
    start = current_target(env)
    start_base = env.base_pose()
    # 3 cm along the right flange's own x, a 0.1 rad turn about its z; base 5 cm forward
    motion = geo.make_pose(geo.rot_z(np.array(0.1)), np.array([0.03, 0.0, 0.0]))
    goal = start.with_arm("arm_right", start.arms["arm_right"] @ motion)
    action = encode_action(ActionSpace(mode), env.exact_state(), goal, np.array([0.05, 0.0, 0.0]))
    env.step(action)
    hold = encode_action(ActionSpace(mode), env.exact_state(), goal, np.zeros(3))
    env.step(hold)
    moved = geo.relative(start.arms["arm_right"], env.ee_poses()["arm_right"])
    np.testing.assert_allclose(moved[:3, 3], [0.03, 0.0, 0.0], atol=1e-3)
    assert abs(geo.rotation_angle(moved[:3, :3]) - 0.1) < 2e-3
    left = geo.relative(start.arms["arm_left"], env.ee_poses()["arm_left"])
    assert np.linalg.norm(left[:3, 3]) < 1e-3  # the other arm stays
    np.testing.assert_allclose(
        geo.planar_delta_xyyaw(start_base, env.base_pose()), [0.05, 0.0, 0.0], atol=1e-3
    )


def test_truncates_after_max_steps(make_env):
    env = make_env(task="box_lift", max_steps=2)
    env.reset(seed=0)
    hold = encode_action(
        ActionSpace("relative"), env.exact_state(), current_target(env), np.zeros(3)
    )
    assert env.step(hold)[3] is False
    assert env.step(hold)[3] is True


def test_action_of_the_wrong_width_is_refused(box_env):
    box_env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action: expected shape \(56,\)"):
        box_env.step(np.zeros(53))


@pytest.mark.parametrize(
    ("kwargs", "setting"),
    [
        ({"task": "open_door"}, "task"),
        ({"action_mode": "delta"}, "action_mode"),
        ({"image_size": (0, 32)}, "image_size"),
        ({"image_size": (24,)}, "image_size"),
        ({"control_hz": 0}, "control_hz"),
        ({"physics_dt": -0.002}, "physics_dt"),
        ({"physics_dt": 0.003}, "physics_dt"),  # not a whole fraction of 0.1 s
        ({"max_steps": 0}, "max_steps"),
        ({"render_mode": "human"}, "render_mode"),
        ({"render_size": (-1, 64)}, "render_size"),
        ({"scene_spread": 1.5}, "scene_spread"),
        ({"scene_spread": -0.1}, "scene_spread"),
        ({"scene_spread": True}, "scene_spread"),
    ],
)
def test_a_bad_setting_is_one_error_naming_it(kwargs, setting):
    from dexroam_train.sim import DexRoamSimEnv

    with pytest.raises(SimSettingError, match=rf"^{setting}: ") as info:
        DexRoamSimEnv(**kwargs)
    assert info.value.setting == setting


@pytest.mark.parametrize("task", ["box_lift", "pick_place"])
def test_scene_spread_shrinks_every_initial_condition_about_its_middle(task):
    from dexroam_train.sim.tasks import make_task

    def scene(spread: float, seed: int) -> np.ndarray:
        init = make_task(task, spread).sample(np.random.default_rng(seed))
        return np.concatenate([init.base, *init.objects.values()])

    middle = scene(0.0, 0)
    for seed in range(5):
        assert np.allclose(scene(0.0, seed), middle)  # no spread: every seed the same scene
        full, half = scene(1.0, seed), scene(0.5, seed)
        # the same draw, half as far from the middle, in every coordinate
        assert np.allclose(half - middle, 0.5 * (full - middle))
    assert not np.allclose(scene(1.0, 0), scene(1.0, 1))


def test_milestones_count_only_in_order():
    tracker = MilestoneTracker(("reached", "grasped", "lifted"))
    # lifted without grasped (e.g. knocked up) does not count
    assert tracker.update({"reached": True, "grasped": False, "lifted": True}) == {
        "reached": True,
        "grasped": False,
        "lifted": False,
    }
    tracker.update({"reached": False, "grasped": True, "lifted": False})
    assert tracker.reached == {"reached": True, "grasped": True, "lifted": False}
    assert tracker.progress == pytest.approx(2 / 3)


def test_a_block_that_lands_in_the_bin_without_a_grasp_is_no_success(make_env):
    """`is_success` is the task's predicate after every milestone before it, in order: a block
    put into the bin without being reached, grasped and lifted (as a push can knock it in) holds
    `placed` now, and is no pick and place."""
    from dexroam_train.sim.tasks import set_free_pose

    env = make_env(task="pick_place")
    env.reset(seed=0)
    task = env.task
    at = task.bin_position(env.data)
    z = at[2] + task.bin_wall[0] + task.block_half[2] + 0.002
    set_free_pose(env.model, env.data, "block_joint", (at[0], at[1], z, 0.0))
    target = current_target(env)
    hold = encode_action(ActionSpace("relative"), env.exact_state(), target, np.zeros(3))
    for _ in range(3):
        _, reward, terminated, _, info = env.step(hold)
    assert task.success(env.data)  # the state predicate: in the bin, released
    assert not any(info["milestones"].values())
    assert info["is_success"] is False and reward == 0.0 and terminated is False
