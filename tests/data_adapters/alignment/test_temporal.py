"""Temporal alignment: progress resampling keeps endpoints and path, SLERP, yaw across +-pi,
nearest images, N_r from a robot LeRobot dataset, a robot HDF5 folder or a speed factor, and
parity with the public resampling on the recorder fixtures."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexroam_train.core import geometry as geo
from dexroam_train.core.action_space import base_motion
from dexroam_train.data_adapters.alignment import action_semantic as sem
from dexroam_train.data_adapters.alignment.temporal import (
    TargetLength,
    TemporalConfig,
    progress_query,
    resample_by_progress,
    robot_task_lengths,
)
from dexroam_train.data_adapters.episode import LEFT_VIEW, RIGHT_VIEW, Episode


class IndexFrames:
    """Frame i is an image filled with i (to check nearest-neighbour pairing)."""

    def __init__(self, n: int, hw=(24, 32)):
        self.n, self.hw = n, hw

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        return np.full(self.hw + (3,), int(i) % 256, np.uint8)


def make_episode(
    n: int = 40, fps: float = 30.0, yaw0: float = 2.8, yaw_rate: float = 0.05, task: str = "pick"
) -> Episode:
    k = np.arange(n, dtype=float)
    # wrist: straight line in the root frame while rotating about z at a constant rate
    arm = geo.make_pose(geo.rot_z(0.03 * k), np.c_[0.3 + 0.01 * k, -0.2 + 0.005 * k, 1.0 + 0 * k])
    torso = geo.make_pose(
        Rotation.from_rotvec(np.c_[0 * k, 0.01 * k, 0 * k]).as_matrix(),
        np.c_[0 * k, 0 * k, 1.3 + 0.002 * k],
    )
    yaw = geo.wrap_angle(yaw0 + yaw_rate * k)  # recorded wrapped: jumps across +-pi
    base = np.c_[0.02 * k, -0.01 * k, yaw]
    hands = np.linspace(0.0, 1.0, n)[:, None] * np.ones(12)
    head = np.c_[np.linspace(-0.5, 0.5, n), np.linspace(0.2, -0.2, n)]
    return Episode(
        timestamps=k / fps,
        arm_left=arm,
        arm_right=arm.copy(),
        torso=torso,
        hand_left=hands,
        hand_right=1.0 - hands,
        head=head,
        images={LEFT_VIEW: IndexFrames(n), RIGHT_VIEW: IndexFrames(n)},
        task=task,
        source="human",
        base_pose=base,
        metadata={"alignment": {"stage": "aligned"}},
        name="test",
    )


def test_progress_grid_matches_the_paper():
    q = progress_query(11, 6)  # s_k = (k-1)/(N_r-1) on N_h = 11 frames
    assert np.allclose(q, [0, 2, 4, 6, 8, 10])


@pytest.mark.parametrize("n_r", [70, 25])  # the robot is slower (upsample) or faster (down)
def test_resampling_keeps_endpoints_and_the_path(n_r):
    ep = make_episode(40)
    out = resample_by_progress(ep, n_r, fps=30.0)
    assert len(out) == n_r
    out.validate()
    assert np.allclose(np.diff(out.timestamps), 1 / 30)
    for name in ("arm_left", "torso"):
        a, b = getattr(ep, name), getattr(out, name)
        assert np.allclose(b[0], a[0]) and np.allclose(b[-1], a[-1])
    # positions on the original straight line: residual of the line fit is zero
    p = out.arm_left[:, :3, 3]
    d = p - p[0]
    direction = ep.arm_left[-1, :3, 3] - ep.arm_left[0, :3, 3]
    direction /= np.linalg.norm(direction)
    assert np.allclose(d - np.outer(d @ direction, direction), 0.0, atol=1e-12)
    # evenly in progress: the wrist's arc length grows linearly
    s = np.linalg.norm(d, axis=1)
    assert np.allclose(np.diff(s), s[-1] / (n_r - 1))
    # rotations by SLERP: a constant-rate rotation stays constant-rate
    yaw = geo.yaw_of(out.arm_left[:, :3, :3])
    assert np.allclose(yaw, np.linspace(0, 0.03 * 39, n_r))
    # joints linear, endpoints kept
    assert np.allclose(out.hand_left[:, 0], np.linspace(0, 1, n_r))
    assert np.allclose(out.head[[0, -1]], ep.head[[0, -1]])
    md = out.metadata
    assert md["original_length"] == 40 and md["resample_factor"] == pytest.approx(n_r / 40)
    assert md["alignment"]["temporal"]["target_length"] == n_r
    assert md["alignment"]["stage"] == "aligned"


def test_base_yaw_across_pi_stays_continuous():
    ep = make_episode(60, yaw0=3.0, yaw_rate=0.02)  # wraps from +pi to -pi around frame 7
    assert np.abs(np.diff(ep.base_pose[:, 2])).max() > np.pi  # the recording jumps
    out = resample_by_progress(ep, 100)
    yaw = out.base_pose[:, 2]
    assert np.allclose(np.diff(yaw), 0.02 * 59 / 99)  # continuous, unwrapped, uniform
    assert np.allclose(yaw[0], 3.0) and np.allclose(
        geo.wrap_angle(yaw[-1]), geo.wrap_angle(3.0 + 0.02 * 59)
    )
    deltas = base_motion(out)[:-1]
    assert np.abs(deltas[:, 2]).max() < 0.02  # no spurious +-2pi turn in the base action
    # planar path is kept: the summed motion reaches the original end point
    end = geo.integrate_planar(deltas, out.base_pose[0])[-1]
    assert np.allclose(end[:2], ep.base_pose[-1, :2], atol=1e-9)


def test_images_use_nearest_frames_and_base_delta_is_integrated():
    ep = make_episode(10)
    out = resample_by_progress(ep, 19)  # s_k*(N_h-1) = k/2
    values = [int(out.images[LEFT_VIEW][k][0, 0, 0]) for k in range(19)]
    assert values == [int(np.rint(k / 2)) for k in range(19)]
    assert values[0] == 0 and values[-1] == 9

    steps = np.tile([0.01, 0.0, 0.05], (10, 1))
    recorded = make_episode(10)
    recorded.base_pose, recorded.base_delta = None, steps
    out = resample_by_progress(recorded, 19)
    assert out.base_delta is None and out.base_pose is not None
    total = geo.integrate_planar(base_motion(out)[:-1])[-1]
    assert np.allclose(total, geo.integrate_planar(steps[:-1])[-1], atol=1e-9)


def test_config_errors_and_disabled_switch():
    with pytest.raises(ValueError, match="target_length"):
        TargetLength(TemporalConfig())
    with pytest.raises(ValueError, match="unknown keys"):
        TemporalConfig.from_dict({"enable": False})
    TemporalConfig(enabled=False).check()  # the ablation needs nothing
    assert TargetLength(TemporalConfig(length_ratio=1.5))("t", 40) == 60
    with pytest.raises(ValueError, match="target_length must be >= 2"):
        resample_by_progress(make_episode(5), 1)


def write_robot_dataset(root, episodes: list[tuple[int, str]], fps: int = 30):
    """A tiny robot LeRobot v3.0 dataset (state only) with episodes of given (length, task)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {"observation.state": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]}}
    ds = LeRobotDataset.create(
        repo_id="test/robot", fps=fps, features=features, root=root, use_videos=False
    )
    for n, task in episodes:
        for _ in range(n):
            ds.add_frame({"observation.state": np.zeros(2, np.float32), "task": task})
        ds.save_episode()
    ds.finalize()
    return root


