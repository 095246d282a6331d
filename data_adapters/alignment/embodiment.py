"""Embodiment alignment of the body, as the public DexRoam alignment computes it.

Input: recorder poses (already z-up: x forward, y left, z up; row-major 4x4, see
docs/human_capture_format.md). Per frame i:

1. Root frame F_H: front = horizontal projection (z zeroed, normalized) of a local axis (the
   stored local z = native +Y) of the `hips` joint; if it is (near) vertical or not finite, the
   same of `chest`; else the previous frame's front (the first frame: (1, 0, 0)). left =
   up x front, front = left x up, R_H = [left | up | front] (root x left, y up, z front),
   origin = hips position dropped onto the floor (z := 0).
2. Chassis (x, y, yaw): the root's displacement in the previous root frame, mapped to base axes
   by A = BASE_FROM_HUMAN_ROOT ((l, u, f) -> (f, l, u)), accumulated with the heading change
   about +z; yaw accumulates (not wrapped). Zero at frame 0.
3. Torso / arm end effectors: position A R_H^T (p_joint - o_H), rotation A R_H^T R_joint C K
   with a fixed rotation C per component (and an extra correction K for the arms), from the
   body-tracking `chest`, `left-hand-wrist-twist` and `right-hand-wrist-twist` joints.
4. Head [yaw, pitch] of A R_H^T R_head: yaw = atan2(R10, R00), pitch = asin(-R20), wrapped to
   [-pi, pi); optionally clipped to the head's joint limits (off by default, as the public code).

The constants are the default embodiment config (conf/embodiment/s1.yaml); a per-operator copy
can change them (and add a position scale / offset). Everything is vectorized over frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout

POSE_COMPONENTS = ("torso", "arm_left", "arm_right")
"""Robot pose components fed by a body joint; the head is fed by the headset."""

BASE_FROM_HUMAN_ROOT = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""A: (left, up, front) in the human root frame -> (front, left, up) in the robot base frame."""

UP = np.array([0.0, 0.0, 1.0])
_DEGENERATE = 1e-9  # a horizontal projection this short has no direction


def _embodiment_conf_dir() -> Path:
    """The packaged conf/embodiment folder (works from an editable install and a wheel)."""
    from importlib.resources import files

    return Path(str(files("dexroam_train.conf"))) / "embodiment"


def _rotation(value: Any, what: str) -> np.ndarray:
    R = np.asarray(value, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"{what}: rotation must be 3x3 (rows), got shape {R.shape}")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.999:
        raise ValueError(f"{what}: not a proper rotation matrix: {R.tolist()}")
    return R


def _vector(value: Any, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f"{what}: expected 3 numbers, got {np.asarray(value).tolist()}")
    return v


@dataclass
class ComponentCalibration:
    """One robot pose component from one body joint: rotation A R_H^T R_joint C K and position
    position_scale * A R_H^T (p_joint - o_H) + offset (base axes, metres)."""

    joint: str
    rotation: np.ndarray  # C
    correction: np.ndarray = field(default_factory=lambda: np.eye(3))  # K
    position_scale: float = 1.0
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_dict(cls, d: dict[str, Any], what: str) -> ComponentCalibration:
        d = dict(d or {})
        unknown = set(d) - {"joint", "rotation", "correction", "position_scale", "offset"}
        if unknown:
            raise ValueError(f"{what}: unknown keys {sorted(unknown)}")
        if "joint" not in d or "rotation" not in d:
            raise ValueError(f"{what}: needs `joint` and `rotation`")
        return cls(
            joint=str(d["joint"]),
            rotation=_rotation(d["rotation"], f"{what}.rotation"),
            correction=_rotation(d.get("correction") or np.eye(3), f"{what}.correction"),
            position_scale=float(d.get("position_scale", 1.0)),
            offset=_vector(d.get("offset", [0, 0, 0]), f"{what}.offset"),
        )

    @property
    def link_rotation(self) -> np.ndarray:
        """C K: the joint frame -> robot link frame rotation."""
        return self.rotation @ self.correction

    def to_dict(self) -> dict[str, Any]:
        return {
            "joint": self.joint,
            "rotation": self.rotation.tolist(),
            "correction": self.correction.tolist(),
            "position_scale": self.position_scale,
            "offset": self.offset.tolist(),
        }


