"""Synthetic raw robot teleop logs (docs/robot_teleop_format.md) with ground truth.

A simulated robot (`synthetic.robot`) performs the same parametric tasks as the human capture
generator, 1.5-2x more slowly (teleoperated robots are slower than people), and the simulated
recorder writes what the Astribot-XHand system records: asynchronous jittered streams at their
native rates (head stereo JPEG ~30 Hz, robot state ~250 Hz, XHand and MANUS ~39 Hz), one clock,
absolute (unix-like) timestamps, base yaw wrapped to [-pi, pi).

Ground truth: the motion is simulated densely (`dense_hz`) and every stream samples it by
interpolation; `ground_truth.npz` in each episode directory holds the true trajectories at the
camera timestamps (what stream synchronization must recover). The reader ignores that file.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters import robot_teleop as rt
from dexroam_train.data_adapters.synthetic.motion import TaskMotion
from dexroam_train.data_adapters.synthetic.performer import MotionParams
from dexroam_train.data_adapters.synthetic.robot import (
    RobotTruth,
    render_sbs,
    simulate_robot_motion,
)

# one instruction per task for every generator: "the same task" matches by text
from dexroam_train.data_adapters.synthetic.tasks import TASK_TEXT, TASKS


@dataclass
class TeleopSimParams:
    """How the simulated robot moves and how the recorder samples it."""

    slowdown: float = 1.75  # robot duration / human natural duration (paper: about 1.5-2x)
    duration_s: float | None = None  # force a total duration (tests: short episodes)
    camera_hz: float = 30.0
    state_hz: float = 250.0
    hand_hz: float = 39.0
    manus_hz: float = 39.0
    timing_jitter: float = 0.15  # std of each sample interval, relative to its period
    stream_margin_s: float = 0.08  # non-camera streams start this much before / end after
    dense_hz: float = 1000.0  # rate of the simulated ground truth
    clock_start: float = 1.718e9  # absolute time of the first camera frame
    sbs_width: int = 1280
    sbs_height: int = 480
    jpeg_quality: int = 90
    with_manus: bool = True
    operator: str = "sim_operator"


def _sample_times(
    rng: np.random.Generator, start: float, end: float, hz: float, jitter: float
) -> np.ndarray:
    """Jittered sample times covering [start, end]: strictly increasing, period 1/hz."""
    period = 1.0 / hz
    n = int(np.ceil((end - start) / period)) + 1
    steps = period * (1.0 + np.clip(rng.normal(0.0, jitter, n - 1), -0.45, 0.45))
    t = start + np.concatenate([[0.0], np.cumsum(steps)])
    while t[-1] < end:  # jitter may leave the end uncovered: extend
        t = np.append(t, t[-1] + period)
    return t


def _write_jpeg(path: Path, bgr: np.ndarray, quality: int) -> None:
    import cv2

    ok, buf = cv2.imencode(".jpg", bgr, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for {path}")
    path.write_bytes(buf.tobytes())


def _write_csv(path: Path, columns: list[str], values: np.ndarray, fmt: list[str]) -> None:
    lines = [",".join(columns)]
    for row in values:
        lines.append(",".join(f % v for f, v in zip(fmt, row)))
    path.write_text("\n".join(lines) + "\n")


# --------------------------------------------------------------------------- one episode
def write_teleop_episode(
    out_dir: Path,
    task: str = "pick_place",
    seed: int = 0,
    sim: TeleopSimParams | None = None,
    params: MotionParams | None = None,
    start_pose: tuple[float, float, float] | None = None,
) -> tuple[Path, dict[str, np.ndarray]]:
    """Write one raw teleop episode directory and return (path, ground truth at camera times).

    start_pose: world planar (x, y, yaw) of the base at the start (random when None).
    Ground truth keys: t (absolute camera times), arm_left/arm_right/torso (T, 4, 4), head (T, 2),
    base_pose (T, 3, yaw unwrapped), hand_left/hand_right (T, 12), phase (T,)."""
    sim = sim or TeleopSimParams()
    rng = np.random.default_rng(seed)
    motion = simulate_robot_motion(task, sim, rng, params, start_pose)
    truth = RobotTruth(motion)
    out_dir = Path(out_dir)
    (out_dir / rt.CAMERA_DIR).mkdir(parents=True, exist_ok=True)
    # the streams draw from `rng` in this order: camera, robot state, XHand, MANUS
    t_cam, gt = _write_camera(out_dir, truth, sim, rng)
    _write_robot_state(out_dir, truth, sim, rng)
    _write_xhand(out_dir, truth, sim, rng)
    if sim.with_manus:
        _write_manus(out_dir, truth, motion, sim, rng)
    _write_meta(out_dir, task, seed, sim, motion, truth.duration)
    gt_abs = dict(gt, t=sim.clock_start + t_cam)
    np.savez_compressed(out_dir / "ground_truth.npz", **gt_abs)
    return out_dir, gt_abs


def _stream_times(
    truth: RobotTruth, sim: TeleopSimParams, rng: np.random.Generator, hz: float
) -> np.ndarray:
    """Sample times of a non-camera stream: it starts before and ends after the camera."""
    m = sim.stream_margin_s
    return _sample_times(rng, -m, truth.duration + m, hz, sim.timing_jitter)


def _write_camera(
    out_dir: Path, truth: RobotTruth, sim: TeleopSimParams, rng: np.random.Generator
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Camera: the reference clock; ~30 Hz with jitter inside [0, D]. Returns the camera times
    (relative) and the ground truth at them."""
    D = truth.duration
    t_cam = _sample_times(rng, 0.0, D, sim.camera_hz, sim.timing_jitter)
    t_cam = t_cam[t_cam <= D]
    gt = truth.at(t_cam)
    names = []
    for k in range(len(t_cam)):
        name = f"{k:06d}.jpg"
        img = render_sbs(gt["head"][k], gt["base_pose"][k], sim.sbs_width, sim.sbs_height)
        _write_jpeg(out_dir / rt.CAMERA_DIR / name, img, sim.jpeg_quality)
        names.append(name)
    t0 = sim.clock_start
    lines = ["frame,timestamp,file"] + [
        f"{k},{t0 + t:.6f},{n}" for k, (t, n) in enumerate(zip(t_cam, names))
    ]
    (out_dir / rt.CAMERA_INDEX).write_text("\n".join(lines) + "\n")
    return t_cam, gt


