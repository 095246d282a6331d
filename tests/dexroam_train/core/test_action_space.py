"""ActionSpace: one parse error naming where a mode came from, which components are relative,
and encode/decode as paired inverses in both modes, plus known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import ACTION_MODES, ActionSpace
from dexroam_train.core.action_space import encode_state
from dexroam_train.data_adapters.episode import Episode


def _poses(rng: np.random.Generator, n: int) -> np.ndarray:
    rotvec = np.cumsum(rng.normal(scale=0.2, size=(n, 3)), axis=0)
    trans = np.cumsum(rng.normal(scale=0.03, size=(n, 3)), axis=0) + rng.normal(size=3) * 0.3
    return geo.make_pose(Rotation.from_rotvec(rotvec).as_matrix(), trans)


def _episode(seed: int = 0, n: int = 16) -> Episode:
    rng = np.random.default_rng(seed)
    lo, hi = layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1]
    head_lo, head_hi = layout.HEAD_LIMITS[:, 0], layout.HEAD_LIMITS[:, 1]
    yaw = np.cumsum(rng.uniform(0.2, 0.5, size=n)) + 2.8  # crosses +pi
    return Episode(
        timestamps=np.arange(n) / 30.0,
        arm_left=_poses(rng, n),
        arm_right=_poses(rng, n),
        torso=_poses(rng, n),
        hand_left=rng.uniform(lo, hi, size=(n, 12)),
        hand_right=rng.uniform(lo, hi, size=(n, 12)),
        head=rng.uniform(head_lo, head_hi, size=(n, 2)),
        images={},
        task="test",
        source="robot",
        base_pose=np.concatenate([rng.normal(size=(n, 2)).cumsum(0) * 0.05, yaw[:, None]], 1),
    )


def test_parse_names_where_a_bad_mode_came_from():
    assert ActionSpace.parse("absolute", where="x").mode == "absolute"
    space = ActionSpace("relative")
    assert ActionSpace.parse(space) is space
    with pytest.raises(ValueError, match=r"ds/meta/dexroam\.json: action_mode must be one of"):
        ActionSpace.parse("delta", where="ds/meta/dexroam.json")
    with pytest.raises(ValueError, match="action_mode"):
        ActionSpace("delta")  # type: ignore[arg-type]
    with pytest.raises(AttributeError):
        space.mode = "absolute"  # type: ignore[misc]  # frozen


def test_relative_and_absolute_components_follow_the_mode():
    rel, ab = ActionSpace("relative"), ActionSpace("absolute")
    assert rel.relative_components == ("arm_left", "arm_right", "torso", "base")
    assert rel.absolute_components == ("hand_left", "hand_right", "head")
    assert ab.relative_components == ("base",)
    assert set(ab.absolute_components) == {
        "hand_left",
        "hand_right",
        "arm_left",
        "arm_right",
        "torso",
        "head",
    }
    for space in (rel, ab):
        names = set(space.relative_components) | set(space.absolute_components)
        assert names == {c.name for c in layout.ACTION_COMPONENTS}
        described = ActionSpace.parse(space.mode).describe()["action"]["components"]
        assert {n for n, c in described.items() if c["semantics"] == "relative"} == set(
            space.relative_components
        )


@pytest.mark.parametrize("mode", ACTION_MODES)
def test_decode_inverts_encode(mode: str):
    ep = _episode()
    space = ActionSpace.parse(mode)
    actions = space.encode(ep)
    state = encode_state(ep, dtype=np.float64)
    assert actions.shape == (len(ep), layout.ACTION_DIM) and actions.dtype == np.float64
    for t, H in ((0, 15), (4, 6)):
        cmd = space.decode(actions[t : t + H], state[t])
        assert cmd.action_mode == mode
        for name in layout.POSE_COMPONENTS:
            np.testing.assert_allclose(
                getattr(cmd, name), getattr(ep, name)[t + 1 : t + H + 1], atol=1e-6
            )
        for name in (*layout.HAND_COMPONENTS, "head"):
            np.testing.assert_allclose(
                getattr(cmd, name), getattr(ep, name)[t + 1 : t + H + 1], atol=1e-6
            )
        # the base path in the frame of the base at t reaches the next base poses
        start = np.repeat(ep.base_pose[t : t + 1], H + 1, axis=0)
        truth = geo.planar_delta_xyyaw(start, ep.base_pose[t : t + H + 1])
        np.testing.assert_allclose(cmd.base_path[:, :2], truth[:, :2], atol=1e-6)
        yaw_err = np.angle(np.exp(1j * (cmd.base_path[:, 2] - truth[:, 2])))
        np.testing.assert_allclose(yaw_err, 0.0, atol=1e-6)
    # the dataset's float32 actions are the same encoding
    np.testing.assert_allclose(
        ActionSpace.parse(mode).encode(ep, dtype=np.float32), actions.astype(np.float32)
    )


def test_known_answers():
    n = 3
    eye = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    arm = eye.copy()
    arm[:, 0, 3] = [0.0, 0.1, 0.3]  # moves +x by 0.1 then 0.2
    ep = Episode(
        timestamps=np.arange(n) / 30.0,
        arm_left=arm,
        arm_right=eye.copy(),
        torso=eye.copy(),
        hand_left=np.zeros((n, 12)),
        hand_right=np.zeros((n, 12)),
        head=np.zeros((n, 2)),
        images={},
        task="test",
        source="robot",
    )
    sl = layout.action_slice("arm_left")
    rel = ActionSpace("relative").encode(ep)[:, sl]
    np.testing.assert_allclose(rel[:, 0], [0.1, 0.2, 0.0])  # dx per step, identity at the end
    np.testing.assert_allclose(rel[:, 3:], np.tile([1, 0, 0, 0, 1, 0], (n, 1)))
    ab = ActionSpace("absolute").encode(ep)[:, sl]
    np.testing.assert_allclose(ab[:, 0], [0.1, 0.3, 0.3])  # the next pose, held at the end
    # a chunk of two +0.5 m steps from a state at x = 1 reaches x = 1.5 and 2.0
    state = encode_state(ep, dtype=np.float64)[0]
    state[layout.state_slice("arm_left")][0] = 1.0
    chunk = np.zeros((2, layout.ACTION_DIM))
    chunk[:, sl] = geo.matrix_to_pose9(np.eye(4))
    chunk[:, sl.start] = 0.5
    got = ActionSpace("relative").decode(chunk, state).arm_left[:, 0, 3]
    np.testing.assert_allclose(got, [1.5, 2.0])
    got = ActionSpace("absolute").decode(chunk, state).arm_left[:, 0, 3]
    np.testing.assert_allclose(got, [0.5, 0.5])


def test_trajectory_view_is_decode_from_the_identity():
    ep = _episode(seed=3)
    for mode in ACTION_MODES:
        space = ActionSpace(mode)
        chunk = space.encode(ep)[2:10]
        view = space.trajectory_view(chunk)
        identity = np.zeros(layout.STATE_DIM)
        for name in layout.POSE_COMPONENTS:
            identity[layout.state_slice(name)] = geo.matrix_to_pose9(np.eye(4))
        cmd = space.decode(chunk, identity, clip_hands=False, clip_head=False)
        for name in layout.POSE_COMPONENTS:
            np.testing.assert_allclose(
                view[:, layout.action_slice(name)], cmd.pose9(name), atol=1e-9
            )
        np.testing.assert_allclose(view[:, layout.action_slice("base")], cmd.base_path[1:])
