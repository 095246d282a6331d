"""Hand retargeting: our XHand URDF, dex-retargeting on it, SDK reorder by name, known answers.

Tolerances (stated): keypoints generated from the XHand's own forward kinematics of known joints,
shrunk by 1/scaling_factor, are matched after scaling with a mean fingertip error below 1 mm and
a maximum below 3 mm; human-like hands with +-10% bone lengths (not exactly reachable) and the
human capture generator's hand skeleton within 12 mm mean. Retargeted joints always lie inside layout.XHAND_LIMITS.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from scipy.spatial.transform import Rotation

from dexroam_train import layout
from dexroam_train.data_adapters.alignment import hands as H
from dexroam_train.data_adapters.assets import xhand_urdf

CONF = Path(__file__).resolve().parents[1] / "conf" / "hands"


@pytest.fixture(scope="module")
def retargeters() -> dict[str, H.HandRetargeter]:
    return {side: H.HandRetargeter(side) for side in H.SIDES}


def _world_wrist(T: int, seed: int) -> np.ndarray:
    """Random WebXR wrist poses in a z-up world, moving over time."""
    rng = np.random.default_rng(seed)
    R = Rotation.from_rotvec(rng.normal(size=(T, 3)) * 0.3) * Rotation.from_rotvec(rng.normal(size=3))
    W = np.tile(np.eye(4), (T, 1, 1))
    W[:, :3, :3] = R.as_matrix()
    W[:, :3, 3] = rng.uniform(-1, 1, size=3) + np.linspace(0, 0.5, T)[:, None]
    return W


# --------------------------------------------------------------------------- the model
def test_urdf_files_match_generator_and_limits():
    for side in H.SIDES:
        path = xhand_urdf.urdf_path(side)
        assert path.read_text() == xhand_urdf.urdf_text(side), f"regenerate {path.name}"
        model = pin.buildModelFromUrdf(str(path))
        assert model.nq == 12
        names = [n for i, n in enumerate(model.names) if model.nqs[i] > 0]
        assert sorted(names) == sorted(H.sdk_joint_names(side))
        for k, name in enumerate(H.sdk_joint_names(side)):
            idx = model.getJointId(name)
            q_idx = model.joints[idx].idx_q
            assert model.lowerPositionLimit[q_idx] == pytest.approx(layout.XHAND_LIMITS[k, 0])
            assert model.upperPositionLimit[q_idx] == pytest.approx(layout.XHAND_LIMITS[k, 1])


def test_hand_link_convention_and_dimensions():
    q0 = np.zeros(12)
    tips = H.xhand_fk("right", q0)  # thumb, index, middle, ring, pinky
    assert (tips[1:, 2] < -0.19).all()  # fingers extend along -z
    # DESIGN 8: middle MCP at z=-0.1082, proximal 0.0558, distal-to-tip 0.04225
    np.testing.assert_allclose(tips[2], [0.004, 0.0065, -0.1082 - 0.0558 - 0.04225], atol=1e-9)
    assert tips[0, 0] > 0.05  # thumb on +x
    q = q0.copy()
    q[layout.XHAND_JOINTS.index("index_joint1")] = 0.5
    assert H.xhand_fk("right", q)[1, 1] > tips[1, 1] + 0.02  # flexion curls toward the palm (+y)
    q = q0.copy()
    q[layout.XHAND_JOINTS.index("thumb_bend_joint")] = 1.2
    assert H.xhand_fk("right", q)[0, 1] > tips[0, 1] + 0.03  # opposition swings the thumb to the palm


def test_left_hand_mirrors_right():
    q = H.random_xhand_trajectory(20, seed=3)
    right = H.xhand_fk("right", q)
    left = H.xhand_fk("left", q)
    np.testing.assert_allclose(left, right * np.array([-1.0, 1.0, 1.0]), atol=1e-12)


# --------------------------------------------------------------------------- reorder by name
def test_reorder_indices_by_name():
    src = ["c", "a", "b"]
    idx = H.reorder_indices(src, ["a", "b", "c"])
    np.testing.assert_array_equal(np.array([10, 20, 30])[idx], [20, 30, 10])
    with pytest.raises(ValueError, match="missing"):
        H.reorder_indices(src, ["a", "d"])


def test_output_is_sdk_order_by_name(retargeters):
    r = retargeters["left"]
    # pinocchio's order differs from the SDK order, so the reorder is doing real work
    assert r.dex_joint_names != r.joint_names
    pin_values = np.arange(12, dtype=float) / 10.0  # value k at pinocchio position k
    out = r.to_sdk_order(pin_values)
    for k, name in enumerate(r.joint_names):
        expected = np.clip(pin_values[r.dex_joint_names.index(name)], *layout.XHAND_LIMITS[k])
        assert out[k] == pytest.approx(expected), name
    # end to end: joints generated in SDK order come back in SDK order
    q = H.random_xhand_trajectory(30, seed=5)
    q_hat = r.retarget_sequence(H.webxr_joints_from_xhand("left", q, 1 / r.scaling_factor))
    assert np.abs(q_hat[:, layout.XHAND_JOINTS.index("mid_joint1")] - q[:, 6]).mean() < 0.05


# --------------------------------------------------------------------------- known answers
@pytest.mark.parametrize("side", H.SIDES)
def test_known_hand_poses_are_matched(retargeters, side):
    r = retargeters[side]
    q = H.random_xhand_trajectory(90, seed=11)
    joints = H.webxr_joints_from_xhand(side, q, scale=1.0 / r.scaling_factor,
                                       wrist_pose=_world_wrist(len(q), seed=2))
    q_hat = r.retarget_sequence(joints)
    assert q_hat.shape == (90, 12)
    err = np.linalg.norm(H.xhand_fk(side, q_hat) - H.xhand_fk(side, q), axis=-1)
    assert err.mean() < 1e-3 and err.max() < 3e-3, (err.mean(), err.max())
    # the scaled human fingertips (wrist frame -> hand link) are what the robot reaches
    human_tips = H.hand_keypoints(joints)[:, list(H.MP_TIPS)] * r.scaling_factor
    assert np.linalg.norm(H.xhand_fk(side, q_hat) - human_tips, axis=-1).mean() < 1e-3


def test_scaling_factor_is_configurable():
    r = H.HandRetargeter("right", scaling_factor=1.4)
    assert r.retargeting.optimizer.scaling == pytest.approx(1.4)
    q = H.random_xhand_trajectory(30, seed=7)
    q_hat = r.retarget_sequence(H.webxr_joints_from_xhand("right", q, scale=1 / 1.4))
    err = np.linalg.norm(H.xhand_fk("right", q_hat) - H.xhand_fk("right", q), axis=-1)
    assert err.mean() < 1e-3
    # the default scale on the same (smaller) hand would not match: scaling matters
    wrong = H.HandRetargeter("right").retarget_sequence(
        H.webxr_joints_from_xhand("right", q, scale=1 / 1.4))
    err_wrong = np.linalg.norm(H.xhand_fk("right", wrong) - H.xhand_fk("right", q), axis=-1)
    assert err_wrong.mean() > 5 * err.mean()


def test_custom_calibration_rotation():
    extra = Rotation.from_euler("xyz", [10, -5, 20], degrees=True).as_matrix()
    C = extra @ H.DEFAULT_CALIBRATION
    r = H.HandRetargeter("right", calibration=C)
    q = H.random_xhand_trajectory(30, seed=8)
    joints = H.webxr_joints_from_xhand("right", q, 1 / r.scaling_factor, calibration=C)
    err = np.linalg.norm(H.xhand_fk("right", r.retarget_sequence(joints)) - H.xhand_fk("right", q), axis=-1)
    assert err.mean() < 1e-3
    with pytest.raises(ValueError, match="rotation"):
        H.HandRetargeter("right", calibration=np.eye(3) * 2)


def test_wrist_offset_calibration():
    d = np.array([0.0, 0.005, 0.02])  # robot flange 2 cm behind and 5 mm palm-side of the wrist
    s = H.DEFAULT_SCALING
    q = H.random_xhand_trajectory(30, seed=16)
    W = _world_wrist(1, seed=3)[0]
    joints = H.webxr_joints_from_xhand("right", q, 1 / s, wrist_pose=W)
    joints[:, 0, :3, 3] += W[:3, :3] @ (H.DEFAULT_CALIBRATION.T @ (-d / s))  # move the wrist
    built = H.build_hand_retargeters({"wrist_offset": {"right": d.tolist(), "left": None}})
    assert np.allclose(built["left"].wrist_offset, 0) and np.allclose(built["right"].wrist_offset, d)
    err = np.linalg.norm(H.xhand_fk("right", built["right"].retarget_sequence(joints))
                         - H.xhand_fk("right", q), axis=-1)
    assert err.mean() < 1e-3
    plain = H.HandRetargeter("right").retarget_sequence(joints)
    assert np.linalg.norm(H.xhand_fk("right", plain) - H.xhand_fk("right", q), axis=-1).mean() > 5e-3


def test_human_like_hands_within_tolerance_and_limits(retargeters):
    """Bone lengths perturbed by +-10% per finger (a different hand, not exactly reachable), plus
    poses beyond the joint range: fingertips still matched within 12 mm mean, joints in limits."""
    rng = np.random.default_rng(4)
    lo, hi = layout.XHAND_LIMITS.T
    q = H.random_xhand_trajectory(60, seed=9, margin=-0.15)  # 15% beyond the limits
    joints = H.webxr_joints_from_xhand("right", np.clip(q, lo - 0.3, hi + 0.3), 1 / 1.15)
    kp = joints[:, :, :3, 3] - joints[:, :1, :3, 3]
    for chain in ([1, 2, 3, 4], [5, 6, 7, 8, 9], [10, 11, 12, 13, 14], [15, 16, 17, 18, 19], [20, 21, 22, 23, 24]):
        f = rng.uniform(0.9, 1.1)
        for j in chain:
            joints[:, j, :3, 3] = joints[:, 0, :3, 3] + kp[:, j] * f
    joints[:, 1:, :3, 3] += rng.normal(scale=0.002, size=joints[:, 1:, :3, 3].shape)
    r = retargeters["right"]
    q_hat = r.retarget_sequence(joints)
    assert (q_hat >= lo - 1e-12).all() and (q_hat <= hi + 1e-12).all()
    human_tips = H.hand_keypoints(joints)[:, list(H.MP_TIPS)] * r.scaling_factor
    err = np.linalg.norm(H.xhand_fk("right", q_hat) - human_tips, axis=-1)
    assert err.mean() < 0.012, err.mean()


# --------------------------------------------------------------------------- sequences, bad input
def test_warm_start_resets_per_sequence(retargeters):
    r = retargeters["right"]
    q = H.random_xhand_trajectory(20, seed=12)
    joints = H.webxr_joints_from_xhand("right", q, 1 / r.scaling_factor)
    first = r.retarget_sequence(joints)
    r.retarget_sequence(joints[::-1])  # leaves a different warm start behind
    np.testing.assert_allclose(r.retarget_sequence(joints), first, atol=1e-9)


def test_invalid_frames_hold_last(retargeters):
    r = retargeters["right"]
    q = H.random_xhand_trajectory(12, seed=13)
    joints = H.webxr_joints_from_xhand("right", q, 1 / r.scaling_factor)
    clean = r.retarget_sequence(joints)
    bad = joints.copy()
    valid = np.ones(12, dtype=bool)
    valid[[0, 1]] = False  # leading: take the first good frame
    valid[5] = False
    bad[7, 3, :3, 3] = np.nan  # NaN keypoint
    bad[9, :, :3, 3] = bad[9, 0, :3, 3]  # all joints coincident: degenerate
    out = r.retarget_sequence(bad, valid)
    np.testing.assert_allclose(out[0], out[2])
    np.testing.assert_allclose(out[1], out[2])
    np.testing.assert_allclose(out[5], out[4])
    np.testing.assert_allclose(out[7], out[6])
    np.testing.assert_allclose(out[9], out[8])
    assert np.isfinite(out).all()
    tips = lambda q: H.xhand_fk("right", q)  # joints may differ in null directions
    np.testing.assert_allclose(tips(out[2:5]), tips(clean[2:5]), atol=3e-3)


def test_invalid_frames_raise_clearly():
    r = H.HandRetargeter("left", on_invalid="raise")
    q = H.random_xhand_trajectory(8, seed=14)
    joints = H.webxr_joints_from_xhand("left", q, 1 / r.scaling_factor)
    joints[6, :, :3, 3] = joints[6, 0, :3, 3]
    with pytest.raises(ValueError, match=r"ep7: left hand, frame 6: degenerate"):
        r.retarget_sequence(joints, name="ep7")
    hold = H.HandRetargeter("left")
    with pytest.raises(ValueError, match="no valid frame"):
        hold.retarget_sequence(joints, np.zeros(8, dtype=bool))
    with pytest.raises(ValueError, match=r"\(T, 25, 4, 4\)"):
        hold.retarget_sequence(joints[:, :21])


def test_dexpilot_and_hydra_config_build():
    cfg = yaml.safe_load((CONF / "xhand_dexpilot.yaml").read_text())
    built = H.build_hand_retargeters(cfg)
    assert set(built) == {"left", "right"}
    assert built["right"].retargeting_type == "dexpilot"
    q = H.random_xhand_trajectory(20, seed=15, margin=0.3)  # open-ish hands, no pinch projection
    joints = H.webxr_joints_from_xhand("right", q, 1 / 1.15)
    q_hat = built["right"].retarget_sequence(joints)
    lo, hi = layout.XHAND_LIMITS.T
    assert ((q_hat >= lo) & (q_hat <= hi)).all()
    err = np.linalg.norm(H.xhand_fk("right", q_hat) - H.xhand_fk("right", q), axis=-1)
    assert err.mean() < 0.01
    assert yaml.safe_load((CONF / "xhand.yaml").read_text())["retargeting_type"] == "vector"


def test_knuckle_variant_recovers_known_poses():
    cfg = yaml.safe_load((CONF / "xhand_knuckle.yaml").read_text())
    r = H.build_hand_retargeters(cfg)["left"]
    assert r.retargeting_type == "knuckle" and r.human_indices.shape == (2, 15)
    q = H.random_xhand_trajectory(30, seed=17)
    q_hat = r.retarget_sequence(H.webxr_joints_from_xhand("left", q, 1 / r.scaling_factor))
    err = np.linalg.norm(H.xhand_fk("left", q_hat) - H.xhand_fk("left", q), axis=-1)
    assert err.mean() < 1e-3 and err.max() < 3e-3
    with pytest.raises(ValueError, match="retargeting_type"):
        H.HandRetargeter("left", retargeting_type="position")


def test_time_retargeting_helper():
    res = H.time_retargeting("left", frames=15)
    assert res["frames"] == 15 and res["frames_per_second"] > 0 and res["tip_error_mm"] < 3.0


def test_synthetic_human_hands_from_capture_generator(retargeters):
    """The human capture generator's hand skeleton (human bone lengths, not the XHand's) opening
    and closing: joints within limits, scaled fingertips matched within 12 mm on average, and
    more closure gives more finger flexion."""
    from dexroam_train.data_adapters.synthetic import webxr_hand_joints

    closure = np.linspace(0.0, 1.0, 25)
    for side in H.SIDES:
        r = retargeters[side]
        # placed anywhere in the world: retargeting works in the wrist frame
        joints = np.einsum("ij,tkjl->tkil", _world_wrist(1, seed=6)[0], webxr_hand_joints(closure, side))
        q = r.retarget_sequence(joints)
        lo, hi = layout.XHAND_LIMITS.T
        assert ((q >= lo) & (q <= hi)).all()
        tips = H.hand_keypoints(joints)[:, list(H.MP_TIPS)] * r.scaling_factor
        err = np.linalg.norm(H.xhand_fk(side, q) - tips, axis=-1)
        assert err.mean() < 0.012, (side, err.mean())
        flex = q[:, [4, 5, 6, 7, 8, 9]].sum(axis=1)  # index, middle, ring flexion
        assert flex[-1] > flex[0] + 3.0 and np.corrcoef(closure, flex)[0, 1] > 0.95


def test_numpy_objective_equals_dex_retargeting_torch_objective():
    fast, ref = H.HandRetargeter("right", objective="numpy"), H.HandRetargeter("right", objective="torch")
    assert type(fast.retargeting.optimizer).__name__ == "NumpyVectorOptimizer"
    assert type(ref.retargeting.optimizer).__name__ == "VectorOptimizer"
    q = H.random_xhand_trajectory(20, seed=18)
    joints = H.webxr_joints_from_xhand("right", q, 1 / fast.scaling_factor, _world_wrist(20, 4))
    vectors = fast.reference_vectors(H.hand_keypoints(joints[:1])[0]).astype(np.float32)
    rng = np.random.default_rng(0)
    for _ in range(3):  # same loss and gradient at random points
        x, last = rng.uniform(0, 1, 12), rng.uniform(0, 1, 12).astype(np.float32)
        g_fast, g_ref = np.zeros(12), np.zeros(12)
        v_fast = fast.retargeting.optimizer.get_objective_function(vectors, np.array([]), last)(x, g_fast)
        v_ref = ref.retargeting.optimizer.get_objective_function(vectors, np.array([]), last)(x, g_ref)
        assert v_fast == pytest.approx(v_ref, rel=1e-6)
        np.testing.assert_allclose(g_fast, g_ref, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(fast.retarget_sequence(joints), ref.retarget_sequence(joints), atol=1e-3)
