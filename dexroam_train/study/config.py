"""The settings of the study in miniature (`python -m dexroam_train +experiment=sim_study`).

`StudyConfig` is the `study` node of conf/experiment/sim_study.yaml (a `_target_` node, so a
typo in `study.<key>` is refused by name before anything runs). `size` picks a preset for every
setting left null; an explicit value wins. `resolved()` returns the settings the study runs with
and raises one `StudySettingError` naming `study.<field>` for a value it cannot take.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

RECIPES = ("robot_only", "cotrain", "pretrain_ft", "pretrain_cotrain_ft")
"""The paper's recipes (conf/recipe/), in the report's order."""
ABLATIONS = ("no_temporal", "no_hands")
"""Human data converted without one alignment stage, trained with `cotrain`."""
ACTION_MODES = ("relative", "absolute")
EMBODIMENTS = {"shared": [0, 0], "per_source": [0, 1]}
"""GR00T's embodiment id of (robot, human): `shared` trains both through one state encoder and
action encoder/decoder, as DexRoam trains both under NEW_EMBODIMENT; `per_source` gives the
human its own (groot_tiny's preset)."""
POLICIES = ("groot_tiny", "pi05_tiny")

# Preset per size; every field a preset names is a StudyConfig field left null there.
#   smoke:   the whole path in a few minutes (CI and tests); its figures mean nothing.
#   default: this 2-core CPU machine, within the hour (docs/sim_study.md says why this size
#            and what it measured).
#   full:    the paper's shape (budgets 10/25/50, 50 human demos, 3 seeds, 50 rollouts per
#            checkpoint, 96x128 views, 6000 steps): a GPU machine (docs/sim_study.md).
SIZES: dict[str, dict[str, Any]] = {
    "smoke": dict(
        robot_budgets=[1],
        human_episodes=2,
        seeds=[0],
        eval_episodes=1,
        eval_max_steps=5,
        image_size=[24, 32],
        steps=2,
        pretrain_steps=2,
        batch_size=2,
        chunk_size=4,
        n_action_steps=2,
        num_val_episodes=1,
        ablation_budget=1,
        videos=0,
        scene_spread=1.0,
        action_mode="absolute",  # the default's path (its relative-action twins included)
    ),
    "default": dict(
        robot_budgets=[5, 10],  # b and 2b: the paper's "b robot + human vs 2b robot-only"
        human_episodes=20,
        seeds=[0, 1],
        eval_episodes=10,
        # 1.5x the teleoperator's mean steps (box_lift ~100, pick_place ~187 at half spread): a
        # failing rollout costs less than the task's whole duration (200, 400)
        eval_max_steps={"box_lift": 150, "pick_place": 280},
        image_size=[48, 64],
        steps=1500,
        pretrain_steps=1500,
        batch_size=8,
        chunk_size=16,
        n_action_steps=8,
        num_val_episodes=2,
        ablation_budget=5,
        videos=1,
        # half the task's ranges: the full ones need ~4000 steps from 20 demos to reach 40%,
        # which the hour on 2 cores cannot buy 22 times (docs/sim_study.md)
        scene_spread=0.5,
        # the paper's: absolute ones carry where the human stands into the robot's targets
        # (docs/sim_study.md, the first default run)
        action_mode="relative",
    ),
    "full": dict(
        robot_budgets=[10, 25, 50],
        human_episodes=50,
        seeds=[0, 1, 2],
        eval_episodes=50,
        eval_max_steps=None,
        image_size=[96, 128],
        steps=6000,
        pretrain_steps=6000,
        batch_size=32,
        chunk_size=16,
        n_action_steps=8,
        num_val_episodes=2,
        ablation_budget=25,
        videos=2,
        scene_spread=1.0,
        action_mode="relative",  # the paper's
    ),
}


def _for_task(value: Any, task: str) -> Any:
    """A preset's value; a dict is one value per task (None for a task it does not name)."""
    return value.get(task) if isinstance(value, dict) else value


class StudySettingError(ValueError):
    """A study setting with a value it cannot take; the message starts with `study.<field>`."""

    def __init__(self, setting: str, value: object, expected: str):
        self.setting = setting
        super().__init__(f"study.{setting}: {value!r} is not allowed; expected {expected}")


@dataclass
class StudyConfig:
    """What the study runs (conf/experiment/sim_study.yaml documents each field)."""

    size: str = "default"
    task: str = "box_lift"
    scene_spread: float | None = None
    recipes: list[str] = field(default_factory=lambda: list(RECIPES))
    ablations: list[str] = field(default_factory=lambda: list(ABLATIONS))
    robot_budgets: list[int] | None = None
    human_episodes: int | None = None
    seeds: list[int] | None = None
    ablation_budget: int | None = None
    eval_episodes: int | None = None
    eval_seed: int = 0
    eval_max_steps: int | None = None
    image_size: list[int] | None = None
    policy: str = "groot_tiny"
    action_mode: str | None = None
    embodiment: str = "shared"
    steps: int | None = None
    pretrain_steps: int | None = None
    batch_size: int | None = None
    chunk_size: int | None = None
    n_action_steps: int | None = None
    num_val_episodes: int | None = None
    lr: float = 2e-3
    tune_vision: bool = True
    robot_demo_seed: int = 1000
    human_demo_seed: int = 5000
    gap: dict[str, Any] = field(default_factory=dict)
    tracking_noise: bool = True
    workers: int = 2
    item_cache_mb: int = 2048
    videos: int | None = None
    device: str = "cpu"

    def resolved(self) -> StudyConfig:
        """The settings with the size's preset filled in, checked."""
        if self.size not in SIZES:
            raise StudySettingError("size", self.size, f"one of {', '.join(SIZES)}")
        preset = SIZES[self.size]
        filled = {
            k: (
                _for_task(preset[k], self.task)
                if getattr(self, k) is None and k in preset
                else getattr(self, k)
            )
            for k in (f.name for f in dataclasses.fields(self))
        }
        out = StudyConfig(**filled)
        out.check()
        return out

    def human_gap(self) -> Any:
        """The simulated human's `HumanGap` from `gap` (its fields by name)."""
        from dexroam_train.sim.human import HumanGap

        names = {f.name for f in dataclasses.fields(HumanGap)}
        given = {k: v for k, v in self.gap.items() if v is not None}  # null: HumanGap's default
        unknown = sorted(set(given) - names)
        if unknown:
            raise StudySettingError(
                f"gap.{unknown[0]}", given[unknown[0]], f"a HumanGap field: {sorted(names)}"
            )
        gap = HumanGap(**given)
        try:
            gap.check()
        except ValueError as e:  # human.<field>: ... -> study.gap.<field>: ...
            raise StudySettingError(
                "gap." + str(e).split(":", 1)[0].removeprefix("human."), "", str(e)
            ) from None
        return gap

    def check(self) -> None:
        from dexroam_train.sim.errors import SimSettingError
        from dexroam_train.sim.tasks import TASKS, check_scene_spread

        if self.task not in TASKS:
            raise StudySettingError("task", self.task, f"one of {', '.join(TASKS)}")
        _names("recipes", self.recipes, RECIPES)
        _names("ablations", self.ablations, ABLATIONS, allow_empty=True)
        if not self.seeds:
            raise StudySettingError("seeds", self.seeds, "at least one training seed")
        if len(set(self.seeds)) != len(self.seeds):
            raise StudySettingError("seeds", self.seeds, "distinct seeds")
        if not self.robot_budgets or any(int(b) < 1 for b in self.robot_budgets):
            raise StudySettingError(
                "robot_budgets", self.robot_budgets, "one or more positive demonstration counts"
            )
        if self.ablations and self.ablation_budget not in self.robot_budgets:
            raise StudySettingError(
                "ablation_budget",
                self.ablation_budget,
                f"one of robot_budgets {self.robot_budgets}",
            )
        for name in ("human_episodes", "eval_episodes", "steps", "pretrain_steps", "batch_size"):
            _positive(name, getattr(self, name))
        for name in ("chunk_size", "n_action_steps", "workers"):
            _positive(name, getattr(self, name))
        if type(self.item_cache_mb) is not int or self.item_cache_mb < 0:
            raise StudySettingError("item_cache_mb", self.item_cache_mb, "MiB >= 0 (0: off)")
        if self.n_action_steps > self.chunk_size:
            raise StudySettingError(
                "n_action_steps", self.n_action_steps, f"at most chunk_size ({self.chunk_size})"
            )
        if self.num_val_episodes is None or self.num_val_episodes < 1:
            raise StudySettingError("num_val_episodes", self.num_val_episodes, ">= 1")
        if self.eval_max_steps is not None:
            _positive("eval_max_steps", self.eval_max_steps)
        if not (isinstance(self.image_size, list | tuple) and len(self.image_size) == 2):
            raise StudySettingError("image_size", self.image_size, "[height, width]")
        if any(int(v) < 8 for v in self.image_size):
            raise StudySettingError("image_size", self.image_size, "both sides >= 8 pixels")
        try:
            check_scene_spread(self.scene_spread)
        except SimSettingError as e:
            raise StudySettingError("scene_spread", self.scene_spread, e.expected) from None
        if self.policy not in POLICIES:
            raise StudySettingError("policy", self.policy, f"one of {', '.join(POLICIES)}")
        if self.embodiment not in EMBODIMENTS:
            raise StudySettingError(
                "embodiment", self.embodiment, f"one of {', '.join(EMBODIMENTS)}"
            )
        if self.action_mode not in ACTION_MODES:
            raise StudySettingError("action_mode", self.action_mode, "relative or absolute")
        if self.device not in ("cpu", "cuda", "auto"):
            raise StudySettingError("device", self.device, "cpu, cuda or auto")
        demos = max(self.robot_budgets) + self.num_val_episodes
        seeds = {
            "robot_demo_seed": range(self.robot_demo_seed, self.robot_demo_seed + 2 * demos),
            "human_demo_seed": range(
                self.human_demo_seed, self.human_demo_seed + 2 * self.human_episodes
            ),
            "eval_seed": range(self.eval_seed, self.eval_seed + self.eval_episodes),
        }
        for a, b in (("robot_demo_seed", "eval_seed"), ("human_demo_seed", "eval_seed")):
            if set(seeds[a]) & set(seeds[b]):
                raise StudySettingError(
                    a, getattr(self, a), f"scene seeds disjoint from the evaluation's {seeds[b]}"
                )
        self.human_gap()

    @property
    def robot_demos(self) -> int:
        """Robot demonstrations recorded: the largest budget plus the validation episodes."""
        return max(self.robot_budgets) + self.num_val_episodes


def _names(setting: str, values: Any, allowed: tuple[str, ...], allow_empty: bool = False) -> None:
    if not isinstance(values, list | tuple) or (not values and not allow_empty):
        raise StudySettingError(setting, values, f"a list of {', '.join(allowed)}")
    for v in values:
        if v not in allowed:
            raise StudySettingError(setting, v, f"one of {', '.join(allowed)}")


def _positive(setting: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise StudySettingError(setting, value, "a positive integer")
