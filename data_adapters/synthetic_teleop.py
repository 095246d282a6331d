"""Synthetic raw robot teleop logs (docs/robot_teleop_format.md) with ground truth.

A simulated robot performs the same parametric tasks as the human capture generator
(`synthetic.simulate_task_motion`), 1.5-2x more slowly (teleoperated robots are slower than
people), and the simulated recorder writes what the Astribot-XHand system records: asynchronous
jittered streams at their native rates (head stereo JPEG ~30 Hz, robot state ~250 Hz, XHand and
MANUS ~39 Hz), one clock, absolute (unix-like) timestamps, base yaw wrapped to [-pi, pi).

Ground truth: the motion is simulated densely (`dense_hz`) and every stream samples it by
interpolation; `ground_truth.npz` in each episode directory holds the true trajectories at the
camera timestamps (what stream synchronization must recover). The reader ignores that file.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.data_adapters import robot_teleop as rt
from dexroam_train.data_adapters.synthetic import (
    TASK_TEXT,  # one instruction per task for both generators: "the same task" matches by text
    TASKS,
    MotionParams,
    TaskMotion,
    simulate_task_motion,
)

# Grasp closure 0..1 -> XHand joints (SDK order, rad): an open hand and a power grasp.
OPEN_HAND = np.array([0.15, 0.0, 0.1, 0.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
POWER_GRASP = np.array([1.1, 0.5, 0.9, 0.05, 1.3, 1.1, 1.35, 1.1, 1.35, 1.1, 1.35, 1.1])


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


def grasp_to_xhand(closure: np.ndarray) -> np.ndarray:
    """(T,) closure in [0, 1] -> (T, 12) XHand joints (SDK order), inside the limits."""
    c = np.clip(np.asarray(closure, dtype=np.float64), 0.0, 1.0)[:, None]
    q = OPEN_HAND + c * (POWER_GRASP - OPEN_HAND)
    return np.clip(q, layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1])


# --------------------------------------------------------------------------- ground truth
class RobotTruth:
    """Continuous-time robot trajectories from a dense TaskMotion: evaluate at any times."""

    def __init__(self, motion: TaskMotion):
        self.motion = motion
        self.t = motion.timestamps
        self.poses = {  # EE poses in the robot base (= root) frame
            "arm_left": motion.in_root("wrist_left"),
            "arm_right": motion.in_root("wrist_right"),
            "torso": motion.in_root("chest"),
        }
        self.base = motion.base_pose.copy()
        self.base[:, 2] = geo.unwrap_yaw(self.base[:, 2])
        self.head = np.clip(
            motion.head_yaw_pitch, layout.HEAD_LIMITS[:, 0], layout.HEAD_LIMITS[:, 1]
        )
        self.hands = {
            "left": grasp_to_xhand(motion.grasp_left),
            "right": grasp_to_xhand(motion.grasp_right),
        }

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def poses_at(self, name: str, t: np.ndarray) -> np.ndarray:
        return geo.interpolate_poses(self.t, self.poses[name], np.clip(t, 0.0, self.duration))

    def linear_at(self, values: np.ndarray, t: np.ndarray) -> np.ndarray:
        return rt.sync_linear(self.t, values, np.clip(t, 0.0, self.duration))

    def phase_at(self, t: np.ndarray) -> np.ndarray:
        return rt.sync_nearest(self.t, self.motion.phase, np.clip(t, 0.0, self.duration))

    def at(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Everything the reader must recover, at times t (relative to the motion start)."""
        out = {name: self.poses_at(name, t) for name in self.poses}
        out["head"] = self.linear_at(self.head, t)
        out["base_pose"] = self.linear_at(self.base, t)
        out["hand_left"] = self.linear_at(self.hands["left"], t)
        out["hand_right"] = self.linear_at(self.hands["right"], t)
        out["phase"] = self.phase_at(t)
        return out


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


