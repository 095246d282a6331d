"""The paper's four recipes on one interface (conf/recipe/*.yaml):

    robot_only            stage2 {robot}
    cotrain               stage2 {robot, human}
    pretrain_ft           stage1 {human} -> stage2 {robot}
    pretrain_cotrain_ft   stage1 {human} -> stage2 {robot, human}

Stage 2 (or the only stage) always gets the same budget (`train.*`, the optimizer and scheduler
nodes), so recipes are compared at equal downstream finetuning. Stage 1 uses `pretrain.*` and runs
in a cache directory keyed by a hash of everything that determines its result (the policy config
with its chunk and normalization, human episodes, optimizer and scheduler, seed): the runs of a sweep that differ only in the robot budget or the
recipe's stage 2 reuse one finished stage-1 checkpoint instead of retraining it.

A source whose budget leaves it with no training episodes is dropped from the stage's mixture.
A one-stage recipe left with no data (robot_only at 0 robot episodes) is "not applicable": the
run writes results.json saying so and exits cleanly. A two-stage recipe whose stage 2 is left with
no data reports its stage-1 model (human-only training).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dexroam_train.core.action_space import DEFAULT_ACTION_MODE, ActionSpace
from dexroam_train.core.dataset_meta import DexroamDatasetMetadata
from dexroam_train.training import mixture, preflight
from dexroam_train.training.config import TrainConfig, from_hydra, node_dict
from dexroam_train.training.interrupt import TrainingInterrupted
from dexroam_train.training.loop import Shared, StageSpec, train_stage
from dexroam_train.training.resume import resume_config, write_run_config

logger = logging.getLogger(__name__)

RESULTS = "results.json"
STAGE1_DONE = "DONE.json"


def _weights(spec: dict[str, float] | None, split: mixture.Split) -> dict[str, float]:
    """Recipe weights restricted to sources that have training episodes."""
    if spec is None:
        return {}
    w = {str(k): float(v) for k, v in spec.items() if float(v) > 0}
    return {s: v for s, v in w.items() if split.train.get(s)}


def optimizer_node(config: TrainConfig, stage: str = "main") -> dict[str, Any]:
    """The optimizer a stage builds (`_target_` node, stage-1 overrides applied)."""
    return node_dict(config.optimizer) | config.optimizer_overrides(stage)


def scheduler_node(config: TrainConfig, stage: str = "main") -> dict[str, Any]:
    """The LR scheduler a stage builds (`_target_` node, stage-1 overrides applied)."""
    return node_dict(config.scheduler) | config.scheduler_overrides(stage)


def _stage_spec(
    config: TrainConfig,
    name: str,
    output_dir: Path,
    weights: dict[str, float],
    init_from: Path | None,
) -> StageSpec:
    t = config.train
    optimizer, scheduler = optimizer_node(config, name), scheduler_node(config, name)
    logger.info("%s: optimizer %s; scheduler %s", name, optimizer, scheduler)
    return StageSpec(
        name=name,
        output_dir=output_dir,
        weights=weights,
        steps=config.stage_steps(name),
        batch_size=config.stage_batch_size(name),
        optimizer=optimizer,
        scheduler=scheduler,
        grad_accum_steps=t.grad_accum_steps,
        grad_clip_norm=float(t.grad_clip_norm) if t.grad_clip_norm else None,
        init_from=init_from,
        resume=config.resume or name == "stage1",  # a partial stage-1 cache entry always resumes
        seed=config.seed,
        log_every=t.log_every,
        save_every=t.save_every,
        keep_last=t.keep_last,
        val_every=config.validation.every,
        val_batches=config.validation.max_batches,
        val_batch_size=config.validation.batch_size,
        val_seed=config.validation.seed,
        num_workers=t.num_workers,
        progress=t.progress,
        config_yaml=config.to_yaml(),
        wandb=node_dict(config.wandb),
    )


def datasets_action_mode(roots: Sequence[Path]) -> str:
    """The action_mode (relative | absolute) the converters recorded in every dataset's
    meta/dexroam.json; datasets that disagree cannot be trained together. Datasets without the
    record (not written by our converter) count as relative, the converters' default."""
    modes: dict[str, list[str]] = {}
    for root in roots:
        mode = DexroamDatasetMetadata(root).action_space.mode
        modes.setdefault(mode, []).append(str(root))
    if len(modes) > 1:
        detail = "; ".join(f"{m}: {r}" for m, r in modes.items())
        raise ValueError(
            f"datasets disagree on action_mode ({detail}): relative and absolute actions "
            "cannot be trained into one policy; reconvert with one action_mode"
        )
    return next(iter(modes), DEFAULT_ACTION_MODE)


