"""The action space: how the 56-D action slots relate to the robot's absolute targets.

One owner for the action mode and everything that follows from it:

- ``mode``: ``"relative"`` (default; arm/torso slots are dT_k = T_k^-1 T_{k+1}) or
  ``"absolute"`` (the paper's ablation: arm/torso slots are the next absolute root-frame pose).
  Hands and head are absolute joint targets and the base is a planar motion in its current
  frame in both modes.
- ``relative_components`` / ``absolute_components``: which action components are which.
- ``encode(episode)``: an episode's absolute trajectories -> (T, 56) actions (the math is
  `data_adapters.alignment.action_semantic`).
- ``decode(chunk, state)``: a predicted chunk plus the current 53-D state -> absolute targets
  (`RobotCommands`). Relative poses compose as T_{k+1} = T_k @ dT_k from the state's pose; step k
  of the chunk becomes the target after action k. Hand joints are clipped to
  `layout.XHAND_LIMITS`, head yaw/pitch to `layout.HEAD_LIMITS`; the base keeps the per-step
  displacement and also gets the integrated planar path in the current base frame.

``encode`` and ``decode`` are inverses: decoding the chunk of an episode's actions that starts at
frame t from the state at t gives the episode's poses and joints at t+1, t+2, ...

The mode is written by the converters (meta/dexroam.json), checked across datasets by the
trainer and saved as the policy config's typed ``action_mode`` field, which export, serving and
evaluation read. Only numpy, `layout` and `geometry` at import: this module is part of the
deployment surface that loads without the training code.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal, Protocol

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout


ActionMode = Literal["relative", "absolute"]


class Trajectories(Protocol):
    """What the encoders read: a demonstration's absolute per-component trajectories in the
    robot's frames (`data_adapters.episode.Episode` is one)."""

    arm_left: np.ndarray  # (T, 4, 4) poses in the base / root frame
    arm_right: np.ndarray
    torso: np.ndarray
    hand_left: np.ndarray  # (T, 12) joint positions (rad)
    hand_right: np.ndarray
    head: np.ndarray  # (T, 2) yaw, pitch (rad)
    base_pose: np.ndarray | None  # (T, 3) planar x, y, yaw in a fixed frame, or
    base_delta: np.ndarray | None  # (T, 3) recorded per-step planar motion
    recorded_relative: dict[str, np.ndarray] | None  # (T, 4, 4) dT as a recorder wrote them


ACTION_MODES: tuple[str, ...] = ("relative", "absolute")
DEFAULT_ACTION_MODE: ActionMode = "relative"


