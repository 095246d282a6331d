"""The training config, typed: Hydra structured configs (dataclasses in the ConfigStore).

`conf/train.yaml` starts from the `train_schema` node registered here, so every key it and its
groups (recipe/, data/, optimizer/, scheduler/) set is typed: an unknown key or a value of the
wrong type fails when Hydra composes the config, naming the key. Each setting's allowed range is
declared beside it (`setting(..., check=...)`) and checked by `TrainConfig.problems()`;
`from_hydra(cfg)` returns the typed `TrainConfig` or raises `PreflightError` with every setting
that is out of range. The trainer saves the config it trained with as `train_config.yaml` in each
checkpoint's `pretrained_model/`; `load_train_config(path)` reads it back typed (export,
evaluation).

One owner per setting:
- chunk length: `policy.chunk_size` (the policy config; `n_action_steps` follows it unless set);
- normalization: `policy.per_source_stats` (per-source or pooled stats; saved with the policy);
- optimizer: the `optimizer` node (`_target_: torch.optim.AdamW`); its defaults are the policy's
  LeRobot preset (`${policy.optimizer_lr}`, ...), and the values it trains with are written back
  into the policy config, so config.json says what was used;
- scheduler: the `scheduler` node (`_target_` a builder in training/schedules.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

from omegaconf import MISSING, OmegaConf

from dexroam_train.core import layout
from dexroam_train.core.action_space import ACTION_MODES


# ----------------------------------------------------------------------------------------------
# Problems (shared with training/preflight.py, which checks the datasets)
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Problem:
    """One thing wrong: `where` is a dataset root (or "" for a setting), `feature` the feature,
    field or config key."""

    where: str
    feature: str
    expected: str
    found: str

    def __str__(self) -> str:
        head = f"{self.where}: {self.feature}" if self.where else self.feature
        return f"{head}: expected {self.expected}; found {self.found}"


class PreflightError(ValueError):
    """Every problem found before training, in one message (one line per problem)."""

    def __init__(self, what: str, problems: Sequence[Problem]):
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{what}: {len(self.problems)} problem(s) found before training:\n{lines}")


# ----------------------------------------------------------------------------------------------
# Checks: value -> what was expected, or None when the value is fine
# ----------------------------------------------------------------------------------------------
Check = Callable[[Any], "str | None"]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))


def at_least(low: int, nullable: bool = False) -> Check:
    def check(v: Any) -> str | None:
        if v is None and nullable:
            return None
        if not _is_int(v) or v < low:
            return f"an integer >= {low}" + (" or null" if nullable else "")
        return None

    return check


def number_in(
    low: float, high: float | None = None, nullable: bool = False, open_low: bool = False
) -> Check:
    def check(v: Any) -> str | None:
        if v is None and nullable:
            return None
        low_ok = _is_number(v) and (float(v) > low if open_low else float(v) >= low)
        if low_ok and (high is None or float(v) <= high):
            return None
        lo = f"> {low}" if open_low else f">= {low}"
        bracket = "(" if open_low else "["
        expected = f"a number {lo}" if high is None else f"a number in {bracket}{low}, {high}]"
        return expected + (" or null" if nullable else "")

    return check


def one_of(*allowed: str, nullable: bool = False) -> Check:
    def check(v: Any) -> str | None:
        if v is None and nullable:
            return None
        if str(v) in allowed:
            return None
        return f"one of {', '.join(allowed)}" + (" or null" if nullable else "")

    return check


def betas_check(v: Any) -> str | None:
    ok = isinstance(v, list | tuple) and len(v) == 2
    if ok and all(_is_number(b) and 0 <= float(b) < 1 for b in v):
        return None
    return "two numbers in [0, 1), e.g. [0.9, 0.999]"


def setting(default: Any = MISSING, *, check: Check | None = None) -> Any:
    """A dataclass field whose allowed values are declared with it (MISSING: no default)."""
    return field(default=default, metadata={"check": check} if check else {})


class Validated:
    """Walks its fields: each declared check, nested configs, then `extra_problems`."""

    def problems(self, prefix: str = "") -> list[Problem]:
        out: list[Problem] = []
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            key = f"{prefix}{f.name}"
            check = f.metadata.get("check")
            expected = check(value) if check else None
            if expected is not None:
                out.append(Problem("", key, expected, repr(value)))
            if isinstance(value, Validated):
                out += value.problems(f"{key}.")
        return out + self.extra_problems(prefix)

    def extra_problems(self, prefix: str) -> list[Problem]:
        return []


# ----------------------------------------------------------------------------------------------
# Optimizer and scheduler nodes (conf/optimizer/, conf/scheduler/)
# ----------------------------------------------------------------------------------------------
@dataclass
class AdamWConfig(Validated):
    """torch.optim.AdamW, built by `hydra.utils.instantiate(cfg.optimizer, params)`."""

    _target_: str = "torch.optim.AdamW"
    lr: float = setting(check=number_in(0, open_low=True))
    betas: list[float] = setting(check=betas_check)
    eps: float = setting(1e-8, check=number_in(0, open_low=True))
    weight_decay: float = setting(0.0, check=number_in(0))
    fused: bool | None = None  # torch's fused CUDA kernel (null: torch decides)


@dataclass
class WarmupCosineConfig(Validated):
    """Linear warmup to the optimizer's lr, then cosine decay to lr * min_lr_ratio at the end of
    the stage (training/schedules.py). warmup_steps wins over warmup_ratio when set."""

    _target_: str = "dexroam_train.training.schedules.warmup_cosine"
    warmup_steps: int | None = setting(None, check=at_least(0, nullable=True))
    warmup_ratio: float = setting(0.05, check=number_in(0, 1))
    min_lr_ratio: float = setting(0.0, check=number_in(0, 1))


@dataclass
class PolicyPresetSchedulerConfig(Validated):
    """The policy config's own LeRobot scheduler preset (`get_scheduler_preset()`), built by
    LeRobot exactly as stock lerobot-train builds it."""

    _target_: str = "dexroam_train.training.schedules.policy_preset"


# _target_ -> schema: how a saved optimizer/scheduler node is read back typed
NODE_SCHEMAS: dict[str, type] = {
    AdamWConfig._target_: AdamWConfig,
    WarmupCosineConfig._target_: WarmupCosineConfig,
    PolicyPresetSchedulerConfig._target_: PolicyPresetSchedulerConfig,
}


# ----------------------------------------------------------------------------------------------
# The groups of conf/train.yaml
# ----------------------------------------------------------------------------------------------
@dataclass
class RecipeConfig(Validated):
    """One of the paper's recipes (conf/recipe/): source -> sampling weight per stage."""

    name: str = MISSING
    stage1: dict[str, float] | None = None  # human pretraining (two-stage recipes)
    stage2: dict[str, float] = MISSING  # the downstream stage (or the only one)

    @property
    def two_stage(self) -> bool:
        return self.stage1 is not None

    def extra_problems(self, prefix: str) -> list[Problem]:
        problems = []
        for stage in ("stage1", "stage2"):
            weights = getattr(self, stage)
            if weights is None:
                continue
            key = f"{prefix}{stage}"
            for source, weight in weights.items():
                if source not in layout.SOURCES:
                    expected, found = f"a source among {list(layout.SOURCES)}", repr(source)
                    problems.append(Problem("", f"{key}.{source}", expected, f"unknown {found}"))
                elif not _is_number(weight) or float(weight) < 0:
                    problems.append(
                        Problem("", f"{key}.{source}", "a sampling weight >= 0", repr(weight))
                    )
            if not any(_is_number(w) and float(w) > 0 for w in weights.values()):
                problems.append(
                    Problem("", key, "at least one source with a weight > 0", repr(dict(weights)))
                )
        return problems


