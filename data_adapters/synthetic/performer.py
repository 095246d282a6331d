"""Who performs a simulated task: body size and speeds (`MotionParams`, a human by default, a
robot when slowed), and a human demonstrator's tracking noise and dropouts
(`DemonstratorParams`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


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
