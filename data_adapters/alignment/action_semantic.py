"""Action-semantic alignment: episodes -> 53-D states and 56-D actions (paper section 3.2).

One implementation for every source (human, robot teleop, public HDF5). Relative actions are
dT_t = T_t^-1 T_{t+1} per pose component in its own current frame, the base action is the planar
motion between consecutive base poses, hands and head take the next step's joint positions.
The last frame has no successor: it holds (identity motion, current joints, zero base motion).
"""

from __future__ import annotations

import numpy as np

from dexroam_train import geometry as geo
from dexroam_train import layout
from dexroam_train.action_space import ActionMode, ActionSpace
from dexroam_train.data_adapters.episode import Episode


def build_state(episode: Episode, dtype: type = np.float32) -> np.ndarray:
    """(T, 53) state (float32, as datasets store it) from the episode's absolute trajectories."""
    parts = {
        "arm_left": geo.matrix_to_pose9(episode.arm_left),
        "arm_right": geo.matrix_to_pose9(episode.arm_right),
        "torso": geo.matrix_to_pose9(episode.torso),
        "hand_left": episode.hand_left,
        "hand_right": episode.hand_right,
        "head": episode.head,
    }
    return layout.join_state(parts).astype(dtype)


def next_step(values: np.ndarray) -> np.ndarray:
    """values[t+1] for t < T-1, values[T-1] for the last frame (hold)."""
    return np.concatenate([values[1:], values[-1:]], axis=0)


def relative_actions(poses: np.ndarray) -> np.ndarray:
    """(T, 4, 4) absolute poses -> (T, 4, 4) with T_t^-1 T_{t+1}, identity at the last frame."""
    rel = np.broadcast_to(np.eye(4), poses.shape).copy()
    if len(poses) > 1:
        rel[:-1] = geo.consecutive_relative(poses)
    return rel


def base_actions(episode: Episode) -> np.ndarray:
    """(T, 3) planar base motion (dx, dy, dtheta) in the current base frame."""
    T = len(episode)
    if episode.base_pose is not None:
        out = np.zeros((T, 3))
        if T > 1:
            out[:-1] = geo.planar_delta_xyyaw(episode.base_pose[:-1], episode.base_pose[1:])
        return out
    if episode.base_delta is not None:
        return np.asarray(episode.base_delta, dtype=np.float64)
    return np.zeros((T, 3))


def build_action(
    episode: Episode, action_mode: ActionMode | ActionSpace = "relative", dtype: type = np.float32
) -> np.ndarray:
    """(T, 56) actions (float32, as datasets store them). An absolute-mode `ActionSpace` puts the
    next absolute root-frame pose in the arm/torso slots instead of the relative transform (the
    paper's ablation). `ActionSpace.encode` is this with float64."""
    space = ActionSpace.parse(action_mode, where="build_action(action_mode)")
    parts: dict[str, np.ndarray] = {
        "hand_left": next_step(episode.hand_left),
        "hand_right": next_step(episode.hand_right),
        "head": next_step(episode.head),
        "base": base_actions(episode),
    }
    for name in layout.POSE_COMPONENTS:
        poses = getattr(episode, name)
        if not space.is_relative(name):
            parts[name] = geo.matrix_to_pose9(next_step(poses))
        elif episode.recorded_relative is not None and name in episode.recorded_relative:
            parts[name] = geo.matrix_to_pose9(episode.recorded_relative[name])
        else:
            parts[name] = geo.matrix_to_pose9(relative_actions(poses))
    return layout.join_action(parts).astype(dtype)


def episode_to_arrays(
    episode: Episode, action_mode: ActionMode | ActionSpace = "relative"
) -> tuple[np.ndarray, np.ndarray]:
    """(state (T, 53), action (T, 56)) for the writer."""
    return build_state(episode), build_action(episode, action_mode)