@dataclass
class RobotDataConfig(Validated):
    roots: list[str] = field(default_factory=list)
    num_episodes: int | None = setting(None, check=at_least(0, nullable=True))  # training budget
    num_val_episodes: int = setting(2, check=at_least(0))  # held out, chosen by val_seed only
    val_seed: int = 0


@dataclass
class HumanDataConfig(Validated):
    roots: list[str] = field(default_factory=list)
    num_episodes: int | None = setting(None, check=at_least(0, nullable=True))


@dataclass
class DataConfig(Validated):
    """The datasets (conf/data/): local LeRobot v3.0 roots per source."""

    video_backend: str = setting("pyav", check=one_of("pyav", "torchcodec", "video_reader"))
    drop_last_frames: int = setting(0, check=at_least(0))
    item_cache_mb: int = setting(0, check=at_least(0))  # MiB of items kept in memory once read
    budget_per_task: bool = False
    mixed_roots: list[str] = field(default_factory=list)
    robot: RobotDataConfig = field(default_factory=RobotDataConfig)
    human: HumanDataConfig = field(default_factory=HumanDataConfig)
    # recorded by the trainer from the datasets (meta/dexroam.json); a value set here must agree
    action_mode: str | None = setting(None, check=one_of(*ACTION_MODES, nullable=True))

    def extra_problems(self, prefix: str) -> list[Problem]:
        """A dataset belongs to one list: one holding both sources goes once in mixed_roots."""
        lists = {
            f"{prefix}robot.roots": self.robot.roots,
            f"{prefix}human.roots": self.human.roots,
            f"{prefix}mixed_roots": self.mixed_roots,
        }
        seen: dict[Path, str] = {}
        problems = []
        for key, roots in lists.items():
            for r in roots:
                p = Path(str(r)).expanduser().resolve()
                if p in seen and seen[p] != key:
                    problems.append(
                        Problem(
                            str(p),
                            f"{seen[p]} and {key}",
                            "each dataset in one list (a dataset holding both sources: once in "
                            "data.mixed_roots, split by its episodes' source)",
                            "listed in both",
                        )
                    )
                seen.setdefault(p, key)
        return problems