def test_target_length_is_the_mean_robot_length_of_the_task(tmp_path):
    root = write_robot_dataset(tmp_path / "robot", [(30, "pick"), (40, "pick"), (12, "wipe")])
    lengths, fps = robot_task_lengths(root)
    assert lengths == {"pick": 35.0, "wipe": 12.0} and fps == 30
    target = TargetLength(TemporalConfig(robot_dataset=str(root)))
    assert target("pick", 20) == 35 and target.fps == 30
    with pytest.raises(ValueError, match="no episodes of task 'pour'"):
        target("pour", 20)
    with pytest.raises(FileNotFoundError, match="not a LeRobot dataset root"):
        robot_task_lengths(tmp_path)


# --------------------------------------------------------------------------- public parity
EPISODES = ("episode0001", "episode0002", "episode0003")  # tests/fixtures/dexroam_capture


def write_robot_hdf5_dir(folder):
    """Robot DexRoam HDF5 episodes of 55, 60 and 62 frames, each found by another rule of the
    public length search: /time; joints_dict/joints_position_command (no /time); the summed
    timestamp_<n> datasets of images_dict/head_stereo/color."""
    import h5py

    folder.mkdir(parents=True, exist_ok=True)
    with h5py.File(folder / "robot_a.hdf5", "w") as f:
        f["time"] = np.arange(55) / 30.0
        f["joints_dict/joints_position_state"] = np.zeros((0, 2))  # empty: skipped
    with h5py.File(folder / "robot_b.hdf5", "w") as f:
        f["joints_dict/joints_position_command"] = np.zeros((60, 16))
    with h5py.File(folder / "robot_c.h5", "w") as f:
        f["images_dict/head_stereo/color/timestamp_0"] = np.zeros(30)
        f["images_dict/head_stereo/color/timestamp_1"] = np.zeros(32)
    return folder