def dataset_fingerprint(root: Path) -> list:
    return DexroamDatasetMetadata(root).fingerprint()


def stage1_key(
    config: TrainConfig,
    spec: StageSpec,
    catalog: mixture.EpisodeCatalog,
    split: mixture.Split,
    num_processes: int = 1,
) -> str:
    """Hash of what determines the stage-1 result (robot data, stage 2 and output paths excluded).
    The number of processes is in it: it sets the global batch and each rank's sample stream."""
    human = split.train.get("human", [])
    roots = sorted({str(catalog.roots[e.dataset]) for e in human})
    fingerprint = {r: dataset_fingerprint(Path(r)) for r in roots}
    key = {
        "num_processes": int(num_processes),
        "policy": config.policy,  # chunk_size and per_source_stats included
        "drop_last_frames": config.data.drop_last_frames,
        "episodes": [(str(catalog.roots[e.dataset]), e.episode_index) for e in human],
        "datasets": fingerprint,
        "weights": spec.weights,
        "val": [(str(catalog.roots[e.dataset]), e.episode_index) for e in split.val],
        "optim": [
            spec.steps,
            spec.batch_size,
            spec.optimizer,
            spec.scheduler,
            spec.grad_accum_steps,
            spec.grad_clip_norm,
        ],
        "seed": spec.seed,
        "mixed_precision": config.train.mixed_precision,
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _write_json_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=str))
    os.replace(tmp, path)


@contextlib.contextmanager
def _file_lock(path: Path, enabled: bool = True):
    if not enabled:
        yield
        return
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def make_accelerator(config: TrainConfig) -> Any:
    from accelerate import Accelerator, DistributedDataParallelKwargs
    from accelerate.state import AcceleratorState

    # Several runs in one process (sweeps with the basic launcher, the demo, tests) may ask for a
    # different mixed precision: drop the previous run's accelerator state, keep the process group.
    AcceleratorState._reset_state(reset_partial_state=False)
    # Flow-matching policies leave some parameters out of a given loss (e.g. sampling-only heads,
    # per-embodiment weights of an absent source): DDP must look for unused parameters.
    ddp = DistributedDataParallelKwargs(find_unused_parameters=config.train.find_unused_parameters)
    return Accelerator(
        mixed_precision=config.train.mixed_precision,
        cpu=config.device == "cpu",
        kwargs_handlers=[ddp],
    )


def use_fsdp(config: TrainConfig, accelerator: Any) -> bool:
    """Shard with FSDP when `train.fsdp=true` or accelerate's config says `distributed_type: FSDP`
    (the trainer shards the policy itself: training/sharding.py)."""
    from accelerate.utils import DistributedType

    wanted = config.train.fsdp or accelerator.distributed_type == DistributedType.FSDP
    if wanted and accelerator.num_processes < 2:
        logger.warning("train.fsdp: a single process has nothing to shard over; training unsharded")
        return False
    return wanted


# AdamW node key -> the LeRobot preset field of the policy config it is written back to
_OPTIMIZER_PRESET_FIELDS = {
    "lr": "optimizer_lr",
    "betas": "optimizer_betas",
    "eps": "optimizer_eps",
    "weight_decay": "optimizer_weight_decay",
}


def policy_config_factory(config: TrainConfig, action_mode: str | None = None):
    """Builds the policy config. The optimizer settings trained with and the datasets' recorded
    `action_mode` go into its fields, so config.json of every checkpoint says what was used (and
    stock lerobot-train, reading the preset, would use the same)."""
    from hydra.utils import instantiate

    def make():
        import torch

        device = "cuda" if torch.cuda.is_available() and config.device != "cpu" else "cpu"
        policy_config = instantiate(config.policy, _convert_="all", device=device)
        optimizer = node_dict(config.optimizer)
        for key, preset_field in _OPTIMIZER_PRESET_FIELDS.items():
            if key in optimizer and hasattr(policy_config, preset_field):
                value = optimizer[key]
                setattr(policy_config, preset_field, tuple(value) if key == "betas" else value)
        if hasattr(policy_config, "optimizer_grad_clip_norm"):
            policy_config.optimizer_grad_clip_norm = float(config.train.grad_clip_norm or 0.0)
        if action_mode is not None:
            where = "training datasets"
            policy_config.action_mode = ActionSpace.parse(action_mode, where=where).mode
        return policy_config

    return make


