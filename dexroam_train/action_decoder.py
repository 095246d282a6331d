"""Predicted 56-D action chunks -> absolute robot commands.

`ActionDecoder(action_mode).decode(chunk, state)` is `ActionSpace.decode` with the clipping
switches fixed once: the decoding itself (relative poses composed from the state's pose,
absolute-mode poses orthonormalized, joints clipped to the hardware limits, the base path
integrated) lives in `dexroam_train.action_space`, next to the encoding it inverts. The
`RobotCommands` type and the chunk helpers are importable from here as well.

Only numpy, `layout` and `geometry`: this module is part of the deployment surface that loads
without the training code.
"""

from __future__ import annotations

import numpy as np

from dexroam_train.action_space import (
    ACTION_MODES,
    ActionMode,
    ActionSpace,
    RobotCommands,
    compose_relative_chunk,
    integrate_planar_chunk,
)

__all__ = [
    "ACTION_MODES",
    "ActionDecoder",
    "ActionMode",
    "RobotCommands",
    "compose_relative_chunk",
    "integrate_planar_chunk",
]


class ActionDecoder:
    """Turns (H, 56) or (B, H, 56) action chunks plus the current 53-D state into commands.

    Args:
        action_mode: "relative" (default; arm/torso slots are dT_k), "absolute" (arm/torso slots
            are absolute targets), or an `ActionSpace`, as the training dataset was written.
        clip_hands / clip_head: clip joint targets to the hardware limits from `layout`.
    """

    def __init__(
        self,
        action_mode: ActionMode | ActionSpace = "relative",
        clip_hands: bool = True,
        clip_head: bool = True,
    ):
        self.space = ActionSpace.parse(action_mode, where="ActionDecoder(action_mode)")
        self.clip_hands = clip_hands
        self.clip_head = clip_head

    @property
    def action_mode(self) -> str:
        return self.space.mode

    def decode(self, actions: np.ndarray, state: np.ndarray) -> RobotCommands:
        return self.space.decode(actions, state, self.clip_hands, self.clip_head)

    __call__ = decode
