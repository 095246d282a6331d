"""Synthetic demonstrations: a shared parametric task-motion model and raw capture generators.

The task-motion model (`simulate_task_motion`) is shared by the human-capture generator (here) and
the robot-teleop generator (`robot_teleop`/`synthetic_teleop`): the same task script played by a
fast human or a slower robot, so tests have ground truth for every alignment stage.

Conventions of the ground truth (`TaskMotion`): a z-up world, metres, radians. Every body pose is
a world 4x4 in the *robot link convention*: x forward, y left, z up (for a wrist: x along the
fingers, z out of the back of a palm-down hand). The root frame is the ground-projected pelvis
frame of the paper, so `in_root(name)` gives exactly what embodiment alignment must recover with
identity root offsets. The human generator (`write_recorder_capture`) writes what the DexRoam
recorder stores (z-up world, each joint in its stored axes, side-by-side JPEGs with the
recorder's colour quirk), inverting the default embodiment constants, so that alignment recovers
`in_root(...)` for torso and arms, the head yaw/pitch, and the base pose relative to the first
frame (the chassis).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexroam_train.core import geometry as geo

PHASES = ("idle", "walk", "turn", "reach", "grasp", "carry", "release", "retract")
"""Phase labels of the task-motion model, `TaskMotion.phase` indexes this tuple."""

POSE_NAMES = ("pelvis", "chest", "head", "wrist_left", "wrist_right")


# --------------------------------------------------------------------------- parameters
@dataclass
class MotionParams:
    """Who performs the task: body size and speeds (human defaults)."""

    height: float = 1.75  # m; body landmarks scale with it
    arm_length: float = 0.62  # m, shoulder to wrist; reach targets are clipped to it
    walk_speed: float = 1.0  # m/s
    turn_speed: float = 1.4  # rad/s
    reach_speed: float = 0.6  # m/s of the wrist
    grasp_time: float = 0.5  # s to close or open a hand
    pause_time: float = 0.25  # s of stillness between phases
    jitter: float = 0.1  # relative randomization of distances, angles and targets per episode

    def slowed(self, factor: float) -> MotionParams:
        """The same performer `factor` times slower (e.g. a teleoperated robot, 1.5-2x)."""
        return dataclasses.replace(
            self,
            walk_speed=self.walk_speed / factor,
            turn_speed=self.turn_speed / factor,
            reach_speed=self.reach_speed / factor,
            grasp_time=self.grasp_time * factor,
            pause_time=self.pause_time * factor,
        )


@dataclass
class DemonstratorParams(MotionParams):
    """A simulated human demonstrator: body, speeds, tracking noise and tracking dropouts."""

    position_noise: float = 0.002  # m, std of tracking noise on every recorded joint
    rotation_noise: float = 0.01  # rad, std of tracking noise
    dropout_rate: float = 0.0  # expected tracking-loss gaps per second, per stream
    dropout_max_frames: int = 4  # gap lengths are uniform in 1..dropout_max_frames
    hand_scale: float = 1.0  # size of the hand skeleton


# --------------------------------------------------------------------------- ground truth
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


# --------------------------------------------------------------------------- keyframe script
def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress 10t^3 - 15t^4 + 6t^5 on [0, 1] (zero velocity and acceleration at
    both ends, so consecutive segments join smoothly)."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


@dataclass
class _Key:
    base: np.ndarray  # (3,) x, y, yaw (continuous)
    wrist_pos: dict[str, np.ndarray]  # side -> (3,) in root
    wrist_rot: dict[str, np.ndarray]  # side -> (3, 3) in root
    grasp: dict[str, float]
    lean: float  # chest pitch forward (rad)
    head: np.ndarray  # (2,) yaw, pitch relative to root
    twist: float = 0.0  # chest yaw toward the working hand (rad)
    tilt: float = 0.0  # chest roll toward the working hand (rad, + tilts the top toward -y)

    def copy(self) -> _Key:
        return _Key(
            self.base.copy(),
            {k: v.copy() for k, v in self.wrist_pos.items()},
            {k: v.copy() for k, v in self.wrist_rot.items()},
            dict(self.grasp),
            self.lean,
            self.head.copy(),
            self.twist,
            self.tilt,
        )


SIDES = ("left", "right")
_SIDE_SIGN = {"left": 1.0, "right": -1.0}  # +y is left in a z-up, x-forward frame

# Wrist attitude offsets (roll about the finger axis = pronation/supination, pitch = wrist
# flexion) per phase, applied to a free hand's rest orientation: a reaching hand turns its thumb
# up and flexes toward the object; people never move a hand by pure translation.
_FREE_ATTITUDE = {"reach": (0.55, 0.35), "carry": (0.3, -0.1)}
# The non-working arm follows the working one at this fraction (support/balance) ...
_SUPPORT_FRACTION = 0.3
# ... and its hand curls slightly with the effort (closure in reach / carry).
_SUPPORT_CLOSURE = {"reach": 0.22, "carry": 0.12}
_ARM_SWING = 0.03  # m, forward/back arm swing of a free hand at full walking speed


class _Script:
    """Builds a keyframe sequence from high-level actions; durations follow the params' speeds."""

    def __init__(self, p: MotionParams, rng: np.random.Generator, start: np.ndarray):
        self.p, self.rng = p, rng
        s = p.height / 1.75
        self.pelvis_h = 0.53 * p.height
        self.shoulder = {
            k: np.array([0.0, _SIDE_SIGN[k] * 0.18 * s, 0.81 * p.height]) for k in SIDES
        }
        self.rest = {
            k: np.array([0.28 * s, _SIDE_SIGN[k] * 0.2 * s, 0.55 * p.height]) for k in SIDES
        }
        rest_rot = {
            k: geo.rot_z(-_SIDE_SIGN[k] * 0.15) for k in SIDES
        }  # hands point slightly inward
        self.rest_rot = {k: v.copy() for k, v in rest_rot.items()}
        key = _Key(
            np.asarray(start, float),
            {k: v.copy() for k, v in self.rest.items()},
            rest_rot,
            {k: 0.0 for k in SIDES},
            0.0,
            np.array([0.0, 0.15]),
        )
        self.keys: list[_Key] = [key]
        self.durations: list[float] = []
        self.phases: list[str] = []

    # -- helpers
    def _j(self, value: float) -> float:
        """Per-episode randomization of a magnitude."""
        return float(value * (1.0 + self.p.jitter * self.rng.uniform(-1.0, 1.0)))

    def _push(self, key: _Key, duration: float, phase: str) -> None:
        self.keys.append(key)
        self.durations.append(max(float(duration), 0.2))
        self.phases.append(phase)

    def _holding(self) -> bool:
        return max(self.keys[-1].grasp.values()) > 0.5

    def pause(self) -> None:
        self._push(self.keys[-1].copy(), self.p.pause_time, "idle")

    # -- locomotion
    def walk(self, distance: float, lateral: float = 0.0) -> None:
        k = self.keys[-1].copy()
        forward, left = self._j(distance), lateral
        c, s = np.cos(k.base[2]), np.sin(k.base[2])
        k.base[:2] += (c * forward - s * left, s * forward + c * left)
        k.head = np.array([0.0, 0.15])
        self._push(
            k,
            np.hypot(forward, left) / self.p.walk_speed + 0.4,
            "carry" if self._holding() else "walk",
        )

    def turn(self, angle: float) -> None:
        k = self.keys[-1].copy()
        a = self._j(angle)
        k.base[2] += a
        k.head = np.array([0.3 * np.sign(a), 0.1])  # look into the turn
        self._push(k, abs(a) / self.p.turn_speed + 0.3, "carry" if self._holding() else "turn")

    # -- manipulation
    def _clip_reach(self, side: str, target: np.ndarray) -> np.ndarray:
        v = target - self.shoulder[side]
        n = np.linalg.norm(v)
        limit = 0.95 * self.p.arm_length * (1.0 + 0.6)  # the lean extends the reach
        return target if n <= limit else self.shoulder[side] + v * (limit / n)

    def _attitude(self, side: str, roll: float, pitch: float) -> np.ndarray:
        """Rest orientation of `side` turned by a (jittered) pronation/supination `roll` about
        the finger axis and a wrist flexion `pitch` (+ points the fingers down)."""
        sign = _SIDE_SIGN[side]  # mirror the roll so both hands turn their thumbs up
        return self.rest_rot[side] @ geo.rot_x(-sign * self._j(roll)) @ geo.rot_y(self._j(pitch))

    def move_wrists(
        self,
        targets: dict[str, np.ndarray],
        phase: str,
        lean: float | None = None,
        rot: dict[str, np.ndarray] | None = None,
        look: bool = True,
    ) -> None:
        k = self.keys[-1].copy()
        dist = 0.0
        kind = "reach" if phase == "reach" else "carry"
        for side, target in targets.items():
            target = np.asarray(target, float) * np.array([1.0, 1.0, 1.0])
            target = target + self.p.jitter * 0.3 * self.rng.uniform(-0.1, 0.1, size=3)
            target = self._clip_reach(side, target)
            dist = max(dist, float(np.linalg.norm(target - k.wrist_pos[side])))
            k.wrist_pos[side] = target
            if rot is not None and side in rot:
                k.wrist_rot[side] = rot[side]
            elif k.grasp[side] > 0.5:
                # a holding hand keeps its grip but tilts: down to place, up to lift
                k.wrist_rot[side] = k.wrist_rot[side] @ geo.rot_y(
                    self._j(0.3 if kind == "reach" else -0.25)
                )
            else:
                k.wrist_rot[side] = self._attitude(side, *_FREE_ATTITUDE[kind])
        free = [side for side in SIDES if side not in targets]
        if len(free) == 1:
            self._support(k, free[0], targets, kind, dist)
        if lean is not None:
            k.lean = lean
            # a one-handed reach also turns and tilts the chest toward the working hand
            side_y = float(np.mean([_SIDE_SIGN[s] for s in targets]))
            k.twist = self._j(0.5 * lean) * side_y
            k.tilt = -self._j(0.25 * lean) * side_y
        if look:
            mean = np.mean([k.wrist_pos[s] for s in targets], axis=0)
            eye = np.array([0.05, 0.0, 0.93 * self.p.height])
            yaw = np.arctan2(mean[1], mean[0])
            pitch = np.arctan2(eye[2] - mean[2], np.hypot(mean[0], mean[1]))
            k.head = np.clip(np.array([yaw, pitch]), [-1.2, -1.0], [1.2, 1.1])
        self._push(k, dist / self.p.reach_speed + 0.3, phase)

    def _support(
        self, k: _Key, side: str, targets: dict[str, np.ndarray], kind: str, dist: float
    ) -> None:
        """The free arm makes a smaller mirrored motion (support/balance), turns its wrist a
        little and curls its hand slightly with the effort."""
        work = next(iter(targets))
        delta = k.wrist_pos[work] - self.rest[work]
        delta = delta * np.array([1.0, -1.0, 1.0])  # mirrored across the sagittal plane
        outward = np.array([0.0, _SIDE_SIGN[side] * 0.04, 0.0])  # balance: the arm moves out a bit
        target = self.rest[side] + self._j(_SUPPORT_FRACTION) * delta + outward
        k.wrist_pos[side] = self._clip_reach(side, target)
        k.wrist_rot[side] = self._attitude(
            side, 0.25 if kind == "reach" else 0.12, 0.2 if kind == "reach" else -0.05
        )
        if k.grasp[side] < 0.5:
            k.grasp[side] = self._j(_SUPPORT_CLOSURE[kind])

    def set_grasp(self, sides: tuple[str, ...], closure: float) -> None:
        k = self.keys[-1].copy()
        for side in sides:
            k.grasp[side] = closure
            # the wrist flexes while the fingers close and extends as they open (release)
            k.wrist_rot[side] = k.wrist_rot[side] @ geo.rot_y(
                self._j(0.15 if closure > 0.5 else -0.2)
            )
        for side in SIDES:
            if side not in sides and k.grasp[side] < 0.5:
                # the other hand opens / closes a little along with the effort
                k.grasp[side] = self._j(0.3 if closure > 0.5 else 0.08)
        self._push(k, self.p.grasp_time, "grasp" if closure > 0.5 else "release")

    def retract(self, sides: tuple[str, ...]) -> None:
        k = self.keys[-1].copy()
        for side in SIDES:  # the supporting arm comes back to rest too
            if side in sides or k.grasp[side] < 0.5:
                k.wrist_pos[side] = self.rest[side].copy()
                k.wrist_rot[side] = self.rest_rot[side].copy()
            if side not in sides and k.grasp[side] < 0.5:
                k.grasp[side] = 0.05  # a relaxed hand is never quite flat
        k.lean, k.twist, k.tilt = 0.0, 0.0, 0.0
        k.head = np.array([0.0, 0.15])
        dist = max(np.linalg.norm(self.keys[-1].wrist_pos[s] - self.rest[s]) for s in SIDES)
        self._push(k, dist / self.p.reach_speed + 0.3, "retract")


