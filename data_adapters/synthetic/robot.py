"""The simulated robot: a task played by a teleoperated robot (the human task script slowed
1.5-2x), its continuous-time ground truth in the robot's frames (`RobotTruth`), its XHand joints
from grasp closure, and what its head camera sees (`render_sbs`). The robot log generators
(`teleop_log`, `robot_hdf5`) sample it."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.data_adapters import robot_teleop as rt
from dexroam_train.data_adapters.synthetic.motion import TaskMotion, simulate_task_motion
from dexroam_train.data_adapters.synthetic.performer import MotionParams

# Grasp closure 0..1 -> XHand joints (SDK order, rad): an open hand and a power grasp.
OPEN_HAND = np.array([0.15, 0.0, 0.1, 0.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
POWER_GRASP = np.array([1.1, 0.5, 0.9, 0.05, 1.3, 1.1, 1.35, 1.1, 1.35, 1.1, 1.35, 1.1])


class RobotPace(Protocol):
    """How fast the simulated robot performs and how densely its ground truth is sampled."""

    slowdown: float  # robot duration / human natural duration (paper: about 1.5-2x)
    duration_s: float | None  # force a total duration (tests: short episodes)
    dense_hz: float  # rate of the simulated ground truth


def grasp_to_xhand(closure: np.ndarray) -> np.ndarray:
    """(T,) closure in [0, 1] -> (T, 12) XHand joints (SDK order), inside the limits."""
    c = np.clip(np.asarray(closure, dtype=np.float64), 0.0, 1.0)[:, None]
    q = OPEN_HAND + c * (POWER_GRASP - OPEN_HAND)
    return np.clip(q, layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1])


def simulate_robot_motion(
    task: str,
    sim: RobotPace,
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
