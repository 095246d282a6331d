"""Hand retargeting: wrist-local key points, dex-retargeting on the XHand model, SDK order by name,
known answers, the numpy objective against dex-retargeting's own, invalid frames, config.

Tolerances (stated): key points made of the XHand's own link positions for known joints, shrunk
by 1/1.2, are reached with the public settings (whose Huber 0.02 and pull toward the previous
frame 0.008 stop the solver a little short) within 5 mm mean fingertip error over a moving
trajectory, and within 3 mm per tip once a pose is held for 30 frames.
"""

from __future__ import annotations


import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from dexroam_train.core import layout
from dexroam_train.data_adapters.alignment import hands as H


@pytest.fixture(scope="module")
def retargeters() -> dict[str, H.HandRetargeter]:
    return H.build_hand_retargeters()


def _poses(T: int, seed: int) -> np.ndarray:
    """Random hand-link poses in the world, moving over time."""
    rng = np.random.default_rng(seed)
    R = Rotation.from_rotvec(rng.normal(size=(T, 3)) * 0.3) * Rotation.from_rotvec(
        rng.normal(size=3)
    )
    X = np.tile(np.eye(4), (T, 1, 1))
    X[:, :3, :3] = R.as_matrix()
    X[:, :3, 3] = rng.uniform(-1, 1, size=3) + np.linspace(0, 0.5, T)[:, None]
    return X


