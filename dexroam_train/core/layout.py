"""The unified 53-D state and 56-D action spaces (the public DexRoam release's layout).

This module is the single owner of the layout: component names, slices, units, and whether a
component is absolute or relative. Everything else (writers, policies, metrics, the action
decoder) imports from here instead of hard-coding a slice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Kind = Literal["pose9", "joints", "planar"]
Semantics = Literal["absolute", "relative"]

STATE_KEY = "observation.state"
ACTION_KEY = "action"
IMAGE_KEYS = ("observation.images.head_stereo_left", "observation.images.head_stereo_right")
IMAGE_HEIGHT = 480
IMAGE_WIDTH = 640

ROT6D_NAMES = ("r00", "r01", "r02", "r10", "r11", "r12")  # first two ROWS of R, see geometry


@dataclass(frozen=True)
class Component:
    """One body component inside a flat vector."""

    name: str
    start: int
    stop: int
    kind: Kind
    semantics: Semantics
    units: str
    dim_names: tuple[str, ...]
    # Group used by metrics and reports ("arm_left", "hand_right", ...).
    group: str

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)

    @property
    def dim(self) -> int:
        return self.stop - self.start

    @property
    def names(self) -> list[str]:
        return [f"{self.name}.{d}" for d in self.dim_names]


XHAND_JOINTS = (
    "thumb_bend_joint",
    "thumb_rota_joint1",
    "thumb_rota_joint2",
    "index_bend_joint",
    "index_joint1",
    "index_joint2",
    "mid_joint1",
    "mid_joint2",
    "ring_joint1",
    "ring_joint2",
    "pinky_joint1",
    "pinky_joint2",
)
"""XHand1 joints in SDK order (the real XHand URDF's joint order and limits)."""

XHAND_LIMITS = np.array(
    [
        [0.0, 1.832],
        [-0.698, 1.57],
        [0.0, 1.57],
        [-0.174, 0.174],
        [0.0, 1.919],
        [0.0, 1.919],
        [0.0, 1.919],
        [0.0, 1.919],
        [0.0, 1.919],
        [0.0, 1.919],
        [0.0, 1.919],
        [0.0, 1.919],
    ],
    dtype=np.float64,
)
"""(12, 2) lower/upper joint limits in rad, SDK order; identical for both hands."""

HEAD_YAW_LIMIT = 1.57
HEAD_PITCH_LIMIT = 1.22
HEAD_LIMITS = np.array([[-HEAD_YAW_LIMIT, HEAD_YAW_LIMIT], [-HEAD_PITCH_LIMIT, HEAD_PITCH_LIMIT]])

_POSE9 = ("x", "y", "z") + ROT6D_NAMES
_HEAD = ("yaw", "pitch")
_PLANAR = ("dx", "dy", "dtheta")


def _build(
    spec: list[tuple[str, Kind, Semantics, str, tuple[str, ...], str]],
) -> tuple[Component, ...]:
    out, start = [], 0
    for name, kind, sem, units, dims, group in spec:
        out.append(Component(name, start, start + len(dims), kind, sem, units, dims, group))
        start += len(dims)
    return tuple(out)


STATE_COMPONENTS: tuple[Component, ...] = _build(
    [
        ("arm_left", "pose9", "absolute", "m, rot6d", _POSE9, "arm_left"),
        ("arm_right", "pose9", "absolute", "m, rot6d", _POSE9, "arm_right"),
        ("torso", "pose9", "absolute", "m, rot6d", _POSE9, "torso"),
        ("hand_left", "joints", "absolute", "rad", XHAND_JOINTS, "hand_left"),
        ("hand_right", "joints", "absolute", "rad", XHAND_JOINTS, "hand_right"),
        ("head", "joints", "absolute", "rad", _HEAD, "head"),
    ]
)

ACTION_COMPONENTS: tuple[Component, ...] = _build(
    [
        ("hand_left", "joints", "absolute", "rad", XHAND_JOINTS, "hand_left"),
        ("hand_right", "joints", "absolute", "rad", XHAND_JOINTS, "hand_right"),
        ("arm_left", "pose9", "relative", "m, rot6d", _POSE9, "arm_left"),
        ("arm_right", "pose9", "relative", "m, rot6d", _POSE9, "arm_right"),
        ("torso", "pose9", "relative", "m, rot6d", _POSE9, "torso"),
        ("head", "joints", "absolute", "rad", _HEAD, "head"),
        ("base", "planar", "relative", "m, m, rad", _PLANAR, "base"),
    ]
)

STATE_DIM = STATE_COMPONENTS[-1].stop  # 53
ACTION_DIM = ACTION_COMPONENTS[-1].stop  # 56

STATE = {c.name: c for c in STATE_COMPONENTS}
ACTION = {c.name: c for c in ACTION_COMPONENTS}

POSE_COMPONENTS = ("arm_left", "arm_right", "torso")
HAND_COMPONENTS = ("hand_left", "hand_right")


def state_names() -> list[str]:
    """Per-dimension feature names of `observation.state` (53)."""
    return [n for c in STATE_COMPONENTS for n in c.names]


def action_names() -> list[str]:
    """Per-dimension feature names of `action` (56)."""
    return [n for c in ACTION_COMPONENTS for n in c.names]


def dim_unit(component: Component, dim_name: str) -> str:
    """The unit of one named dimension of `component` ("m", "rad", or "" for rot6d entries)."""
    if component.kind == "pose9":
        return "m" if dim_name in ("x", "y", "z") else ""
    if component.kind == "planar":
        return "rad" if dim_name == "dtheta" else "m"
    return component.units


def action_dim_unit(name: str) -> str:
    """Unit of an action dimension named as in `action_names()`, e.g. "arm_left.x" -> "m"."""
    component, dim_name = name.split(".", 1)
    return dim_unit(ACTION[component], dim_name)


def state_slice(name: str) -> slice:
    return STATE[name].slice


def action_slice(name: str) -> slice:
    return ACTION[name].slice


def split(vector: np.ndarray, components: tuple[Component, ...]) -> dict[str, np.ndarray]:
    """Split (..., D) into {component: (..., d)} views."""
    expected = components[-1].stop
    if vector.shape[-1] != expected:
        raise ValueError(f"expected last dimension {expected}, got shape {tuple(vector.shape)}")
    return {c.name: vector[..., c.slice] for c in components}


def split_state(state: np.ndarray) -> dict[str, np.ndarray]:
    return split(state, STATE_COMPONENTS)


def split_action(action: np.ndarray) -> dict[str, np.ndarray]:
    return split(action, ACTION_COMPONENTS)


def join(parts: dict[str, np.ndarray], components: tuple[Component, ...]) -> np.ndarray:
    """Inverse of `split`: concatenate components in layout order, checking every width."""
    missing = [c.name for c in components if c.name not in parts]
    if missing:
        raise KeyError(f"missing components {missing}")
    arrays = []
    for c in components:
        a = np.asarray(parts[c.name])
        if a.shape[-1] != c.dim:
            raise ValueError(f"component {c.name!r} needs width {c.dim}, got {a.shape}")
        arrays.append(a)
    return np.concatenate(arrays, axis=-1)


def join_state(parts: dict[str, np.ndarray]) -> np.ndarray:
    return join(parts, STATE_COMPONENTS)


def join_action(parts: dict[str, np.ndarray]) -> np.ndarray:
    return join(parts, ACTION_COMPONENTS)


# Data sources. The mixture loader puts `SOURCE_ID_KEY` (int64, index into SOURCES) in every
# batch; policies map it to an embodiment id by config. Stock lerobot-train batches lack it:
# policies then assume "robot".
SOURCES = ("robot", "human")
SOURCE_ID_KEY = "source_id"


def source_id(source: str) -> int:
    if source not in SOURCES:
        raise ValueError(f"unknown source {source!r}; expected one of {SOURCES}")
    return SOURCES.index(source)
