"""Embodiment alignment of the body (paper section 3.2, DESIGN section 4).

WebXR poses (y-up, -z forward, column-major 16-float matrices) -> a z-up world -> the
pelvis-centric, ground-projected root frame F_H of the paper:

    z_H = -g/|g|,  Pi_G = I - z_H z_H^T,
    x_t = normalize(Pi_G f_pelvis,t),  y_t = z_H x x_t,
    W_T_H,t = [x_t y_t z_H Pi_G p_pelvis,t; 0 0 0 1]            (world origin on the ground)
    H_T_J,t = (W_T_H,t)^-1 W_T_J,t    for J in {chest, head, l-wrist, r-wrist}

then each component goes through a fixed calibration transform from the human joint frame to the
robot link frame (`ComponentCalibration`, defaults for the S1-like robot in
conf/embodiment/s1.yaml): chest -> torso target, wrists -> arm EE targets, head -> yaw and pitch
only (clipped to the head's joint limits), root trajectory -> planar base pose (x, y, yaw
unwrapped). Everything is vectorized over frames. Hands are retargeted by `alignment.hands`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexroam_train import geometry as geo
from dexroam_train import layout

BODY_COMPONENTS = ("torso", "arm_left", "arm_right", "head")
"""Robot components fed by a human joint: torso <- chest, arms <- wrists, head <- headset."""



def _embodiment_conf_dir() -> Path:
    """The packaged conf/embodiment folder (works from an editable install and a wheel)."""
    from importlib.resources import files

    return Path(str(files("dexroam_train.conf"))) / "embodiment"


def webxr_matrices(flat: np.ndarray) -> np.ndarray:
    """(..., 16) column-major 4x4 matrices as Vuer/WebXR stream them -> (..., 4, 4)."""
    flat = np.asarray(flat)
    if not np.issubdtype(flat.dtype, np.floating):
        flat = flat.astype(np.float64)
    # dtype kept (float32 recordings stay float32): a view, no copy of a long capture
    if flat.shape[-1] != 16:
        raise ValueError(f"expected 16 floats per matrix, got shape {flat.shape}")
    # column-major: the first four floats are the first column
    return np.swapaxes(flat.reshape(flat.shape[:-1] + (4, 4)), -1, -2)


def to_webxr_flat(T: np.ndarray) -> np.ndarray:
    """Inverse of `webxr_matrices`: (..., 4, 4) -> (..., 16) column-major."""
    T = np.asarray(T)
    return np.swapaxes(T, -1, -2).reshape(T.shape[:-2] + (16,))


def _as_rotation(value: Any, what: str) -> np.ndarray:
    """A 3x3 matrix given as nested lists, or {rpy_deg: [r, p, y]} (extrinsic xyz)."""
    if isinstance(value, dict):
        if "rpy_deg" in value:
            return Rotation.from_euler("xyz", value["rpy_deg"], degrees=True).as_matrix()
        if "matrix" in value:
            value = value["matrix"]
    R = np.asarray(value, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"{what}: rotation must be 3x3 or {{rpy_deg: [...]}}, got shape {R.shape}")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.999:
        raise ValueError(f"{what}: rotation is not a proper rotation matrix: {R.tolist()}")
    return R


@dataclass
class ComponentCalibration:
    """Fixed transform from a human joint frame (in F_H) to a robot link frame.

    With H_T_J = [R_J | p]:  T_link = [R_J R | s p + root_offset + R_J t]
    (s = position_scale, R / t = rotation / translation), i.e. the joint position is scaled and
    offset in F_H, then the joint frame is re-expressed as the link frame by [R | t] (axes
    convention, e.g. WebXR wrist -Z-along-the-fingers -> robot EE x-forward). The link offset t
    is NOT scaled: it is a fixed mounting distance on the robot side.
    """

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    root_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    position_scale: float = 1.0

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None, what: str = "calibration") -> ComponentCalibration:
        d = dict(d or {})
        unknown = set(d) - {"rotation", "translation", "root_offset", "position_scale"}
        if unknown:
            raise ValueError(f"{what}: unknown keys {sorted(unknown)}")
        return cls(
            rotation=_as_rotation(d.get("rotation", np.eye(3).tolist()), what),
            translation=np.asarray(d.get("translation", [0, 0, 0]), dtype=np.float64).reshape(3),
            root_offset=np.asarray(d.get("root_offset", [0, 0, 0]), dtype=np.float64).reshape(3),
            position_scale=float(d.get("position_scale", 1.0)),
        )

    @property
    def joint_to_link(self) -> np.ndarray:
        return geo.make_pose(self.rotation, self.translation)

    def apply(self, T_root_joint: np.ndarray) -> np.ndarray:
        """(..., 4, 4) human joint pose in F_H -> robot link pose in F_H."""
        T = np.array(T_root_joint, dtype=np.float64, copy=True)
        T[..., :3, 3] = self.position_scale * T[..., :3, 3] + self.root_offset
        return T @ self.joint_to_link

    def invert(self, T_root_link: np.ndarray) -> np.ndarray:
        """Inverse of `apply` (used by the synthetic generator to emit human joint poses)."""
        T = np.asarray(T_root_link, dtype=np.float64) @ geo.inverse(self.joint_to_link)
        T = T.copy()
        T[..., :3, 3] = (T[..., :3, 3] - self.root_offset) / self.position_scale
        return T


@dataclass
class EmbodimentConfig:
    """World conventions and per-component calibrations (see conf/embodiment/s1.yaml)."""

    world_from_webxr: np.ndarray = field(
        default_factory=lambda: np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    )
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    pelvis_forward_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    head_limits: np.ndarray = field(default_factory=lambda: layout.HEAD_LIMITS.copy())
    components: dict[str, ComponentCalibration] = field(
        default_factory=lambda: {c: ComponentCalibration() for c in BODY_COMPONENTS}
    )
    name: str = "custom"

    @classmethod
    def from_dict(cls, d: dict[str, Any], name: str = "custom") -> EmbodimentConfig:
        d = dict(d)
        unknown = set(d) - {"world_from_webxr", "gravity", "pelvis_forward_axis", "head_limits",
                            "components", "name"}
        if unknown:
            raise ValueError(f"embodiment {name!r}: unknown keys {sorted(unknown)}")
        comps_in = dict(d.get("components") or {})
        bad = set(comps_in) - set(BODY_COMPONENTS)
        if bad:
            raise ValueError(f"embodiment {name!r}: unknown components {sorted(bad)}; "
                             f"expected {BODY_COMPONENTS}")
        comps = {c: ComponentCalibration.from_dict(comps_in.get(c), f"{name}.components.{c}")
                 for c in BODY_COMPONENTS}
        limits = d.get("head_limits")
        limits = layout.HEAD_LIMITS.copy() if limits is None else np.asarray(limits, float)
        if limits.shape != (2, 2):
            raise ValueError(f"embodiment {name!r}: head_limits must be [[yaw_lo, yaw_hi], "
                             f"[pitch_lo, pitch_hi]], got shape {limits.shape}")
        gravity = np.asarray(d.get("gravity", [0, 0, -1]), float).reshape(3)
        if np.linalg.norm(gravity) < 1e-9:
            raise ValueError(f"embodiment {name!r}: gravity must be non-zero")
        return cls(
            world_from_webxr=_as_rotation(
                d.get("world_from_webxr", cls().world_from_webxr.tolist()), f"{name}.world_from_webxr"
            ),
            gravity=gravity,
            pelvis_forward_axis=np.asarray(d.get("pelvis_forward_axis", [0, 0, -1]), float).reshape(3),
            head_limits=limits,
            components=comps,
            name=str(d.get("name", name)),
        )

    @classmethod
    def load(cls, name_or_path: str | Path = "s1") -> EmbodimentConfig:
        """Load `conf/embodiment/<name>.yaml` (packaged) or a YAML file path."""
        import yaml

        path = Path(name_or_path)
        conf_dir = _embodiment_conf_dir()
        if not path.suffix:
            path = conf_dir / f"{name_or_path}.yaml"
        if not path.is_file():
            known = sorted(p.stem for p in conf_dir.glob("*.yaml"))
            raise FileNotFoundError(f"embodiment config {name_or_path!r} not found ({path}); "
                                    f"packaged: {known}")
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        return cls.from_dict(data, name=path.stem)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serializable (recorded in episode metadata)."""
        return {
            "name": self.name,
            "world_from_webxr": self.world_from_webxr.tolist(),
            "gravity": self.gravity.tolist(),
            "pelvis_forward_axis": self.pelvis_forward_axis.tolist(),
            "head_limits": self.head_limits.tolist(),
            "components": {
                c: {"rotation": k.rotation.tolist(), "translation": k.translation.tolist(),
                    "root_offset": k.root_offset.tolist(), "position_scale": k.position_scale}
                for c, k in self.components.items()
            },
        }

    @property
    def world_from_webxr_pose(self) -> np.ndarray:
        return geo.make_pose(self.world_from_webxr, np.zeros(3))