@dataclass(frozen=True)
class ActionSpace:
    """The 56-D action space in one of `ACTION_MODES`."""

    mode: ActionMode = DEFAULT_ACTION_MODE

    def __post_init__(self) -> None:
        if self.mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.mode!r}")

    @classmethod
    def parse(cls, value: ActionSpace | str, where: str = "action_mode") -> ActionSpace:
        """An ActionSpace from a mode string (or an ActionSpace); `where` names the file, key or
        argument the value came from, for the one error a bad value raises."""
        if isinstance(value, ActionSpace):
            return value
        if value not in ACTION_MODES:
            raise ValueError(f"{where}: action_mode must be one of {ACTION_MODES}, got {value!r}")
        return cls(value)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ components
    @property
    def relative_components(self) -> tuple[str, ...]:
        """Action components whose slots are motions relative to the current state."""
        return tuple(c.name for c in layout.ACTION_COMPONENTS if self.is_relative(c.name))

    @property
    def absolute_components(self) -> tuple[str, ...]:
        """Action components whose slots are absolute targets."""
        return tuple(c.name for c in layout.ACTION_COMPONENTS if not self.is_relative(c.name))

    def is_relative(self, name: str) -> bool:
        """Whether action component `name` holds a relative motion in this mode. The layout says
        which components are relative by default; absolute mode makes the poses absolute."""
        component = layout.ACTION[name]
        if self.mode == "absolute" and component.kind == "pose9":
            return False
        return component.semantics == "relative"

    def describe(self) -> dict:
        """A JSON-serializable description of both spaces in this mode (saved with datasets and
        export bundles): every component's slice, kind, units, dimension names and whether its
        action slots are relative or absolute here."""

        def component(c: layout.Component, is_action: bool) -> dict:
            semantics = c.semantics
            if is_action:
                semantics = "relative" if self.is_relative(c.name) else "absolute"
            return {
                "start": c.start,
                "end": c.stop,
                "kind": c.kind,
                "semantics": semantics,
                "units": c.units,
                "names": list(c.dim_names),
            }

        return {
            "rot6d": "first two rows of the rotation matrix, row-major (r00 r01 r02 r10 r11 r12)",
            "action_mode": self.mode,
            "relative_pose": "dT_t = T_t^-1 T_{t+1}, targets compose as T_t @ dT_t",
            "planar": "(dx, dy, dtheta) of the next base pose in the current base frame",
            "state": {
                "dim": layout.STATE_DIM,
                "components": {c.name: component(c, False) for c in layout.STATE_COMPONENTS},
            },
            "action": {
                "dim": layout.ACTION_DIM,
                "components": {c.name: component(c, True) for c in layout.ACTION_COMPONENTS},
            },
        }

    # ------------------------------------------------------------------ encode / decode
    def encode(self, trajectories: Trajectories, dtype: type = np.float64) -> np.ndarray:
        """(T, 56) actions of a demonstration's absolute trajectories (the paper's action
        semantics, section 3.2): relative poses dT_t = T_t^-1 T_{t+1} in their own current frame
        (or the next absolute pose in absolute mode), next-step hand and head joints, the planar
        base motion in the current base frame. The last frame has no successor and holds
        (identity motion, current joints, zero base motion). Computed in float64, returned as
        `dtype` (datasets store float32)."""
        parts: dict[str, np.ndarray] = {
            name: next_step(getattr(trajectories, name))
            for name in (*layout.HAND_COMPONENTS, "head")
        }
        parts["base"] = base_motion(trajectories)
        recorded = trajectories.recorded_relative or {}
        for name in layout.POSE_COMPONENTS:
            poses = getattr(trajectories, name)
            if not self.is_relative(name):
                parts[name] = geo.matrix_to_pose9(next_step(poses))
            elif name in recorded:
                parts[name] = geo.matrix_to_pose9(recorded[name])
            else:
                parts[name] = geo.matrix_to_pose9(relative_motion(poses))
        return layout.join_action(parts).astype(dtype)

    def absolute_from_states(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """(T, 56) absolute-mode actions rebuilt from a (T, 53) state sequence and its actions in
        this mode: the next step's poses, hands and head (the last frame holds); the base keeps
        its planar motion. Equals `ActionSpace("absolute").encode` of the demonstration the
        states came from."""
        state = np.asarray(state, dtype=np.float64)
        action = np.asarray(action, dtype=np.float64)
        following = layout.split_state(next_step(state))
        absolute = ActionSpace("absolute")
        parts = {c: following[c] for c in absolute.absolute_components}
        parts |= {c: action[:, layout.action_slice(c)] for c in absolute.relative_components}
        return layout.join_action(parts)

    def decode(
        self,
        chunk: np.ndarray,
        state: np.ndarray,
        clip_hands: bool = True,
        clip_head: bool = True,
    ) -> RobotCommands:
        """(H, 56) or (B, H, 56) actions plus the (53,) or (B, 53) state -> absolute targets."""
        chunk, state = _check(chunk, state)
        act = layout.split_action(chunk)
        st = layout.split_state(state)
        poses = {}
        for name in layout.POSE_COMPONENTS:
            targets = geo.pose9_to_matrix(act[name])
            if self.is_relative(name):
                targets = compose_relative_chunk(geo.pose9_to_matrix(st[name]), targets)
            poses[name] = targets

        clipped: dict[str, int] = {}
        hands = {}
        for name in layout.HAND_COMPONENTS:
            lo, hi = layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1]
            hands[name], clipped[name] = _clip(act[name], lo, hi, clip_hands)
        head, clipped["head"] = _clip(
            act["head"], layout.HEAD_LIMITS[:, 0], layout.HEAD_LIMITS[:, 1], clip_head
        )
        base_delta = np.asarray(act["base"], dtype=np.float64)
        return RobotCommands(
            arm_left=poses["arm_left"],
            arm_right=poses["arm_right"],
            torso=poses["torso"],
            hand_left=hands["hand_left"],
            hand_right=hands["hand_right"],
            head=head,
            base_delta=base_delta.copy(),
            base_path=integrate_planar_chunk(base_delta),
            clipped=clipped,
            action_mode=self.mode,
        )

    def trajectory_view(self, chunks: np.ndarray) -> np.ndarray:
        """(..., H, 56) chunks -> the same shape with every component as a trajectory relative to
        the chunk start: arm/torso slots = pose9 of the composed targets (relative mode) or the
        targets as they are (absolute mode), base slots = integrated planar pose (x, y, yaw)
        after each step; hands/head unchanged. Used to compare chunks without a state."""
        chunks = np.asarray(chunks, dtype=np.float64)
        out = chunks.copy()
        eye = np.broadcast_to(np.eye(4), chunks.shape[:-2] + (4, 4))
        for name in layout.POSE_COMPONENTS:
            if self.is_relative(name):
                sl = layout.action_slice(name)
                targets = compose_relative_chunk(eye, geo.pose9_to_matrix(chunks[..., sl]))
                out[..., sl] = geo.matrix_to_pose9(targets)
        base = layout.action_slice("base")
        out[..., base] = integrate_planar_chunk(chunks[..., base])[..., 1:, :]
        return out


