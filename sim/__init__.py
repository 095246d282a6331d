"""The simulated DexRoam robot (MuJoCo): an input device and an evaluator.

`DexRoamSimEnv` observes the 53-D state and the two head views and takes the 56-D action through
the project's one action-space decoder; `teleop` records scripted robot demonstrations in the
DexRoam robot HDF5 format that `python -m dexroam_train.convert source=dexroam_hdf5` reads.
Imports only `dexroam_train.core` and third-party packages.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless by default

from dexroam_train.sim.config import SimConfig, SimSettingError  # noqa: E402
from dexroam_train.sim.env import DexRoamSimEnv  # noqa: E402
from dexroam_train.sim.tasks import TASKS  # noqa: E402

__all__ = ["DexRoamSimEnv", "SimConfig", "SimSettingError", "TASKS"]
