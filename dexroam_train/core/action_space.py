"""The action space: how the action slots relate to the robot's absolute targets.

One owner for the action mode and everything that follows from it, for any `layout.Layout`
(default: the robot's 53-D state / 56-D action, `layout.DEXROAM`). Every operation walks the
layout's table by component kind, so a component added there is encoded, decoded, described and
put in the modality config without touching this module:

- ``mode``: ``"relative"`` (default; pose slots are dT_k = T_k^-1 T_{k+1}) or ``"absolute"`` (the
  paper's ablation: pose slots are the next absolute root-frame pose). Joint components are
  absolute next-step targets and planar components (the base) a motion in their current frame in
  both modes.
- ``encode(trajectories)``: a demonstration's absolute trajectories -> (T, A) actions.
- ``decode(chunk, state)``: a predicted chunk plus the current state -> absolute targets
  (`RobotCommands`). Relative poses compose as T_{k+1} = T_k @ dT_k from the state's pose; step k
  of the chunk becomes the target after action k. Joints are clipped to their limits; a planar
  component keeps the per-step displacement and also gets the integrated path in its current
  frame.
- ``describe()`` (saved with datasets and bundles) and ``modality_json()`` (the dataset's
  GR00T-style meta/modality.json).

``encode`` and ``decode`` are inverses: decoding the chunk of an episode's actions that starts at
frame t from the state at t gives the episode's poses and joints at t+1, t+2, ...

The mode is parsed once where it enters (the converter's settings, a dataset's meta/dexroam.json,
a policy config's typed ``action_mode`` field) and passed on as an ``ActionSpace``. Only numpy,
`layout` and `geometry` at import: the deployment surface loads without the training code.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.layout import DEXROAM, Layout

ActionMode = Literal["relative", "absolute"]
ACTION_MODES: tuple[str, ...] = ("relative", "absolute")
DEFAULT_ACTION_MODE: ActionMode = "relative"

Trajectories = Any
"""What the encoders read: an object with a demonstration's absolute trajectories in the robot's
frames, one attribute per state component of the layout (a pose component as (T, 4, 4) poses, a
joint component as (T, d) positions), for every planar action component `<name>_pose` (T, 3)
(x, y, yaw in a fixed frame) or `<name>_delta` (T, 3) (recorded per-step motion), and optionally
`recorded_relative` {pose component: (T, 4, 4) dT as a recorder wrote them}.
`data_adapters.episode.Episode` is one."""


@dataclass(frozen=True)
class ActionSpace:
    """The action space of `layout` in one of `ACTION_MODES`."""

    mode: ActionMode = DEFAULT_ACTION_MODE
    layout: Layout = field(default=DEXROAM, repr=False)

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
        return tuple(c.name for c in self.layout.action if self.is_relative(c.name))

    @property
    def absolute_components(self) -> tuple[str, ...]:
        """Action components whose slots are absolute targets."""
        return tuple(c.name for c in self.layout.action if not self.is_relative(c.name))

    def is_relative(self, name: str) -> bool:
        """Whether action component `name` holds a relative motion in this mode. The layout says
        which components are relative by default; absolute mode makes the poses absolute."""
        component = self.layout.action_component(name)
        if self.mode == "absolute" and component.kind == "pose9":
            return False
        return component.semantics == "relative"

    def describe(self) -> dict:
        """A JSON-serializable description of both spaces in this mode (saved with datasets and
        export bundles): every component's slice, kind, units, dimension names and whether its
        action slots are relative or absolute here. The mode itself is recorded once per
        artifact beside it (meta/dexroam.json `action_mode`, a policy's config.json)."""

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
            "relative_pose": "dT_t = T_t^-1 T_{t+1}, targets compose as T_t @ dT_t",
            "planar": "(dx, dy, dtheta) of the next base pose in the current base frame",
            "state": {
                "dim": self.layout.state_dim,
                "components": {c.name: component(c, False) for c in self.layout.state},
            },
            "action": {
                "dim": self.layout.action_dim,
                "components": {c.name: component(c, True) for c in self.layout.action},
            },
        }

    def modality_json(self) -> dict:
        """GR00T-style meta/modality.json: [start, end) slices of state and action, the video
        keys and the language annotation.

        The fields are those of Isaac-GR00T's `LeRobotStateActionMetadata` (start, end,
        original_key, absolute, rotation_type, dtype). As in GR00T's own datasets, a rotation is a
        field of its own marked with its `rotation_type`: each 9-D pose component (xyz + rot6d)
        is written as two fields, `<component>_pos` (3, `rotation_type` null) and
        `<component>_rot6d` (6, `rotation_6d`); joints and planar motion are one field each. (Our
        rot6d is the first two ROWS of the rotation matrix, recorded in meta/dexroam.json.)"""
        action: dict[str, dict] = {}
        for c in self.layout.action:
            action.update(_modality_fields(c, layout.ACTION_KEY, not self.is_relative(c.name)))
        state: dict[str, dict] = {}
        for c in self.layout.state:
            state.update(_modality_fields(c, layout.STATE_KEY, True))
        return {
            "state": state,
            "action": action,
            "video": {k.rsplit(".", 1)[-1]: {"original_key": k} for k in layout.IMAGE_KEYS},
            "annotation": {"human.task_description": {"original_key": "task_index"}},
        }

    # ------------------------------------------------------------------ encode / decode
    def encode(self, trajectories: Trajectories, dtype: type = np.float64) -> np.ndarray:
        """(T, A) actions of a demonstration's absolute trajectories (the paper's action
        semantics, section 3.2): relative poses dT_t = T_t^-1 T_{t+1} in their own current frame
        (or the next absolute pose in absolute mode), next-step joints, the planar motion in the
        current frame. The last frame has no successor and holds (identity motion, current
        joints, zero planar motion). Computed in float64, returned as `dtype` (datasets store
        float32)."""
        recorded = getattr(trajectories, "recorded_relative", None) or {}
        frames = len(getattr(trajectories, self.layout.state[0].name))
        parts: dict[str, np.ndarray] = {}
        for c in self.layout.action:
            if c.kind == "planar":
                parts[c.name] = planar_motion(trajectories, c.name, frames)
            elif c.kind == "joints":
                parts[c.name] = next_step(np.asarray(getattr(trajectories, c.name)))
            elif not self.is_relative(c.name):
                parts[c.name] = geo.matrix_to_pose9(next_step(getattr(trajectories, c.name)))
            elif c.name in recorded:
                parts[c.name] = geo.matrix_to_pose9(recorded[c.name])
            else:
                parts[c.name] = geo.matrix_to_pose9(relative_motion(getattr(trajectories, c.name)))
        return self.layout.join_action(parts).astype(dtype)

    def encode_state(self, trajectories: Trajectories, dtype: type = np.float32) -> np.ndarray:
        """(T, S) states (float32 by default, as datasets store them) of absolute trajectories."""
        parts = {}
        for c in self.layout.state:
            value = getattr(trajectories, c.name)
            parts[c.name] = geo.matrix_to_pose9(value) if c.kind == "pose9" else value
        return self.layout.join_state(parts).astype(dtype)

    def absolute_from_states(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """(T, A) absolute-mode actions rebuilt from a (T, S) state sequence and its actions in
        this mode: the next step's poses and joints (the last frame holds); planar components
        keep their motion. Equals `ActionSpace("absolute").encode` of the demonstration the
        states came from."""
        state = np.asarray(state, dtype=np.float64)
        action = np.asarray(action, dtype=np.float64)
        following = self.layout.split_state(next_step(state))
        recorded = self.layout.split_action(action)
        parts = {
            c.name: following[c.name] if c.kind != "planar" else recorded[c.name]
            for c in self.layout.action
        }
        return self.layout.join_action(parts)

    def decode(
        self,
        chunk: np.ndarray,
        state: np.ndarray,
        clip_hands: bool = True,
        clip_head: bool = True,
    ) -> RobotCommands:
        """(H, A) or (B, H, A) actions plus the (S,) or (B, S) state -> absolute targets.
        clip_hands / clip_head: clip hand / other joint targets to their limits."""
        chunk, state = self._check(chunk, state)
        act = self.layout.split_action(chunk)
        st = self.layout.split_state(state)
        poses, joints, planar, paths, clipped = {}, {}, {}, {}, {}
        for c in self.layout.action:
            if c.kind == "pose9":
                targets = geo.pose9_to_matrix(act[c.name])
                if self.is_relative(c.name):
                    targets = compose_relative_chunk(geo.pose9_to_matrix(st[c.name]), targets)
                poses[c.name] = targets
            elif c.kind == "joints":
                enabled = clip_hands if c.name in layout.HAND_COMPONENTS else clip_head
                joints[c.name], clipped[c.name] = _clip(act[c.name], c.limit_array, enabled)
            else:
                planar[c.name] = np.asarray(act[c.name], dtype=np.float64).copy()
                paths[c.name] = integrate_planar_chunk(planar[c.name])
        return RobotCommands(
            poses=poses,
            joints=joints,
            planar=planar,
            paths=paths,
            clipped=clipped,
            action_mode=self.mode,
            horizon=int(chunk.shape[-2]),
        )

    def trajectory_view(self, chunks: np.ndarray) -> np.ndarray:
        """(..., H, A) chunks -> the same shape with every component as a trajectory relative to
        the chunk start: pose slots = pose9 of the composed targets (relative mode) or the
        targets as they are (absolute mode), planar slots = integrated planar pose (x, y, yaw)
        after each step; joints unchanged. Used to compare chunks without a state."""
        chunks = np.asarray(chunks, dtype=np.float64)
        out = chunks.copy()
        eye = np.broadcast_to(np.eye(4), chunks.shape[:-2] + (4, 4))
        for c in self.layout.action:
            if c.kind == "pose9" and self.is_relative(c.name):
                targets = compose_relative_chunk(eye, geo.pose9_to_matrix(chunks[..., c.slice]))
                out[..., c.slice] = geo.matrix_to_pose9(targets)
            elif c.kind == "planar":
                out[..., c.slice] = integrate_planar_chunk(chunks[..., c.slice])[..., 1:, :]
        return out

    def _check(self, actions: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        actions = np.asarray(actions, dtype=np.float64)
        state = np.asarray(state, dtype=np.float64)
        a_dim, s_dim = self.layout.action_dim, self.layout.state_dim
        if actions.ndim not in (2, 3) or actions.shape[-1] != a_dim:
            raise ValueError(
                f"actions: expected (H, {a_dim}) or (B, H, {a_dim}), "
                f"got shape {tuple(actions.shape)}"
            )
        expected_state = actions.shape[:-2] + (s_dim,)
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


@dataclass
class RobotCommands:
    """Absolute commands for one chunk, keyed by layout component. Leading dims are (H,) or
    (B, H) as in the input chunk. Components read as attributes: `cmd.arm_left` (pose targets,
    (..., H, 4, 4) in the robot root frame, the frame of the state's poses), `cmd.hand_left`
    (joint targets, clipped to the limits), `cmd.base_delta` (per-step planar motion in the
    frame at step k) and `cmd.base_path` ((..., H + 1, 3) planar x, y, yaw in the current frame;
    [0] = 0)."""

    poses: dict[str, np.ndarray]
    joints: dict[str, np.ndarray]
    planar: dict[str, np.ndarray]
    paths: dict[str, np.ndarray]
    # Number of values moved by clipping, per joint component (monitoring: a policy that keeps
    # asking for out-of-range joints is drifting).
    clipped: dict[str, int]
    action_mode: str
    horizon: int

    def __getattr__(self, name: str) -> np.ndarray:
        values = self.__dict__
        for table in ("poses", "joints"):
            if name in values.get(table, {}):
                return values[table][name]
        for suffix, table in (("_delta", "planar"), ("_path", "paths")):
            if name.endswith(suffix) and name[: -len(suffix)] in values.get(table, {}):
                return values[table][name[: -len(suffix)]]
        raise AttributeError(f"{type(self).__name__} has no component or field {name!r}")

    def pose9(self, name: str) -> np.ndarray:
        """(..., H, 9) xyz + rot6d of a pose component's targets."""
        return geo.matrix_to_pose9(self._pose(name))

    def pose7(self, name: str) -> np.ndarray:
        """(..., H, 7) xyz + quaternion xyzw of a pose component's targets."""
        return geo.matrix_to_pose7(self._pose(name))

    def _pose(self, name: str) -> np.ndarray:
        if name not in self.poses:
            raise KeyError(f"{name!r} is not a pose component; expected one of {list(self.poses)}")
        return self.poses[name]

    def to_dict(self) -> dict:
        """Plain dict of float32 arrays (and the clip counts): msgpack/JSON friendly. Keys: each
        pose and joint component, `<planar>_delta`, `<planar>_path`, clipped, action_mode and
        `<pose>_pose7`."""
        out: dict = {}
        for table in (self.poses, self.joints):
            out.update({k: v.astype(np.float32) for k, v in table.items()})
        for name, delta in self.planar.items():
            out[f"{name}_delta"] = delta.astype(np.float32)
            out[f"{name}_path"] = self.paths[name].astype(np.float32)
        out["clipped"] = {k: int(v) for k, v in self.clipped.items()}
        out["action_mode"] = self.action_mode
        for name in self.poses:
            out[f"{name}_pose7"] = self.pose7(name).astype(np.float32)
        return out


# ---------------------------------------------------------------------- helpers
def encode_state(trajectories: Trajectories, dtype: type = np.float32) -> np.ndarray:
    """(T, 53) states of the robot's layout (`ActionSpace.encode_state` of `layout.DEXROAM`)."""
    return ActionSpace().encode_state(trajectories, dtype)


def next_step(values: np.ndarray) -> np.ndarray:
    """values[t+1] for t < T-1, values[T-1] for the last frame (hold)."""
    return np.concatenate([values[1:], values[-1:]], axis=0)


def relative_motion(poses: np.ndarray) -> np.ndarray:
    """(T, 4, 4) absolute poses -> (T, 4, 4) with T_t^-1 T_{t+1}, identity at the last frame."""
    rel = np.broadcast_to(np.eye(4), poses.shape).copy()
    if len(poses) > 1:
        rel[:-1] = geo.consecutive_relative(poses)
    return rel


def planar_motion(trajectories: Trajectories, name: str, frames: int) -> np.ndarray:
    """(T, 3) planar motion (dx, dy, dtheta) of component `name` in its current frame: from its
    poses (`<name>_pose`) when recorded, else the recorded deltas (`<name>_delta`), else none
    (a fixed base)."""
    pose = getattr(trajectories, f"{name}_pose", None)
    delta = getattr(trajectories, f"{name}_delta", None)
    T = frames
    if pose is not None:
        out = np.zeros((T, 3))
        if T > 1:
            out[:-1] = geo.planar_delta_xyyaw(pose[:-1], pose[1:])
        return out
    if delta is not None:
        return np.asarray(delta, dtype=np.float64)
    return np.zeros((T, 3))


def base_motion(trajectories: Trajectories) -> np.ndarray:
    """(T, 3) planar motion of the robot's base."""
    return planar_motion(trajectories, "base", len(trajectories.hand_left))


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


def _modality_fields(c: layout.Component, key: str, absolute: bool) -> dict[str, dict]:
    def entry(start: int, stop: int, rotation_type: str | None = None) -> dict:
        return {
            "start": start,
            "end": stop,
            "original_key": key,
            "absolute": absolute,
            "rotation_type": rotation_type,
            "dtype": "float32",
        }

    if c.kind != "pose9":
        return {c.name: entry(c.start, c.stop)}
    return {
        f"{c.name}_pos": entry(c.start, c.start + 3),
        f"{c.name}_rot6d": entry(c.start + 3, c.stop, "rotation_6d"),
    }


def _clip(values: np.ndarray, limits: np.ndarray | None, enabled: bool) -> tuple[np.ndarray, int]:
    values = np.asarray(values, dtype=np.float64)
    if not enabled or limits is None:
        return values.copy(), 0
    out = np.clip(values, limits[:, 0], limits[:, 1])
    return out, int(np.count_nonzero(out != values))