def _write_robot_state(
    out_dir: Path, truth: RobotTruth, sim: TeleopSimParams, rng: np.random.Generator
) -> None:
    """Robot state ~250 Hz: EE poses (xyz + xyzw), head joints, odometry (yaw wrapped)."""
    t_s = _stream_times(truth, sim, rng, sim.state_hz)
    cols, vals = [rt.TIME], [sim.clock_start + t_s]
    for name in rt.POSE_FIELDS:
        p7 = geo.matrix_to_pose7(truth.poses_at(name, t_s))
        flip = rng.random(len(p7)) < 0.3  # q and -q are the same rotation: the reader must cope
        p7[flip, 3:] *= -1.0
        cols += rt.pose_columns(name)
        vals += list(p7.T)
    head = truth.linear_at(truth.head, t_s)
    base = truth.linear_at(truth.base, t_s)
    cols += list(rt.HEAD_COLUMNS) + list(rt.BASE_COLUMNS) + ["control_mode"]
    vals += [
        head[:, 0],
        head[:, 1],
        base[:, 0],
        base[:, 1],
        geo.wrap_angle(base[:, 2]),
        truth.phase_at(t_s).astype(np.float64),
    ]
    fmt = ["%.6f"] + ["%.7f"] * (len(cols) - 2) + ["%d"]
    _write_csv(out_dir / rt.ROBOT_STATE, cols, np.stack(vals, axis=-1), fmt)


