"""The paper's four recipes on one interface (conf/recipe/*.yaml):

    robot_only            stage2 {robot}
    cotrain               stage2 {robot, human}
    pretrain_ft           stage1 {human} -> stage2 {robot}
    pretrain_cotrain_ft   stage1 {human} -> stage2 {robot, human}

Stage 2 (or the only stage) always gets the same budget (`train.*`), so recipes are compared at
equal downstream finetuning. Stage 1 uses `pretrain.*` and runs in a cache directory keyed by a
hash of everything that determines its result (policy config, human episodes, optimisation,
seed, horizon, normalization): the runs of a sweep that differ only in the robot budget or the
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
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

from dexroam_train.action_space import DEFAULT_ACTION_MODE, ActionSpace
from dexroam_train.dataset_meta import DexroamDatasetMetadata
from dexroam_train.training import mixture, preflight
from dexroam_train.training.loop import Shared, StageSpec, train_stage, warmup_steps_for

logger = logging.getLogger(__name__)

RESULTS = "results.json"
STAGE1_DONE = "DONE.json"


def _weights(spec: Any, split: mixture.Split) -> dict[str, float]:
    """Recipe weights restricted to sources that have training episodes."""
    if spec is None:
        return {}
    w = {str(k): float(v) for k, v in dict(spec).items() if float(v) > 0}
    return {s: v for s, v in w.items() if split.train.get(s)}


# `train.<key>: null` takes the policy config's LeRobot optimizer preset field; a number wins.
OPTIMIZER_FROM_POLICY = {
    "lr": "optimizer_lr",
    "weight_decay": "optimizer_weight_decay",
    "betas": "optimizer_betas",
    "eps": "optimizer_eps",
    "grad_clip_norm": "optimizer_grad_clip_norm",
}
OPTIMIZER_FALLBACK = {
    "lr": 1e-4,
    "weight_decay": 0.0,
    "betas": (0.9, 0.999),
    "eps": 1e-8,
    "grad_clip_norm": 1.0,
}


def optimizer_settings(
    cfg: DictConfig, policy_config: Any, stage: str = "main"
) -> tuple[dict[str, Any], dict[str, str]]:
    """AdamW settings of a stage and where each came from. Precedence, highest first:
    `pretrain.<key>` (stage 1 only; lr), `train.<key>`, the policy config's `optimizer_<key>`
    (e.g. policy=pi05_tiny -> optimizer_lr 1e-3), then a generic default."""
    values: dict[str, Any] = {}
    origin: dict[str, str] = {}
    for key, policy_field in OPTIMIZER_FROM_POLICY.items():
        if stage == "stage1" and cfg.pretrain.get(key) is not None:
            values[key], origin[key] = cfg.pretrain[key], f"pretrain.{key}"
        elif cfg.train.get(key) is not None:
            values[key], origin[key] = cfg.train[key], f"train.{key}"
        elif getattr(policy_config, policy_field, None) is not None:
            values[key], origin[key] = (
                getattr(policy_config, policy_field),
                f"policy.{policy_field}",
            )
        else:
            values[key], origin[key] = OPTIMIZER_FALLBACK[key], "default"
    values["lr"], values["weight_decay"], values["eps"] = (
        float(values[k]) for k in ("lr", "weight_decay", "eps")
    )
    values["betas"] = tuple(float(b) for b in values["betas"])
    values["grad_clip_norm"] = float(values["grad_clip_norm"]) if values["grad_clip_norm"] else None
    return values, origin


def _stage_spec(
    cfg: DictConfig,
    name: str,
    output_dir: Path,
    weights: dict[str, float],
    init_from: Path | None,
    policy_config: Any = None,
) -> StageSpec:
    t = cfg.train
    p = cfg.pretrain if name == "stage1" else None

    def pick(key: str) -> Any:  # stage 1: `pretrain.<key>` unless null, else `train.<key>`
        return p[key] if p is not None and p.get(key) is not None else t[key]

    optim, optim_origin = optimizer_settings(cfg, policy_config, name)
    logger.info(
        "%s: AdamW %s", name, ", ".join(f"{k}={optim[k]} ({optim_origin[k]})" for k in optim)
    )

    steps = int(pick("steps"))
    if p is not None and (p.get("warmup_steps") is not None or p.get("warmup_ratio") is not None):
        warmup = warmup_steps_for(steps, p.get("warmup_steps"), p.get("warmup_ratio"))
    else:
        warmup = warmup_steps_for(steps, t.warmup_steps, t.warmup_ratio)
    return StageSpec(
        name=name,
        output_dir=output_dir,
        weights=weights,
        steps=steps,
        batch_size=int(pick("batch_size")),
        lr=optim["lr"],
        weight_decay=optim["weight_decay"],
        warmup_steps=warmup,
        grad_accum_steps=int(t.grad_accum_steps),
        betas=optim["betas"],
        eps=optim["eps"],
        min_lr_ratio=float(t.min_lr_ratio),
        grad_clip_norm=optim["grad_clip_norm"],
        init_from=init_from,
        resume=bool(cfg.resume) or name == "stage1",  # a partial stage-1 cache entry always resumes
        seed=int(cfg.seed),
        log_every=int(t.log_every),
        save_every=int(t.save_every),
        keep_last=t.keep_last,
        val_every=int(cfg.validation.every),
        val_batches=int(cfg.validation.max_batches),
        val_batch_size=int(cfg.validation.batch_size),
        val_seed=int(cfg.validation.seed),
        num_workers=int(t.num_workers),
        progress=bool(t.progress),
        config_yaml=OmegaConf.to_yaml(cfg, resolve=True),
        wandb=OmegaConf.to_container(cfg.wandb, resolve=True),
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
    cfg: DictConfig,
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
        "policy": OmegaConf.to_container(cfg.policy, resolve=True),
        "horizon": cfg.data.horizon,
        "normalization": cfg.data.normalization,
        "drop_last_frames": cfg.data.drop_last_frames,
        "episodes": [(str(catalog.roots[e.dataset]), e.episode_index) for e in human],
        "datasets": fingerprint,
        "weights": spec.weights,
        "val": [(str(catalog.roots[e.dataset]), e.episode_index) for e in split.val],
        "optim": [
            spec.steps,
            spec.batch_size,
            spec.lr,
            spec.weight_decay,
            spec.warmup_steps,
            spec.grad_accum_steps,
            list(spec.betas),
            spec.eps,
            spec.min_lr_ratio,
            spec.grad_clip_norm,
        ],
        "seed": spec.seed,
        "mixed_precision": cfg.train.mixed_precision,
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


def make_accelerator(cfg: DictConfig) -> Any:
    from accelerate import Accelerator, DistributedDataParallelKwargs
    from accelerate.state import AcceleratorState

    # Several runs in one process (sweeps with the basic launcher, the demo, tests) may ask for a
    # different mixed precision: drop the previous run's accelerator state, keep the process group.
    AcceleratorState._reset_state(reset_partial_state=False)
    # Flow-matching policies leave some parameters out of a given loss (e.g. sampling-only heads,
    # per-embodiment weights of an absent source): DDP must look for unused parameters.
    ddp = DistributedDataParallelKwargs(
        find_unused_parameters=bool(cfg.train.find_unused_parameters)
    )
    return Accelerator(
        mixed_precision=str(cfg.train.mixed_precision),
        cpu=str(cfg.device) == "cpu",
        kwargs_handlers=[ddp],
    )


def use_fsdp(cfg: DictConfig, accelerator: Any) -> bool:
    """Shard with FSDP when `train.fsdp=true` or accelerate's config says `distributed_type: FSDP`
    (the trainer shards the policy itself: training/sharding.py)."""
    from accelerate.utils import DistributedType

    wanted = (
        bool(cfg.train.get("fsdp", False)) or accelerator.distributed_type == DistributedType.FSDP
    )
    if wanted and accelerator.num_processes < 2:
        logger.warning("train.fsdp: a single process has nothing to shard over; training unsharded")
        return False
    return wanted


def policy_config_factory(cfg: DictConfig, horizon: int | None, action_mode: str | None = None):
    """Builds the policy config; `action_mode` (the datasets' recorded mode) goes into its typed
    field, so it is saved in config.json with every checkpoint."""
    from hydra.utils import instantiate

    def make():
        import torch

        device = "cuda" if torch.cuda.is_available() and str(cfg.device) != "cpu" else "cpu"
        config = instantiate(cfg.policy, _convert_="all", device=device)
        if horizon is not None:
            config.chunk_size = int(horizon)
            if (
                getattr(config, "n_action_steps", None) is not None
                and config.n_action_steps > horizon
            ):
                config.n_action_steps = int(horizon)
        if action_mode is not None:
            config.action_mode = ActionSpace.parse(action_mode, where="training datasets").mode
        return config

    return make


def run(cfg: DictConfig) -> dict[str, Any]:
    """Run the configured recipe; writes `<output_dir>/results.json` and returns its content."""
    t0 = time.perf_counter()
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    recipe = cfg.recipe
    budgets = {"robot": cfg.data.robot.num_episodes, "human": cfg.data.human.num_episodes}
    result: dict[str, Any] = {
        "recipe": recipe.name,
        "budgets": budgets,
        "seed": int(cfg.seed),
        "status": "ok",
    }

    if not (list(cfg.data.robot.roots) or list(cfg.data.human.roots) or list(cfg.data.mixed_roots)):
        raise ValueError(
            "no datasets given: set data.robot.roots=[...], data.human.roots=[...] "
            "and/or data.mixed_roots=[...] (local LeRobot v3.0 roots)"
        )
    # every setting and every dataset checked before anything is built: all problems in one error
    preflight.check_run(cfg)
    accelerator = make_accelerator(cfg)
    horizon = cfg.data.horizon
    factory = policy_config_factory(cfg, horizon)
    probe_config = factory()
    result["policy"] = str(getattr(probe_config, "type", "?"))
    if horizon is None:
        horizon = int(probe_config.chunk_size)
    catalog = mixture.build_catalog(
        {"robot": list(cfg.data.robot.roots), "human": list(cfg.data.human.roots)},
        mixed_roots=list(cfg.data.mixed_roots),
        horizon=int(horizon),
        video_backend=cfg.data.video_backend,
    )
    # every dataset must carry the same action semantics; the mode goes into the policy config's
    # typed `action_mode` field (config.json of every checkpoint), which export, serving and
    # evaluation read; train_config.yaml keeps it as `data.action_mode` too
    action_mode = datasets_action_mode(catalog.roots)
    factory = policy_config_factory(cfg, cfg.data.horizon, action_mode)
    with open_dict(cfg):
        cfg.data.action_mode = action_mode
    result["action_mode"] = action_mode
    split = mixture.split_episodes(
        catalog,
        budgets,
        int(cfg.data.robot.num_val_episodes),
        int(cfg.data.robot.val_seed),
        int(cfg.seed),
        per_task=bool(cfg.data.get("budget_per_task", False)),
    )
    result["episodes"] = {s: len(v) for s, v in split.train.items()} | {"val": len(split.val)}
    if accelerator.is_main_process:
        (out / "split.json").write_text(json.dumps(split.describe(), indent=2))
    shared = Shared(
        accelerator=accelerator,
        catalog=catalog,
        split=split,
        dataset=mixture.MixtureDataset(catalog),
        policy_config_factory=factory,
        normalization=str(cfg.data.normalization),
        drop_last_frames=int(cfg.data.drop_last_frames),
        fsdp=use_fsdp(cfg, accelerator),
        fsdp_wrap_modules=list(cfg.train.get("fsdp_wrap_modules") or []) or None,
    )

    init_from = None
    stage1_result = None
    if recipe.stage1 is not None:
        w1 = _weights(recipe.stage1, split)
        if not w1:
            raise ValueError(
                f"recipe {recipe.name}: stage 1 needs human episodes (data.human.roots is empty?)"
            )
        cache_root = Path(cfg.pretrain.cache_dir)
        probe = _stage_spec(cfg, "stage1", cache_root, w1, None, probe_config)
        key = stage1_key(cfg, probe, catalog, split, accelerator.num_processes)
        cache = cache_root / key
        probe.output_dir = cache
        done = cache / STAGE1_DONE
        # Parallel sweep jobs (e.g. a joblib launcher) sharing a key: the first trains, the others
        # wait on the lock and then reuse. DDP ranks decide together instead (no lock).
        with _file_lock(cache_root / f"{key}.lock", enabled=accelerator.num_processes == 1):
            reused = done.exists()
            if reused:
                stage1_result = json.loads(done.read_text())
                logger.info("stage 1: reusing %s", cache)
            else:
                cache.mkdir(parents=True, exist_ok=True)
                stage1_result = train_stage(probe, shared)
                if accelerator.is_main_process:
                    _write_json_atomic(done, stage1_result)
        accelerator.wait_for_everyone()
        init_from = Path(stage1_result["checkpoint"])
        result["stage1"] = {
            "key": key,
            "cache": str(cache),
            "reused": reused,
            "checkpoint": str(init_from),
            "val": stage1_result.get("val", {}),
        }

    w2 = _weights(recipe.stage2, split)
    if not w2:
        if stage1_result is None:
            result["status"] = "not_applicable"
            result["reason"] = (
                f"recipe {recipe.name} has no training data with budgets {budgets} "
                f"(robot-only with 0 robot episodes)"
            )
        else:
            result["note"] = (
                "stage 2 has no data (0 robot episodes): the stage-1 model is the result"
            )
            result["val"] = stage1_result.get("val", {})
            result["checkpoint"] = stage1_result["checkpoint"]
    else:
        result["weights"] = w2
        spec = _stage_spec(
            cfg, "stage2" if recipe.stage1 is not None else "main", out, w2, init_from, probe_config
        )
        optim, optim_origin = optimizer_settings(cfg, probe_config)
        result["optimizer"] = {k: list(v) if isinstance(v, tuple) else v for k, v in optim.items()}
        result["optimizer_from"] = optim_origin  # which key set each value (train.* or policy.*)
        r2 = train_stage(spec, shared)
        result.update(
            val=r2["val"],
            checkpoint=r2["checkpoint"],
            final_loss=r2["final_loss"],
            steps=r2["steps"],
        )
    result["seconds"] = time.perf_counter() - t0
    if accelerator.is_main_process:
        _write_json_atomic(out / RESULTS, result)
    return result