@dataclass
class LoopConfig(Validated):
    """`train.*`: the downstream (stage-2 / one-stage) loop; every recipe gets the same budget."""

    steps: int = setting(1000, check=at_least(1))
    batch_size: int = setting(8, check=at_least(1))  # per process
    grad_accum_steps: int = setting(1, check=at_least(1))
    grad_clip_norm: float | None = setting(1.0, check=number_in(0, nullable=True))  # 0/null: off
    mixed_precision: str = setting("no", check=one_of("no", "bf16", "fp16"))
    num_workers: int = setting(0, check=at_least(0))
    find_unused_parameters: bool = False
    fsdp: bool = False
    fsdp_wrap_modules: list[str] | None = None  # null: the policy's own _fsdp_wrap_modules
    log_every: int = setting(10, check=at_least(1))
    save_every: int = setting(500, check=at_least(1))
    keep_last: int | None = setting(2, check=at_least(0, nullable=True))
    progress: bool = True


@dataclass
class PretrainConfig(Validated):
    """`pretrain.*`: stage 1 (human pretrain) of the two-stage recipes; null: as stage 2."""

    steps: int = setting(1000, check=at_least(1))
    batch_size: int | None = setting(None, check=at_least(1, nullable=True))
    lr: float | None = setting(None, check=number_in(0, nullable=True, open_low=True))
    warmup_ratio: float | None = setting(None, check=number_in(0, 1, nullable=True))
    warmup_steps: int | None = setting(None, check=at_least(0, nullable=True))
    cache_dir: str = "outputs/stage1_cache"

    def scheduler_overrides(self) -> dict[str, Any]:
        """The warmup of stage 1, when set (both keys: warmup_steps wins, as for the scheduler)."""
        if self.warmup_steps is None and self.warmup_ratio is None:
            return {}
        return {"warmup_steps": self.warmup_steps, "warmup_ratio": self.warmup_ratio or 0.0}


@dataclass
class ValidationConfig(Validated):
    every: int = setting(500, check=at_least(0))  # steps; also at the end; 0: only at the end
    max_batches: int = setting(8, check=at_least(1))
    batch_size: int = setting(8, check=at_least(1))
    seed: int = 0  # fixed flow-matching noise, independent of the training RNG


@dataclass
class WandbConfig(Validated):
    mode: str = setting("offline", check=one_of("offline", "online", "disabled"))
    project: str = "dexroam"
    entity: str | None = None
    name: str | None = None
    tags: list[str] = field(default_factory=list)


