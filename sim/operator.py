"""The pieces of a scripted operator: absolute targets, their interpolation, operator noise, and
the 56-D action that asks the env for a target (the inverse of the action decoder).

An operator thinks in absolute targets (`Target`: EE and torso poses in the base frame, hand and
head joints, the base pose in the world); `encode_action` turns the next target into the action
the env's action mode expects, from the state the env reported, so the env is driven through
its normal interface only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace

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