def _script_pick_place(sc: _Script) -> None:
    h = sc.p.height / 1.75
    sc.walk(2.0)
    sc.move_wrists({"right": [0.5 * h, -0.18 * h, 0.80]}, "reach", lean=0.25)
    sc.set_grasp(("right",), 1.0)
    sc.move_wrists({"right": [0.35 * h, -0.2 * h, 1.0]}, "carry", lean=0.05)
    sc.turn(np.pi / 2)
    sc.walk(1.0)
    sc.move_wrists({"right": [0.5 * h, -0.1 * h, 0.82]}, "reach", lean=0.25)
    sc.set_grasp(("right",), 0.0)
    sc.retract(("right",))
    sc.pause()


def _script_carry_box(sc: _Script) -> None:
    h = sc.p.height / 1.75
    both = ("left", "right")
    sc.walk(1.5)
    sc.move_wrists(
        {"left": [0.45 * h, 0.2 * h, 0.65], "right": [0.45 * h, -0.2 * h, 0.65]},
        "reach",
        lean=0.4,
        rot={"left": geo.rot_z(-0.3) @ geo.rot_x(-1.2), "right": geo.rot_z(0.3) @ geo.rot_x(1.2)},
    )
    sc.set_grasp(both, 0.8)
    sc.move_wrists(
        {"left": [0.35 * h, 0.2 * h, 1.0], "right": [0.35 * h, -0.2 * h, 1.0]}, "carry", lean=0.0
    )
    sc.turn(np.pi)
    sc.walk(2.0)
    sc.move_wrists(
        {"left": [0.45 * h, 0.2 * h, 0.75], "right": [0.45 * h, -0.2 * h, 0.75]}, "reach", lean=0.3
    )
    sc.set_grasp(both, 0.0)
    sc.retract(both)
    sc.pause()


