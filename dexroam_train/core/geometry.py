"""SE(3), rotation, rot6d and planar math: the one owner of these conventions.

All functions are vectorized over leading dimensions: a pose is (..., 4, 4), a rotation (..., 3, 3),
a quaternion (..., 4) in **xyzw** order (scipy's order), rot6d (..., 6) = the first two **rows**
of the rotation matrix (the public DexRoam converter's convention; Zhou et al. use columns).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

_EPS = 1e-12


# --------------------------------------------------------------------------- SE(3) basics
def make_pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(..., 3, 3) and (..., 3) -> (..., 4, 4)."""
    rotation = np.asarray(rotation, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    lead = np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1])
    T = np.zeros(lead + (4, 4))
    T[..., :3, :3] = rotation
    T[..., :3, 3] = translation
    T[..., 3, 3] = 1.0
    return T


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for batched homogeneous transforms."""
    return np.matmul(a, b)


def inverse(T: np.ndarray) -> np.ndarray:
    """Closed-form inverse of rigid transforms (..., 4, 4)."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_pose(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def relative(T_from: np.ndarray, T_to: np.ndarray) -> np.ndarray:
    """T_from^-1 T_to: the motion from T_from to T_to expressed in T_from's own frame."""
    return compose(inverse(T_from), T_to)


def consecutive_relative(T: np.ndarray) -> np.ndarray:
    """(T, 4, 4) -> (T-1, 4, 4) with entry t = T_t^-1 T_{t+1}."""
    return relative(T[:-1], T[1:])


# --------------------------------------------------------------------------- quaternions
def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw -> (..., 3, 3). Zero-norm quaternions (they occur in the public release)
    mean identity; other quaternions are normalized."""
    q = np.asarray(q, dtype=np.float64)
    flat = q.reshape(-1, 4).copy()
    norms = np.linalg.norm(flat, axis=-1)
    zero = norms < 1e-9
    flat[zero] = (0.0, 0.0, 0.0, 1.0)
    mats = Rotation.from_quat(flat).as_matrix()
    return mats.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 4) xyzw with non-negative w (canonical sign)."""
    R = np.asarray(R, dtype=np.float64)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """(T, 4) quaternions with signs flipped so that consecutive ones have a non-negative dot
    product (the first kept), as recorders and the public alignment write them."""
    q = np.array(q, dtype=np.float64, copy=True)
    if len(q) < 2:
        return q
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)])
    return q * sign[:, None]


def pose7_to_matrix(p: np.ndarray) -> np.ndarray:
    """(..., 7) xyz + quaternion xyzw -> (..., 4, 4)."""
    p = np.asarray(p, dtype=np.float64)
    return make_pose(quat_xyzw_to_matrix(p[..., 3:7]), p[..., :3])


def matrix_to_pose7(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[..., :3, 3], matrix_to_quat_xyzw(T[..., :3, :3])], axis=-1)


# --------------------------------------------------------------------------- rot6d
def matrix_to_rot6d(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): first two rows, row-major."""
    R = np.asarray(R)
    return R[..., :2, :].reshape(R.shape[:-2] + (6,))


def rot6d_to_matrix(r6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt on the two rows; the third row is their cross
    product, so any (non-degenerate) 6-vector maps to a proper rotation."""
    r6 = np.asarray(r6, dtype=np.float64)
    a1, a2 = r6[..., 0:3], r6[..., 3:6]
    b1 = a1 / np.maximum(np.linalg.norm(a1, axis=-1, keepdims=True), _EPS)
    a2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2 / np.maximum(np.linalg.norm(a2, axis=-1, keepdims=True), _EPS)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-2)


def matrix_to_pose9(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) -> (..., 9): xyz + rot6d."""
    T = np.asarray(T)
    return np.concatenate([T[..., :3, 3], matrix_to_rot6d(T[..., :3, :3])], axis=-1)


def pose9_to_matrix(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    return make_pose(rot6d_to_matrix(p[..., 3:9]), p[..., :3])


# --------------------------------------------------------------------------- angles
def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def unwrap_yaw(yaw: np.ndarray, axis: int = -1) -> np.ndarray:
    """Remove 2*pi jumps so that a yaw sequence is continuous (before interpolation)."""
    return np.unwrap(np.asarray(yaw, dtype=np.float64), axis=axis)


def yaw_of(R: np.ndarray) -> np.ndarray:
    """Heading of the x axis of R projected on the xy plane (z-up world)."""
    R = np.asarray(R)
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def yaw_pitch_of(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intrinsic z-y'-x'' (yaw, pitch) of R; roll is discarded (a 2-DoF head)."""
    R = np.asarray(R, dtype=np.float64)
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    return yaw, pitch


def rot_z(theta: np.ndarray) -> np.ndarray:
    theta = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def rot_x(theta: np.ndarray) -> np.ndarray:
    """(...,) angles -> (..., 3, 3) rotations about x."""
    theta = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1], R[..., 1, 2] = c, -s
    R[..., 2, 1], R[..., 2, 2] = s, c
    return R


