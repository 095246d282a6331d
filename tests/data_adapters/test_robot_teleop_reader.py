"""Robot teleop logs: stream synchronization (known answers and generator ground truth), the
Episode it produces, and clear errors on bad input.

Stated tolerances against the generator's ground truth (a 2.5 s episode, i.e. motion ~6x faster
than a real robot's, so interpolation errors are pessimistic): 250 Hz robot-state streams within
1 mm / 0.1 deg / 2 mrad, 39 Hz XHand feedback within 0.05 rad, discrete signals exact on >= 97%
of frames (they may differ only within one 250 Hz sample of a change).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.data_adapters import robot_teleop as rt
from dexroam_train.data_adapters.synthetic import teleop_log as st
from dexroam_train.data_adapters.alignment import action_semantic as sem
from dexroam_train.data_adapters.episode import LEFT_VIEW, RIGHT_VIEW
from dexroam_train.data_adapters.reader import EpisodeReader, EpisodeReadError

W, H = 128, 48  # tiny side-by-side frames


def tiny_reader(**kw) -> rt.RobotTeleopReader:
    args = dict(sbs_width=W, sbs_height=H, view_width=None, view_height=None)
    args.update(kw)
    return rt.RobotTeleopReader(**args)


@pytest.fixture(scope="module")
def episode_dir(tmp_path_factory) -> Path:
    path, _ = st.write_teleop_episode(
        tmp_path_factory.mktemp("tele") / "ep", "pick_place", seed=3, sim=st.tiny_sim()
    )
    return path


@pytest.fixture()
def copy_ep(episode_dir, tmp_path) -> Path:
    dst = tmp_path / "ep"
    shutil.copytree(episode_dir, dst)
    return dst


# --------------------------------------------------------------------------- sync, known answers
def test_sync_linear_and_nearest_known_answers():
    rng = np.random.default_rng(0)
    t_src = np.sort(rng.uniform(0, 1, 50))
    t_src[0], t_src[-1] = 0.0, 1.0
    t_ref = np.linspace(0.0, 1.0, 31)
    values = np.stack([3 * t_src - 1, -2 * t_src], axis=-1)  # linear: interpolation is exact
    np.testing.assert_allclose(
        rt.sync_linear(t_src, values, t_ref), np.stack([3 * t_ref - 1, -2 * t_ref], -1), atol=1e-12
    )
    labels = np.arange(len(t_src))
    got = rt.sync_nearest(t_src, labels, t_ref)
    expected = np.argmin(np.abs(t_ref[:, None] - t_src[None, :]), axis=1)
    np.testing.assert_array_equal(got, expected)


def test_sync_rotations_slerp_known_answer():
    # constant-rate rotation about a fixed axis: SLERP between any samples is exact
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    t_src = np.array([0.0, 0.13, 0.3, 0.52, 0.8, 1.0])
    q = Rotation.from_rotvec(np.outer(2.0 * t_src, axis)).as_quat()
    q[::2] *= -1  # sign flips are the same rotation
    t_ref = np.linspace(0, 1, 17)
    R = rt.sync_rotations(t_src, q, t_ref)
    R_true = Rotation.from_rotvec(np.outer(2.0 * t_ref, axis)).as_matrix()
    assert geo.rotation_angle(np.swapaxes(R, -1, -2) @ R_true).max() < 1e-6  # arccos resolution


def test_sync_yaw_is_continuous_across_pi():
    t = np.linspace(0, 1, 40)
    yaw_true = np.pi - 0.3 + 0.6 * t  # crosses +pi
    t_ref = np.linspace(0, 1, 25)
    got = rt.sync_yaw(t, geo.wrap_angle(yaw_true), t_ref)
    np.testing.assert_allclose(got, np.pi - 0.3 + 0.6 * t_ref, atol=1e-12)


# --------------------------------------------------------------------------- generator truth
def test_streams_match_ground_truth(episode_dir):
    gt = st.load_ground_truth(episode_dir)
    s = tiny_reader().read_streams(episode_dir)
    np.testing.assert_allclose(s.t, gt["t"], atol=2e-6)
    assert abs(s.rates_hz["camera"] - 30) < 2 and abs(s.rates_hz["robot_state"] - 250) < 10
    assert abs(s.rates_hz["xhand"] - 39) < 3 and abs(s.rates_hz["manus"] - 39) < 3
    for name in rt.POSE_FIELDS:
        pos_err = np.linalg.norm(s.poses[name][:, :3, 3] - gt[name][:, :3, 3], axis=-1)
        rot_err = geo.rotation_angle(
            np.swapaxes(s.poses[name][:, :3, :3], -1, -2) @ gt[name][:, :3, :3]
        )
        assert pos_err.max() < 1e-3, name
        assert np.degrees(rot_err.max()) < 0.1, name
    assert np.abs(s.head - gt["head"]).max() < 2e-3
    assert np.abs(s.base_pose - gt["base_pose"]).max() < 2e-3
    assert np.abs(s.hand_left - gt["hand_left"]).max() < 0.05
    assert np.abs(s.hand_right - gt["hand_right"]).max() < 0.05
    assert np.mean(s.discrete["robot_state.control_mode"] == gt["phase"]) >= 0.97
    assert set(s.manus) >= {"left_index_flex", "right_thumb_flex"}


def test_base_yaw_unwrapped_across_pi(tmp_path):
    path, gt = st.write_teleop_episode(
        tmp_path / "yaw",
        "throw_trash",
        seed=5,
        sim=st.tiny_sim(duration_s=3.0),
        start_pose=(0.0, 0.0, -3.0),
    )
    logged = rt.read_table(path / rt.ROBOT_STATE, ["base_yaw"])[0].col("base_yaw")
    assert np.abs(np.diff(logged)).max() > np.pi  # the log wraps at +-pi ...
    ep = tiny_reader().read(path)[0]
    assert np.abs(np.diff(ep.base_pose[:, 2])).max() < 1.0  # ... the episode does not (fast turn)
    np.testing.assert_allclose(ep.base_pose, gt["base_pose"], atol=2e-3)


def test_episode_images_and_actions(episode_dir):
    reader = tiny_reader()
    assert isinstance(reader, EpisodeReader)
    [ep] = reader.read(episode_dir)
    T = len(ep)
    gt = st.load_ground_truth(episode_dir)
    assert ep.source == "robot" and ep.metadata["source"] == "robot"
    assert ep.metadata["demonstrator_id"] == "sim_operator"
    assert ep.task.startswith("pick up") and ep.metadata["original_length"] == T
    assert ep.timestamps[0] == 0.0 and ep.base_pose.shape == (T, 3)
    # left view = left half of the JPEG, right view = right half, RGB
    bgr = cv2.imread(str(episode_dir / "camera" / "000004.jpg"))
    np.testing.assert_array_equal(ep.images[LEFT_VIEW][4], bgr[:, : W // 2, ::-1])
    np.testing.assert_array_equal(ep.images[RIGHT_VIEW][4], bgr[:, W // 2 :, ::-1])
    assert len(ep.images[LEFT_VIEW]) == T
    # resize per view (e.g. 640x480 in production): here 32x24
    small = tiny_reader(view_width=32, view_height=24).read(episode_dir)[0]
    assert small.images[RIGHT_VIEW][0].shape == (24, 32, 3)
    # the shared action-semantic stage builds the actions from the synced trajectories
    state, action = sem.episode_to_arrays(ep)
    assert state.shape == (T, layout.STATE_DIM) and action.shape == (T, layout.ACTION_DIM)
    base_true = geo.planar_delta_xyyaw(gt["base_pose"][:-1], gt["base_pose"][1:])
    np.testing.assert_allclose(action[:-1, layout.action_slice("base")], base_true, atol=2e-3)


def test_discover(episode_dir, tmp_path):
    reader = tiny_reader()
    assert reader.discover([episode_dir]) == [episode_dir]
    assert reader.discover([episode_dir.parent]) == [episode_dir]
    assert reader.discover([episode_dir / "meta.json", episode_dir]) == [episode_dir]
    with pytest.raises(EpisodeReadError, match="not an episode directory"):
        reader.discover([episode_dir / rt.ROBOT_STATE])
    with pytest.raises(EpisodeReadError, match="does not exist"):
        reader.discover([tmp_path / "nope"])
    with pytest.raises(EpisodeReadError, match="no teleop episode"):
        reader.discover([tmp_path])


# --------------------------------------------------------------------------- bad input
def _edit_line(path: Path, line: int, fn) -> None:
    lines = path.read_text().splitlines()
    lines[line - 1] = fn(lines[line - 1])
    path.write_text("\n".join(lines) + "\n")


def test_non_monotonic_timestamps(copy_ep):
    f = copy_ep / rt.ROBOT_STATE
    lines = f.read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]  # file lines 11 and 12 swapped
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        EpisodeReadError, match=r"robot_state\.csv.*'timestamp'.*line 12: non-monotonic"
    ):
        tiny_reader().read(copy_ep)


def test_duplicate_camera_timestamp(copy_ep):
    f = copy_ep / rt.CAMERA_INDEX
    lines = f.read_text().splitlines()
    stamp = lines[5].split(",")[1]
    _edit_line(f, 7, lambda ln: ",".join([ln.split(",")[0], stamp, ln.split(",")[2]]))
    with pytest.raises(EpisodeReadError, match=r"timestamps\.csv.*line 7: duplicate"):
        tiny_reader().read(copy_ep)


def test_stream_not_covering_camera(copy_ep):
    f = copy_ep / rt.XHAND
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    with pytest.raises(EpisodeReadError, match=r"xhand\.csv.*covers .* camera frames span"):
        tiny_reader().read(copy_ep)
    [ep] = tiny_reader(trim_to_coverage=True).read(copy_ep)
    full = len(st.load_ground_truth(copy_ep)["t"])
    start, end = ep.metadata["alignment"]["trimmed_frames"]
    assert start == 0 and end > 0 and len(ep) == full - end


def test_stream_gap(copy_ep):
    f = copy_ep / rt.XHAND
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[:30] + lines[45:]) + "\n")
    with pytest.raises(EpisodeReadError, match=r"xhand\.csv.*lines 30-31: 0\.\d+ s gap"):
        tiny_reader().read(copy_ep)


def test_wrong_image_size(copy_ep, episode_dir):
    with pytest.raises(
        EpisodeReadError, match=r"000000\.jpg.*frame 0.*128x48, expected side-by-side 1280x480"
    ):
        rt.RobotTeleopReader().read(episode_dir)
    bad = np.zeros((H, W + 2, 3), np.uint8)
    cv2.imwrite(str(copy_ep / "camera" / "000009.jpg"), bad)
    with pytest.raises(EpisodeReadError, match=r"000009\.jpg.*frame 9.*130x48"):
        tiny_reader().read(copy_ep)


def test_missing_files(copy_ep):
    (copy_ep / "camera" / "000003.jpg").unlink()
    with pytest.raises(
        EpisodeReadError,
        match=r"timestamps\.csv.*frame 3.*line 5: image file '000003\.jpg' is missing",
    ):
        tiny_reader().read(copy_ep)
    (copy_ep / rt.XHAND).unlink()
    shutil.copy(st.__file__, copy_ep / "camera" / "000003.jpg")  # not a JPEG either
    with pytest.raises(EpisodeReadError, match=r"000003\.jpg.*unreadable JPEG"):
        tiny_reader().read(copy_ep)
    with pytest.raises(EpisodeReadError, match=r"xhand\.csv: missing file"):
        tiny_reader(check_image_sizes=False).read(copy_ep)
    (copy_ep / rt.META_FILE).unlink()
    with pytest.raises(EpisodeReadError, match=r"meta\.json: missing file"):
        tiny_reader().read(copy_ep)


def test_bad_values_name_line_and_column(copy_ep):
    f = copy_ep / rt.ROBOT_STATE
    header = f.read_text().splitlines()[0].split(",")
    k = header.index("head_pitch")
    _edit_line(
        f, 20, lambda ln: ",".join(c if i != k else "abc" for i, c in enumerate(ln.split(",")))
    )
    with pytest.raises(
        EpisodeReadError, match=r"robot_state\.csv.*'head_pitch'.*line 20: value 'abc'"
    ):
        tiny_reader().read(copy_ep)
    _edit_line(
        f, 20, lambda ln: ",".join(c if i != k else "0.1" for i, c in enumerate(ln.split(",")))
    )
    qs = [header.index(f"torso_q{a}") for a in "xyzw"]
    _edit_line(
        f, 33, lambda ln: ",".join(c if i not in qs else "0" for i, c in enumerate(ln.split(",")))
    )
    with pytest.raises(EpisodeReadError, match=r"robot_state\.csv.*line 33: zero-norm quaternion"):
        tiny_reader().read(copy_ep)
    f.write_text(f.read_text().replace("base_yaw", "base_heading", 1))
    with pytest.raises(EpisodeReadError, match=r"robot_state\.csv.*missing column.*base_yaw"):
        tiny_reader().read(copy_ep)


def test_xhand_logged_in_degrees_is_refused(copy_ep):
    f = copy_ep / rt.XHAND
    lines = f.read_text().splitlines()
    header = lines[0].split(",")
    cols = [i for i, c in enumerate(header) if c != "timestamp"]
    # every hand column in degrees (the public release's XHand unit) instead of radians
    lines[1:] = [
        ",".join(
            c if i not in cols else str(float(c) * 57.2958) for i, c in enumerate(ln.split(","))
        )
        for ln in lines[1:]
    ]
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        EpisodeReadError, match=r"hand_(left|right).*degrees where radians are expected"
    ):
        tiny_reader().read(copy_ep)


def test_simulated_robot_is_slower_than_the_human():
    from dexroam_train.data_adapters.synthetic.motion import simulate_task_motion
    from dexroam_train.data_adapters.synthetic.performer import MotionParams
    from dexroam_train.data_adapters.synthetic.robot import simulate_robot_motion

    for task in ("pick_place", "carry_box"):
        human = simulate_task_motion(task, fps=50.0, params=MotionParams(jitter=0.1), rng=7)
        robot = simulate_robot_motion(
            task, st.TeleopSimParams(dense_hz=50.0), np.random.default_rng(7)
        )
        ratio = robot.timestamps[-1] / human.timestamps[-1]
        assert 1.5 <= ratio <= 2.0, (task, ratio)
    # recorded streams are jittered, not perfectly periodic
    t = st._sample_times(np.random.default_rng(0), 0.0, 1.0, 250.0, 0.15)
    assert np.diff(t).std() > 0.05 / 250.0 and (np.diff(t) > 0).all() and t[-1] >= 1.0
