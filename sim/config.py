"""The simulator's settings, checked once: a bad value is one `SimSettingError` naming it."""

from __future__ import annotations

from dataclasses import dataclass

from dexroam_train.core.action_space import ACTION_MODES
from dexroam_train.sim.errors import SimSettingError
from dexroam_train.sim.tasks import TASKS, check_scene_spread

__all__ = ["SimConfig", "SimSettingError"]


@dataclass(frozen=True)
class SimConfig:
    """Settings of `DexRoamSimEnv`.

    task: a registered task name (`tasks.TASKS`).
    action_mode: how the arm/torso action slots are read, "relative" (dT in the pose's own frame)
        or "absolute" (next pose in the base frame), as the dataset was converted.
    image_size: (height, width) of each head view.
    control_hz: policy steps per second (the dataset's fps); physics_dt: physics step (s), a
        whole number of which make one control step.
    max_steps: control steps before truncation (None: the task's duration at control_hz).
    scene_spread: the fraction of the task's initial-condition ranges drawn (`tasks`), 0..1.
    """

    task: str = "box_lift"
    action_mode: str = "relative"
    image_size: tuple[int, int] = (96, 128)
    control_hz: float = 10.0
    physics_dt: float = 0.002
    max_steps: int | None = None
    terminate_on_success: bool = False
    scene_spread: float = 1.0

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise SimSettingError("task", self.task, f"one of {sorted(TASKS)}")
        object.__setattr__(self, "scene_spread", check_scene_spread(self.scene_spread))
        if self.action_mode not in ACTION_MODES:
            raise SimSettingError("action_mode", self.action_mode, f"one of {ACTION_MODES}")
        size = tuple(self.image_size) if _is_pair(self.image_size) else None
        if size is None or not all(_positive_int(v) for v in size):
            raise SimSettingError("image_size", self.image_size, "(height, width), both > 0")
        object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))
        for name in ("control_hz", "physics_dt"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not value > 0:
                raise SimSettingError(name, value, "a number > 0")
        ratio = 1.0 / (self.control_hz * self.physics_dt)
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise SimSettingError(
                "physics_dt",
                self.physics_dt,
                f"a whole fraction of the control period 1/control_hz = {1 / self.control_hz:g} s",
            )
        if self.max_steps is not None and not _positive_int(self.max_steps):
            raise SimSettingError("max_steps", self.max_steps, "an integer > 0 or None")

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(1.0 / (self.control_hz * self.physics_dt)))


def _is_pair(value: object) -> bool:
    return isinstance(value, (tuple, list)) and len(value) == 2


def _positive_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0
