import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexroam_train.core import geometry as geo


def random_poses(rng, shape):
    n = int(np.prod(shape))
    R = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix().reshape(shape + (3, 3))
    t = rng.normal(size=shape + (3,))
    return geo.make_pose(R, t)


def test_inverse_compose_relative():
    rng = np.random.default_rng(1)
    A, B = random_poses(rng, (5, 3)), random_poses(rng, (5, 3))
    np.testing.assert_allclose(
        geo.compose(A, geo.inverse(A)), np.broadcast_to(np.eye(4), A.shape), atol=1e-12
    )
    np.testing.assert_allclose(geo.inverse(A), np.linalg.inv(A), atol=1e-12)
    rel = geo.relative(A, B)
    np.testing.assert_allclose(geo.compose(A, rel), B, atol=1e-12)
    seq = random_poses(rng, (10,))
    d = geo.consecutive_relative(seq)
    assert d.shape == (9, 4, 4)
    np.testing.assert_allclose(seq[:-1] @ d, seq[1:], atol=1e-12)


def test_quaternion_xyzw_against_scipy_and_zero_norm():
    rng = np.random.default_rng(2)
    q = Rotation.random(20, random_state=3).as_quat()  # scipy: xyzw
    R = geo.quat_xyzw_to_matrix(q.reshape(4, 5, 4))
    np.testing.assert_allclose(R.reshape(20, 3, 3), Rotation.from_quat(q).as_matrix(), atol=1e-12)
    q2 = geo.matrix_to_quat_xyzw(R).reshape(20, 4)
    assert (q2[:, 3] >= 0).all()
    np.testing.assert_allclose(np.abs(np.sum(q2 * q, axis=1)), 1.0, atol=1e-10)
    np.testing.assert_allclose(geo.quat_xyzw_to_matrix(np.zeros(4)), np.eye(3))
    # a wxyz quaternion read as xyzw would be a different rotation: the order matters
    w_first = np.array([np.cos(0.3), np.sin(0.3), 0, 0])
    assert not np.allclose(
        geo.quat_xyzw_to_matrix(w_first), Rotation.from_rotvec([0.6, 0, 0]).as_matrix()
    )
    assert rng is not None


def test_rot6d_rows_convention_and_gram_schmidt():
    R = Rotation.random(50, random_state=4).as_matrix()
    r6 = geo.matrix_to_rot6d(R)
    np.testing.assert_array_equal(r6[:, :3], R[:, 0, :])  # first ROW
    np.testing.assert_array_equal(r6[:, 3:], R[:, 1, :])  # second ROW
    np.testing.assert_allclose(geo.rot6d_to_matrix(r6), R, atol=1e-12)
    noisy = r6 * 1.7 + np.random.default_rng(5).normal(scale=0.05, size=r6.shape)
    M = geo.rot6d_to_matrix(noisy)
    np.testing.assert_allclose(
        M @ np.swapaxes(M, -1, -2), np.broadcast_to(np.eye(3), M.shape), atol=1e-10
    )
    np.testing.assert_allclose(np.linalg.det(M), 1.0, atol=1e-10)
    # Gram-Schmidt keeps the direction of the first row
    first = noisy[:, :3] / np.linalg.norm(noisy[:, :3], axis=1, keepdims=True)
    np.testing.assert_allclose(M[:, 0], first, atol=1e-12)


def test_pose9_pose7_round_trip():
    rng = np.random.default_rng(6)
    T = random_poses(rng, (8,))
    np.testing.assert_allclose(geo.pose9_to_matrix(geo.matrix_to_pose9(T)), T, atol=1e-12)
    np.testing.assert_allclose(geo.pose7_to_matrix(geo.matrix_to_pose7(T)), T, atol=1e-12)


@pytest.mark.parametrize("yaw0", [np.pi - 0.05, -np.pi + 0.05, 0.3])
def test_planar_delta_across_pi(yaw0):
    # turn by +0.1 rad crossing +-pi while moving 0.2 m forward in the current heading
    p0 = np.array([1.0, -2.0, yaw0])
    p1 = np.array([1.0 + 0.2 * np.cos(yaw0), -2.0 + 0.2 * np.sin(yaw0), geo.wrap_angle(yaw0 + 0.1)])
    d = geo.planar_delta(geo.planar_to_matrix(p0), geo.planar_to_matrix(p1))
    np.testing.assert_allclose(d, [0.2, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(geo.planar_delta_xyyaw(p0, p1), d, atol=1e-12)
    back = geo.integrate_planar(d[None], p0)[-1]
    np.testing.assert_allclose(geo.wrap_angle(back[2] - p1[2]), 0.0, atol=1e-12)
    np.testing.assert_allclose(back[:2], p1[:2], atol=1e-12)


def test_unwrap_yaw_continuous():
    true = np.linspace(0, 4 * np.pi, 200)
    wrapped = geo.wrap_angle(true)
    assert np.abs(np.diff(wrapped)).max() > 6
    un = geo.unwrap_yaw(wrapped)
    assert np.abs(np.diff(un)).max() < 0.1
    np.testing.assert_allclose(un, true, atol=1e-9)


def test_slerp_and_yaw_pitch():
    R0, R1 = np.eye(3), Rotation.from_rotvec([0, 0, 1.0]).as_matrix()
    mid = geo.slerp(np.array([0.0, 1.0]), np.stack([R0, R1]), np.array([0.5]))[0]
    np.testing.assert_allclose(mid, Rotation.from_rotvec([0, 0, 0.5]).as_matrix(), atol=1e-12)
    R = Rotation.from_euler("ZYX", [[0.4, -0.3, 0.2]]).as_matrix()
    yaw, pitch = geo.yaw_pitch_of(R)
    np.testing.assert_allclose([yaw[0], pitch[0]], [0.4, -0.3], atol=1e-12)
    np.testing.assert_allclose(geo.rotation_angle(R1), 1.0, atol=1e-12)


def test_axis_rotations_and_pairwise_slerp():
    a = np.array([0.3, -1.2])
    assert np.allclose(geo.rot_x(a), Rotation.from_euler("x", a[:, None]).as_matrix())
    assert np.allclose(geo.rot_y(a), Rotation.from_euler("y", a[:, None]).as_matrix())
    assert np.allclose(geo.rot_z(a), Rotation.from_euler("z", a[:, None]).as_matrix())
    Ra = Rotation.random(5, random_state=3).as_matrix()
    Rb = Ra @ geo.rot_z(np.full(5, 0.8))  # 0.8 rad apart about each one's own z
    mid = geo.slerp_between(Ra, Rb, np.full(5, 0.25))
    assert np.allclose(mid, Ra @ geo.rot_z(np.full(5, 0.2)))
    assert np.allclose(geo.slerp_between(Ra, Rb, 0.0), Ra)
    assert np.allclose(geo.slerp_between(Ra, Rb, 1.0), Rb)
    # (N, J) pairs with per-N weights broadcast over J
    two = geo.slerp_between(Ra[:, None], Rb[:, None], np.full((5, 1), 0.5))
    assert two.shape == (5, 1, 3, 3) and np.allclose(two[:, 0], Ra @ geo.rot_z(np.full(5, 0.4)))
