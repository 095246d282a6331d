"""One training stage, nanoGPT-style: build, (resume), loop, validate, checkpoint.

`train_stage(spec, shared)` trains one stage of a recipe as a `StageRun` in named steps: setup,
resume, the loop of `train_step`s (micro-batches with gradient accumulation, no DDP sync until
the last one, clip, optimizer step, LR schedule) with logging, periodic validation and atomic
checkpoints, then finish and teardown. Ctrl-C stops it at a step boundary (`interrupt.py`). The data stream is a pure function of (seed, samples consumed) and the RNG is
checkpointed, so a killed run resumed with `resume=true` reproduces the uninterrupted run.
"""

from __future__ import annotations

import contextlib
import gc
import json
import logging
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from dexroam_train.core import layout
from dexroam_train.core.split_record import SPLIT_FILE, SplitRecord, read_split
from dexroam_train.training import checkpoints as ckpt_io
from dexroam_train.training import sharding
from dexroam_train.training import mixture
from dexroam_train.training.interrupt import STOP, TrainingInterrupted
from dexroam_train.training.validation import validate

logger = logging.getLogger(__name__)


@dataclass
class StageSpec:
    """What one stage trains: its data weights and its optimisation budget."""

    name: str  # "stage1" | "stage2" | "main"
    output_dir: Path
    weights: dict[str, float]  # source -> sampling weight (only sources with training episodes)
    steps: int
    batch_size: int
    optimizer: dict[str, Any]  # a _target_ node, built with the policy's trainable parameters
    scheduler: dict[str, Any]  # a _target_ node (training/schedules.py)
    grad_accum_steps: int = 1
    grad_clip_norm: float | None = 1.0
    init_from: Path | None = None  # stage-1 checkpoint to initialize the weights from
    resume: bool = False
    seed: int = 0
    log_every: int = 10
    save_every: int = 500
    keep_last: int | None = 2
    val_every: int = 0
    val_batches: int = 8
    val_batch_size: int = 8
    val_seed: int = 0
    num_workers: int = 0
    progress: bool = True
    config_yaml: str | None = None
    wandb: dict[str, Any] = field(default_factory=lambda: {"mode": "disabled"})


@dataclass
class Shared:
    """What the stages of one run share: the accelerator, the data and the policy config."""

    accelerator: Any
    catalog: mixture.EpisodeCatalog
    split: mixture.Split
    dataset: mixture.MixtureDataset
    policy_config_factory: Any  # () -> a fresh PreTrainedConfig
    drop_last_frames: int = 0  # episode-aware: no window starts in the last N frames of an episode
    fsdp: bool = False  # shard the policy over the ranks (training/sharding.py) instead of DDP
    fsdp_wrap_modules: list[str] | None = None  # None: the policy's _fsdp_wrap_modules


def normalization_of(policy_config: Any) -> str:
    """Which normalization stats, per_source or pooled: the policy config's `per_source_stats`."""
    return "per_source" if getattr(policy_config, "per_source_stats", False) else "pooled"


def build_policy(shared: Shared, stats: dict[str, Any], policy_config: Any) -> tuple[Any, Any, Any]:
    from dexroam_train.policies.factory import make_policy_and_processors

    policy_config.device = shared.accelerator.device.type
    return make_policy_and_processors(policy_config, stats)


def build_optimizer(spec: StageSpec, policy: Any) -> tuple[Any, Any]:
    """The stage's optimizer over the policy's trainable parameters and its LR scheduler, both
    from their `_target_` nodes."""
    from hydra.utils import instantiate

    # the policy decides what is trainable (GR00T: frozen VLM); param groups pass through as given
    params = list(
        policy.get_optim_params() if hasattr(policy, "get_optim_params") else policy.parameters()
    )
    if params and not isinstance(params[0], dict):
        params = [p for p in params if p.requires_grad]
    # partial: the live objects (parameters, optimizer, policy config) are passed as they are,
    # not through the config (Hydra would turn a dataclass argument into a mapping)
    optimizer = instantiate(spec.optimizer, _partial_=True, _convert_="all")(params)
    make_scheduler = instantiate(spec.scheduler, _partial_=True, _convert_="all")
    scheduler = make_scheduler(
        optimizer=optimizer, total_steps=spec.steps, policy_config=policy.config
    )
    return optimizer, scheduler