@dataclass
class EmbodimentConfig:
    """Root-frame rule, base axes, per-component constants and the head switch
    (conf/embodiment/s1.yaml holds the public values)."""

    forward_joints: tuple[str, ...] = ("hips", "chest")
    forward_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    default_front: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    origin_joint: str = "hips"
    ground_z: float = 0.0
    base_from_root: np.ndarray = field(default_factory=lambda: BASE_FROM_HUMAN_ROOT.copy())
    components: dict[str, ComponentCalibration] = field(default_factory=dict)
    head_clip: bool = False
    head_limits: np.ndarray = field(default_factory=lambda: layout.HEAD_LIMITS.copy())
    name: str = "custom"

    @classmethod
    def from_dict(cls, d: dict[str, Any], name: str = "custom") -> EmbodimentConfig:
        d = dict(d)
        known = {
            "forward_joints",
            "forward_axis",
            "default_front",
            "origin_joint",
            "ground_z",
            "base_from_root",
            "components",
            "head_clip",
            "head_limits",
            "name",
        }
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"embodiment {name!r}: unknown keys {sorted(unknown)}")
        comps = dict(d.get("components") or {})
        if set(comps) != set(POSE_COMPONENTS):
            raise ValueError(
                f"embodiment {name!r}: components must be {POSE_COMPONENTS}, got {sorted(comps)}"
            )
        limits = d.get("head_limits")
        limits = layout.HEAD_LIMITS.copy() if limits is None else np.asarray(limits, float)
        if limits.shape != (2, 2):
            raise ValueError(
                f"embodiment {name!r}: head_limits must be [[yaw_lo, yaw_hi], "
                f"[pitch_lo, pitch_hi]], got shape {limits.shape}"
            )
        forward = list(d.get("forward_joints") or ["hips", "chest"])
        if not forward:
            raise ValueError(f"embodiment {name!r}: forward_joints must name at least one joint")
        return cls(
            forward_joints=tuple(str(j) for j in forward),
            forward_axis=_vector(d.get("forward_axis", [0, 0, 1]), f"{name}.forward_axis"),
            default_front=_vector(d.get("default_front", [1, 0, 0]), f"{name}.default_front"),
            origin_joint=str(d.get("origin_joint", "hips")),
            ground_z=float(d.get("ground_z", 0.0)),
            base_from_root=_rotation(
                d.get("base_from_root", BASE_FROM_HUMAN_ROOT), f"{name}.base_from_root"
            ),
            components={
                c: ComponentCalibration.from_dict(comps[c], f"{name}.components.{c}")
                for c in POSE_COMPONENTS
            },
            head_clip=bool(d.get("head_clip", False)),
            head_limits=limits,
            name=str(d.get("name", name)),
        )

    @classmethod
    def load(cls, name_or_path: str | Path = "s1") -> EmbodimentConfig:
        """`conf/embodiment/<name>.yaml` (packaged) or a YAML file path."""
        import yaml

        path = Path(name_or_path)
        conf_dir = _embodiment_conf_dir()
        if not path.suffix:
            path = conf_dir / f"{name_or_path}.yaml"
        if not path.is_file():
            known = sorted(p.stem for p in conf_dir.glob("*.yaml"))
            raise FileNotFoundError(
                f"embodiment config {name_or_path!r} not found ({path}); packaged: {known}"
            )
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        return cls.from_dict(data, name=path.stem)

    @classmethod
    def resolve(cls, value: str | dict | EmbodimentConfig | None) -> EmbodimentConfig:
        """A config from a name/path, a mapping (overrides on top of s1), or a config."""
        if isinstance(value, EmbodimentConfig):
            return value
        if value is None:
            return cls.load("s1")
        if isinstance(value, dict):
            base = cls.load("s1").to_dict()
            base.update(value)
            return cls.from_dict(base, name=str(value.get("name", "custom")))
        return cls.load(str(value))

    @property
    def required_joints(self) -> tuple[str, ...]:
        """Body joints the alignment reads (a capture missing one is refused)."""
        names = [
            *self.forward_joints,
            self.origin_joint,
            *(c.joint for c in self.components.values()),
        ]
        return tuple(dict.fromkeys(names))

    def to_dict(self) -> dict[str, Any]:
        """JSON-serializable (recorded in the episode metadata)."""
        return {
            "name": self.name,
            "forward_joints": list(self.forward_joints),
            "forward_axis": self.forward_axis.tolist(),
            "default_front": self.default_front.tolist(),
            "origin_joint": self.origin_joint,
            "ground_z": self.ground_z,
            "base_from_root": self.base_from_root.tolist(),
            "components": {c: k.to_dict() for c, k in self.components.items()},
            "head_clip": self.head_clip,
            "head_limits": self.head_limits.tolist(),
        }