def rot_y(theta: np.ndarray) -> np.ndarray:
    """(...,) angles -> (..., 3, 3) rotations about y."""
    theta = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2] = c, s
    R[..., 1, 1] = 1.0
    R[..., 2, 0], R[..., 2, 2] = -s, c
    return R


# --------------------------------------------------------------------------- planar
def planar_to_matrix(xy_yaw: np.ndarray) -> np.ndarray:
    """(..., 3) planar (x, y, yaw) -> (..., 4, 4) on the ground plane."""
    p = np.asarray(xy_yaw, dtype=np.float64)
    t = np.concatenate([p[..., :2], np.zeros(p.shape[:-1] + (1,))], axis=-1)
    return make_pose(rot_z(p[..., 2]), t)


def matrix_to_planar(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) -> (..., 3) (x, y, yaw), dropping z, roll and pitch."""
    T = np.asarray(T)
    return np.stack([T[..., 0, 3], T[..., 1, 3], yaw_of(T[..., :3, :3])], axis=-1)


def planar_delta(T_from: np.ndarray, T_to: np.ndarray) -> np.ndarray:
    """(dx, dy, dtheta) of T_to in T_from's frame; dtheta wrapped to [-pi, pi)."""
    d = matrix_to_planar(relative(T_from, T_to))
    d[..., 2] = wrap_angle(d[..., 2])
    return d


def planar_delta_xyyaw(p_from: np.ndarray, p_to: np.ndarray) -> np.ndarray:
    """planar_delta for planar (x, y, yaw) poses without building matrices."""
    p_from = np.asarray(p_from, dtype=np.float64)
    p_to = np.asarray(p_to, dtype=np.float64)
    c, s = np.cos(p_from[..., 2]), np.sin(p_from[..., 2])
    dx_w = p_to[..., 0] - p_from[..., 0]
    dy_w = p_to[..., 1] - p_from[..., 1]
    return np.stack(
        [c * dx_w + s * dy_w, -s * dx_w + c * dy_w, wrap_angle(p_to[..., 2] - p_from[..., 2])],
        axis=-1,
    )


def integrate_planar(deltas: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Compose (N, 3) planar deltas into N+1 planar poses starting at `start` (default origin)."""
    deltas = np.asarray(deltas, dtype=np.float64)
    pose = np.zeros(3) if start is None else np.asarray(start, dtype=np.float64).copy()
    out = [pose.copy()]
    for dx, dy, dth in deltas:
        c, s = np.cos(pose[2]), np.sin(pose[2])
        pose = np.array([pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, pose[2] + dth])
        out.append(pose.copy())
    return np.stack(out)


# --------------------------------------------------------------------------- interpolation
def slerp(times: np.ndarray, rotations: np.ndarray, query: np.ndarray) -> np.ndarray:
    """SLERP (N, 3, 3) keyframes at increasing `times` onto `query` times (clamped to range)."""
    times = np.asarray(times, dtype=np.float64)
    query = np.clip(np.asarray(query, dtype=np.float64), times[0], times[-1])
    if len(times) == 1:
        return np.repeat(np.asarray(rotations, dtype=np.float64), len(query), axis=0)
    return Slerp(times, Rotation.from_matrix(rotations))(query).as_matrix()


def slerp_between(R_a: np.ndarray, R_b: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Element-wise SLERP R_a -> R_b: (..., 3, 3) pairs and (...,) weights in [0, 1] (0 gives R_a,
    1 gives R_b), along the shortest arc. For many independent pairs (gap filling, keyframes)."""
    R_a = np.asarray(R_a, dtype=np.float64)
    R_b = np.asarray(R_b, dtype=np.float64)
    lead = np.broadcast_shapes(R_a.shape[:-2], R_b.shape[:-2], np.shape(weight))
    Ra = Rotation.from_matrix(np.broadcast_to(R_a, lead + (3, 3)).reshape(-1, 3, 3))
    Rb = Rotation.from_matrix(np.broadcast_to(R_b, lead + (3, 3)).reshape(-1, 3, 3))
    w = np.broadcast_to(np.asarray(weight, dtype=np.float64), lead).reshape(-1, 1)
    out = Ra * Rotation.from_rotvec((Ra.inv() * Rb).as_rotvec() * w)
    return out.as_matrix().reshape(lead + (3, 3))


def interpolate_poses(times: np.ndarray, poses: np.ndarray, query: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses -> (M, 4, 4): translation linear, rotation SLERP."""
    poses = np.asarray(poses, dtype=np.float64)
    t = np.stack([np.interp(query, times, poses[:, i, 3]) for i in range(3)], axis=-1)
    return make_pose(slerp(times, poses[:, :3, :3], query), t)


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Geodesic angle (rad) of rotations (..., 3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))
