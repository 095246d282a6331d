"""The keyframe script of a simulated task: high-level actions (walk, turn, reach, grasp, carry,
release, retract) become keyframes of the base, wrists, hands, chest and head, each with a
duration from the performer's speeds; `motion.simulate_task_motion` plays them back with
minimum-jerk segments. Poses are in the root frame (x forward, y left, z up)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters.synthetic.performer import MotionParams


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress 10t^3 - 15t^4 + 6t^5 on [0, 1] (zero velocity and acceleration at
    both ends, so consecutive segments join smoothly)."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


@dataclass
class Keyframe:
    base: np.ndarray  # (3,) x, y, yaw (continuous)
    wrist_pos: dict[str, np.ndarray]  # side -> (3,) in root
    wrist_rot: dict[str, np.ndarray]  # side -> (3, 3) in root
    grasp: dict[str, float]
    lean: float  # chest pitch forward (rad)
    head: np.ndarray  # (2,) yaw, pitch relative to root
    twist: float = 0.0  # chest yaw toward the working hand (rad)
    tilt: float = 0.0  # chest roll toward the working hand (rad, + tilts the top toward -y)

    def copy(self) -> Keyframe:
        return Keyframe(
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
SIDE_SIGN = {"left": 1.0, "right": -1.0}  # +y is left in a z-up, x-forward frame

# Wrist attitude offsets (roll about the finger axis = pronation/supination, pitch = wrist
# flexion) per phase, applied to a free hand's rest orientation: a reaching hand turns its thumb
# up and flexes toward the object; people never move a hand by pure translation.
_FREE_ATTITUDE = {"reach": (0.55, 0.35), "carry": (0.3, -0.1)}
# The non-working arm follows the working one at this fraction (support/balance) ...
_SUPPORT_FRACTION = 0.3
# ... and its hand curls slightly with the effort (closure in reach / carry).
_SUPPORT_CLOSURE = {"reach": 0.22, "carry": 0.12}


class TaskScript:
    """Builds a keyframe sequence from high-level actions; durations follow the params' speeds."""

    def __init__(self, p: MotionParams, rng: np.random.Generator, start: np.ndarray):
        self.p, self.rng = p, rng
        s = p.height / 1.75
        self.pelvis_h = 0.53 * p.height
        self.shoulder = {
            k: np.array([0.0, SIDE_SIGN[k] * 0.18 * s, 0.81 * p.height]) for k in SIDES
        }
        self.rest = {
            k: np.array([0.28 * s, SIDE_SIGN[k] * 0.2 * s, 0.55 * p.height]) for k in SIDES
        }
        rest_rot = {
            k: geo.rot_z(-SIDE_SIGN[k] * 0.15) for k in SIDES
        }  # hands point slightly inward
        self.rest_rot = {k: v.copy() for k, v in rest_rot.items()}
        key = Keyframe(
            np.asarray(start, float),
            {k: v.copy() for k, v in self.rest.items()},
            rest_rot,
            {k: 0.0 for k in SIDES},
            0.0,
            np.array([0.0, 0.15]),
        )
        self.keys: list[Keyframe] = [key]
        self.durations: list[float] = []
        self.phases: list[str] = []

    # -- helpers
    def _j(self, value: float) -> float:
        """Per-episode randomization of a magnitude."""
        return float(value * (1.0 + self.p.jitter * self.rng.uniform(-1.0, 1.0)))

    def _push(self, key: Keyframe, duration: float, phase: str) -> None:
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
        sign = SIDE_SIGN[side]  # mirror the roll so both hands turn their thumbs up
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
            side_y = float(np.mean([SIDE_SIGN[s] for s in targets]))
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
        self, k: Keyframe, side: str, targets: dict[str, np.ndarray], kind: str, dist: float
    ) -> None:
        """The free arm makes a smaller mirrored motion (support/balance), turns its wrist a
        little and curls its hand slightly with the effort."""
        work = next(iter(targets))
        delta = k.wrist_pos[work] - self.rest[work]
        delta = delta * np.array([1.0, -1.0, 1.0])  # mirrored across the sagittal plane
        outward = np.array([0.0, SIDE_SIGN[side] * 0.04, 0.0])  # balance: the arm moves out a bit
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