# --------------------------------------------------------------------------- root frame
def horizontal_direction(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) vectors -> (unit horizontal directions (T, 3), valid (T,)): z zeroed, normalized;
    invalid where the projection is shorter than 1e-9 or not finite."""
    h = np.array(v, dtype=np.float64, copy=True)
    h[:, 2] = 0.0
    n = np.linalg.norm(h, axis=-1)
    ok = np.isfinite(n) & (n > _DEGENERATE)
    out = np.zeros_like(h)
    out[ok] = h[ok] / n[ok, None]
    return out, ok


@dataclass
class RootFrames:
    rotation: np.ndarray  # (T, 3, 3) R_H = [left | up | front]
    origin: np.ndarray  # (T, 3) hips on the floor
    front: np.ndarray  # (T, 3) unit, horizontal
    fallbacks: dict[str, int]  # frames whose front came from each fallback


def root_frames(
    forward_poses: list[np.ndarray], origin_pose: np.ndarray, config: EmbodimentConfig
) -> RootFrames:
    """Per-frame root frames from the forward joints' poses (in fallback order) and the origin
    joint's pose (all (T, 4, 4), z-up world)."""
    T = len(origin_pose)
    front = np.zeros((T, 3))
    have = np.zeros(T, bool)
    fallbacks: dict[str, int] = {}
    for name, pose in zip(config.forward_joints, forward_poses):
        axis = np.asarray(pose, dtype=np.float64)[:, :3, :3] @ config.forward_axis
        d, ok = horizontal_direction(axis)
        take = ok & ~have
        front[take] = d[take]
        if name != config.forward_joints[0]:
            fallbacks[name] = int(take.sum())
        have |= take
    missing = np.flatnonzero(~have)
    if len(missing):
        # previous frame's front, the default one before any frame had a front
        prev = np.maximum.accumulate(np.where(have, np.arange(T), -1))
        default, _ = horizontal_direction(config.default_front[None])
        front[missing] = np.where(
            prev[missing, None] >= 0, front[np.maximum(prev[missing], 0)], default[0]
        )
        fallbacks["previous_front"] = len(missing)
    left = np.cross(UP, front)
    left /= np.linalg.norm(left, axis=-1, keepdims=True)
    front = np.cross(left, UP)
    front /= np.linalg.norm(front, axis=-1, keepdims=True)
    R = np.stack([left, np.broadcast_to(UP, left.shape), front], axis=-1)
    origin = np.array(origin_pose[:, :3, 3], dtype=np.float64, copy=True)
    origin[:, 2] = config.ground_z
    return RootFrames(R, origin, front, fallbacks)