def webxr_to_world(T_webxr: np.ndarray, config: EmbodimentConfig) -> np.ndarray:
    """(..., 4, 4) poses in the WebXR y-up world -> the z-up world (a change of world basis; the
    joint-local axes are untouched)."""
    T = np.asarray(T_webxr, dtype=np.float64)
    out = np.empty(T.shape)
    out[..., :3, :] = config.world_from_webxr @ T[..., :3, :]
    out[..., 3, :] = T[..., 3, :]
    return out


def root_frame(
    pelvis_world: np.ndarray,
    gravity: np.ndarray = np.array([0.0, 0.0, -1.0]),
    forward_axis: np.ndarray = np.array([0.0, 0.0, -1.0]),
) -> np.ndarray:
    """(T, 4, 4) pelvis poses in the z-up world -> (T, 4, 4) W_T_H per the paper's equations.

    forward_axis: the pelvis's local forward direction (WebXR joints: -Z).
    Raises ValueError naming the first frame whose forward axis is (near) vertical.
    """
    P = np.asarray(pelvis_world, dtype=np.float64)
    z = -np.asarray(gravity, dtype=np.float64)
    z = z / np.linalg.norm(z)
    proj = np.eye(3) - np.outer(z, z)  # Pi_G
    f = P[..., :3, :3] @ np.asarray(forward_axis, dtype=np.float64)
    xf = f @ proj.T
    n = np.linalg.norm(xf, axis=-1)
    bad = n < 1e-6
    if bad.any():
        raise ValueError(f"pelvis forward axis is vertical (no ground projection) at frame "
                         f"{int(np.argmax(bad.reshape(-1)))}")
    x = xf / n[..., None]
    y = np.cross(np.broadcast_to(z, x.shape), x)
    R = np.stack([x, y, np.broadcast_to(z, x.shape)], axis=-1)  # columns x, y, z
    return geo.make_pose(R, P[..., :3, 3] @ proj.T)


