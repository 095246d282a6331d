"""A scripted operator: absolute targets, their interpolation, operator noise, the 56-D action
that asks the env for a target (the inverse of the action decoder), and `ScriptedTeleoperator`,
which drives an env through waypoints the way a person does and records every frame.

An operator thinks in absolute targets (`Target`: EE and torso poses in the base frame, hand and
head joints, the base pose in the world); `encode_action` turns the next target into the action
the env's action mode expects, from the state the env reported, so the env is driven through
its normal interface only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.sim import robot_model as rm
from dexroam_train.sim.recorder import EpisodeRecorder

if TYPE_CHECKING:
    from dexroam_train.sim.env import DexRoamSimEnv

_r, _p, _y = rm.HAND_MOUNT_RPY
HAND_MOUNT = geo.rot_z(np.array(_y)) @ geo.rot_y(np.array(_p)) @ geo.rot_x(np.array(_r))
"""Flange -> hand frame rotation (the model's mount, URDF rpy)."""

ARMS = ("arm_left", "arm_right")
HANDS = ("hand_left", "hand_right")


@dataclass(frozen=True)
class Target:
    """An operator's absolute intent at one instant."""

    arms: dict[str, np.ndarray]  # {arm: (4, 4)} flange pose in the base frame
    torso: np.ndarray  # (4, 4) in the base frame
    hands: dict[str, np.ndarray]  # {hand: (12,)} joint targets, SDK order
    head: np.ndarray  # (2,) yaw, pitch
    base: np.ndarray  # (3,) x, y, yaw in the world

    def with_arm(self, arm: str, pose: np.ndarray) -> Target:
        return replace(self, arms={**self.arms, arm: np.asarray(pose, dtype=np.float64)})

    def with_hand(self, hand: str, joints: np.ndarray) -> Target:
        return replace(self, hands={**self.hands, hand: np.asarray(joints, dtype=np.float64)})


def min_jerk(s: float) -> float:
    """The minimum-jerk time scaling of s in [0, 1] (zero velocity and acceleration at the ends)."""
    s = float(np.clip(s, 0.0, 1.0))
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def interpolate_pose(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Translation linear, rotation SLERP, at fraction s."""
    R = geo.slerp_between(a[:3, :3], b[:3, :3], np.array(s))
    return geo.make_pose(R, (1.0 - s) * a[:3, 3] + s * b[:3, 3])


def interpolate(a: Target, b: Target, s: float) -> Target:
    base = a.base + s * np.array(
        [*(b.base[:2] - a.base[:2]), geo.wrap_angle(b.base[2] - a.base[2])]
    )
    return Target(
        arms={k: interpolate_pose(a.arms[k], b.arms[k], s) for k in ARMS},
        torso=interpolate_pose(a.torso, b.torso, s),
        hands={k: (1.0 - s) * a.hands[k] + s * b.hands[k] for k in HANDS},
        head=(1.0 - s) * a.head + s * b.head,
        base=base,
    )


class SmoothNoise:
    """Operator tremor: low-pass filtered Gaussian noise, one channel per dimension."""

    def __init__(self, rng: np.random.Generator, dim: int, sigma: float, smoothing: float = 0.85):
        self.rng, self.sigma, self.smoothing = rng, sigma, smoothing
        self.value = np.zeros(dim)
        # the stationary std of x' = a x + sqrt(1 - a^2) sigma n is sigma
        self._gain = np.sqrt(1.0 - smoothing**2) * sigma

    def __call__(self) -> np.ndarray:
        self.value = self.smoothing * self.value + self._gain * self.rng.standard_normal(
            self.value.shape
        )
        return self.value.copy()


def jitter_pose(T: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """T moved by offset[:3] (m, base frame) and rotated by the rotation vector offset[3:]."""
    R = (
        geo.rot_z(np.array(offset[5]))
        @ geo.rot_y(np.array(offset[4]))
        @ geo.rot_x(np.array(offset[3]))
    )
    return geo.make_pose(R @ T[:3, :3], T[:3, 3] + offset[:3])


def encode_action(
    space: ActionSpace, state: np.ndarray, target: Target, base_delta: np.ndarray
) -> np.ndarray:
    """The 56-D action that asks for `target` from `state` (53-D, as the env reported it):
    arm/torso slots dT = T_state^-1 T_target (relative mode) or T_target (absolute), hands and
    head the targets, base the planar motion `base_delta` in the current base frame."""
    st = layout.split_state(np.asarray(state, dtype=np.float64))
    parts: dict[str, np.ndarray] = {}
    for name in layout.POSE_COMPONENTS:
        goal = target.torso if name == "torso" else target.arms[name]
        if space.is_relative(name):
            goal = geo.relative(geo.pose9_to_matrix(st[name]), goal)
        parts[name] = geo.matrix_to_pose9(goal)
    parts.update({k: target.hands[k] for k in HANDS})
    parts["head"] = target.head
    parts["base"] = np.asarray(base_delta, dtype=np.float64)
    return layout.join_action(parts)


@dataclass(frozen=True)
class OperatorStyle:
    """How the simulated operator deviates from the plan (all seeded)."""

    speed: tuple[float, float] = (0.85, 1.2)  # per-episode factor on every duration
    segment_speed: float = 0.1  # +- per-segment factor on top
    tremor_m: float = 0.001  # smooth hand tremor, position std (m)
    tremor_rad: float = 0.004  # and rotation std (rad)
    aim_error_m: float = 0.005  # first approach to a grasp misses by this std (m), then corrects
    pause_probability: float = 0.35  # chance of a pause between phases
    pause_s: tuple[float, float] = (0.2, 0.8)
    head_noise_rad: float = 0.02


class ScriptedTeleoperator:
    """Drives an env, right after `reset`, through one task script; records every frame."""

    def __init__(self, env: DexRoamSimEnv, rng: np.random.Generator, style: OperatorStyle):
        self.env, self.rng, self.style = env, rng, style
        self.speed = rng.uniform(*style.speed)
        self.tremor = {
            arm: (
                SmoothNoise(rng, 3, style.tremor_m),
                SmoothNoise(rng, 3, style.tremor_rad),
            )
            for arm in rm.ARMS
        }
        state = layout.split_state(env.exact_state())
        self.current = Target(
            arms=env.ee_poses(),
            torso=env.torso_pose(),
            hands={h: state[h].copy() for h in ("hand_left", "hand_right")},
            head=state["head"].copy(),
            base=env.base_pose(),
        )
        self.commanded_base = env.base_pose()  # what the operator's own base commands add up to
        self.recorder = EpisodeRecorder(env)
        self.info: dict = {}
        self.phases: list[str] = []
        self.done = False

    # ------------------------------------------------------------------ motions
    def start(self, observation: dict) -> None:
        self.recorder.record(observation)

    def go(self, goal: Target, seconds: float, phase: str) -> None:
        """Move to `goal` along a minimum-jerk path in about `seconds`."""
        self.phases.append(phase)
        scale = self.speed * (1.0 + self.rng.uniform(-1, 1) * self.style.segment_speed)
        steps = max(1, int(round(seconds * scale * self.env.control_hz)))
        start = self.current
        for k in range(steps):
            if self.done:
                return
            self._step(interpolate(start, goal, min_jerk((k + 1) / steps)))
        self.current = goal

    def hold(self, seconds: float, phase: str = "hold") -> None:
        self.go(self.current, seconds, phase)

    def maybe_pause(self) -> None:
        if self.rng.uniform() < self.style.pause_probability:
            self.hold(self.rng.uniform(*self.style.pause_s), "pause")

    def approach(self, goal: Target, arms: tuple[str, ...], seconds: float, phase: str) -> None:
        """Go to `goal` the way an operator does: aim, miss by a few millimetres (and stop a
        little high), pause, correct."""
        missed = goal
        for arm in arms:
            error = self.rng.normal(0.0, self.style.aim_error_m, 3)
            error[2] = abs(error[2]) + 0.003
            missed = missed.with_arm(arm, jitter_pose(goal.arms[arm], np.r_[error, 0, 0, 0]))
        self.go(missed, seconds, phase)
        self.hold(self.rng.uniform(0.1, 0.4), "pause")
        self.go(goal, 0.5, f"{phase}_correction")

    def _step(self, target: Target) -> None:
        arms = {}
        for arm, (position, rotation) in self.tremor.items():
            arms[arm] = jitter_pose(target.arms[arm], np.r_[position(), rotation()])
        noisy = replace(target, arms=arms)
        delta = geo.planar_delta_xyyaw(self.commanded_base, target.base)
        self.commanded_base = target.base.copy()
        action = encode_action(self.env.action_space_decoder, self.env.exact_state(), noisy, delta)
        observation, _, terminated, truncated, self.info = self.env.step(action)
        self.recorder.record(observation)
        self.done = terminated or truncated

    # ------------------------------------------------------------------ scene helpers
    def to_base(self, world_pose: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """A world pose in the base frame (of the measured base, or of planar pose `base`)."""
        frame = (
            self.env.binding.base_pose(self.env.data)
            if base is None
            else geo.planar_to_matrix(base)
        )
        return geo.relative(frame, world_pose)

    @staticmethod
    def flange_for(point_in_hand: np.ndarray, at: np.ndarray, R_flange: np.ndarray) -> np.ndarray:
        """World flange pose that puts `point_in_hand` (hand frame) at world point `at`."""
        R_hand = R_flange @ HAND_MOUNT
        return geo.make_pose(R_flange, at - R_hand @ point_in_hand)

    def look_at(self, point_world: np.ndarray) -> np.ndarray:
        """Head (yaw, pitch) that points the head's forward axis at a world point."""
        d = self.env.data
        head = d.xpos[self.env.model.body("head_link").id]
        local = geo.inverse(self.env.binding.base_pose(d))[:3, :3] @ (point_world - head)
        yaw = np.arctan2(local[1], local[0])
        pitch = np.arctan2(-local[2], np.hypot(local[0], local[1]))
        noise = self.rng.normal(0.0, self.style.head_noise_rad, 2)
        return np.clip(
            np.array([yaw, pitch]) + noise, layout.HEAD_LIMITS[:, 0], layout.HEAD_LIMITS[:, 1]
        )