@dataclass
class RobotCommands:
    """Absolute commands for one chunk. Leading dims are (H,) or (B, H) as in the input chunk.

    Poses are homogeneous matrices in the robot root frame (the frame of the state's poses);
    `*_pose9` is the same target as xyz + rot6d (first two rows), handy for a wire format.
    """

    arm_left: np.ndarray  # (..., H, 4, 4) left EE targets
    arm_right: np.ndarray  # (..., H, 4, 4) right EE targets
    torso: np.ndarray  # (..., H, 4, 4) torso targets
    hand_left: np.ndarray  # (..., H, 12) joint targets (rad), clipped to XHand limits
    hand_right: np.ndarray  # (..., H, 12)
    head: np.ndarray  # (..., H, 2) yaw, pitch targets (rad), clipped to head limits
    base_delta: np.ndarray  # (..., H, 3) per-step (dx, dy, dtheta) in the base's frame at step k
    base_path: np.ndarray  # (..., H + 1, 3) planar (x, y, yaw) in the current base frame; [0] = 0
    # Number of values moved by clipping, per component (monitoring: a policy that keeps
    # asking for out-of-range joints is drifting).
    clipped: dict[str, int]
    action_mode: str = DEFAULT_ACTION_MODE

    @property
    def horizon(self) -> int:
        return int(self.hand_left.shape[-2])

    def pose9(self, name: str) -> np.ndarray:
        """(..., H, 9) xyz + rot6d of a pose component's targets."""
        return geo.matrix_to_pose9(self._pose(name))

    def pose7(self, name: str) -> np.ndarray:
        """(..., H, 7) xyz + quaternion xyzw of a pose component's targets."""
        return geo.matrix_to_pose7(self._pose(name))

    def _pose(self, name: str) -> np.ndarray:
        if name not in layout.POSE_COMPONENTS:
            raise KeyError(
                f"{name!r} is not a pose component; expected one of {layout.POSE_COMPONENTS}"
            )
        return getattr(self, name)

    def to_dict(self) -> dict:
        """Plain dict of float32 arrays (and the clip counts): msgpack/JSON friendly."""
        out: dict = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                out[f.name] = value.astype(np.float32)
            elif isinstance(value, dict):
                out[f.name] = {k: int(v) for k, v in value.items()}
            else:
                out[f.name] = value
        for name in layout.POSE_COMPONENTS:
            out[f"{name}_pose7"] = self.pose7(name).astype(np.float32)
        return out