@dataclass
class BodyAlignment:
    """Robot-space absolute trajectories from the human body (all (T, ...))."""

    root: np.ndarray  # (T, 4, 4) W_T_H
    base_pose: np.ndarray  # (T, 3) x, y, yaw (unwrapped)
    torso: np.ndarray  # (T, 4, 4) in F_H, robot torso link convention
    arm_left: np.ndarray  # (T, 4, 4) in F_H, robot EE convention
    arm_right: np.ndarray
    head: np.ndarray  # (T, 2) yaw, pitch (rad), clipped to head limits
    head_clipped: int  # frames where a head angle hit a joint limit


def align_body(
    pelvis: np.ndarray,
    chest: np.ndarray,
    head: np.ndarray,
    wrist_left: np.ndarray,
    wrist_right: np.ndarray,
    config: EmbodimentConfig,
) -> BodyAlignment:
    """Embodiment alignment of the body from z-up world poses (T, 4, 4) of the human joints."""
    W_T_H = root_frame(pelvis, config.gravity, config.pelvis_forward_axis)
    H_inv = geo.inverse(W_T_H)
    cal = config.components

    def in_root(T_world: np.ndarray, component: str) -> np.ndarray:
        return cal[component].apply(H_inv @ T_world)

    head_root = in_root(head, "head")
    yaw, pitch = geo.yaw_pitch_of(head_root[:, :3, :3])
    raw = np.stack([yaw, pitch], axis=-1)
    lo, hi = config.head_limits[:, 0], config.head_limits[:, 1]
    head_cmd = np.clip(raw, lo, hi)
    planar = geo.matrix_to_planar(W_T_H)
    planar[:, 2] = geo.unwrap_yaw(planar[:, 2])
    return BodyAlignment(
        root=W_T_H,
        base_pose=planar,
        torso=in_root(chest, "torso"),
        arm_left=in_root(wrist_left, "arm_left"),
        arm_right=in_root(wrist_right, "arm_right"),
        head=head_cmd,
        head_clipped=int(np.any(raw != head_cmd, axis=-1).sum()),
    )
