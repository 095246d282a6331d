import numpy as np
import pytest

from dexroam_train.core import geometry as geo
from dexroam_train.core.action_space import ActionSpace, encode_state
from dexroam_train.eval import replay as rp


@pytest.fixture(scope="module")
def reachable_targets(s1_robot, s1_joint_trajectory):
    """Factory `reachable_targets(seed, T=40) -> Targets`: the S1-like model's own forward
    kinematics of a smooth joint trajectory (so every pose target is reachable)."""

    def reachable_targets(seed: int, T: int = 40) -> rp.Targets:
        robot = s1_robot
        q = s1_joint_trajectory(np.random.default_rng(seed), T)
        poses = {c: np.stack([robot.fk(qt, c) for qt in q]) for c in rp.POSE_TARGETS}
        return rp.Targets(poses, q[:, robot.joint_idx["head"]], f"fk{seed}", "synthetic")

    return reachable_targets


def test_urdf_matches_the_design_numbers(s1_robot):
    robot = s1_robot
    m = robot.model
    assert m.nq == 3 + 4 + 2 + 14
    # torso limits and link lengths of the S1-like model
    lim = {
        n: (
            robot.lower[m.joints[m.getJointId(n)].idx_q],
            robot.upper[m.joints[m.getJointId(n)].idx_q],
        )
        for n in (
            "torso_joint1",
            "torso_joint2",
            "torso_joint3",
            "torso_joint4",
            "head_yaw_joint",
            "head_pitch_joint",
        )
    }
    assert lim["torso_joint1"] == pytest.approx((0.0, 1.4))
    assert lim["torso_joint2"] == pytest.approx((-2.3, 0.0))
    assert lim["torso_joint3"] == pytest.approx((0.0, 2.3))
    assert lim["head_pitch_joint"] == pytest.approx((-1.22, 1.22))
    q = robot.neutral()
    shoulder = robot.fk(q, "torso")[:3, 3] + np.array([0, 0.2, 0.1])
    ee = robot.fk(q, "arm_left")[:3, 3]
    assert np.linalg.norm(shoulder - ee) == pytest.approx(0.309 + 0.277 + 0.15)


@pytest.mark.parametrize("seed", [0, 1])
def test_replay_of_a_reachable_trajectory_is_exact(seed, reachable_targets):
    res = rp.replay(reachable_targets(seed))
    assert res.completed and sum(res.ik_failures.values()) == 0
    for c in rp.POSE_TARGETS:
        assert res.position_mm[c].max() < 1.0, c
        assert res.rotation_deg[c].max() < 0.1, c
    assert res.rotation_deg["head"].max() < 1e-4  # arccos rounding near identity
    summary = rp.summarize([res])
    assert summary["completed"] == 1 and summary["ik_failures"] == 0


def test_unreachable_targets_are_reported_as_ik_failures(reachable_targets):
    tg = reachable_targets(2, T=10)
    tg.poses["arm_right"] = tg.poses["arm_right"].copy()
    tg.poses["arm_right"][5:, 0, 3] += 2.0  # 2 m away from where the arm can go
    tg.head = tg.head.copy()
    tg.head[:, 1] = 1.5  # beyond the 1.22 rad pitch limit
    res = rp.replay(tg, settings=rp.IKSettings(restarts=2))
    assert res.ik_failures["arm_right"] == 5
    assert res.failed_frames["arm_right"] == [5, 6, 7, 8, 9]
    assert rp.episode_report(res)["failed_frames"] == {"arm_right": [5, 6, 7, 8, 9]}
    assert res.ik_failures["arm_left"] == 0
    assert not res.completed
    assert res.rotation_deg["head"] == pytest.approx(np.full(10, np.degrees(1.5 - 1.22)), abs=1e-6)
    table = rp.format_table({"synthetic": [res]})
    assert "0/1" in table and "| Head | Rotation |" in table
    summary = rp.summarize([res])
    assert summary["ik_failure_frames"] == 5 and summary["ik_failure_rate"] == pytest.approx(0.5)
    assert "| IK failure frames (rate) | | 5 (50.0%) |" in table
    # two components failing at the same frames count once per frame
    both = rp.ReplayResult(
        res.name,
        res.task,
        res.position_mm,
        res.rotation_deg,
        {**res.ik_failures, "arm_left": 5},
        res.joints,
        {**res.failed_frames, "arm_left": [5, 6, 7, 8, 9]},
        res.not_converged,
    )
    assert (
        rp.summarize([both])["ik_failure_frames"] == 5 and rp.summarize([both])["ik_failures"] == 10
    )


def test_targets_from_states_and_composed_actions_agree(make_s1_episode):
    ep = make_s1_episode(np.random.default_rng(3), 15, "human", "pour_water")
    state, action = encode_state(ep), ActionSpace().encode(ep, dtype=np.float32)
    from_states = rp.targets_from_states(state)
    closed = rp.targets_from_actions(state, action, mode="closed_loop")
    opened = rp.targets_from_actions(state, action, mode="open_loop")
    for c in rp.POSE_TARGETS:
        # T_t dT_t = T_{t+1}: one step ahead of the state targets (last action holds)
        assert np.allclose(closed.poses[c][:-1], from_states.poses[c][1:], atol=1e-5)
        assert np.allclose(opened.poses[c][:-1], from_states.poses[c][1:], atol=1e-4)
        assert np.allclose(from_states.poses[c], getattr(ep, c), atol=1e-6)
    absolute = rp.targets_from_actions(
        state, ActionSpace.parse("absolute").encode(ep, dtype=np.float32), semantics="absolute"
    )
    assert np.allclose(
        absolute.poses["torso"][:-1], geo.pose9_to_matrix(state[1:, 18:27]), atol=1e-5
    )


def test_replay_decodes_actions_with_the_datasets_recorded_mode(tmp_path, meta_only_dataset):
    from omegaconf import OmegaConf

    from dexroam_train.core.action_space import ActionSpace
    from dexroam_train.evaluate import _replay_action_space

    ab, plain = (
        meta_only_dataset(tmp_path / "ab", "absolute"),
        meta_only_dataset(tmp_path / "p", None),
    )
    assert _replay_action_space(OmegaConf.create({"dataset": str(ab), "action_mode": None})) == (
        ActionSpace("absolute")
    )
    assert _replay_action_space(OmegaConf.create({"dataset": str(plain), "action_mode": None})) == (
        ActionSpace("relative")  # unrecorded: the converters' default
    )
    given = OmegaConf.create({"dataset": str(ab), "action_mode": "relative"})
    assert _replay_action_space(given).mode == "relative"
    with pytest.raises(ValueError, match="action_mode=: action_mode must be one of"):
        _replay_action_space(OmegaConf.create({"dataset": str(ab), "action_mode": "delta"}))
