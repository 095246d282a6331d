"""Action-semantic alignment: episodes -> 53-D states and 56-D actions (paper section 3.2).

One stage for every source (human, robot teleop, public HDF5): the encoding itself is the
foundation's (`dexroam_train.core.action_space`: `encode_state` and `ActionSpace.encode`), so the
converter, the evaluation and the simulator share one definition of what an action means.
"""

from __future__ import annotations

import numpy as np

from dexroam_train.core.action_space import ActionMode, ActionSpace, encode_state
from dexroam_train.data_adapters.episode import Episode


def episode_to_arrays(
    episode: Episode, action_mode: ActionMode | ActionSpace = "relative"
) -> tuple[np.ndarray, np.ndarray]:
    """(state (T, 53), action (T, 56)), float32 as the writer stores them."""
    space = ActionSpace.parse(action_mode, where="episode_to_arrays(action_mode)")
    return encode_state(episode), space.encode(episode, dtype=np.float32)