def _write_xhand(
    out_dir: Path, truth: RobotTruth, sim: TeleopSimParams, rng: np.random.Generator
) -> None:
    """XHand joint feedback ~39 Hz."""
    t_h = _stream_times(truth, sim, rng, sim.hand_hz)
    hand_vals = (
        [sim.clock_start + t_h]
        + list(truth.linear_at(truth.hands["left"], t_h).T)
        + list(truth.linear_at(truth.hands["right"], t_h).T)
    )
    _write_csv(
        out_dir / rt.XHAND, rt.XHAND_COLUMNS, np.stack(hand_vals, axis=-1), ["%.6f"] + ["%.7f"] * 24
    )


def _write_manus(
    out_dir: Path,
    truth: RobotTruth,
    motion: TaskMotion,
    sim: TeleopSimParams,
    rng: np.random.Generator,
) -> None:
    """MANUS glove ~39 Hz (its own clock phase): per-finger flexion proxies of the closure."""
    t_m = _stream_times(truth, sim, rng, sim.manus_hz)
    mcols, mvals = [rt.TIME], [sim.clock_start + t_m]
    for side in ("left", "right"):
        closure = np.interp(
            np.clip(t_m, 0, truth.duration), truth.t, getattr(motion, f"grasp_{side}")
        )
        for finger in ("thumb", "index", "middle", "ring", "pinky"):
            mcols.append(f"{side}_{finger}_flex")
            mvals.append(1.4 * closure)
    _write_csv(
        out_dir / rt.MANUS,
        mcols,
        np.stack(mvals, axis=-1),
        ["%.6f"] + ["%.6f"] * (len(mcols) - 1),
    )


def _write_meta(
    out_dir: Path, task: str, seed: int, sim: TeleopSimParams, motion: TaskMotion, duration: float
) -> None:
    meta = {
        "format": rt.FORMAT_NAME,
        "version": rt.FORMAT_VERSION,
        "task": TASK_TEXT.get(task, task),
        "task_id": task,
        "operator": sim.operator,
        "robot": "astribot_s1_xhand",
        "synthetic": {
            "seed": seed,
            "slowdown": sim.slowdown,
            "duration_s": duration,
            "natural_duration_s": motion.metadata.get("natural_duration_s"),
        },
    }
    (out_dir / rt.META_FILE).write_text(json.dumps(meta, indent=2))


def load_ground_truth(episode_dir: Path) -> dict[str, np.ndarray]:
    with np.load(Path(episode_dir) / "ground_truth.npz") as z:
        return {k: z[k] for k in z.files}


def generate_teleop_dataset(
    out_dir: Path,
    tasks: tuple[str, ...] = ("pick_place",),
    episodes_per_task: int = 2,
    seed: int = 0,
    sim: TeleopSimParams | None = None,
    on_written: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Write `episodes_per_task` raw teleop episodes per task under out_dir/<task>_<k>/;
    `on_written(path)` is called after each episode (progress)."""
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise ValueError(f"unknown task(s) {unknown}; known: {sorted(TASKS)}")
    paths = []
    for i, task in enumerate(tasks):
        for k in range(episodes_per_task):
            path, _ = write_teleop_episode(
                Path(out_dir) / f"{task}_{k:03d}", task, seed=seed + 1000 * i + k, sim=sim
            )
            paths.append(path)
            if on_written is not None:
                on_written(path)
    return paths


def tiny_sim(**overrides) -> TeleopSimParams:
    """Small, fast settings for tests: a 2.5 s episode, 128x48 side-by-side JPEGs."""
    base = dict(duration_s=2.5, sbs_width=128, sbs_height=48, dense_hz=500.0, jpeg_quality=85)
    base.update(overrides)
    return dataclasses.replace(TeleopSimParams(), **base)