class MetricsLog:
    """metrics.jsonl (always) + wandb (offline by default) on the main process."""

    def __init__(
        self,
        path: Path,
        wandb_cfg: dict[str, Any],
        run_name: str,
        config: dict | None,
        enabled: bool,
    ):
        self.enabled = enabled
        self.path = path
        self.run = None
        if not enabled:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        mode = str(wandb_cfg.get("mode", "offline"))
        if mode != "disabled":
            import wandb

            id_file = path.parent / "wandb_id.txt"
            run_id = id_file.read_text().strip() if id_file.exists() else secrets.token_hex(4)
            id_file.write_text(run_id)
            self.run = wandb.init(
                project=wandb_cfg.get("project", "dexroam"),
                entity=wandb_cfg.get("entity"),
                name=wandb_cfg.get("name") or run_name,
                tags=list(wandb_cfg.get("tags") or []),
                mode=mode,
                dir=str(path.parent),
                id=run_id,
                resume="allow",
                config=config,
                reinit="finish_previous",
            )

    def log(self, record: dict[str, Any]) -> None:
        if not self.enabled:
            return
        with open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")
        if self.run is not None:
            self.run.log({k: v for k, v in record.items() if k != "step"}, step=record["step"])

    def close(self) -> None:
        if self.run is not None:
            self.run.finish()
            self.run = None


def _micro_batches(loader: Any):
    while True:  # the sampler is infinite; re-enter only if a loader ever ends
        yield from loader


def checkpoint_records(spec: StageSpec, split: SplitRecord) -> dict[str, str]:
    """The files every checkpoint of this stage carries beside the weights: the training config
    and the split (with the stage-1 split it started from, so evaluation knows every episode the
    weights have seen)."""
    init = None
    if spec.init_from is not None:
        model_dir = Path(spec.init_from)
        init = read_split(model_dir / ckpt_io.PRETRAINED_MODEL_DIR) or read_split(model_dir)
    record = SplitRecord(split.datasets, split.train, split.val, init)
    files = {SPLIT_FILE: json.dumps(record.to_json(), indent=1)}
    if spec.config_yaml is not None:
        files["train_config.yaml"] = spec.config_yaml
    return files


def train_stage(spec: StageSpec, shared: Shared) -> dict[str, Any]:
    """Train one stage; returns {"checkpoint", "val", "steps", "final_loss", "seconds"}.
    Raises `TrainingInterrupted` at a step boundary when a stop was requested (Ctrl-C)."""
    run = StageRun(spec, shared)
    run.setup()
    run.resume()
    try:
        run.train()
        return run.finish()
    finally:
        run.teardown()