def _script_throw_trash(sc: _Script) -> None:
    h = sc.p.height / 1.75
    sc.walk(1.0)
    sc.move_wrists({"right": [0.45 * h, -0.15 * h, 0.35]}, "reach", lean=0.6)
    sc.set_grasp(("right",), 1.0)
    sc.move_wrists({"right": [0.3 * h, -0.2 * h, 0.95]}, "carry", lean=0.0)
    sc.turn(-np.pi / 2)
    sc.walk(1.5)
    sc.move_wrists({"right": [0.5 * h, -0.1 * h, 0.9]}, "reach", lean=0.1)
    sc.set_grasp(("right",), 0.0)
    sc.retract(("right",))
    sc.pause()


def _script_pour_water(sc: _Script) -> None:
    h = sc.p.height / 1.75
    sc.walk(0.8)
    sc.move_wrists(
        {"right": [0.45 * h, -0.22 * h, 0.85]},
        "reach",
        lean=0.2,
        rot={"right": geo.rot_z(0.2) @ geo.rot_x(1.3)},
    )
    sc.set_grasp(("right",), 0.9)
    sc.move_wrists({"right": [0.45 * h, -0.02 * h, 1.0]}, "carry", lean=0.1)
    # pour: roll the hand about its finger axis, then back
    sc.move_wrists(
        {"right": [0.45 * h, -0.02 * h, 1.0]},
        "carry",
        rot={"right": geo.rot_z(0.2) @ geo.rot_x(2.5)},
    )
    sc.move_wrists(
        {"right": [0.45 * h, -0.02 * h, 1.0]},
        "carry",
        rot={"right": geo.rot_z(0.2) @ geo.rot_x(1.3)},
    )
    sc.move_wrists({"right": [0.45 * h, -0.22 * h, 0.85]}, "reach", lean=0.2)
    sc.set_grasp(("right",), 0.0)
    sc.retract(("right",))
    sc.turn(-0.8)
    sc.pause()


