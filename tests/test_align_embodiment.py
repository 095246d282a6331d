"""Embodiment alignment with known answers: root frame, base motion, relative wrist transforms,
head yaw/pitch, calibration (paper section 3.2)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexroam_train import geometry as geo
from dexroam_train.data_adapters.alignment import action_semantic as sem
from dexroam_train.data_adapters.alignment.embodiment import (
    ComponentCalibration,
    EmbodimentConfig,
    align_body,
    root_frame,
    to_webxr_flat,
    webxr_matrices,
    webxr_to_world,
)
from dexroam_train.data_adapters.episode import Episode

# z-up world from WebXR (x fwd = -z_xr, y left = -x_xr, z up = y_xr), as documented in s1.yaml
M = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# robot link axes written in the WebXR joint frame (x = -Z, y = -X, z = +Y)
C = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])


def xr_pose(T_zup_link: np.ndarray) -> np.ndarray:
    """Robot-convention z-up world pose -> WebXR joint pose in the WebXR world (by hand)."""
    Mi = geo.make_pose(M.T, np.zeros(3))
    return Mi @ T_zup_link @ geo.make_pose(C.T, np.zeros(3))


def test_column_major_matrices_as_vuer_streams_them():
    T = geo.make_pose(Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix(), [1.0, 2.0, 3.0])
    flat = T.T.reshape(16)  # column-major: first 4 floats are the first column
    assert np.allclose(flat[12:15], [1.0, 2.0, 3.0])
    assert np.allclose(webxr_matrices(flat), T)
    assert np.allclose(to_webxr_flat(T), flat)
    assert webxr_matrices(np.zeros((5, 7, 16))).shape == (5, 7, 4, 4)


def test_default_config_is_the_documented_s1_calibration():
    cfg = EmbodimentConfig.load("s1")
    assert np.allclose(cfg.world_from_webxr, M)
    for comp in ("torso", "arm_left", "arm_right", "head"):
        assert np.allclose(cfg.components[comp].rotation, C)
    assert np.allclose(cfg.head_limits, [[-1.57, 1.57], [-1.22, 1.22]])
    # a y-up point 1 m ahead (-z) and 2 m up maps to x=1, z=2
    p = webxr_to_world(geo.make_pose(np.eye(3), [0.0, 2.0, -1.0]), cfg)
    assert np.allclose(p[:3, 3], [1.0, 0.0, 2.0])


def walk(n: int, v: float, omega: float, dt: float, yaw0: float = 0.0):
    """Planar poses of a walker with constant forward speed and turn rate (x, y, yaw)."""
    t = np.arange(n) * dt
    yaw = yaw0 + omega * t
    x = (v / omega) * (np.sin(yaw) - np.sin(yaw0))
    y = -(v / omega) * (np.cos(yaw) - np.cos(yaw0))
    return np.stack([x, y, yaw], axis=-1)


def test_known_walking_path_gives_known_planar_deltas():
    n, v, omega, dt = 120, 1.1, 0.8, 1 / 30
    planar = walk(n, v, omega, dt, yaw0=2.9)  # crosses +pi
    rng = np.random.default_rng(0)
    # pelvis 0.95 m up with gait pitch then roll (intrinsic) and bob: none may leak into the
    # ground-projected frame (pitch/roll about the forward axis keep its horizontal direction)
    tilt = Rotation.from_euler("YX", rng.uniform(-0.1, 0.1, size=(n, 2))).as_matrix()
    pelvis = geo.planar_to_matrix(planar) @ geo.make_pose(tilt, np.c_[np.zeros((n, 2)),
                                                                       0.95 + 0.02 * rng.random(n)])
    cfg = EmbodimentConfig.load("s1")
    pelvis_world = webxr_to_world(xr_pose(pelvis), cfg)
    ident = np.broadcast_to(pelvis_world, (n, 4, 4))
    body = align_body(pelvis_world, ident, ident, ident, ident, cfg)

    assert np.allclose(body.base_pose[:, :2], planar[:, :2], atol=1e-9)
    assert np.allclose(body.base_pose[:, 2], planar[:, 2], atol=1e-9)  # unwrapped past +pi
    assert np.abs(np.diff(body.base_pose[:, 2])).max() < 0.1
    assert np.allclose(body.root[:, 2, 3], 0.0) and np.allclose(body.root[:, :3, 2], [0, 0, 1])

    ep = Episode(np.arange(n) * dt, body.arm_left, body.arm_right, body.torso, np.zeros((n, 12)),
                 np.zeros((n, 12)), body.head, {}, "walk", "human", base_pose=body.base_pose)
    deltas = sem.base_actions(ep)[:-1]
    a = omega * dt
    expected = [(v / omega) * np.sin(a), (v / omega) * (1 - np.cos(a)), a]
    assert np.allclose(deltas, expected, atol=1e-9)
    assert np.allclose(geo.integrate_planar(deltas, planar[0])[:, :2], planar[:, :2], atol=1e-9)


def test_root_frame_matches_the_paper_equations_on_tilted_pelvis():
    rng = np.random.default_rng(1)
    R = Rotation.random(50, random_state=2).as_matrix()
    pelvis = geo.make_pose(R, rng.normal(size=(50, 3)))
    F = root_frame(pelvis, forward_axis=np.array([1.0, 0.0, 0.0]))
    f = R[:, :, 0]
    x = f * [1, 1, 0]
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    assert np.allclose(F[:, :3, 0], x)
    assert np.allclose(F[:, :3, 1], np.cross([0, 0, 1], x))
    assert np.allclose(F[:, :3, 3], pelvis[:, :3, 3] * [1, 1, 0])
    assert np.allclose(np.linalg.det(F[:, :3, :3]), 1.0)


def test_vertical_pelvis_forward_axis_is_a_clear_error():
    pelvis = np.broadcast_to(np.eye(4), (3, 4, 4)).copy()
    pelvis[2, :3, :3] = Rotation.from_euler("y", -np.pi / 2).as_matrix()  # x axis -> +z
    with pytest.raises(ValueError, match="frame 2"):
        root_frame(pelvis, forward_axis=np.array([1.0, 0.0, 0.0]))


def test_known_wrist_motion_gives_known_relative_transforms_while_walking():
    n, dt = 60, 1 / 30
    planar = walk(n, 0.8, -0.5, dt, yaw0=-3.0)
    root = geo.planar_to_matrix(planar)
    k = np.arange(n)
    # in the root frame: translate 1 cm/frame forward while rolling 0.02 rad/frame about EE x
    wrist_root = geo.make_pose(Rotation.from_rotvec(np.c_[0.02 * k, 0 * k, 0 * k]).as_matrix(),
                               np.c_[0.3 + 0.01 * k, -0.2 + 0 * k, 1.0 + 0 * k])
    cfg = EmbodimentConfig.load("s1")
    pelvis = root @ geo.make_pose(np.eye(3), [0, 0, 0.95])
    w = lambda T: webxr_to_world(xr_pose(T), cfg)
    chest = root @ geo.make_pose(Rotation.from_euler("y", 0.3).as_matrix(), [0, 0, 1.3])
    body = align_body(w(pelvis), w(chest), w(chest), w(root @ wrist_root), w(root @ wrist_root), cfg)

    assert np.allclose(body.arm_right, wrist_root, atol=1e-9)
    rel = sem.relative_actions(body.arm_right)[:-1]
    expected = geo.make_pose(Rotation.from_rotvec([0.02, 0, 0]).as_matrix(), [0.01, 0, 0])
    assert np.allclose(rel, expected, atol=1e-9)
    # the chest (torso target) keeps its pitch and height in the root frame
    assert np.allclose(body.torso[:, :3, 3], [0, 0, 1.3], atol=1e-9)
    assert np.allclose(geo.yaw_pitch_of(body.torso[:, :3, :3])[1], 0.3)


def test_head_yaw_pitch_only_and_clipped_to_limits():
    n = 5
    yaw = np.array([0.0, 0.5, -1.0, 2.0, 0.3])
    pitch = np.array([0.2, -0.4, 1.5, 0.1, 0.0])
    roll = np.full(n, 0.3)  # the 2-DoF head drops roll
    R = geo.rot_z(yaw) @ Rotation.from_euler("YX", np.c_[pitch, roll]).as_matrix()  # z-y-x
    cfg = EmbodimentConfig.load("s1")
    root = geo.planar_to_matrix(np.tile([1.0, -2.0, 0.7], (n, 1)))
    head = root @ geo.make_pose(R, np.tile([0.05, 0, 1.65], (n, 1)))
    pelvis = root @ geo.make_pose(np.eye(3), [0, 0, 0.95])
    w = lambda T: webxr_to_world(xr_pose(T), cfg)
    body = align_body(w(pelvis), w(pelvis), w(head), w(pelvis), w(pelvis), cfg)
    expected = np.c_[np.clip(yaw, -1.57, 1.57), np.clip(pitch, -1.22, 1.22)]
    assert np.allclose(body.head, expected, atol=1e-9)
    assert body.head_clipped == 2


def test_calibration_offsets_scale_and_inverse():
    cal = ComponentCalibration.from_dict(
        {"rotation": {"rpy_deg": [0, 90, 0]}, "translation": [0.0, 0.0, 0.1],
         "root_offset": [0.1, 0.0, -0.3], "position_scale": 0.8}
    )
    T = geo.make_pose(Rotation.random(4, random_state=0).as_matrix(), np.ones((4, 3)))
    out = cal.apply(T)
    assert np.allclose(cal.invert(out), T)
    assert np.allclose(out[:, :3, :3], T[:, :3, :3] @ cal.rotation)
    assert np.allclose(out[:, :3, 3], 0.8 * T[:, :3, 3] + [0.1, 0, -0.3]
                       + np.einsum("tij,j->ti", T[:, :3, :3], [0, 0, 0.1]))
    with pytest.raises(ValueError, match="proper rotation"):
        ComponentCalibration.from_dict({"rotation": np.diag([1.0, 1.0, -1.0]).tolist()})
    with pytest.raises(ValueError, match="unknown keys"):
        ComponentCalibration.from_dict({"rotaton": np.eye(3).tolist()})
    with pytest.raises(FileNotFoundError, match="packaged"):
        EmbodimentConfig.load("no_such_robot")


def test_head_sign_convention_matches_the_s1_like_head_joints():
    """A WebXR headset looking down and to the left gives positive pitch and positive yaw, and
    those joint values turn the S1-like model's head the same way (pitch about +y = nose down)."""
    from importlib.resources import files

    import pinocchio as pin

    cfg = EmbodimentConfig.load("s1")
    # WebXR viewer: -Z forward, +Y up, +X right; turn left = +0.4 about +Y, look down = -0.3 about +X
    R_xr = Rotation.from_euler("YX", [0.4, -0.3]).as_matrix()
    head = geo.make_pose(R_xr, [0.0, 1.6, 0.0])[None]
    pelvis = geo.make_pose(np.eye(3), [0.0, 0.95, 0.0])[None]
    w = lambda T: webxr_to_world(T, cfg)
    body = align_body(w(pelvis), w(pelvis), w(head), w(pelvis), w(pelvis), cfg)
    assert np.allclose(body.head[0], [0.4, 0.3], atol=1e-9)
    gaze_world = w(head)[0, :3, :3] @ [0.0, 0.0, -1.0]  # where the human looks (z-up world)

    urdf = files("dexroam_train.eval") / "assets" / "s1_like.urdf"
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    q = pin.neutral(model)
    q[model.joints[model.getJointId("head_yaw_joint")].idx_q] = body.head[0, 0]
    q[model.joints[model.getJointId("head_pitch_joint")].idx_q] = body.head[0, 1]
    pin.framesForwardKinematics(model, data, q)
    R_torso = data.oMf[model.getFrameId("torso_link")].rotation
    R_head = data.oMf[model.getFrameId("head_link")].rotation
    gaze_robot = (R_torso.T @ R_head)[:, 0]  # head x axis in the (upright) torso frame
    assert np.allclose(gaze_robot, gaze_world, atol=1e-9)
    assert gaze_robot[2] < 0 and gaze_robot[1] > 0  # down and to the left
