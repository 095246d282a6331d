"""The shared task-motion model and the synthetic recorder-capture generator."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import yaml

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters.synthetic.human_hands import webxr_hand_joints
from dexroam_train.data_adapters.synthetic.keyframes import minimum_jerk
from dexroam_train.data_adapters.synthetic.motion import PHASES, TaskMotion, simulate_task_motion
from dexroam_train.data_adapters.synthetic.performer import DemonstratorParams, MotionParams
from dexroam_train.data_adapters.synthetic.recorder import generate_human_captures, recorder_poses
from dexroam_train.data_adapters.synthetic.tasks import TASKS


def test_minimum_jerk_profile():
    s = minimum_jerk(np.linspace(0, 1, 101))
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    assert minimum_jerk(np.array([0.5]))[0] == pytest.approx(0.5)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_task_is_a_smooth_mobile_manipulation(task):
    m = simulate_task_motion(task, fps=30.0, rng=0)
    T = len(m)
    assert T > 100 and np.allclose(np.diff(m.timestamps), 1 / 30)
    names = set(m.phase_names())
    assert {"walk", "reach", "grasp", "carry", "release"} <= names
    for name in ("chest", "head", "wrist_left", "wrist_right", "root"):
        P = getattr(m, name)
        assert P.shape == (T, 4, 4)
        assert np.allclose(P[:, :3, :3] @ np.swapaxes(P[:, :3, :3], 1, 2), np.eye(3), atol=1e-9)
    # smooth: no position jumps (>= 5 cm per frame) and bounded accelerations
    for name in ("wrist_left", "wrist_right"):
        p = m.in_root(name)[:, :3, 3]
        assert np.abs(np.diff(p, axis=0)).max() < 0.05
        assert np.abs(np.diff(p, 2, axis=0)).max() * 30**2 < 20.0
    assert np.abs(np.diff(m.base_pose[:, 2])).max() < 0.1  # yaw continuous
    for g in (m.grasp_left, m.grasp_right):
        assert g.min() >= 0.0 and g.max() <= 1.0
    assert max(m.grasp_left.max(), m.grasp_right.max()) > 0.7
    # the root is the ground-projected pelvis frame
    assert np.allclose(m.root[:, 2, 3], 0.0)
    assert np.allclose(geo.matrix_to_planar(m.root)[:, :2], m.base_pose[:, :2])
    assert np.abs(m.head_yaw_pitch).max() < 1.22


@pytest.mark.parametrize("task", sorted(TASKS))
def test_both_arms_move_and_rotate_in_every_task(task):
    """No degenerate dimensions: both wrists translate and rotate, both hands open and close, and
    the chest leans (pitch) as well as turns, in every task (one-handed ones included)."""
    m = simulate_task_motion(task, fps=30.0, rng=3)
    for side in ("left", "right"):
        P = m.in_root(f"wrist_{side}")
        pos = P[:, :3, 3]
        assert np.linalg.norm(pos.max(0) - pos.min(0)) > 0.05, side
        rel = np.swapaxes(P[:1, :3, :3], 1, 2) @ P[:, :3, :3]  # rotation since the first frame
        angle = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
        assert np.degrees(angle).max() > 10.0, side
        grasp = getattr(m, f"grasp_{side}")
        assert grasp.max() - grasp.min() > 0.1, side
        # still smooth: no rotation jumps between frames (< 15 degrees at 30 fps; the fastest
        # turn is the pour's roll, about 400 deg/s at its peak)
        step = np.swapaxes(P[:-1, :3, :3], 1, 2) @ P[1:, :3, :3]
        step_angle = np.arccos(np.clip((np.trace(step, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
        assert np.degrees(step_angle).max() < 15.0, side
    chest = m.in_root("chest")[:, :3, :3]
    lean = np.degrees(np.arcsin(np.clip(-chest[:, 2, 0], -1.0, 1.0)))  # chest x tips down
    assert lean.max() - lean.min() > 5.0


def test_demonstrator_parameters_shape_the_motion():
    """Height, arm length, walking/reaching speed and tracking noise each change what is emitted."""

    def run(**kw):
        return simulate_task_motion("throw_trash", params=MotionParams(jitter=0.0, **kw), rng=0)

    for height in (1.55, 1.9):  # upright at the start: the head is 0.93 x height above the ground
        assert run(height=height).in_root("head")[0, 2, 3] == pytest.approx(0.93 * height)
    reach = {}
    for arm in (0.4, 0.8):  # reach targets are clipped to the arm (the lean extends it 1.6x)
        shoulder = np.array([0.0, -0.18, 0.81 * 1.75])
        wrist = run(arm_length=arm).in_root("wrist_right")[:, :3, 3]
        reach[arm] = np.linalg.norm(wrist - shoulder, axis=1).max()
        assert reach[arm] <= 0.95 * arm * 1.6 + 1e-9
    assert reach[0.4] < reach[0.8] - 0.1
    walk = {v: run(walk_speed=v).metadata["natural_duration_s"] for v in (0.5, 2.0)}
    hand = {v: run(reach_speed=v).metadata["natural_duration_s"] for v in (0.3, 1.2)}
    assert walk[0.5] > walk[2.0] + 3.0 and hand[0.3] > hand[1.2] + 2.0
    assert "turn" in simulate_task_motion("pour_water", rng=0).phase_names()
    # tracking noise: the recorded headset position scatters around the truth by its std
    m = run()
    clean = recorder_poses(m, DemonstratorParams(position_noise=0.0, rotation_noise=0.0), rng=1)
    noisy = recorder_poses(m, DemonstratorParams(position_noise=0.01, rotation_noise=0.0), rng=1)
    err = noisy["head"][:, :3, 3] - clean["head"][:, :3, 3]  # translation
    assert 0.008 < err.std() < 0.012


def test_duration_seed_and_slower_performer():
    human = simulate_task_motion("pick_place", params=MotionParams(jitter=0.0), rng=1)
    robot = simulate_task_motion("pick_place", params=MotionParams(jitter=0.0).slowed(1.75), rng=1)
    ratio = robot.metadata["natural_duration_s"] / human.metadata["natural_duration_s"]
    assert 1.5 <= ratio <= 2.0
    # same task, same path: the end pose agrees when the start pose agrees
    assert np.allclose(
        robot.base_pose[-1], robot.base_pose[0] + (human.base_pose[-1] - human.base_pose[0])
    )
    fixed = simulate_task_motion("carry_box", duration_s=4.0, fps=10.0, rng=2)
    assert len(fixed) == 41 and fixed.timestamps[-1] == pytest.approx(4.0)
    a = simulate_task_motion("throw_trash", rng=5)
    b = simulate_task_motion("throw_trash", rng=5)
    assert np.array_equal(a.wrist_right, b.wrist_right)
    with pytest.raises(ValueError, match="unknown task"):
        simulate_task_motion("juggle")
    assert PHASES[0] == "idle"


def test_hand_joints_follow_the_webxr_convention():
    closure = np.array([0.0, 0.5, 1.0])
    for side in ("left", "right"):
        J = webxr_hand_joints(closure, side)
        assert J.shape == (3, 25, 4, 4)
        # each finger bone runs along its joint's -Z toward the next joint
        for f in range(4):
            for b in range(4):
                j = 5 + 5 * f + b
                bone = J[:, j + 1, :3, 3] - J[:, j, :3, 3]
                minus_z = -J[:, j, :3, 2]
                cos = np.sum(bone * minus_z, -1) / np.linalg.norm(bone, axis=-1)
                assert np.allclose(cos, 1.0)
        # open hand: fingers point along -Z of the wrist; closed: tips curl toward the palm (-Y)
        tips = J[:, [9, 14, 19, 24]][..., :3, 3]  # (closure, finger, xyz)
        assert (tips[0, :, 2] < -0.12).all()
        assert (tips[2, :, 1] < tips[0, :, 1] - 0.02).all()
        assert (tips[2, :, 2] > tips[0, :, 2] + 0.08).all()  # a fist is much shorter
        # thumb on +X for the left hand, -X for the right (WebXR joint frames)
        sign = 1 if side == "left" else -1
        assert sign * J[0, 4, 0, 3] > 0.03


def test_generator_writes_the_recorder_schema(tmp_path):
    params = DemonstratorParams(dropout_rate=2.0)
    paths = generate_human_captures(
        tmp_path,
        num_episodes=2,
        task="pour_water",
        seed=0,
        image_size=(384, 108),
        fps=10.0,
        duration_s=2.0,
        params=params,
    )
    assert [p.name for p in paths] == ["episode0001.h5", "episode0002.h5"]
    with h5py.File(paths[0]) as f:
        meta = dict(f["meta"].attrs)
        assert meta["schema"] == "wholebody-async-jpeg-v1" and meta["capture_status"] == "stopped"
        assert (meta["frame_width"], meta["frame_height"]) == (384, 108)
        names = [n.decode() for n in f["body/joint_names"][()]]
        assert len(names) == 33 and names[0] == "hips" and names[11] == "left-hand-wrist-twist"
        assert f["head/matrix_f32"].shape == (21, 4, 4) and f["body/matrices_f32"].shape == (
            21,
            33,
            4,
            4,
        )
        assert f["body/left_hand_matrices_f32"].shape == (21, 25, 4, 4)
        assert np.array_equal(f["head/sample_wall_ns"][()], f["body/sample_wall_ns"][()])
        assert (np.diff(f["body/sample_wall_ns"][()]) > 0).all()
        lost = np.isnan(f["body/left_hand_matrices_f32"][()]).any(axis=(1, 2, 3))
        assert lost.any() and not lost.all()  # dropouts appear as NaN matrices
        jpeg = bytes(f["zed/frame_jpeg_bytes"][0])
        assert jpeg[:2] == b"\xff\xd8" and len(f["zed/frame_jpeg_bytes"]) == 21
        assert int(f["stats/zed_count"][()]) == 21
    gt = TaskMotion.load(tmp_path / "episode0002.gt.npz")
    assert gt.task == "pour_water" and len(gt) == 21
    mapping = yaml.safe_load((tmp_path / "tasks.yaml").read_text())
    assert mapping["episode0001.h5"]["demonstrator"] != mapping["episode0002.h5"]["demonstrator"]
    assert mapping["episode0001.h5"]["task"] == mapping["episode0002.h5"]["task"]