def chassis_poses(
    root: RootFrames, base_from_root: np.ndarray = BASE_FROM_HUMAN_ROOT
) -> np.ndarray:
    """(T, 3) planar (x, y, yaw) of the root relative to the first frame's root, accumulated step
    by step as the public alignment does (yaw not wrapped)."""
    R, o, f = root.rotation, root.origin, root.front
    T = len(o)
    out = np.zeros((T, 3))
    if T < 2:
        return out
    step = np.einsum("ij,tkj,tk->ti", base_from_root, R[:-1], o[1:] - o[:-1])  # A R^T dp
    f0, f1 = f[:-1], f[1:]
    dyaw = geo.wrap_angle(np.arctan2(np.cross(f0, f1) @ UP, np.sum(f0 * f1, axis=-1)))
    yaw = np.concatenate([[0.0], np.cumsum(dyaw)])
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])  # heading before each step
    out[1:, 0] = np.cumsum(c * step[:, 0] - s * step[:, 1])
    out[1:, 1] = np.cumsum(s * step[:, 0] + c * step[:, 1])
    out[:, 2] = yaw
    return out


def component_poses(
    root: RootFrames,
    joint_pose: np.ndarray,
    cal: ComponentCalibration,
    base_from_root: np.ndarray = BASE_FROM_HUMAN_ROOT,
) -> np.ndarray:
    """(T, 4, 4) robot link poses in the base (human root) frame from world joint poses."""
    J = np.asarray(joint_pose, dtype=np.float64)
    M = base_from_root @ np.swapaxes(root.rotation, -1, -2)  # (T, 3, 3) world -> base axes
    p = np.einsum("tij,tj->ti", M, J[:, :3, 3] - root.origin)
    return geo.make_pose(M @ J[:, :3, :3] @ cal.link_rotation, cal.position_scale * p + cal.offset)


def head_yaw_pitch(
    root: RootFrames, head_pose: np.ndarray, base_from_root: np.ndarray = BASE_FROM_HUMAN_ROOT
) -> np.ndarray:
    """(T, 2) [yaw, pitch] of the headset in the base frame, each wrapped to [-pi, pi)."""
    M = base_from_root @ np.swapaxes(root.rotation, -1, -2)
    R = M @ np.asarray(head_pose, dtype=np.float64)[:, :3, :3]
    yaw, pitch = geo.yaw_pitch_of(R)
    return geo.wrap_angle(np.stack([yaw, pitch], axis=-1))


@dataclass
class BodyAlignment:
    """Robot-space absolute trajectories from the human body (all (T, ...))."""

    root: RootFrames
    base_pose: np.ndarray  # (T, 3) chassis x, y, yaw (accumulated)
    torso: np.ndarray  # (T, 4, 4) in the base frame
    arm_left: np.ndarray
    arm_right: np.ndarray
    head: np.ndarray  # (T, 2) yaw, pitch (rad)
    head_clipped: int  # frames where clipping changed a head angle (0 when clipping is off)


def align_body(
    joints: dict[str, np.ndarray], head: np.ndarray, config: EmbodimentConfig
) -> BodyAlignment:
    """Embodiment alignment from world poses (T, 4, 4): `joints` maps body joint names (at least
    `config.required_joints`) to their poses, `head` is the headset pose."""
    A = config.base_from_root
    root = root_frames(
        [joints[j] for j in config.forward_joints], joints[config.origin_joint], config
    )
    poses = {c: component_poses(root, joints[k.joint], k, A) for c, k in config.components.items()}
    raw_head = head_yaw_pitch(root, head, A)
    head_cmd, clipped = raw_head, 0
    if config.head_clip:
        head_cmd = np.clip(raw_head, config.head_limits[:, 0], config.head_limits[:, 1])
        clipped = int(np.any(head_cmd != raw_head, axis=-1).sum())
    return BodyAlignment(
        root=root, base_pose=chassis_poses(root, A), head=head_cmd, head_clipped=clipped, **poses
    )