@dataclass
class TrainConfig(Validated):
    """`python -m dexroam_train`'s whole config (conf/train.yaml and its groups)."""

    policy: Any = MISSING  # a LeRobot PreTrainedConfig node (_target_), typed by its dataclass
    recipe: RecipeConfig = field(default_factory=RecipeConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optimizer: Any = MISSING  # a _target_ node, e.g. AdamWConfig
    scheduler: Any = MISSING  # a _target_ node, e.g. WarmupCosineConfig
    train: LoopConfig = field(default_factory=LoopConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    wandb: WandbConfig = field(default_factory=WandbConfig)
    seed: int = 1000
    output_dir: str = "outputs/train"
    resume: bool = False  # continue the run in output_dir from checkpoints/last
    device: str = setting("auto", check=one_of("auto", "cpu", "cuda"))
    # +experiment=sim_study: the study in miniature instead of one training run (a _target_ node,
    # dexroam_train.study.config.StudyConfig, checked by the study)
    study: Any = None

    def problems(self, prefix: str = "") -> list[Problem]:
        found = super().problems(prefix)
        if not self.recipe.two_stage:  # stage-1 settings do not apply to a one-stage recipe
            found = [p for p in found if not p.feature.startswith("pretrain.")]
        return found

    def extra_problems(self, prefix: str) -> list[Problem]:
        problems = []
        for key in ("optimizer", "scheduler"):
            node = getattr(self, key)  # a schema instance is checked with the other fields
            if not isinstance(node, Validated) and not (
                isinstance(node, dict) and node.get("_target_")
            ):
                problems.append(Problem("", key, "a node with a _target_", repr(node)))
        if self.recipe.two_stage and self.pretrain.scheduler_overrides():
            if not isinstance(self.scheduler, WarmupCosineConfig):
                problems.append(
                    Problem(
                        "",
                        "pretrain.warmup_steps / pretrain.warmup_ratio",
                        "null with this scheduler (only scheduler=warmup_cosine has a warmup "
                        "to override per stage)",
                        repr(self.pretrain.scheduler_overrides()),
                    )
                )
        return problems

    # ---- what the trainer reads ------------------------------------------------------------
    def stage_batch_size(self, stage: str) -> int:
        if stage == "stage1" and self.pretrain.batch_size is not None:
            return self.pretrain.batch_size
        return self.train.batch_size

    def stage_steps(self, stage: str) -> int:
        return self.pretrain.steps if stage == "stage1" else self.train.steps

    def optimizer_overrides(self, stage: str) -> dict[str, Any]:
        if stage == "stage1" and self.pretrain.lr is not None:
            return {"lr": self.pretrain.lr}
        return {}

    def scheduler_overrides(self, stage: str) -> dict[str, Any]:
        return self.pretrain.scheduler_overrides() if stage == "stage1" else {}

    def to_dict(self) -> dict[str, Any]:
        return OmegaConf.to_container(OmegaConf.structured(self), resolve=True)  # type: ignore[return-value]

    def to_yaml(self) -> str:
        return OmegaConf.to_yaml(OmegaConf.structured(self), resolve=True)


def register() -> None:
    """Put the schemas in Hydra's ConfigStore (conf/train.yaml and the group files use them)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    # at the root, not in the groups: the schemas are not options a user picks (--help lists the
    # groups' options); the group files name them with `/<schema>@_here_`
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="adamw_schema", node=AdamWConfig)
    cs.store(name="warmup_cosine_schema", node=WarmupCosineConfig)
    cs.store(name="policy_preset_schema", node=PolicyPresetSchedulerConfig)


def _typed_node(node: Any) -> Any:
    """A plain optimizer/scheduler mapping merged onto its schema (by _target_), when known."""
    if OmegaConf.is_dict(node):
        schema = NODE_SCHEMAS.get(str(node.get("_target_")))
        if schema is not None:
            return OmegaConf.merge(OmegaConf.structured(schema), node)
    return node


def _to_typed(cfg: Any) -> TrainConfig:
    """A config mapping (composed by Hydra, or read from a file) as a TrainConfig: merged onto
    the schema (a no-op for a composed one), optimizer/scheduler nodes typed by their _target_."""
    merged = OmegaConf.merge(OmegaConf.structured(TrainConfig), cfg)
    merged.optimizer = _typed_node(merged.optimizer)
    merged.scheduler = _typed_node(merged.scheduler)
    typed = OmegaConf.to_object(merged)
    assert isinstance(typed, TrainConfig)
    return typed


def from_hydra(cfg: Any) -> TrainConfig:
    """The composed Hydra config as a `TrainConfig`; raises PreflightError naming every setting
    outside its range."""
    typed = _to_typed(cfg)
    problems = typed.problems()
    if problems:
        raise PreflightError("invalid settings", problems)
    return typed


def load_train_config(path: str | Path) -> TrainConfig:
    """A saved train_config.yaml, typed; errors name the file and the key."""
    path = Path(path)
    raw = OmegaConf.load(path)
    if "optimizer" not in raw or "scheduler" not in raw:
        raise ValueError(
            f"{path}: a training config of an earlier dexroam-train (no `optimizer` / `scheduler` "
            "node: train.lr, train.warmup_* and data.horizon moved to optimizer.*, scheduler.* "
            "and policy.chunk_size); it is not read: retrain, or rewrite it with today's keys"
        )
    try:
        return _to_typed(raw)
    except Exception as exc:  # omegaconf's errors name the key; add the file
        raise ValueError(f"{path}: not a dexroam-train training config: {exc}") from exc


def node_dict(node: Any) -> dict[str, Any]:
    """An optimizer/scheduler node (schema instance or mapping) as a plain dict."""
    if is_dataclass(node):
        return OmegaConf.to_container(OmegaConf.structured(node), resolve=True)  # type: ignore[return-value]
    return dict(node)