# --------------------------------------------------------------------------- images
def render_sbs(truth_head: np.ndarray, base: np.ndarray, width: int, height: int) -> np.ndarray:
    """A simple moving scene, side-by-side (H, W, 3) BGR: the background hue follows the base
    heading, a block follows the head, the right view is shifted (stereo disparity)."""
    half = width // 2
    yy, xx = np.mgrid[0:height, 0:half]
    hue = (np.sin(base[2]) + 1.0) * 0.5
    view = np.empty((height, half, 3), dtype=np.uint8)
    view[..., 0] = (80 + 100 * hue + 40 * xx / max(half, 1)).astype(np.uint8)
    view[..., 1] = (60 + 120 * yy / max(height, 1)).astype(np.uint8)
    view[..., 2] = (200 - 100 * hue).astype(np.uint8)
    cx = int(half * (0.5 - 0.3 * truth_head[0] / layout.HEAD_YAW_LIMIT))
    cy = int(height * (0.5 + 0.3 * truth_head[1] / layout.HEAD_PITCH_LIMIT))
    size = max(2, height // 6)
    views = []
    for shift in (0, -max(1, half // 40)):
        v = view.copy()
        x0 = int(np.clip(cx + shift - size, 0, half - 1))
        y0 = int(np.clip(cy - size, 0, height - 1))
        v[y0 : y0 + 2 * size, x0 : x0 + 2 * size] = (255, 255, 255)
        views.append(v)
    return np.concatenate(views, axis=1)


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
def simulate_robot_motion(
    task: str,
    sim: TeleopSimParams,
    rng: np.random.Generator,
    params: MotionParams | None = None,
    start_pose: tuple[float, float, float] | None = None,
) -> TaskMotion:
    """The task played by a robot: the human script slowed by `sim.slowdown`, densely sampled."""
    robot = (params or MotionParams(jitter=0.1)).slowed(sim.slowdown)
    return simulate_task_motion(
        task,
        duration_s=sim.duration_s,
        fps=sim.dense_hz,
        params=robot,
        rng=rng,
        start_pose=start_pose,
    )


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
    D, j, m = truth.duration, sim.timing_jitter, sim.stream_margin_s

    # Camera: the reference clock; ~30 Hz with jitter inside [0, D].
    t_cam = _sample_times(rng, 0.0, D, sim.camera_hz, j)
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

    # Robot state ~250 Hz: EE poses (xyz + xyzw), head joints, odometry (yaw wrapped).
    t_s = _sample_times(rng, -m, D + m, sim.state_hz, j)
    cols, vals = [rt.TIME], [t0 + t_s]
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

    # XHand joint feedback ~39 Hz.
    t_h = _sample_times(rng, -m, D + m, sim.hand_hz, j)
    hand_vals = (
        [t0 + t_h]
        + list(truth.linear_at(truth.hands["left"], t_h).T)
        + list(truth.linear_at(truth.hands["right"], t_h).T)
    )
    _write_csv(
        out_dir / rt.XHAND, rt.XHAND_COLUMNS, np.stack(hand_vals, axis=-1), ["%.6f"] + ["%.7f"] * 24
    )

    # MANUS glove ~39 Hz (its own clock phase): per-finger flexion proxies of the closure.
    if sim.with_manus:
        t_m = _sample_times(rng, -m, D + m, sim.manus_hz, j)
        mcols, mvals = [rt.TIME], [t0 + t_m]
        for side in ("left", "right"):
            closure = np.interp(np.clip(t_m, 0, D), truth.t, getattr(motion, f"grasp_{side}"))
            for finger in ("thumb", "index", "middle", "ring", "pinky"):
                mcols.append(f"{side}_{finger}_flex")
                mvals.append(1.4 * closure)
        _write_csv(
            out_dir / rt.MANUS,
            mcols,
            np.stack(mvals, axis=-1),
            ["%.6f"] + ["%.6f"] * (len(mcols) - 1),
        )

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
            "duration_s": D,
            "natural_duration_s": motion.metadata.get("natural_duration_s"),
        },
    }
    (out_dir / rt.META_FILE).write_text(json.dumps(meta, indent=2))
    gt_abs = dict(gt, t=t0 + t_cam)
    np.savez_compressed(out_dir / "ground_truth.npz", **gt_abs)
    return out_dir, gt_abs


def load_ground_truth(episode_dir: Path) -> dict[str, np.ndarray]:
    with np.load(Path(episode_dir) / "ground_truth.npz") as z:
        return {k: z[k] for k in z.files}


def generate_teleop_dataset(
    out_dir: Path,
    tasks: tuple[str, ...] = ("pick_place",),
    episodes_per_task: int = 2,
    seed: int = 0,
    sim: TeleopSimParams | None = None,
) -> list[Path]:
    """Write `episodes_per_task` raw teleop episodes per task under out_dir/<task>_<k>/."""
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
    return paths


def tiny_sim(**overrides) -> TeleopSimParams:
    """Small, fast settings for tests: a 2.5 s episode, 128x48 side-by-side JPEGs."""
    base = dict(duration_s=2.5, sbs_width=128, sbs_height=48, dense_hz=500.0, jpeg_quality=85)
    base.update(overrides)
    return dataclasses.replace(TeleopSimParams(), **base)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="Write synthetic raw robot teleop episodes.")
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--tasks", nargs="+", default=["pick_place"])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tiny", action="store_true", help="short episodes, 128x48 JPEGs")
    a = ap.parse_args()
    written = generate_teleop_dataset(
        a.out_dir, tuple(a.tasks), a.episodes, a.seed, tiny_sim() if a.tiny else None
    )
    print(f"wrote {len(written)} teleop episode(s) under {a.out_dir}")
