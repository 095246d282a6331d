"""The seam between every input format and the LeRobot writer.

An `Episode` holds absolute per-component trajectories in robot space (arm and torso poses in the
robot base / human root frame, hand and head joints, planar base motion), the stereo frames, the
timestamps and metadata. Readers (DexRoam HDF5, human capture, robot teleop) produce episodes;
only `alignment.action_semantic` turns an episode into 53-D states and 56-D actions; only
`lerobot_writer` touches LeRobot's write API.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dexroam_train.core.layout import DEXROAM, IMAGE_KEYS

JOINT_UNIT_MARGIN = 0.35  # rad (20 deg) beyond the joint limits that recorded values may reach


class JointUnitError(ValueError):
    """A joint value no real joint reaches; `field` (hand_left | hand_right | head) and `frame`."""

    def __init__(self, field: str, frame: int, message: str) -> None:
        super().__init__(message)
        self.field, self.frame = field, frame


LEFT_VIEW, RIGHT_VIEW = IMAGE_KEYS


def looks_like_degrees(value: np.ndarray, limits: np.ndarray, margin: float) -> bool:
    """True when (T, J) joint values fit the limits read in degrees but not in radians: some value
    is beyond the radian range and every value is within the degree range (plus the margin)."""
    deg_lo = np.rad2deg(limits[:, 0] - margin)
    deg_hi = np.rad2deg(limits[:, 1] + margin)
    within_deg = bool(((value >= deg_lo) & (value <= deg_hi)).all())
    beyond_rad = bool((np.abs(value) > np.abs(limits).max() + margin).any())
    return within_deg and beyond_rad


@runtime_checkable
class FrameSource(Protocol):
    """Anything indexable giving (H, W, 3) uint8 RGB frames: an ndarray, a lazy video reader."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> np.ndarray: ...


class ResampledFrames:
    """A lazy view of a frame source at given indices (nearest-neighbour temporal resampling)."""

    def __init__(self, frames: FrameSource, indices: Sequence[int]):
        self.frames = frames
        self.indices = np.asarray(indices, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> np.ndarray:
        return self.frames[int(self.indices[index])]

    def close(self) -> None:
        """Close the underlying source (e.g. a video decoder) if it can be closed."""
        close = getattr(self.frames, "close", None)
        if callable(close):
            close()


@dataclass
class Episode:
    """One demonstration in robot space, absolute trajectories, length T."""

    timestamps: np.ndarray  # (T,) seconds, strictly increasing
    arm_left: np.ndarray  # (T, 4, 4) left EE pose in the base/root frame
    arm_right: np.ndarray  # (T, 4, 4)
    torso: np.ndarray  # (T, 4, 4)
    hand_left: np.ndarray  # (T, 12) XHand joints, rad, SDK order
    hand_right: np.ndarray  # (T, 12)
    head: np.ndarray  # (T, 2) yaw, pitch (rad)
    images: dict[str, FrameSource]  # {IMAGE_KEY: frames}, RGB uint8
    task: str
    source: str  # "robot" | "human"
    # Planar base pose (x, y, yaw) in a world frame, yaw continuous (unwrapped)...
    base_pose: np.ndarray | None = None  # (T, 3)
    # ...or the recorded per-step base motion (dx, dy, dtheta) from t to t+1 (public HDF5).
    base_delta: np.ndarray | None = None  # (T, 3)
    # Recorded per-step relative poses {arm_left|arm_right|torso: (T, 4, 4)}, used as the
    # relative actions when present (public HDF5 release), instead of recomputing them.
    recorded_relative: dict[str, np.ndarray] | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    name: str = ""  # for error messages: the file the episode came from

    def __len__(self) -> int:
        return int(len(self.timestamps))

    @property
    def fps(self) -> float:
        if len(self) < 2:
            return 30.0
        return float((len(self) - 1) / (self.timestamps[-1] - self.timestamps[0]))

    def check_joint_units(
        self,
        where: str | None = None,
        margin: float = JOINT_UNIT_MARGIN,
        fields: tuple[str, ...] = ("hand_left", "hand_right", "head"),
    ) -> None:
        """Recorded joint values beyond the XHand / head range by more than `margin` (rad) are
        not motion (often degrees logged as radians, the public release's XHand unit): refuse
        them, naming the field, joint and frame. Readers of recorded joint streams call it
        (switchable there); retargeted human hands come out of an optimizer within the limits.
        `fields`: which of hand_left, hand_right, head to check."""
        where = where or self.name or "<episode>"
        for key in fields:
            limits = DEXROAM.state_component(key).limit_array
            value = np.asarray(getattr(self, key), dtype=np.float64)
            lo, hi = limits[:, 0] - margin, limits[:, 1] + margin
            bad = (value < lo) | (value > hi)
            if bad.any():
                frame, joint = np.argwhere(bad)[0].tolist()
                hint = ""
                if looks_like_degrees(value, limits, margin):
                    hint = " (the values look like degrees where radians are expected)"
                raise JointUnitError(
                    key,
                    frame,
                    f"{where}: field {key!r} joint {joint} is {value[frame, joint]:.3f} rad at "
                    f"frame {frame}, outside the range [{limits[joint, 0]:.3f}, "
                    f"{limits[joint, 1]:.3f}] rad by more than the margin {margin} rad{hint}",
                )

    def validate(self) -> None:
        """Check shapes and finiteness; raise ValueError naming the episode, field and frame."""
        T = len(self)
        where = self.name or "<episode>"
        # the layout's table: poses as (T, 4, 4), joints as (T, d), planar motion as (T, 3)
        shapes = {c.name: (T, 4, 4) if c.kind == "pose9" else (T, c.dim) for c in DEXROAM.state}
        for name in DEXROAM.planar_components:
            for key in (f"{name}_pose", f"{name}_delta"):
                if getattr(self, key) is not None:
                    shapes[key] = (T, 3)
        for key, shape in shapes.items():
            value = np.asarray(getattr(self, key))
            if value.shape != shape:
                raise ValueError(
                    f"{where}: field {key!r} has shape {value.shape}, expected {shape}"
                )
            bad = ~np.isfinite(value.reshape(T, -1)).all(axis=1)
            if bad.any():
                raise ValueError(
                    f"{where}: field {key!r} has NaN/inf at frame {int(np.argmax(bad))}"
                )
        dt = np.diff(self.timestamps)
        if (dt <= 0).any():
            i = int(np.argmax(dt <= 0))
            raise ValueError(
                f"{where}: timestamps not strictly increasing at frame {i + 1} "
                f"({self.timestamps[i]:.6f} -> {self.timestamps[i + 1]:.6f})"
            )
        for key, frames in self.images.items():
            if len(frames) != T:
                raise ValueError(
                    f"{where}: image stream {key!r} has {len(frames)} frames, expected {T}"
                )