# ---------------------------------------------------------------------- helpers
def encode_state(trajectories: Trajectories, dtype: type = np.float32) -> np.ndarray:
    """(T, 53) states (float32 by default, as datasets store them) of absolute trajectories."""
    parts = {
        name: geo.matrix_to_pose9(getattr(trajectories, name)) for name in layout.POSE_COMPONENTS
    }
    parts |= {name: getattr(trajectories, name) for name in (*layout.HAND_COMPONENTS, "head")}
    return layout.join_state(parts).astype(dtype)


def next_step(values: np.ndarray) -> np.ndarray:
    """values[t+1] for t < T-1, values[T-1] for the last frame (hold)."""
    return np.concatenate([values[1:], values[-1:]], axis=0)


def relative_motion(poses: np.ndarray) -> np.ndarray:
    """(T, 4, 4) absolute poses -> (T, 4, 4) with T_t^-1 T_{t+1}, identity at the last frame."""
    rel = np.broadcast_to(np.eye(4), poses.shape).copy()
    if len(poses) > 1:
        rel[:-1] = geo.consecutive_relative(poses)
    return rel


def base_motion(trajectories: Trajectories) -> np.ndarray:
    """(T, 3) planar base motion (dx, dy, dtheta) in the current base frame: from the base poses
    when recorded, else the recorded deltas, else none (a fixed base)."""
    T = len(trajectories.hand_left)
    if trajectories.base_pose is not None:
        out = np.zeros((T, 3))
        if T > 1:
            pose = trajectories.base_pose
            out[:-1] = geo.planar_delta_xyyaw(pose[:-1], pose[1:])
        return out
    if trajectories.base_delta is not None:
        return np.asarray(trajectories.base_delta, dtype=np.float64)
    return np.zeros((T, 3))


def compose_relative_chunk(T0: np.ndarray, dT: np.ndarray) -> np.ndarray:
    """T0 (..., 4, 4), dT (..., H, 4, 4) -> targets (..., H, 4, 4); target k = T0 dT_0 ... dT_k."""
    out = np.empty(dT.shape, dtype=np.float64)
    current = np.asarray(T0, dtype=np.float64)
    for k in range(dT.shape[-3]):
        current = geo.compose(current, dT[..., k, :, :])
        out[..., k, :, :] = current
    return out


def integrate_planar_chunk(deltas: np.ndarray) -> np.ndarray:
    """(..., H, 3) planar deltas -> (..., H + 1, 3) poses in the current base frame.

    Yaw accumulates without wrapping, so a path turning through +-pi stays continuous."""
    deltas = np.asarray(deltas, dtype=np.float64)
    flat = deltas.reshape((-1,) + deltas.shape[-2:])
    paths = np.stack([geo.integrate_planar(d) for d in flat])
    return paths.reshape(deltas.shape[:-2] + (deltas.shape[-2] + 1, 3))


def _clip(
    values: np.ndarray, lo: np.ndarray, hi: np.ndarray, enabled: bool
) -> tuple[np.ndarray, int]:
    values = np.asarray(values, dtype=np.float64)
    if not enabled:
        return values.copy(), 0
    out = np.clip(values, lo, hi)
    return out, int(np.count_nonzero(out != values))


def _check(actions: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    actions = np.asarray(actions, dtype=np.float64)
    state = np.asarray(state, dtype=np.float64)
    if actions.ndim not in (2, 3) or actions.shape[-1] != layout.ACTION_DIM:
        raise ValueError(
            f"actions: expected (H, {layout.ACTION_DIM}) or (B, H, {layout.ACTION_DIM}), "
            f"got shape {tuple(actions.shape)}"
        )
    expected_state = actions.shape[:-2] + (layout.STATE_DIM,)
    if state.shape != expected_state:
        raise ValueError(
            f"{layout.STATE_KEY}: expected shape {expected_state} for actions of shape "
            f"{tuple(actions.shape)}, got {tuple(state.shape)}"
        )
    for what, a in (("actions", actions), (layout.STATE_KEY, state)):
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0].tolist()
            raise ValueError(f"{what}: non-finite value at index {bad}")
    return actions, state