def test_robot_dir_rule_and_speed_factor(tmp_path):
    from dexroam_train.data_adapters.alignment.temporal import robot_dir_length, robot_hdf5_length

    folder = write_robot_hdf5_dir(tmp_path / "robot")
    assert [robot_hdf5_length(p) for p in sorted(folder.iterdir())] == [55, 60, 62]
    assert robot_dir_length(folder) == (59, [55, 60, 62])  # floor(59 + 0.5)
    assert TargetLength(TemporalConfig(robot_dir=str(folder)))("any task", 40) == 59
    # the public speed rule: max(2, floor(N_h / s + 0.5))
    assert TargetLength(TemporalConfig(speed_factor=0.8))("t", 41) == 51  # 51.25
    assert TargetLength(TemporalConfig(speed_factor=2.0))("t", 41) == 21  # 20.5 rounds up
    with pytest.raises(ValueError, match="set only one of"):
        TemporalConfig(target_length=30, speed_factor=1.5).check()
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no .hdf5/.h5 robot episodes"):
        robot_dir_length(tmp_path / "empty")


@pytest.fixture(scope="module")
def public_runs(tmp_path_factory, capture):
    """Each fixture capture aligned by this project for the public runs `robotdir` (robot files of
    55/60/62 frames -> 59) and `target30`, with hands (reset per episode)."""
    from dexroam_train.data_adapters.human_capture import HumanCaptureReader

    robot = write_robot_hdf5_dir(tmp_path_factory.mktemp("robot"))
    out = {}
    for run, temporal in (
        ("robotdir", {"robot_dir": str(robot)}),
        ("target30", {"target_length": 30}),
    ):
        reader = HumanCaptureReader(default_task="t", temporal=temporal, image_size=(32, 24))
        out[run] = {name: reader.read(capture(name))[0] for name in EPISODES}
    return out


@pytest.mark.parametrize("run", ["robotdir", "target30"])
def test_resampling_equals_the_public_one(public_runs, run, public_alignment, pose7_error):
    """Body to 1e-6 on every fixture; hands (degrees) within 0.5 mean / 3 max on episode0001,
    the one file whose public run started its retargeters fresh."""
    for name in EPISODES:
        ep, ref = public_runs[run][name], public_alignment(name)
        assert len(ep) == len(ref[f"{run}__frame_times_s"])
        for comp in ("arm_left", "arm_right", "torso"):
            dp, dq = pose7_error(getattr(ep, comp), ref[f"{run}__{comp}_pose7"])
            assert dp < 1e-6 and dq < 1e-6, (name, comp, dp, dq)
        assert np.abs(ep.base_pose - ref[f"{run}__chassis_xyyaw"]).max() < 1e-6
        assert np.abs(ep.head - ref[f"{run}__head_cmd_yaw_pitch"]).max() < 1e-6
        temporal = ep.metadata["alignment"]["temporal"]
        assert temporal["original_length"] == len(ref["plain__frame_times_s"])
        assert temporal["target_length"] == len(ep)
    ep, ref = public_runs[run]["episode0001"], public_alignment("episode0001")
    for side in ("left", "right"):
        err = np.abs(np.rad2deg(getattr(ep, f"hand_{side}")) - ref[f"{run}__xhand_{side}_deg"])
        assert err.mean() <= 0.5 and err.max() <= 3.0, (side, err.mean(), err.max())


def test_relative_actions_are_built_on_the_resampled_sequence(public_runs):
    ep = public_runs["target30"]["episode0002"]
    state, action = sem.episode_to_arrays(ep)
    assert state.shape == (30, 53) and action.shape == (30, 56)
    rel = geo.pose9_to_matrix(action[:-1, 24:33])  # left arm, T_t^-1 T_{t+1} of resampled frames
    assert np.abs(rel - geo.consecutive_relative(ep.arm_left)).max() < 1e-5
    base = action[:-1, 53:56]
    assert np.abs(base - geo.planar_delta_xyyaw(ep.base_pose[:-1], ep.base_pose[1:])).max() < 1e-6
