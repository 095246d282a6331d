"""The unified 53-D state and 56-D action spaces (the public DexRoam release's layout).

This module is the single owner of the layout, written as one table of components: name, slice,
kind (pose9 | joints | planar), whether an action component is a relative motion or an absolute
target, units, dimension names, joint limits, and the GR00T modality key the DexRoam GR00T
fine-tune gives it. A `Layout` is such a table; `DEXROAM` is the robot's. The encoder and decoder
(`action_space.ActionSpace`), the modality configs, the episode checks, the client's keys and the
docs' table are derived from it, so a new component is one row here (CONTRIBUTING.md lists the
few other files that carry data for it).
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
    # The key of this part in the DexRoam GR00T modality config (video/state/action keys).
    gr00t_key: str = ""
    # (dim, 2) lower/upper joint limits (joints only): actions are clipped to them, recorded
    # values far outside them are refused.
    limits: tuple[tuple[float, float], ...] | None = None
    description: str = ""  # for the docs' table

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)

    @property
    def dim(self) -> int:
        return self.stop - self.start

    @property
    def names(self) -> list[str]:
        return [f"{self.name}.{d}" for d in self.dim_names]

    @property
    def limit_array(self) -> np.ndarray | None:
        return None if self.limits is None else np.asarray(self.limits, dtype=np.float64)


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


@dataclass(frozen=True)
class Row:
    """One row of a layout table before the slices are laid out."""

    name: str
    kind: Kind
    semantics: Semantics
    units: str
    dim_names: tuple[str, ...]
    gr00t_key: str
    limits: np.ndarray | None = None
    description: str = ""


@dataclass(frozen=True)
class Layout:
    """A state and an action vector, each a tuple of components in concatenation order."""

    state: tuple[Component, ...]
    action: tuple[Component, ...]

    @classmethod
    def from_rows(cls, state: list[Row], action: list[Row]) -> Layout:
        return cls(_lay_out(state), _lay_out(action))

    @property
    def state_dim(self) -> int:
        return self.state[-1].stop

    @property
    def action_dim(self) -> int:
        return self.action[-1].stop

    def state_component(self, name: str) -> Component:
        return _named(self.state, name, "state")

    def action_component(self, name: str) -> Component:
        return _named(self.action, name, "action")

    def has_state(self, name: str) -> bool:
        return any(c.name == name for c in self.state)

    @property
    def pose_components(self) -> tuple[str, ...]:
        """Components held as 4x4 poses in trajectories (pose9 in the vectors)."""
        return tuple(c.name for c in self.state if c.kind == "pose9")

    @property
    def joint_components(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.state if c.kind == "joints")

    @property
    def planar_components(self) -> tuple[str, ...]:
        """Action components of planar motion (dx, dy, dtheta in the current frame)."""
        return tuple(c.name for c in self.action if c.kind == "planar")

    def split_state(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return split(state, self.state)

    def split_action(self, action: np.ndarray) -> dict[str, np.ndarray]:
        return split(action, self.action)

    def join_state(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        return join(parts, self.state)

    def join_action(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        return join(parts, self.action)


def _lay_out(rows: list[Row]) -> tuple[Component, ...]:
    out, start = [], 0
    for r in rows:
        limits = None if r.limits is None else tuple(tuple(map(float, lim)) for lim in r.limits)
        stop = start + len(r.dim_names)
        out.append(
            Component(
                r.name,
                start,
                stop,
                r.kind,
                r.semantics,
                r.units,
                r.dim_names,
                r.name,
                r.gr00t_key,
                limits,
                r.description,
            )
        )
        start = stop
    return tuple(out)


def _named(components: tuple[Component, ...], name: str, which: str) -> Component:
    for c in components:
        if c.name == name:
            return c
    raise KeyError(f"no {which} component {name!r}; expected one of {[c.name for c in components]}")


def _pose(name: str, semantics: Semantics, gr00t_key: str, description: str) -> Row:
    return Row(name, "pose9", semantics, "m, rot6d", _POSE9, gr00t_key, None, description)


def _hand(side: str, description: str) -> Row:
    return Row(
        f"hand_{side}",
        "joints",
        "absolute",
        "rad",
        XHAND_JOINTS,
        f"{side}_dex_hand",
        XHAND_LIMITS,
        description,
    )


def _head(description: str) -> Row:
    return Row("head", "joints", "absolute", "rad", _HEAD, "head_joint", HEAD_LIMITS, description)


DEXROAM = Layout.from_rows(
    state=[
        _pose("arm_left", "absolute", "left_arm", "left arm end-effector pose, base frame"),
        _pose("arm_right", "absolute", "right_arm", "right arm end-effector pose, base frame"),
        _pose("torso", "absolute", "torso", "torso pose, base frame"),
        _hand("left", "left XHand joints, SDK order"),
        _hand("right", "right XHand joints"),
        _head("head yaw, pitch"),
    ],
    action=[
        _hand("left", "left XHand joint targets, next step"),
        _hand("right", "right XHand joint targets, next step"),
        _pose("arm_left", "relative", "left_arm", "left arm dT = T_t^-1 T_{t+1}, own frame"),
        _pose("arm_right", "relative", "right_arm", "right arm dT, own frame"),
        _pose("torso", "relative", "torso", "torso dT, own frame"),
        _head("head yaw, pitch targets, next step"),
        Row(
            "base",
            "planar",
            "relative",
            "m, m, rad",
            _PLANAR,
            "mobile_relative",
            None,
            "base motion in the current base frame",
        ),
    ],
)
"""The DexRoam robot's layout (the public release's 53-D state / 56-D action)."""

STATE_COMPONENTS: tuple[Component, ...] = DEXROAM.state
ACTION_COMPONENTS: tuple[Component, ...] = DEXROAM.action
STATE_DIM = DEXROAM.state_dim  # 53
ACTION_DIM = DEXROAM.action_dim  # 56

STATE = {c.name: c for c in STATE_COMPONENTS}
ACTION = {c.name: c for c in ACTION_COMPONENTS}

POSE_COMPONENTS = DEXROAM.pose_components  # ("arm_left", "arm_right", "torso")
HAND_COMPONENTS = ("hand_left", "hand_right")


def markdown_table(layout: Layout = DEXROAM) -> str:
    """The docs' table of both spaces (README.md holds this text; a test keeps them equal)."""
    lines = [
        f"| `{STATE_KEY}` ({layout.state_dim}) | | `{ACTION_KEY}` ({layout.action_dim}) | |",
        "|---|---|---|---|",
    ]
    rows = max(len(layout.state), len(layout.action))
    for i in range(rows):
        cells = []
        for comps in (layout.state, layout.action):
            if i >= len(comps):
                cells += ["", ""]
                continue
            c = comps[i]
            cells.append(f"{c.start}:{c.stop} `{c.name}`: {c.description} ({c.units})")
            cells.append(c.semantics)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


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
