"""The shared parametric task-motion model: a task script played back as ground truth.

`simulate_task_motion` is shared by the human recorder-capture generator (`synthetic.recorder`)
and the robot generators (`synthetic.robot`, `teleop_log`, `robot_hdf5`): the same task script
played by a fast human or a slower robot, so tests have ground truth for every alignment stage.

Conventions of the ground truth (`TaskMotion`): a z-up world, metres, radians. Every body pose is
a world 4x4 in the *robot link convention*: x forward, y left, z up (for a wrist: x along the
fingers, z out of the back of a palm-down hand). The root frame is the ground-projected pelvis
frame of the paper, so `in_root(name)` gives exactly what embodiment alignment must recover with
identity root offsets.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters.synthetic.keyframes import (
    SIDE_SIGN,
    SIDES,
    Keyframe,
    TaskScript,
    minimum_jerk,
)
from dexroam_train.data_adapters.synthetic.performer import MotionParams
from dexroam_train.data_adapters.synthetic.tasks import TASKS

PHASES = ("idle", "walk", "turn", "reach", "grasp", "carry", "release", "retract")
"""Phase labels of the task-motion model, `TaskMotion.phase` indexes this tuple."""

POSE_NAMES = ("pelvis", "chest", "head", "wrist_left", "wrist_right")

_ARM_SWING = 0.03  # m, forward/back arm swing of a free hand at full walking speed


@dataclass
class TaskMotion:
    """Ground truth of one simulated task execution (see module docstring for conventions)."""

    task: str
    fps: float
    timestamps: np.ndarray  # (T,) s
    base_pose: np.ndarray  # (T, 3) root planar pose (x, y, yaw unwrapped) in the world
    root: np.ndarray  # (T, 4, 4) root frame F_H in the world
    pelvis: np.ndarray  # (T, 4, 4) world
    chest: np.ndarray
    head: np.ndarray
    wrist_left: np.ndarray
    wrist_right: np.ndarray
    grasp_left: np.ndarray  # (T,) closure 0 (open) .. 1 (closed)
    grasp_right: np.ndarray
    head_yaw_pitch: np.ndarray  # (T, 2) head yaw/pitch relative to the root frame
    phase: np.ndarray  # (T,) int index into PHASES
    metadata: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(len(self.timestamps))

    def in_root(self, name: str) -> np.ndarray:
        """(T, 4, 4) pose of `name` (one of POSE_NAMES) in the root frame F_H."""
        return geo.relative(self.root, getattr(self, name))

    def phase_names(self) -> list[str]:
        return [PHASES[i] for i in self.phase]

    def save(self, path: Path) -> None:
        """Write as npz (ground truth beside a generated capture)."""
        arrays = {k: v for k, v in dataclasses.asdict(self).items() if isinstance(v, np.ndarray)}
        np.savez_compressed(
            path, task=self.task, fps=self.fps, metadata=json.dumps(self.metadata), **arrays
        )

    @classmethod
    def load(cls, path: Path) -> TaskMotion:
        with np.load(path, allow_pickle=False) as z:
            kw = {k: z[k] for k in z.files if k not in ("task", "fps", "metadata")}
            return cls(
                task=str(z["task"]),
                fps=float(z["fps"]),
                metadata=json.loads(str(z["metadata"])),
                **kw,
            )


def _interp_keys(keys: list[Keyframe], key_times: np.ndarray, t: np.ndarray):
    """Evaluate the keyframe sequence at times t with minimum-jerk segments."""
    seg = np.clip(np.searchsorted(key_times, t, side="right") - 1, 0, len(keys) - 2)
    t0, t1 = key_times[seg], key_times[seg + 1]
    s = minimum_jerk((t - t0) / np.maximum(t1 - t0, 1e-9))

    def scalar(get) -> np.ndarray:
        v = np.array([get(k) for k in keys], dtype=np.float64)
        a, b = v[seg], v[seg + 1]
        s_ = s.reshape(s.shape + (1,) * (a.ndim - 1))
        return a + s_ * (b - a)

    out = {
        "base": scalar(lambda k: k.base),
        "lean": scalar(lambda k: k.lean),
        "twist": scalar(lambda k: k.twist),
        "tilt": scalar(lambda k: k.tilt),
        "head": scalar(lambda k: k.head),
    }
    for side in SIDES:
        out[f"pos_{side}"] = scalar(lambda k, side=side: k.wrist_pos[side])
        out[f"grasp_{side}"] = scalar(lambda k, side=side: k.grasp[side])
        R = np.stack([k.wrist_rot[side] for k in keys])
        out[f"rot_{side}"] = geo.slerp_between(R[seg], R[seg + 1], s)
    return out, seg


def simulate_task_motion(
    task: str,
    duration_s: float | None = None,
    fps: float = 30.0,
    params: MotionParams | None = None,
    rng: np.random.Generator | int | None = None,
    start_pose: tuple[float, float, float] | None = None,
) -> TaskMotion:
    """Play the named task script and return its ground truth.

    duration_s: total duration; None takes the natural duration from the params' speeds (a human
    is faster; the robot generator passes a 1.5-2x longer duration or slowed params). start_pose:
    world planar (x, y, yaw) at the start (random when None).
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known tasks: {sorted(TASKS)}")
    params = params or MotionParams()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    script = _scripted(task, params, rng, start_pose)
    key_times, natural = _key_times(script, duration_s)
    total = float(key_times[-1])
    t = np.arange(int(round(total * fps)) + 1) / fps
    v, seg = _interp_keys(script.keys, key_times, np.minimum(t, total))
    base = v["base"]
    root = geo.planar_to_matrix(base)
    gait = _gait(base, t, params)
    poses = _body_poses(v, root, gait, script.pelvis_h, params.height, t)
    phase = np.array([PHASES.index(script.phases[i]) for i in seg], dtype=np.int64)
    return TaskMotion(
        task=task,
        fps=float(fps),
        timestamps=t,
        base_pose=base,
        root=root,
        grasp_left=np.clip(v["grasp_left"], 0.0, 1.0),
        grasp_right=np.clip(v["grasp_right"], 0.0, 1.0),
        head_yaw_pitch=v["head"].copy(),
        phase=phase,
        metadata={"natural_duration_s": natural, "params": dataclasses.asdict(params)},
        **poses,
    )