class StageRun:
    """One stage in named steps: `setup` (policy, optimizer, sampler, loaders, log), `resume`
    (weights, optimizer, scheduler and data position from the last checkpoint), `train` (the
    loop of `step`s with logging, validation and checkpoints), `finish` (final validation and
    checkpoint), `teardown` (release the accelerator's references)."""

    def __init__(self, spec: StageSpec, shared: Shared) -> None:
        self.spec, self.shared, self.acc = spec, shared, shared.accelerator
        self.step = 0
        self.last: Path | None = None  # the checkpoint resumed from
        self.loss_value, self.val_metrics = float("nan"), {}
        self.tied: list[str] = []
        self.t0 = time.perf_counter()

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        from accelerate.utils import set_seed

        spec, shared, acc = self.spec, self.shared, self.acc
        # seed + rank: each DDP rank draws its own noise / flow-matching times / dropout masks
        # (rank 0 is the single-process run); the data order comes from the sampler
        set_seed(spec.seed, device_specific=True)
        self.train_eps = {s: shared.split.train[s] for s in spec.weights}
        stats_split = mixture.Split(train=self.train_eps, val=shared.split.val)
        policy_config = shared.policy_config_factory()
        stats = mixture.training_stats(shared.catalog, stats_split, normalization_of(policy_config))
        self.model_files = checkpoint_records(
            spec, mixture.split_record(shared.catalog, stats_split)
        )
        self.policy, self.pre, self.post = build_policy(shared, stats, policy_config)
        if spec.init_from is not None:
            ckpt_io.load_policy_weights(self.policy, spec.init_from)
        if acc.is_main_process:
            stale = ckpt_io.remove_stale(spec.output_dir)
            if stale:
                logger.info(
                    "%s: removed unfinished checkpoint files of a killed run: %s", spec.name, stale
                )
        acc.wait_for_everyone()
        self.last = ckpt_io.last_checkpoint(spec.output_dir) if spec.resume else None
        if self.last is not None:
            ckpt_io.load_policy_weights(self.policy, self.last)
        if shared.fsdp:  # shard the loaded weights; the optimizer is built over the shards
            self.tied = sharding.tied_duplicates(self.policy)
            sharding.shard(
                self.policy, acc.device, str(acc.mixed_precision), shared.fsdp_wrap_modules
            )
        self.optimizer, self.scheduler = build_optimizer(spec, self.policy)
        frames = {
            s: shared.dataset.global_indices(eps, shared.drop_last_frames)
            for s, eps in self.train_eps.items()
        }
        self.sampler = mixture.MixtureSampler(
            frames,
            spec.weights,
            seed=spec.seed,
            rank=acc.process_index,
            world_size=acc.num_processes,
        )
        self.samples_per_step = spec.batch_size * spec.grad_accum_steps * acc.num_processes

    def resume(self) -> None:
        """Optimizer, scheduler, generators and data position of the last checkpoint (when
        resuming), then the model and loaders around them."""
        spec, shared, acc = self.spec, self.shared, self.acc
        sampler_state = None
        if self.last is not None:
            load_optimizer = None
            if shared.fsdp:

                def load_optimizer(state):
                    sharding.load_full_optimizer_state(self.policy, self.optimizer, state)

            self.step, sampler_state = ckpt_io.load_training_state(
                self.last,
                self.optimizer,
                self.scheduler,
                rank=acc.process_index,
                world_size=acc.num_processes,
                load_optimizer=load_optimizer,
            )
            logger.info("%s: resumed from %s (step %d)", spec.name, self.last, self.step)
        self.sampler.start = self.step * self.samples_per_step
        if sampler_state is not None:  # the data position as saved (even if the batch changed)
            self.sampler.load_state_dict(sampler_state)
        # sharded: the policy is already distributed (FSDP2); otherwise accelerate wraps it (DDP)
        if shared.fsdp:
            self.model = self.policy
        else:
            self.model, self.optimizer = acc.prepare(self.policy, self.optimizer)
        self.loader = mixture.make_train_loader(
            shared.dataset,
            self.sampler,
            spec.batch_size,
            spec.num_workers,
            pin_memory=acc.device.type == "cuda",
        )
        self.val_loader = mixture.make_val_loader(
            shared.dataset,
            mixture.validation_indices(
                shared.dataset, shared.split.val, spec.val_batches * spec.val_batch_size
            ),
            spec.val_batch_size,
        )
        self.log = self._open_log()
        if self.last is not None:
            self.log.log({"step": self.step, "event": "resumed", "checkpoint": str(self.last)})

    def _open_log(self) -> MetricsLog:
        from omegaconf import OmegaConf

        spec = self.spec
        run_config = (
            OmegaConf.to_container(OmegaConf.create(spec.config_yaml)) if spec.config_yaml else None
        )
        return MetricsLog(
            spec.output_dir / "metrics.jsonl",
            spec.wandb,
            f"{spec.output_dir.name}-{spec.name}",
            run_config,
            enabled=self.acc.is_main_process,
        )

    # ------------------------------------------------------------------ the loop
    def train(self) -> None:
        spec = self.spec
        self.model.train()
        self.first_step = self.step
        self.data = _micro_batches(self.loader)
        bar = None
        if spec.progress and self.acc.is_main_process:
            from tqdm.auto import tqdm

            bar = tqdm(total=spec.steps, initial=self.step, desc=spec.name, dynamic_ncols=True)
        self.t_last, self.step_last = time.perf_counter(), self.step
        try:
            while self.step < spec.steps:
                grad_norm, lr_used, human_frac = self.train_step()
                if self.step % spec.log_every == 0 or self.step == spec.steps:
                    self.log_step(grad_norm, lr_used, human_frac, bar)
                if bar is not None:
                    bar.update(1)
                if spec.val_every and self.step % spec.val_every == 0 and self.step != spec.steps:
                    self.val_metrics = self.validate()
                    self.log.log({"step": self.step, "stage": spec.name, **_val(self.val_metrics)})
                if self.step % spec.save_every == 0 and self.step != spec.steps:
                    self.save()
                if self.step < spec.steps and self.stop_requested():
                    raise TrainingInterrupted(
                        spec.name,
                        self.step,
                        spec.output_dir,
                        ckpt_io.last_checkpoint(spec.output_dir),
                    )
        finally:
            if bar is not None:
                bar.close()

    def train_step(self) -> tuple[Any, float, float]:
        """One optimizer step over `grad_accum_steps` micro-batches (no DDP gradient sync until
        the last); returns (grad norm, the learning rate used, the human share of the frames)."""
        spec, shared, acc, model = self.spec, self.shared, self.acc, self.model
        loss_sum, human = 0.0, 0
        for micro in range(spec.grad_accum_steps):
            batch = next(self.data)
            human += int((batch[layout.SOURCE_ID_KEY] == layout.source_id("human")).sum())
            batch = self.pre(batch)
            last_micro = micro == spec.grad_accum_steps - 1
            if shared.fsdp:  # FSDP2 reduce-scatters gradients only on the last micro-batch
                model.set_requires_gradient_sync(last_micro)
                sync = contextlib.nullcontext()
            else:
                sync = contextlib.nullcontext() if last_micro else acc.no_sync(model)
            with sync, acc.autocast():
                loss, _ = model(batch)
                acc.backward(loss / spec.grad_accum_steps)
            loss_sum += float(loss.detach()) / spec.grad_accum_steps
        grad_norm = None
        if spec.grad_clip_norm and shared.fsdp:
            grad_norm = sharding.clip_grad_norm(model, spec.grad_clip_norm)
        elif spec.grad_clip_norm:
            grad_norm = acc.clip_grad_norm_(model.parameters(), spec.grad_clip_norm)
        lr_used = self.scheduler.get_last_lr()[0]  # the rate this update used (logged)
        self.optimizer.step()
        self.scheduler.step()
        self.optimizer.zero_grad(set_to_none=True)
        self.step += 1
        self.loss_value = loss_sum
        return grad_norm, lr_used, human / (spec.batch_size * spec.grad_accum_steps)

    def log_step(self, grad_norm: Any, lr_used: float, human_frac: float, bar: Any) -> None:
        acc = self.acc
        if acc.num_processes > 1:  # log the mean over ranks (every rank takes this branch)
            self.loss_value = float(
                acc.reduce(torch.tensor(self.loss_value, device=acc.device), "mean")
            )
        now = time.perf_counter()
        sps = (self.step - self.step_last) / max(now - self.t_last, 1e-9)
        self.t_last, self.step_last = now, self.step
        self.log.log(
            {
                "step": self.step,
                "stage": self.spec.name,
                "loss": self.loss_value,
                "lr": lr_used,
                "grad_norm": float(grad_norm) if grad_norm is not None else None,
                "steps_per_s": sps,
                "samples_per_s": sps * self.samples_per_step,
                "human_frac": human_frac,
            }
        )
        if bar is not None:
            bar.set_postfix(loss=f"{self.loss_value:.4f}", steps_s=f"{sps:.2f}")

    def stop_requested(self) -> bool:
        """A stop was asked for (Ctrl-C / SIGTERM); under DDP, on any rank (every rank asks)."""
        asked = STOP.requested
        if self.acc.num_processes > 1:
            flag = torch.tensor(float(asked), device=self.acc.device)
            asked = bool(self.acc.reduce(flag, "max") > 0)
        return asked

    def validate(self) -> dict[str, float]:
        if not self.shared.split.val:
            return {}
        unwrapped = self.acc.unwrap_model(self.model)
        with self.acc.autocast():
            return validate(
                unwrapped,
                self.pre,
                self.post,
                self.val_loader,
                seed=self.spec.val_seed,
                device=self.acc.device,
            )

    def save(self) -> Path:
        """Checkpoint the current step (collective: every rank calls it)."""
        spec, shared, acc, model = self.spec, self.shared, self.acc, self.model
        consumed = self.sampler.start + (self.step - self.first_step) * self.samples_per_step
        acc.wait_for_everyone()
        rng_states = [ckpt_io.rng_state()]
        if acc.num_processes > 1:  # every rank's generators (a collective: all ranks call it)
            from accelerate.utils import gather_object

            rng_states = gather_object(rng_states)
        path = None
        model_state = optimizer_state = None
        if shared.fsdp:  # gathered to rank 0 (collectives: every rank takes this branch)
            model_state = sharding.full_model_state(model, drop=self.tied)
            optimizer_state = sharding.full_optimizer_state(model, self.optimizer)
        if acc.is_main_process:
            optimizer = self.optimizer
            path = ckpt_io.save_checkpoint(
                spec.output_dir,
                self.step,
                spec.steps,
                acc.unwrap_model(model),
                self.pre,
                self.post,
                optimizer.optimizer if hasattr(optimizer, "optimizer") else optimizer,
                self.scheduler,
                self.sampler.state_dict(consumed),
                self.model_files,
                extra={"stage": spec.name, "samples_consumed": consumed},
                rng_states=rng_states,
                model_state=model_state,
                optimizer_state=optimizer_state,
            )
            ckpt_io.prune(spec.output_dir, spec.keep_last)
        acc.wait_for_everyone()
        return path or ckpt_io.last_checkpoint(spec.output_dir)

    # ------------------------------------------------------------------ the end
    def finish(self) -> dict[str, Any]:
        self.val_metrics = self.validate()
        self.log.log(
            {"step": self.step, "stage": self.spec.name, "final": True, **_val(self.val_metrics)}
        )
        final = self.save()
        return {
            "checkpoint": str(final),
            "val": self.val_metrics,
            "steps": self.step,
            "final_loss": self.loss_value,
            "seconds": time.perf_counter() - self.t0,
        }

    def teardown(self) -> None:
        """The Accelerator keeps every prepared model/optimizer: release this stage's before the
        next stage builds its own (a 3B-parameter stage 1 + AdamW state would otherwise stay on
        the GPU)."""
        if getattr(self, "log", None) is not None:
            self.log.close()
        if getattr(self, "model", None) is not None:
            self.acc.free_memory(self.model, self.optimizer)
        self.model = self.optimizer = self.policy = self.scheduler = None
        self.loader = self.val_loader = self.data = None
        gc.collect()
        if torch.cuda.is_available():
            torch.cuda.empty_cache()


def _val(metrics: dict[str, float]) -> dict[str, float]:
    return {f"val/{k}": v for k, v in metrics.items()}
