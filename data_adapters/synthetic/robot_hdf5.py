"""Simulated DexRoam robot episodes in the public release's HDF5 schema (docs/dexroam_hdf5.md).

The simulated robot (`synthetic.robot`) performs a named task; its ground truth is sampled at
the release's frame rate into one file per episode: state poses and the recorded per-step
relative poses (T_t^-1 T_{t+1}, identity at the last frame), XHand joints in degrees, head
yaw/pitch as the last two joint-command columns, the base motion (dx, dy, dtheta) in the
current base frame (zero at the last frame), and BGR stereo views of the simulated head camera,
one gzip chunk per frame. The task instruction is the `task` file attribute, so the files
convert with `source=dexroam_hdf5` and match recorder captures of the same task by text.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters import dexroam_hdf5 as fmt
from dexroam_train.data_adapters.episode import LEFT_VIEW, RIGHT_VIEW
from dexroam_train.data_adapters.synthetic.robot import (
    RobotTruth,
    render_sbs,
    simulate_robot_motion,
)
from dexroam_train.data_adapters.synthetic.tasks import TASK_TEXT, TASKS


@dataclass
class RobotHDF5Params:
    """How the simulated robot moves and how its episodes are recorded."""

    slowdown: float = 1.75  # robot duration / human natural duration (paper: about 1.5-2x)
    duration_s: float | None = None  # force a total duration; None: the task's natural pace
    fps: float = 30.0  # frame rate of the recording
    dense_hz: float = 1000.0  # rate of the simulated ground truth
    view_width: int = 640  # each stereo view (W, H)
    view_height: int = 480
    clock_start: float = 1.718e9  # /time of the first frame
    operator: str = "sim_operator"  # the file's demonstrator_id


def frame_times(duration: float, fps: float) -> np.ndarray:
    """Frame times k / fps covering [0, duration]."""
    return np.arange(int(np.floor(duration * fps + 1e-9)) + 1) / float(fps)


def robot_hdf5_arrays(truth: RobotTruth, t: np.ndarray, clock_start: float) -> dict:
    """Every non-image array of the release schema, keyed by HDF5 path, at times `t`."""
    out: dict[str, np.ndarray] = {fmt.TIME_KEY: clock_start + t}
    for field_name, ds_name in fmt.POSE_NAMES.items():
        poses = truth.poses_at(field_name, t)
        relative = np.broadcast_to(np.eye(4), poses.shape).copy()
        relative[:-1] = geo.consecutive_relative(poses)
        out[f"{fmt.POSE_GROUP}/{ds_name}"] = geo.matrix_to_pose7(poses)
        out[f"{fmt.RELATIVE_GROUP}/{ds_name}"] = geo.matrix_to_pose7(relative)
    for side, key in (("left", fmt.HAND_KEYS["hand_left"]), ("right", fmt.HAND_KEYS["hand_right"])):
        out[key] = np.rad2deg(truth.linear_at(truth.hands[side], t))  # recorded in degrees
    out[fmt.JOINT_COMMAND_KEY] = truth.linear_at(truth.head, t)  # (T, 2): yaw, pitch last
    base = truth.linear_at(truth.base, t)
    motion = np.zeros((len(t), fmt.BASE_DIM))
    motion[:-1] = geo.planar_delta_xyyaw(base[:-1], base[1:])
    out[fmt.BASE_KEY] = motion
    return out


def write_robot_hdf5_episode(
    path: str | Path,
    task: str = "pick_place",
    seed: int = 0,
    params: RobotHDF5Params | None = None,
) -> Path:
    """Write one simulated robot episode of `task` to `path` (see module docstring)."""
    params = params or RobotHDF5Params()
    truth = RobotTruth(simulate_robot_motion(task, params, np.random.default_rng(seed)))
    t = frame_times(truth.duration, params.fps)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for key, value in robot_hdf5_arrays(truth, t, params.clock_start).items():
            f.create_dataset(key, data=value)
        _write_views(f, truth, t, params)
        f.attrs["task"] = TASK_TEXT.get(task, task)
        f.attrs["task_id"] = task
        f.attrs["demonstrator_id"] = params.operator
    return path


def _write_views(f: h5py.File, truth: RobotTruth, t: np.ndarray, params: RobotHDF5Params) -> None:
    """The two stereo views, stored BGR as the release does, one compressed chunk per frame so
    that memory stays flat and the reader's per-frame reads stay cheap."""
    w, h = params.view_width, params.view_height
    views = {
        view: f.create_dataset(
            fmt.IMAGE_KEYS[view],
            (len(t), h, w, 3),
            dtype=np.uint8,
            chunks=(1, h, w, 3),
            compression="gzip",
            compression_opts=1,
        )
        for view in (LEFT_VIEW, RIGHT_VIEW)
    }
    head, base = truth.linear_at(truth.head, t), truth.linear_at(truth.base, t)
    for k in range(len(t)):
        sbs = render_sbs(head[k], base[k], 2 * w, h)  # BGR side by side
        views[LEFT_VIEW][k] = sbs[:, :w]
        views[RIGHT_VIEW][k] = sbs[:, w:]


def generate_robot_hdf5(
    out_dir: str | Path,
    num_episodes: int = 4,
    task: str = "pick_place",
    seed: int = 0,
    params: RobotHDF5Params | None = None,
    on_written: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Write `num_episodes` simulated robot episodes of `task` as out_dir/<task>_NNN.hdf5 (seed
    `seed + k` for episode k); `on_written(path)` is called after each (progress)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known tasks: {sorted(TASKS)}")
    paths = []
    for k in range(num_episodes):
        path = write_robot_hdf5_episode(
            Path(out_dir) / f"{task}_{k:03d}.hdf5", task, seed=seed + k, params=params
        )
        paths.append(path)
        if on_written is not None:
            on_written(path)
    return paths