TASKS = {
    "pick_place": _script_pick_place,
    "carry_box": _script_carry_box,
    "throw_trash": _script_throw_trash,
    "pour_water": _script_pour_water,
}
"""Named parametric tasks (mobile manipulation: walk, turn, reach, grasp, carry, release)."""

TASK_TEXT = {
    "pick_place": "pick up the object and place it on the other table",
    "carry_box": "carry the box to the other side of the room",
    "throw_trash": "pick up the trash and throw it into the bin",
    "pour_water": "pour water from the bottle into the cup",
}
"""A natural-language instruction per task (written as the dataset task)."""


# --------------------------------------------------------------------------- playback
def _interp_keys(keys: list[_Key], key_times: np.ndarray, t: np.ndarray):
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
    if start_pose is None:
        start_pose = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi))
    script = _Script(params, rng, np.asarray(start_pose, float))
    script.pause()
    TASKS[task](script)

    durations = np.asarray(script.durations)
    natural = float(durations.sum())
    if duration_s is not None:
        durations = durations * (float(duration_s) / natural)
    key_times = np.concatenate([[0.0], np.cumsum(durations)])
    total = float(key_times[-1])
    n = int(round(total * fps)) + 1
    t = np.arange(n) / fps
    v, seg = _interp_keys(script.keys, key_times, np.minimum(t, total))

    base = v["base"]
    root = geo.planar_to_matrix(base)

    # Walking gait: pelvis bob, pitch and roll scale with planar speed. Pitch and roll leave the
    # ground projection of the pelvis forward axis unchanged, so the root frame stays exact.
    speed = np.linalg.norm(np.gradient(base[:, :2], t, axis=0), axis=1) if n > 1 else np.zeros(n)
    gait = np.clip(speed / max(params.walk_speed, 1e-6), 0.0, 1.0)
    phase_angle = 2.0 * np.pi * 1.8 * t
    pelvis_local = geo.make_pose(
        geo.rot_y(0.03 * gait * np.sin(phase_angle)) @ geo.rot_x(0.03 * gait * np.cos(phase_angle)),
        np.stack(
            [np.zeros(n), np.zeros(n), script.pelvis_h + 0.015 * gait * np.sin(2 * phase_angle)], -1
        ),
    )
    # chest: yaw toward the working hand, forward lean (pitch) and a small sideways tilt (roll)
    R_lean = geo.rot_z(v["twist"]) @ geo.rot_y(v["lean"]) @ geo.rot_x(v["tilt"])
    pelvis_pos = np.array([0.0, 0.0, script.pelvis_h])
    chest_local = geo.make_pose(
        R_lean, pelvis_pos + np.einsum("tij,j->ti", R_lean, [-0.02, 0.0, 0.21 * params.height])
    )
    yaw, pitch = v["head"][:, 0], v["head"][:, 1]
    head_local = geo.make_pose(
        geo.rot_z(yaw) @ geo.rot_y(pitch),
        pelvis_pos + np.einsum("tij,j->ti", R_lean, [0.05, 0.0, 0.40 * params.height]),
    )
    poses = {
        "pelvis": root @ pelvis_local,
        "chest": root @ chest_local,
        "head": root @ head_local,
    }
    for side in SIDES:
        # walking arm swing (opposite sides in anti-phase), damped while the hand holds something
        free = 1.0 - np.clip(v[f"grasp_{side}"], 0.0, 1.0)
        swing = _ARM_SWING * gait * free * _SIDE_SIGN[side] * np.sin(0.5 * phase_angle)
        pos = v[f"pos_{side}"] + swing[:, None] * np.array([1.0, 0.0, 0.0])
        poses[f"wrist_{side}"] = root @ geo.make_pose(v[f"rot_{side}"], pos)

    phase = np.array([PHASES.index(script.phases[i]) for i in seg], dtype=np.int64)
    return TaskMotion(
        task=task,
        fps=float(fps),
        timestamps=t,
        base_pose=base,
        root=root,
        grasp_left=np.clip(v["grasp_left"], 0.0, 1.0),
        grasp_right=np.clip(v["grasp_right"], 0.0, 1.0),
        head_yaw_pitch=np.stack([yaw, pitch], axis=-1),
        phase=phase,
        metadata={"natural_duration_s": natural, "params": dataclasses.asdict(params)},
        **poses,
    )


