"""Observation and action keys of a DexRoam robot on the wire (the servers' default mappings).

openpi clients send a flat map (``DexRoamInputs`` in the public DexRoam openpi config); Isaac-GR00T
clients send the modality layout of the DexRoam GR00T fine-tune (``astri_xhand_stereo_config``):
video, state and action keys in the order the 53-D state / 56-D action concatenate them.
"""

from __future__ import annotations

# openpi: what `WebsocketClientPolicy.infer(obs)` sends from a DexRoam robot
OPENPI_IMAGE_LEFT = "observation/images/head_stereo_left"
OPENPI_IMAGE_RIGHT = "observation/images/head_stereo_right"
OPENPI_STATE = "observation/state"
OPENPI_PROMPT = "prompt"

# Isaac-GR00T modality config (keys without the "video."/"state."/"action." prefix)
GR00T_VIDEO_KEYS = ("head_stereo_left", "head_stereo_right")
GR00T_STATE_KEYS = (
    "left_arm",
    "right_arm",
    "torso",
    "left_dex_hand",
    "right_dex_hand",
    "head_joint",
)
GR00T_STATE_DIMS = (9, 9, 9, 12, 12, 2)  # = 53
GR00T_ACTION_KEYS = (
    "left_dex_hand",
    "right_dex_hand",
    "left_arm",
    "right_arm",
    "torso",
    "head_joint",
    "mobile_relative",
)
GR00T_ACTION_DIMS = (12, 12, 9, 9, 9, 2, 3)  # = 56
GR00T_LANGUAGE_KEY = "annotation.human.task_description"