def _tip_error(side: str, q_hat: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.linalg.norm(H.xhand_fk(side, q_hat) - H.xhand_fk(side, q), axis=-1)


# --------------------------------------------------------------------------- key points
@pytest.mark.parametrize("side", H.SIDES)
def test_wrist_local_keypoints_invert_the_world_pose(side):
    kp = H.keypoints_from_xhand(side, H.random_xhand_trajectory(6, seed=1))
    world = H.hand_matrices_from_keypoints(kp, side, _poses(6, seed=2))
    out = H.wrist_local_keypoints(world.astype(np.float32), side)
    assert out.shape == (6, 25, 3) and out.dtype == np.float64
    np.testing.assert_allclose(out, kp, atol=1e-5)  # float32 input
    np.testing.assert_allclose(H.wrist_local_keypoints(world, side), kp, atol=1e-12)


def test_wrist_local_keypoints_use_the_side_rotation():
    # one joint 1 m along the wrist's stored local x, y, z axes in turn
    M = np.tile(np.eye(4), (3, 25, 1, 1))
    for axis in range(3):
        M[axis, 1, axis, 3] = 1.0
    left = H.wrist_local_keypoints(M, "left")[:, 1]
    right = H.wrist_local_keypoints(M, "right")[:, 1]
    # left: hand link = (local z, local x, local y); right: (-local z, local x, -local y)
    np.testing.assert_allclose(left, [[0, 1, 0], [0, 0, 1], [1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(right, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-12)
    with pytest.raises(ValueError, match=r"\(T, 25, 4, 4\)"):
        H.wrist_local_keypoints(M[:, :21], "left")
    with pytest.raises(ValueError, match="side"):
        H.wrist_local_keypoints(M, "middle")


def test_nan_matrices_give_nan_keypoints_without_warnings():
    M = H.hand_matrices_from_keypoints(H.keypoints_from_xhand("left", np.zeros((2, 12))), "left")
    M[1, 0] = np.nan
    with np.errstate(all="raise"):
        out = H.wrist_local_keypoints(M, "left")
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()


# --------------------------------------------------------------------------- the retargeter
def test_built_with_the_public_settings(retargeters, repo_root):
    conf = repo_root / "conf" / "hands" / "xhand.yaml"
    assert set(retargeters) == {"left", "right"}
    for side, r in retargeters.items():
        opt = r.retargeting.optimizer
        assert type(opt).__name__ == "NumpyVectorOptimizer"
        assert (opt.scaling, opt.huber_loss.beta, opt.norm_delta) == (1.2, 0.02, 0.008)
        assert opt.opt.get_ftol_abs() == 1e-6 and opt.opt.get_algorithm_name().startswith("Seq")
        assert r.retargeting.filter.alpha == 0.5
        np.testing.assert_array_equal(r.human_indices, [[0] * 5, [4, 9, 14, 19, 24]])
        assert opt.task_link_names == [
            f"{side}_hand_{t}"
            for t in ("thumb_rota_tip", "index_rota_tip", "mid_tip", "ring_tip", "pinky_tip")
        ]
    # the yaml defaults are the library defaults
    assert {
        k: v for k, v in yaml.safe_load(conf.read_text()).items() if k in H.DEFAULTS
    } == H.DEFAULTS


def test_reset_restarts_from_limit_midpoints_and_empties_the_filter(retargeters):
    r = retargeters["right"]
    kp = H.keypoints_from_xhand("right", H.random_xhand_trajectory(5, seed=4))
    r.retarget_sequence(kp)
    assert r.retargeting.filter.is_init
    r.reset()
    assert not r.retargeting.filter.is_init
    mid = layout.XHAND_LIMITS.mean(axis=1)
    np.testing.assert_allclose(r.to_sdk_order(r.retargeting.last_qpos), mid, atol=1e-6)


def test_output_is_sdk_order_by_name(retargeters):
    r = retargeters["left"]
    assert r.dex_joint_names != r.joint_names  # the reorder is doing real work
    pin_values = np.arange(12, dtype=float)
    out = r.to_sdk_order(pin_values)
    for k, name in enumerate(r.joint_names):
        assert name == f"left_hand_{layout.XHAND_JOINTS[k]}"
        assert out[k] == pin_values[r.dex_joint_names.index(name)]


@pytest.mark.parametrize("side", H.SIDES)
def test_known_hand_poses_are_reached(retargeters, side):
    r = retargeters[side]
    q = H.random_xhand_trajectory(60, seed=11)
    world = H.hand_matrices_from_keypoints(H.keypoints_from_xhand(side, q), side, _poses(60, 5))
    q_hat = r.retarget_sequence(world)  # world matrices are accepted too
    assert q_hat.shape == (60, 12)
    assert _tip_error(side, q_hat, q).mean() < 5e-3
    held = np.tile(q[30], (30, 1))
    err = _tip_error(side, r.retarget_sequence(H.keypoints_from_xhand(side, held)), held)
    assert err[-1].max() < 3e-3 and err[0].max() > err[-1].max()  # warm start converges
    lo, hi = layout.XHAND_LIMITS.T
    assert ((q_hat >= lo - 1.001e-3) & (q_hat <= hi + 1.001e-3)).all()


def test_clip_to_limits_and_scaling_are_configurable():
    r = H.HandRetargeter("right", scaling_factor=1.5, clip_to_limits=True, low_pass_alpha=-1)
    assert r.retargeting.optimizer.scaling == 1.5 and r.retargeting.filter is None
    q = np.tile(H.random_xhand_trajectory(1, seed=7), (25, 1))
    q_hat = r.retarget_sequence(H.keypoints_from_xhand("right", q, scale=1 / 1.5))
    assert _tip_error("right", q_hat, q)[-1].max() < 3e-3
    lo, hi = layout.XHAND_LIMITS.T
    assert ((q_hat >= lo) & (q_hat <= hi)).all()
    assert np.allclose(r.to_sdk_order(np.full(12, -1.0))[0], 0.0)  # clipped at thumb_bend's 0


def test_numpy_objective_equals_dex_retargeting_torch_objective():
    fast = H.HandRetargeter("right")
    ref = H.HandRetargeter("right", objective="torch")
    assert type(ref.retargeting.optimizer).__name__ == "VectorOptimizer"
    q = H.random_xhand_trajectory(12, seed=18)
    kp = H.keypoints_from_xhand("right", q) + np.random.default_rng(1).normal(0, 0.01, (12, 25, 3))
    rng = np.random.default_rng(0)
    for t in (0, 6):  # same loss and gradient at random points, near and far (Huber both sides)
        vectors = fast.reference_vectors(kp[t])
        for _ in range(3):
            x, last = rng.uniform(-0.2, 1.5, 12), rng.uniform(0, 1, 12).astype(np.float32)
            g_fast, g_ref = np.zeros(12), np.zeros(12)
            f_fast = fast.retargeting.optimizer.get_objective_function(vectors, np.array([]), last)
            f_ref = ref.retargeting.optimizer.get_objective_function(vectors, np.array([]), last)
            assert f_fast(x, g_fast) == pytest.approx(f_ref(x, g_ref), rel=1e-12, abs=1e-15)
            np.testing.assert_allclose(g_fast, g_ref, rtol=1e-9, atol=1e-14)
            assert f_fast(x, np.zeros(0)) == pytest.approx(f_ref(x, np.zeros(0)), rel=1e-12)
    # and the same retargeted joints (the solver takes the same steps)
    np.testing.assert_allclose(fast.retarget_sequence(kp), ref.retarget_sequence(kp), atol=1e-6)


# --------------------------------------------------------------------------- bad input
def test_invalid_frames_hold_the_previous_output(retargeters):
    r = retargeters["right"]
    kp = H.keypoints_from_xhand("right", H.random_xhand_trajectory(12, seed=13))
    clean = r.retarget_sequence(kp)
    bad = kp.copy()
    valid = np.ones(12, dtype=bool)
    valid[[0, 1]] = False  # leading: the first good result
    valid[5] = False
    bad[7, 3] = np.nan
    bad[9] = 0.0  # all joints at the wrist: degenerate
    out = r.retarget_sequence(bad, valid)
    for t, src in [(0, 2), (1, 2), (5, 4), (7, 6), (9, 8)]:
        np.testing.assert_array_equal(out[t], out[src])
    assert np.isfinite(out).all() and r.stats.invalid >= 5
    # skipped frames advance neither the warm start nor the filter: frames 2..4 start where a
    # sequence starting at frame 2 would
    np.testing.assert_allclose(out[2:5], r.retarget_sequence(kp[2:5]), atol=1e-12)
    assert not np.allclose(out[2:5], clean[2:5], atol=1e-3)


def test_invalid_frames_raise_clearly():
    r = H.HandRetargeter("left", on_invalid="raise")
    kp = H.keypoints_from_xhand("left", H.random_xhand_trajectory(8, seed=14))
    kp[6] = kp[6, :1]
    with pytest.raises(ValueError, match=r"ep7: left hand, frame 6: degenerate"):
        r.retarget_sequence(kp, name="ep7")
    hold = H.HandRetargeter("left")
    with pytest.raises(ValueError, match="no valid frame"):
        hold.retarget_sequence(kp, np.zeros(8, dtype=bool))
    with pytest.raises(ValueError, match=r"\(T, 25, 3\)"):
        hold.retarget_sequence(kp[:, :21])
    assert hold.retarget_sequence(kp[:0]).shape == (0, 12)


def test_build_hand_retargeters_config_errors():
    with pytest.raises(ValueError, match="unknown keys.*calibration"):
        H.build_hand_retargeters({"calibration": {"left": None}})
    with pytest.raises(ValueError, match="retargeting_type"):
        H.HandRetargeter("left", retargeting_type="dexpilot")
    with pytest.raises(ValueError, match="objective"):
        H.HandRetargeter("left", objective="jax")


def test_time_retargeting_helper():
    res = H.time_retargeting("left", frames=20)
    assert res["frames"] == 20 and res["frames_per_second"] > 0 and res["tip_error_mm"] < 10.0