# --------------------------------------------------------------------------- human hands
_FINGERS = ("index", "middle", "ring", "pinky")
# base offsets across the palm (toward the thumb side first), bone lengths (metacarpal, proximal,
# intermediate, distal) in m, and splay (rad) of each finger at an open hand
_FINGER_X = (0.025, 0.005, -0.014, -0.032)
_FINGER_BONES = (
    (0.068, 0.040, 0.024, 0.022),
    (0.066, 0.045, 0.028, 0.024),
    (0.062, 0.042, 0.026, 0.023),
    (0.056, 0.034, 0.019, 0.021),
)
_FINGER_SPLAY = (0.10, 0.0, -0.08, -0.18)
_FINGER_FLEX = (0.05, 1.35, 1.5, 1.0)  # at closure 1: metacarpal, MCP, PIP, DIP
_THUMB_BONES = (0.045, 0.036, 0.030)  # metacarpal, proximal, distal
_THUMB_FLEX = (0.35, 0.55, 0.7)


def _chain(R0: np.ndarray, p0: np.ndarray, lengths, flex: np.ndarray) -> list[np.ndarray]:
    """Poses (T, 4, 4) of a finger chain: one joint per bone start plus the tip. Each joint's -Z
    runs along its bone; flexion rotates about -X (curls toward the palm, -Y)."""
    out, R, p = [], R0, p0
    for i, length in enumerate(lengths):
        R = R @ geo.rot_x(-flex[:, i])
        out.append(geo.make_pose(R, p))
        p = p + R @ np.array([0.0, 0.0, -length])
    out.append(geo.make_pose(R, p))  # tip carries the distal bone's orientation
    return out


def webxr_hand_joints(closure: np.ndarray, side: str, scale: float = 1.0) -> np.ndarray:
    """(T,) grasp closure 0..1 -> (T, 25, 4, 4) WebXR hand joint poses in the wrist joint frame.

    WebXR convention: each joint's -Z points along the bone toward the fingertip, +Y out of the
    back of the hand, X completes a right-handed frame (toward the thumb on the left hand, away
    from it on the right). Joint order: wrist, thumb x4, index/middle/ring/pinky x5 (the WebXR hand order).
    """
    c = np.clip(np.asarray(closure, dtype=np.float64), 0.0, 1.0)
    T = len(c)
    thumb_x = 1.0 if side == "left" else -1.0
    eye = np.broadcast_to(np.eye(3), (T, 3, 3))
    joints = [geo.make_pose(eye, np.zeros((T, 3)))]  # wrist
    # thumb: starts beside the palm, points forward and out toward the thumb side, nail sideways
    R_thumb = np.broadcast_to(geo.rot_y(-thumb_x * 0.75) @ geo.rot_z(thumb_x * 0.9), (T, 3, 3))
    R_thumb = R_thumb @ geo.rot_z(-thumb_x * 0.6 * c)  # opposition turns the thumb toward the palm
    flex = np.stack([c * f for f in _THUMB_FLEX], axis=-1)
    p0 = np.broadcast_to(scale * np.array([thumb_x * 0.022, -0.012, -0.025]), (T, 3))
    joints += _chain(R_thumb, p0, [scale * b for b in _THUMB_BONES], flex)
    for i in range(4):
        splay = _FINGER_SPLAY[i] * (1.0 - 0.7 * c)
        R0 = geo.rot_y(thumb_x * splay)
        flex = np.stack([c * f for f in _FINGER_FLEX], axis=-1)
        p0 = np.broadcast_to(scale * np.array([thumb_x * _FINGER_X[i], 0.0, -0.012]), (T, 3))
        joints += _chain(R0, p0, [scale * b for b in _FINGER_BONES[i]], flex)
    return np.stack(joints, axis=1)


_LEG_NAMES = (
    "upper-leg",
    "lower-leg",
    "foot-ankle-twist",
    "foot-ankle",
    "foot-subtalar",
    "foot-transverse",
    "foot-ball",
)