def _check_policy(factory: Any) -> Any:
    """The policy config, built once before anything else: its own checks (its dataclass's
    __post_init__) become a settings problem naming `policy`."""
    from hydra.errors import InstantiationException

    try:
        return factory()
    except (InstantiationException, TypeError, ValueError) as exc:
        cause = exc.__cause__ or exc
        raise preflight.PreflightError(
            "invalid settings",
            [preflight.Problem("", "policy", "a valid policy config", f"{cause}")],
        ) from None


def _train(spec: StageSpec, shared: Shared, run_dir: Path) -> dict[str, Any]:
    """train_stage; an interruption names the run's directory (what resume=true takes), also
    when it hit stage 1, which trains in the shared cache."""
    try:
        return train_stage(spec, shared)
    except TrainingInterrupted as stop:
        stop.output_dir = run_dir
        raise


@dataclass
class RunPlan:
    """What a run decided before training: its config, directory, data and the shared parts."""

    config: TrainConfig
    out: Path
    shared: Shared
    result: dict[str, Any]  # results.json, filled as the stages finish


def run(cfg: Any, overrides: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the configured recipe (the composed Hydra config, or a TrainConfig); writes
    `<output_dir>/results.json` and returns its content. With `resume=true` the run's saved
    config is the config (`training/resume.py`); `overrides` are the command line's settings,
    checked against it (None: every setting of `cfg` is)."""
    t0 = time.perf_counter()
    plan = prepare(settle_config(cfg, overrides))
    stage1 = train_stage1(plan)
    train_stage2(plan, stage1)
    plan.result["seconds"] = time.perf_counter() - t0
    if plan.shared.accelerator.is_main_process:
        _write_json_atomic(plan.out / RESULTS, plan.result)
    return plan.result


def settle_config(cfg: Any, overrides: Sequence[str] | None) -> TrainConfig:
    """The typed config to run: as given, or the run's own when resuming."""
    config = cfg if isinstance(cfg, TrainConfig) else from_hydra(cfg)
    if config.resume:
        config = resume_config(config, overrides)
    data = config.data
    if not (data.robot.roots or data.human.roots or data.mixed_roots):
        raise ValueError(
            "no datasets given: set data.robot.roots=[...], data.human.roots=[...] "
            "and/or data.mixed_roots=[...] (local LeRobot v3.0 roots)"
        )
    return config


def prepare(config: TrainConfig) -> RunPlan:
    """Every check before anything is built (datasets, policy, action mode), then the catalog,
    the split and what the stages share."""
    data = config.data
    preflight.check_run(config)  # every dataset checked: all problems in one error
    probe_config = _check_policy(policy_config_factory(config))
    out = Path(config.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    accelerator = make_accelerator(config)
    if accelerator.is_main_process:
        write_run_config(config)  # what `resume=true output_dir=...` continues with
    budgets = {"robot": data.robot.num_episodes, "human": data.human.num_episodes}
    result: dict[str, Any] = {
        "recipe": config.recipe.name,
        "budgets": budgets,
        "seed": config.seed,
        "status": "ok",
        "policy": str(getattr(probe_config, "type", "?")),
    }
    catalog = mixture.build_catalog(
        {"robot": list(data.robot.roots), "human": list(data.human.roots)},
        mixed_roots=list(data.mixed_roots),
        horizon=int(probe_config.chunk_size),  # the one owner of the action chunk
        video_backend=data.video_backend,
    )
    action_mode = _run_action_mode(config, catalog)
    result["action_mode"] = action_mode
    split = mixture.split_episodes(
        catalog,
        budgets,
        data.robot.num_val_episodes,
        data.robot.val_seed,
        config.seed,
        per_task=data.budget_per_task,
    )
    result["episodes"] = {s: len(v) for s, v in split.train.items()} | {"val": len(split.val)}
    if accelerator.is_main_process:
        (out / "split.json").write_text(json.dumps(split.describe(), indent=2))
    shared = Shared(
        accelerator=accelerator,
        catalog=catalog,
        split=split,
        dataset=mixture.MixtureDataset(catalog, item_cache_mb=data.item_cache_mb),
        policy_config_factory=policy_config_factory(config, action_mode),
        drop_last_frames=data.drop_last_frames,
        fsdp=use_fsdp(config, accelerator),
        fsdp_wrap_modules=config.train.fsdp_wrap_modules or None,
    )
    return RunPlan(config, out, shared, result)


def _run_action_mode(config: TrainConfig, catalog: mixture.EpisodeCatalog) -> str:
    """The datasets' recorded action mode (they must agree); `data.action_mode`, when set, must
    equal it. It goes into the policy config's typed `action_mode` field (config.json of every
    checkpoint: its one record), which export, serving and evaluation read."""
    action_mode = datasets_action_mode(catalog.roots)
    setting = config.data.action_mode
    if setting is not None and setting != action_mode:
        raise preflight.PreflightError(
            "invalid settings",
            [
                preflight.Problem(
                    "",
                    "data.action_mode",
                    f"the datasets' recorded mode {action_mode!r} (or null)",
                    repr(setting),
                )
            ],
        )
    return action_mode


def train_stage1(plan: RunPlan) -> dict[str, Any] | None:
    """Stage 1 (human pretrain) of a two-stage recipe, trained once per key in the shared cache
    (or reused from it); None for a one-stage recipe."""
    config, shared, result = plan.config, plan.shared, plan.result
    recipe, accelerator, split = config.recipe, shared.accelerator, shared.split
    if recipe.stage1 is None:
        return None
    w1 = _weights(recipe.stage1, split)
    if not w1:
        raise ValueError(
            f"recipe {recipe.name}: stage 1 needs human episodes (data.human.roots is empty?)"
        )
    cache_root = Path(config.pretrain.cache_dir)
    probe = _stage_spec(config, "stage1", cache_root, w1, None)
    key = stage1_key(config, probe, shared.catalog, split, accelerator.num_processes)
    cache = cache_root / key
    probe.output_dir = cache
    done = cache / STAGE1_DONE
    # Parallel sweep jobs (e.g. a joblib launcher) sharing a key: the first trains, the others
    # wait on the lock and then reuse. DDP ranks decide together instead (no lock).
    with _file_lock(cache_root / f"{key}.lock", enabled=accelerator.num_processes == 1):
        reused = done.exists()
        if reused:
            stage1 = json.loads(done.read_text())
            logger.info("stage 1: reusing %s", cache)
        else:
            cache.mkdir(parents=True, exist_ok=True)
            stage1 = _train(probe, shared, plan.out)
            if accelerator.is_main_process:
                _write_json_atomic(done, stage1)
    accelerator.wait_for_everyone()
    result["stage1"] = {
        "key": key,
        "cache": str(cache),
        "reused": reused,
        "checkpoint": stage1["checkpoint"],
        "val": stage1.get("val", {}),
    }
    return stage1


def train_stage2(plan: RunPlan, stage1: dict[str, Any] | None) -> None:
    """The downstream stage (or the only one), from the stage-1 weights when there are; with no
    data for it, the stage-1 model is the result (or the run does not apply)."""
    config, result = plan.config, plan.result
    recipe = config.recipe
    w2 = _weights(recipe.stage2, plan.shared.split)
    if not w2:
        if stage1 is None:
            result["status"] = "not_applicable"
            result["reason"] = (
                f"recipe {recipe.name} has no training data with budgets {result['budgets']} "
                f"(robot-only with 0 robot episodes)"
            )
        else:
            result["note"] = (
                "stage 2 has no data (0 robot episodes): the stage-1 model is the result"
            )
            result["val"] = stage1.get("val", {})
            result["checkpoint"] = stage1["checkpoint"]
        return
    result["weights"] = w2
    init_from = Path(stage1["checkpoint"]) if stage1 is not None else None
    name = "stage2" if recipe.stage1 is not None else "main"
    spec = _stage_spec(config, name, plan.out, w2, init_from)
    result["optimizer"] = spec.optimizer
    result["scheduler"] = spec.scheduler
    result["grad_clip_norm"] = spec.grad_clip_norm
    r2 = _train(spec, plan.shared, plan.out)
    result.update(
        val=r2["val"],
        checkpoint=r2["checkpoint"],
        final_loss=r2["final_loss"],
        steps=r2["steps"],
    )
