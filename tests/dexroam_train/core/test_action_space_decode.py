"""ActionSpace.decode against known answers: composed relative transforms, absolute mode, base path
across +-pi, clipping, shapes and errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import RobotCommands
from dexroam_train.core.action_space import ActionSpace, encode_state
from dexroam_train.data_adapters.episode import Episode

BASE = layout.action_slice("base")
DTHETA = BASE.stop - 1  # the base's dtheta column


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """A smooth-ish random pose trajectory (n, 4, 4)."""
    rotvec = np.cumsum(rng.normal(scale=0.15, size=(n, 3)), axis=0)
    trans = np.cumsum(rng.normal(scale=0.02, size=(n, 3)), axis=0) + rng.normal(size=3) * 0.3
    return geo.make_pose(Rotation.from_rotvec(rotvec).as_matrix(), trans)


def _episode(rng: np.random.Generator, n: int = 20) -> Episode:
    lo, hi = layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1]
    yaw = np.cumsum(rng.uniform(0.2, 0.6, size=n)) + 2.5  # crosses +pi
    xy = np.cumsum(rng.normal(scale=0.05, size=(n, 2)), axis=0)
    return Episode(
        timestamps=np.arange(n) / 30.0,
        arm_left=_random_poses(rng, n),
        arm_right=_random_poses(rng, n),
        torso=_random_poses(rng, n),
        hand_left=rng.uniform(lo, hi, size=(n, 12)),
        hand_right=rng.uniform(lo, hi, size=(n, 12)),
        head=rng.uniform(-1.0, 1.0, size=(n, 2)),
        images={},
        task="test",
        source="robot",
        base_pose=np.concatenate([xy, yaw[:, None]], axis=1),
    )


def test_relative_chunk_composes_to_known_absolute_targets():
    rng = np.random.default_rng(0)
    ep = _episode(rng)
    state = encode_state(ep).astype(np.float64)
    action = ActionSpace.parse("relative").encode(ep, dtype=np.float32).astype(np.float64)
    t, H = 3, 8
    cmd = ActionSpace("relative").decode(action[t : t + H], state[t])
    assert isinstance(cmd, RobotCommands) and cmd.horizon == H
    for name in layout.POSE_COMPONENTS:
        truth = getattr(ep, name)[t + 1 : t + H + 1]
        got = getattr(cmd, name)
        assert got.shape == (H, 4, 4)
        # float32 storage of the dataset bounds the error: mm-scale would be a real bug
        np.testing.assert_allclose(got[:, :3, 3], truth[:, :3, 3], atol=2e-5)
        ang = geo.rotation_angle(np.swapaxes(got[:, :3, :3], -1, -2) @ truth[:, :3, :3])
        assert ang.max() < 1e-4
        # proper rotations after Gram-Schmidt
        np.testing.assert_allclose(np.linalg.det(got[:, :3, :3]), 1.0, atol=1e-9)
    np.testing.assert_allclose(cmd.hand_left, ep.hand_left[t + 1 : t + H + 1], atol=1e-6)
    np.testing.assert_allclose(cmd.head, ep.head[t + 1 : t + H + 1], atol=1e-6)
    # the base path, in the current base frame, equals the recorded world path seen from pose t
    truth_path = geo.planar_delta_xyyaw(ep.base_pose[t], ep.base_pose[t : t + H + 1])
    assert cmd.base_path.shape == (H + 1, 3)
    np.testing.assert_allclose(cmd.base_path[:, :2], truth_path[:, :2], atol=1e-5)
    np.testing.assert_allclose(geo.wrap_angle(cmd.base_path[:, 2] - truth_path[:, 2]), 0, atol=1e-5)
    np.testing.assert_allclose(cmd.base_delta, action[t : t + H, BASE])


def test_hand_built_chunk_known_answer():
    """Start at x=1 facing +x; step 0 moves +0.1 along its own x and turns 90 deg about z; step 1
    moves +0.1 along its (now +y facing) x: the target is (1.1, 0.1, 0)."""
    state = np.zeros(layout.STATE_DIM)
    start = geo.make_pose(np.eye(3), [1.0, 0.0, 0.0])
    for name in layout.POSE_COMPONENTS:
        state[layout.state_slice(name)] = geo.matrix_to_pose9(start)
    d0 = geo.make_pose(geo.rot_z(np.pi / 2), [0.1, 0.0, 0.0])
    d1 = geo.make_pose(np.eye(3), [0.1, 0.0, 0.0])
    chunk = np.zeros((2, layout.ACTION_DIM))
    for name in layout.POSE_COMPONENTS:
        # scaled, non-orthogonal rot6d: Gram-Schmidt must fix it
        p0, p1 = geo.matrix_to_pose9(d0), geo.matrix_to_pose9(d1)
        p0[3:6] *= 3.0
        p1[6:9] += 0.01 * p1[3:6]
        chunk[0, layout.action_slice(name)] = p0
        chunk[1, layout.action_slice(name)] = p1
    cmd = ActionSpace().decode(chunk, state)
    np.testing.assert_allclose(cmd.arm_right[0, :3, 3], [1.1, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(cmd.arm_right[1, :3, 3], [1.1, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(cmd.torso[1, :3, :3], geo.rot_z(np.pi / 2), atol=1e-12)


def test_absolute_mode_passes_targets_through():
    rng = np.random.default_rng(1)
    ep = _episode(rng)
    state = encode_state(ep).astype(np.float64)
    action = ActionSpace.parse("absolute").encode(ep, dtype=np.float32).astype(np.float64)
    cmd = ActionSpace("absolute").decode(action[:5], state[0])
    for name in layout.POSE_COMPONENTS:
        np.testing.assert_allclose(getattr(cmd, name), getattr(ep, name)[1:6], atol=1e-5)
    # the same chunk read as relative would be wrong: the mode matters
    wrong = ActionSpace("relative").decode(action[:5], state[0])
    assert np.abs(wrong.arm_left[:, :3, 3] - ep.arm_left[1:6, :3, 3]).max() > 1e-2
    assert cmd.to_dict()["action_mode"] == "absolute"


def test_planar_integration_across_pi():
    chunk = np.zeros((4, layout.ACTION_DIM))
    for name in layout.POSE_COMPONENTS:
        chunk[:, layout.action_slice(name)] = geo.matrix_to_pose9(np.eye(4))
    chunk[:, BASE] = [1.0, 0.0, np.pi / 2]  # drive a unit square, turning left
    state = np.zeros(layout.STATE_DIM)
    for name in layout.POSE_COMPONENTS:
        state[layout.state_slice(name)] = geo.matrix_to_pose9(np.eye(4))
    path = ActionSpace().decode(chunk, state).base_path
    expected_xy = [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]
    np.testing.assert_allclose(path[:, :2], expected_xy, atol=1e-12)
    np.testing.assert_allclose(path[:, 2], np.arange(5) * np.pi / 2, atol=1e-12)  # continuous

    # small steps with dtheta across +pi (wrapped inputs like -pi+eps) keep going the same way
    chunk[:, BASE] = [0.1, 0.0, 0.0]
    chunk[0, DTHETA] = np.pi - 0.05
    chunk[1:, DTHETA] = 0.1  # yaw goes pi-0.05 -> pi+0.05 -> ...
    path = ActionSpace().decode(chunk, state).base_path
    assert np.all(np.diff(path[1:, 2]) > 0)
    assert path[2, 2] > np.pi
    np.testing.assert_allclose(
        path[2, :2], path[1, :2] + 0.1 * np.array([np.cos(np.pi - 0.05), np.sin(np.pi - 0.05)])
    )


def test_clipping_to_hardware_limits():
    chunk = np.zeros((3, layout.ACTION_DIM))
    for name in layout.POSE_COMPONENTS:
        chunk[:, layout.action_slice(name)] = geo.matrix_to_pose9(np.eye(4))
    chunk[:, layout.action_slice("hand_left")] = 5.0  # above every XHand upper limit
    chunk[:, layout.action_slice("hand_right")] = -5.0
    chunk[:, layout.action_slice("head")] = [[3.0, -3.0], [0.1, 0.2], [-2.0, 2.0]]
    state = np.zeros(layout.STATE_DIM)
    cmd = ActionSpace().decode(chunk, state)
    np.testing.assert_array_equal(
        cmd.hand_left, np.broadcast_to(layout.XHAND_LIMITS[:, 1], (3, 12))
    )
    np.testing.assert_array_equal(
        cmd.hand_right, np.broadcast_to(layout.XHAND_LIMITS[:, 0], (3, 12))
    )
    np.testing.assert_allclose(cmd.head, [[1.57, -1.22], [0.1, 0.2], [-1.57, 1.22]])
    assert cmd.clipped == {"hand_left": 36, "hand_right": 36, "head": 4}
    raw = ActionSpace().decode(chunk, state, clip_hands=False, clip_head=False)
    assert raw.hand_left.max() == 5.0 and raw.clipped["head"] == 0


def test_batched_chunks_match_per_sample():
    rng = np.random.default_rng(2)
    eps = [_episode(rng) for _ in range(3)]
    states = np.stack([encode_state(e)[0] for e in eps])
    actions = np.stack([ActionSpace().encode(e, dtype=np.float32)[:6] for e in eps])
    dec = ActionSpace()
    batched = dec.decode(actions, states)
    assert batched.arm_left.shape == (3, 6, 4, 4) and batched.base_path.shape == (3, 7, 3)
    for b in range(3):
        one = dec.decode(actions[b], states[b])
        np.testing.assert_allclose(batched.torso[b], one.torso)
        np.testing.assert_allclose(batched.base_path[b], one.base_path)
    d = batched.to_dict()
    assert d["arm_left_pose7"].shape == (3, 6, 7) and d["arm_left"].dtype == np.float32


def test_bad_inputs_name_the_problem():
    dec = ActionSpace()
    with pytest.raises(ValueError, match="actions"):
        dec.decode(np.zeros((4, layout.ACTION_DIM - 1)), np.zeros(layout.STATE_DIM))
    with pytest.raises(ValueError, match="observation.state"):
        dec.decode(np.zeros((4, layout.ACTION_DIM)), np.zeros(layout.STATE_DIM - 1))
    bad = np.zeros((4, layout.ACTION_DIM))
    bad[2, 7] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value at index \[2, 7\]"):
        dec.decode(bad, np.zeros(layout.STATE_DIM))
    with pytest.raises(ValueError, match="action_mode"):
        ActionSpace("delta")