# --------------------------------------------------------------------------- recorder captures
# Ground truth -> what the DexRoam recorder stores (z-up world, x forward, y left; see
# alignment.embodiment for the inverse): the root frame R_H = R_gt A, so a body joint whose robot
# link has world rotation R_link is stored as R_link (C K)^T, the hips so that their local z is
# the forward axis, the headset in the link convention (x view, y left, z up).
_HIPS_FROM_LINK = np.array(
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
)  # A: local z = x_link
# hand link (x palmar, y pinky-left/thumb-right, z along the fingers) in the EE link's axes
_HAND_LINK_IN_EE = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# native WebXR wrist axes (X thumb-left/away-right, Y back of the hand, -Z along the fingers)
# -> hand link axes: x = -Y, y = -X, z = -Z
_HAND_LINK_FROM_WEBXR = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
BODY_JOINT_NAMES = (
    "hips",
    "spine-lower",
    "spine-middle",
    "spine-upper",
    "chest",
    "neck",
    "head",
    "left-shoulder",
    "left-scapula",
    "left-arm-upper",
    "left-arm-lower",
    "left-hand-wrist-twist",
    "right-shoulder",
    "right-scapula",
    "right-arm-upper",
    "right-arm-lower",
    "right-hand-wrist-twist",
    "left-hand-palm",
    "right-hand-palm",
    "left-upper-leg",
    "left-lower-leg",
    "left-foot-ankle-twist",
    "left-foot-ankle",
    "left-foot-subtalar",
    "left-foot-transverse",
    "left-foot-ball",
    "right-upper-leg",
    "right-lower-leg",
    "right-foot-ankle-twist",
    "right-foot-ankle",
    "right-foot-subtalar",
    "right-foot-transverse",
    "right-foot-ball",
)
"""The recorder's body joint order (`body/joint_names`)."""


def _noisy(T: np.ndarray, rng: np.random.Generator, pos: float, rot: float) -> np.ndarray:
    if pos <= 0 and rot <= 0:
        return T
    out = np.array(T, copy=True)
    lead = T.shape[:-2]
    out[..., :3, 3] += rng.normal(0.0, pos, size=lead + (3,))
    dR = Rotation.from_rotvec(rng.normal(0.0, rot, size=(int(np.prod(lead)), 3))).as_matrix()
    out[..., :3, :3] = dR.reshape(lead + (3, 3)) @ out[..., :3, :3]
    return out


def _dropouts(
    T: int, fps: float, params: DemonstratorParams, rng: np.random.Generator
) -> np.ndarray:
    """(T,) validity with random short tracking-loss gaps (never the first or last frame)."""
    valid = np.ones(T, bool)
    n = rng.poisson(params.dropout_rate * T / fps) if params.dropout_rate > 0 else 0
    for _ in range(n):
        length = int(rng.integers(1, params.dropout_max_frames + 1))
        start = int(rng.integers(1, max(2, T - length - 1)))
        if valid[max(0, start - 1) : start + length + 1].all():  # gaps never touch
            valid[start : start + length] = False
    return valid


def _with_rotation(T: np.ndarray, R: np.ndarray) -> np.ndarray:
    out = np.array(T, dtype=np.float64, copy=True)
    out[..., :3, :3] = out[..., :3, :3] @ R
    return out


def recorder_poses(
    motion: TaskMotion,
    params: DemonstratorParams | None = None,
    rng: np.random.Generator | int | None = None,
    embodiment: Any = None,
) -> dict[str, np.ndarray]:
    """The recorder's pose datasets for a task motion: head (T, 4, 4), body (T, 33, 4, 4) in
    `BODY_JOINT_NAMES` order, left/right hand (T, 25, 4, 4), world frame, float64; tracking
    noise per `params`, lost frames (dropouts) as NaN matrices."""
    from dexroam_train.data_adapters.alignment.embodiment import EmbodimentConfig
    from dexroam_train.data_adapters.alignment.hands import hand_matrices_from_keypoints

    params = params or DemonstratorParams()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    cfg = EmbodimentConfig.resolve(embodiment)
    comps = cfg.components
    T = len(motion)
    idx = {n: i for i, n in enumerate(BODY_JOINT_NAMES)}
    pelvis = _with_rotation(motion.pelvis, _HIPS_FROM_LINK)
    chest = _with_rotation(motion.chest, comps["torso"].link_rotation.T)
    body = np.repeat(pelvis[:, None], len(BODY_JOINT_NAMES), axis=1)
    for name, w in {"spine-lower": 0.25, "spine-middle": 0.5, "spine-upper": 0.75}.items():
        body[:, idx[name], :3, 3] = (1 - w) * pelvis[:, :3, 3] + w * chest[:, :3, 3]
    body[:, idx["chest"]] = chest
    body[:, idx["neck"]] = chest
    body[:, idx["neck"], :3, 3] = 0.5 * (chest[:, :3, 3] + motion.head[:, :3, 3])
    body[:, idx["head"]] = motion.head
    hands = {}
    for side in SIDES:
        ee = getattr(motion, f"wrist_{side}")
        twist = _with_rotation(ee, comps[f"arm_{side}"].link_rotation.T)
        shoulder = chest[:, :3, 3] + motion.root[:, :3, 1] * _SIDE_SIGN[side] * 0.18
        for name, w in (
            ("shoulder", 0.0),
            ("scapula", 0.0),
            ("arm-upper", 0.1),
            ("arm-lower", 0.5),
            ("hand-wrist-twist", 1.0),
            ("hand-palm", 1.0),
        ):
            j = idx[f"{side}-{name}"]
            body[:, j] = twist if w >= 1.0 else chest
            body[:, j, :3, 3] = (1 - w) * shoulder + w * ee[:, :3, 3]
        for k, name in enumerate(_LEG_NAMES):
            j = idx[f"{side}-{name}"]
            foot = pelvis[:, :3, 3] + motion.root[:, :3, 1] * _SIDE_SIGN[side] * 0.1
            body[:, j, :3, 3] = foot * np.array([1.0, 1.0, 1.0 - (k + 1) / len(_LEG_NAMES)])
        local = webxr_hand_joints(getattr(motion, f"grasp_{side}"), side, params.hand_scale)
        keypoints = local[:, :, :3, 3] @ _HAND_LINK_FROM_WEBXR.T
        hand_link = _with_rotation(ee, _HAND_LINK_IN_EE)
        hands[side] = hand_matrices_from_keypoints(keypoints, side, hand_link)
    streams = {
        "head": np.array(motion.head, dtype=np.float64),
        "body": body,
        "left_hand": hands["left"],
        "right_hand": hands["right"],
    }
    for name, clean in list(streams.items()):
        m = _noisy(clean, rng, params.position_noise, params.rotation_noise)
        m[~_dropouts(T, motion.fps, params, rng)] = np.nan
        streams[name] = m
    return streams