def _scripted(
    task: str,
    params: MotionParams,
    rng: np.random.Generator,
    start_pose: tuple[float, float, float] | None,
) -> TaskScript:
    """The task's keyframes from `start_pose` (random when None), after a first pause."""
    if start_pose is None:
        start_pose = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi))
    script = TaskScript(params, rng, np.asarray(start_pose, float))
    script.pause()
    TASKS[task](script)
    return script


def _key_times(script: TaskScript, duration_s: float | None) -> tuple[np.ndarray, float]:
    """Keyframe times (s), stretched to `duration_s` when given, and the natural duration."""
    durations = np.asarray(script.durations)
    natural = float(durations.sum())
    if duration_s is not None:
        durations = durations * (float(duration_s) / natural)
    return np.concatenate([[0.0], np.cumsum(durations)]), natural


def _gait(base: np.ndarray, t: np.ndarray, params: MotionParams) -> np.ndarray:
    """(T,) walking intensity 0..1: the base's planar speed relative to the walking speed."""
    n = len(t)
    speed = np.linalg.norm(np.gradient(base[:, :2], t, axis=0), axis=1) if n > 1 else np.zeros(n)
    return np.clip(speed / max(params.walk_speed, 1e-6), 0.0, 1.0)


def _body_poses(
    v: dict[str, np.ndarray],
    root: np.ndarray,
    gait: np.ndarray,
    pelvis_h: float,
    height: float,
    t: np.ndarray,
) -> dict[str, np.ndarray]:
    """World poses of pelvis, chest, head and wrists from the played-back keyframes `v`."""
    n = len(t)
    # Walking gait: pelvis bob, pitch and roll scale with planar speed. Pitch and roll leave the
    # ground projection of the pelvis forward axis unchanged, so the root frame stays exact.
    phase_angle = 2.0 * np.pi * 1.8 * t
    pelvis_local = geo.make_pose(
        geo.rot_y(0.03 * gait * np.sin(phase_angle)) @ geo.rot_x(0.03 * gait * np.cos(phase_angle)),
        np.stack([np.zeros(n), np.zeros(n), pelvis_h + 0.015 * gait * np.sin(2 * phase_angle)], -1),
    )
    # chest: yaw toward the working hand, forward lean (pitch) and a small sideways tilt (roll)
    R_lean = geo.rot_z(v["twist"]) @ geo.rot_y(v["lean"]) @ geo.rot_x(v["tilt"])
    pelvis_pos = np.array([0.0, 0.0, pelvis_h])
    chest_local = geo.make_pose(
        R_lean, pelvis_pos + np.einsum("tij,j->ti", R_lean, [-0.02, 0.0, 0.21 * height])
    )
    yaw, pitch = v["head"][:, 0], v["head"][:, 1]
    head_local = geo.make_pose(
        geo.rot_z(yaw) @ geo.rot_y(pitch),
        pelvis_pos + np.einsum("tij,j->ti", R_lean, [0.05, 0.0, 0.40 * height]),
    )
    poses = {
        "pelvis": root @ pelvis_local,
        "chest": root @ chest_local,
        "head": root @ head_local,
    }
    for side in SIDES:
        # walking arm swing (opposite sides in anti-phase), damped while the hand holds something
        free = 1.0 - np.clip(v[f"grasp_{side}"], 0.0, 1.0)
        swing = _ARM_SWING * gait * free * SIDE_SIGN[side] * np.sin(0.5 * phase_angle)
        pos = v[f"pos_{side}"] + swing[:, None] * np.array([1.0, 0.0, 0.0])
        poses[f"wrist_{side}"] = root @ geo.make_pose(v[f"rot_{side}"], pos)
    return poses