def _stereo_image(i: int, n: int, w: int, h: int, head_yaw: float) -> np.ndarray:
    """A cheap, deterministic side-by-side RGB frame: per-view gradient (red across, green down,
    blue with time) plus a bar that moves with the head yaw (right view shifted by a disparity)."""
    half = w // 2
    x = np.arange(half)
    view = np.empty((h, half, 3), np.uint8)
    view[..., 0] = (x * 255 // max(half - 1, 1))[None, :]
    view[..., 1] = (np.arange(h) * 255 // max(h - 1, 1))[:, None]
    view[..., 2] = int(255 * i / max(n - 1, 1))
    img = np.concatenate([view, view], axis=1)
    for v in range(2):
        bar = int((0.5 - head_yaw / 3.0) * half) - v * max(2, half // 40)
        img[:, v * half + max(0, bar - half // 30) : v * half + max(0, bar + half // 30)] = 255
    return img


ZED_RESOLUTIONS = {
    "VGA": (672, 376),
    "HD720": (1280, 720),
    "HD1080": (1920, 1080),
    "HD2K": (2208, 1242),
}
"""Per-eye (W, H) of the ZED Mini modes (`meta/zed_res`)."""


def write_recorder_capture(
    path: str | Path,
    motion: TaskMotion,
    params: DemonstratorParams | None = None,
    rng: np.random.Generator | int | None = None,
    image_size: tuple[int, int] = (3840, 1080),
    mode: str = "jpeg",
    distinct_frames: int | None = None,
    missing_frames: int = 0,
    capture_status: str = "stopped",
    start_ns: int = 1_760_000_000_000_000_000,
    embodiment: Any = None,
) -> Path:
    """Write one capture in the recorder's HDF5 schema (docs/human_capture_format.md) from a task
    motion, and its ground truth beside it (`<stem>.gt.npz`, `TaskMotion.save`).

    image_size: side-by-side (W, H) (3840x1080 = HD1080). mode: "jpeg" (SBS JPEGs with the
    recorder's colour quirk) or "raw" (frame_rgb_u8). distinct_frames: render and encode only that
    many different frames and cycle them (fast long captures for the benchmark). missing_frames:
    drop that many stereo frames (failed grabs) from the middle."""
    import h5py

    from dexroam_train.data_adapters.frames import encode_jpeg

    if mode not in ("jpeg", "raw"):
        raise ValueError(f"mode must be 'jpeg' or 'raw', got {mode!r}")
    params = params or DemonstratorParams()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    T = len(motion)
    poses = recorder_poses(motion, params, rng, embodiment)
    step = np.diff(np.round(motion.timestamps * 1e9).astype(np.int64), prepend=0)
    jitter = rng.integers(-300_000, 300_000, size=T) * (np.arange(T) > 0)
    wall = start_ns + np.cumsum(step) + jitter
    mono = wall - start_ns + 5_000_000_000
    w, h = image_size
    zed_res = next(
        (k for k, (vw, vh) in ZED_RESOLUTIONS.items() if (2 * vw, vh) == (w, h)), "HD1080"
    )
    keep = np.ones(T, bool)
    if missing_frames:
        keep[np.linspace(T // 4, 3 * T // 4, missing_frames).astype(int)] = False
    zed_frames = np.flatnonzero(keep)
    yaw = motion.head_yaw_pitch[:, 0]
    n_distinct = min(distinct_frames or len(zed_frames), len(zed_frames))
    with h5py.File(path, "w") as f:
        meta = f.create_group("meta")
        for k, v in {
            "schema": f"wholebody-async-{mode}-v1",
            "created_at": "2026-01-01T12:00:00",
            "zed_res": zed_res,
            "fps": int(round(motion.fps)),
            "stream_mode": "left",
            "frame_height": h,
            "frame_width": w,
            "zed_encoding": "jpeg" if mode == "jpeg" else "raw_uint8",
            "capture_status": capture_status,
        }.items():
            meta.attrs[k] = v
        if mode == "jpeg":
            meta.attrs["jpeg_quality"] = 85
        for group, stream in (("head", "head"), ("body", "body")):
            g = f.create_group(group)
            g.create_dataset("sample_monotonic_ns", data=mono)
            g.create_dataset("sample_wall_ns", data=wall)
            g.create_dataset("event_monotonic_ns", data=mono - 2_000_000)
            g.create_dataset("event_wall_ns", data=wall - 2_000_000)
            key, chunk = (
                ("matrix_f32", (1, 4, 4)) if group == "head" else ("matrices_f32", (1, 33, 4, 4))
            )
            g.create_dataset(key, data=poses[stream].astype(np.float32), chunks=chunk)
        body = f["body"]
        body.create_dataset(
            "joint_names", data=list(BODY_JOINT_NAMES), dtype=h5py.string_dtype("utf-8")
        )
        for side in SIDES:
            m = poses[f"{side}_hand"].astype(np.float32)
            body.create_dataset(f"{side}_hand_matrices_f32", data=m, chunks=(1, 25, 4, 4))
            body.create_dataset(f"{side}_hand_key_points_world_f32", data=m[:, :, :3, 3])
        zed = f.create_group("zed")
        zed.create_dataset("capture_monotonic_ns", data=mono[zed_frames] + 1_000_000)
        zed.create_dataset("capture_wall_ns", data=wall[zed_frames] + 1_000_000)
        zed.create_dataset("image_ts_ns", data=wall[zed_frames] + 500_000)
        Z = len(zed_frames)
        if mode == "jpeg":
            ds = zed.create_dataset("frame_jpeg_bytes", (Z,), dtype=h5py.vlen_dtype(np.uint8))
        else:
            ds = zed.create_dataset(
                "frame_rgb_u8", (Z, h, w, 3), dtype=np.uint8, chunks=(1, h, w, 3)
            )
        cache: dict[int, Any] = {}
        for k, i in enumerate(zed_frames):
            slot = k % n_distinct
            if slot not in cache:
                img = _stereo_image(int(i), T, w, h, float(yaw[i]))
                # the recorder hands RGB data to a BGR JPEG encoder: reproduce that
                cache[slot] = (
                    np.frombuffer(encode_jpeg(img, 85, swapped_channels=True), np.uint8)
                    if mode == "jpeg"
                    else img
                )
                if n_distinct == Z:  # nothing to reuse: keep memory flat
                    ds[k] = cache.pop(slot)
                    continue
            ds[k] = cache[slot]
        stats = f.create_group("stats")
        for k, v in {
            "head_count": T,
            "body_count": T,
            "zed_count": Z,
            "backlog_peak_bytes": 0,
        }.items():
            stats.create_dataset(k, data=np.int64(v))
        stats.create_dataset(
            "overflow_reason",
            data="" if capture_status != "overflow_error" else "backlog_budget_exceeded",
            dtype=h5py.string_dtype("utf-8"),
        )
    motion.save(path.with_name(path.name.split(".")[0] + ".gt.npz"))
    return path


def generate_human_captures(
    out_dir: str | Path,
    num_episodes: int = 4,
    task: str = "pick_place",
    seed: int = 0,
    image_size: tuple[int, int] = (3840, 1080),
    fps: float = 30.0,
    params: DemonstratorParams | None = None,
    duration_s: float | None = None,
    mode: str = "jpeg",
    num_demonstrators: int = 2,
    distinct_frames: int | None = None,
    task_map: bool = True,
) -> list[Path]:
    """Generate `num_episodes` recorder captures of `task` as out_dir/episode0001.h5, ... (and
    each one's ground truth `episodeNNNN.gt.npz`). Each episode varies the demonstrator (height,
    arm length, speeds within +-10%) and the task script's jitter. The recorder stores no task or
    demonstrator; with `task_map` a mapping file out_dir/tasks.yaml names both per file
    (data_adapters.task_map)."""
    rng = np.random.default_rng(seed)
    base = params or DemonstratorParams()
    out = Path(out_dir)
    paths, mapping = [], {}
    for i in range(num_episodes):
        who = i % max(num_demonstrators, 1)
        f = np.random.default_rng([seed, who]).uniform(0.9, 1.1, size=4)
        p = dataclasses.replace(
            base,
            height=base.height * f[0],
            arm_length=base.arm_length * f[1],
            walk_speed=base.walk_speed * f[2],
            reach_speed=base.reach_speed * f[3],
        )
        motion = simulate_task_motion(task, duration_s, fps, p, rng)
        path = write_recorder_capture(
            out / f"episode{i + 1:04d}.h5",
            motion,
            p,
            rng,
            image_size=image_size,
            mode=mode,
            distinct_frames=distinct_frames,
        )
        paths.append(path)
        mapping[path.name] = {"task": TASK_TEXT.get(task, task), "demonstrator": f"demo_{who:02d}"}
    if task_map:
        import yaml

        (out / "tasks.yaml").write_text(
            "# capture file -> task and demonstrator (the recorder stores neither)\n"
            + yaml.safe_dump(mapping, sort_keys=True)
        )
    return paths
