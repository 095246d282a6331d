"""Checkpoints in LeRobot's layout, written atomically, with everything `resume=true` needs.

    <output_dir>/checkpoints/
        000500/
            pretrained_model/      policy.save_pretrained (config.json, model.safetensors),
                                   pre/postprocessor.save_pretrained (processor json + safetensors),
                                   train_config.yaml (the typed training config),
                                   dexroam_split.json (the episodes trained on and held out)
            training_state/        optimizer_state.pt, scheduler_state.json, rng_state.pt,
                                   sampler_state.json, training_step.json
        last -> 000500             symlink (replaced atomically)

A checkpoint is first written to `checkpoints/.tmp-<step>-<pid>/` and renamed into place when
complete, so a run killed while saving leaves either the old or the new checkpoint, never half
of one. The step directory naming and the pretrained_model/ / training_state/ layout follow
lerobot.common.train_utils and lerobot.utils.constants; the training-state files are this project's own (torch/json).
"""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
from pathlib import Path
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
from lerobot.utils.constants import (
    CHECKPOINTS_DIR,
    LAST_CHECKPOINT_LINK,
    PRETRAINED_MODEL_DIR,
    TRAINING_STATE_DIR,
    TRAINING_STEP,
)
from lerobot.common.train_utils import get_step_identifier

SAMPLER_STATE = "sampler_state.json"
OPTIMIZER_STATE = "optimizer_state.pt"
SCHEDULER_STATE = "scheduler_state.json"
RNG_STATE = "rng_state.pt"

logger = logging.getLogger(__name__)


class _DropTemporaryDirRecords(logging.Filter):
    """huggingface_hub logs "Model weights successfully saved to <dir>!" for the `.tmp-*`
    directory a checkpoint is written to, renamed a moment later: a path that no longer exists.
    `save_checkpoint` logs the final one instead."""

    def filter(self, record: logging.LogRecord) -> bool:
        return f"{os.sep}{CHECKPOINTS_DIR}{os.sep}.tmp-" not in record.getMessage()


def _hub_save_logger() -> logging.Logger:
    """The logger of huggingface_hub's `save_torch_state_dict` (named by its file's path)."""
    from huggingface_hub.serialization import _torch

    return getattr(_torch, "logger", None) or logging.getLogger(_torch.__file__)


_hub_save_logger().addFilter(_DropTemporaryDirRecords())


def rng_state() -> dict[str, Any]:
    """This process's generators: Python, numpy, torch CPU and its own (current) CUDA device.
    Under DDP every rank has its own; the checkpoint keeps one per rank (`rng_states`)."""
    state = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda_device"] = torch.cuda.current_device()
        state["cuda"] = torch.cuda.get_rng_state()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])


def rng_state_of_rank(saved: dict[str, Any], rank: int, world_size: int) -> dict[str, Any] | None:
    """The generators saved for `rank`; None (with the caller warning) when the checkpoint was
    written by another number of processes."""
    states = saved["per_rank"]
    return states[rank] if len(states) == world_size else None


def checkpoints_dir(output_dir: Path) -> Path:
    return Path(output_dir) / CHECKPOINTS_DIR


def save_checkpoint(
    output_dir: Path,
    step: int,
    total_steps: int,
    policy: Any,
    preprocessor: Any,
    postprocessor: Any,
    optimizer: torch.optim.Optimizer | None,
    scheduler: Any | None,
    sampler_state: dict[str, Any] | None,
    model_files: Mapping[str, str] | None = None,
    extra: dict[str, Any] | None = None,
    rng_states: list[dict[str, Any]] | None = None,
    model_state: dict[str, torch.Tensor] | None = None,
    optimizer_state: dict[str, Any] | None = None,
) -> Path:
    """Write checkpoint `step` atomically and point `last` at it. Returns its directory.
    model_files: file name -> text written into pretrained_model/ (the training config, the
    split record).
    rng_states: every rank's `rng_state()` (gathered by the caller); None = this process only.
    model_state / optimizer_state: the full states gathered from a sharded run (written in the
    single-process layout instead of `policy.state_dict()` / `optimizer.state_dict()`)."""
    ckpt_root = checkpoints_dir(output_dir)
    ckpt_root.mkdir(parents=True, exist_ok=True)
    final = ckpt_root / get_step_identifier(step, total_steps)
    tmp = ckpt_root / f".tmp-{final.name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    model_dir = tmp / PRETRAINED_MODEL_DIR
    if model_state is None:
        policy.save_pretrained(model_dir)
    else:  # what LeRobot's save_pretrained writes, from the gathered weights
        from huggingface_hub import save_torch_state_dict

        model_dir.mkdir(parents=True)
        policy.config._save_pretrained(model_dir)
        save_torch_state_dict(model_state, str(model_dir), max_shard_size=policy._max_shard_size)
    if preprocessor is not None:
        preprocessor.save_pretrained(model_dir)
    if postprocessor is not None:
        postprocessor.save_pretrained(model_dir)
    for name, text in (model_files or {}).items():
        (model_dir / name).write_text(text)

    state_dir = tmp / TRAINING_STATE_DIR
    state_dir.mkdir(parents=True)
    (state_dir / TRAINING_STEP).write_text(json.dumps({"step": step, **(extra or {})}, indent=2))
    torch.save({"per_rank": rng_states or [rng_state()]}, state_dir / RNG_STATE)
    if optimizer_state is not None:
        torch.save(optimizer_state, state_dir / OPTIMIZER_STATE)
    elif optimizer is not None:
        torch.save(optimizer.state_dict(), state_dir / OPTIMIZER_STATE)
    if scheduler is not None:
        (state_dir / SCHEDULER_STATE).write_text(json.dumps(scheduler.state_dict(), indent=2))
    if sampler_state is not None:
        (state_dir / SAMPLER_STATE).write_text(json.dumps(sampler_state, indent=2))
    _fsync_tree(tmp)

    if final.exists():  # re-saving a step (e.g. after a resume): swap out the old one
        old = ckpt_root / f".old-{final.name}-{os.getpid()}"
        os.replace(final, old)  # a kill here leaves `last` dangling: last_checkpoint falls back
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, final)
    _fsync_dir(ckpt_root)
    update_last(ckpt_root, final.name)
    _fsync_dir(ckpt_root)
    logger.info("checkpoint of step %d saved to %s", step, final)
    return final


def _fsync_dir(path: Path) -> None:
    """Make a rename in `path` durable (a crash right after could otherwise lose it)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def remove_stale(output_dir: Path) -> list[str]:
    """Delete `.tmp-*` / `.old-*` / `.last-*` left in checkpoints/ by a killed run (each may be a
    whole model + optimizer); returns their names. Call from the main process before training."""
    root = checkpoints_dir(output_dir)
    if not root.is_dir():
        return []
    removed = []
    for p in root.iterdir():
        if p.name.startswith((".tmp-", ".old-", ".last-")):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            removed.append(p.name)
    return sorted(removed)


def _fsync_tree(root: Path) -> None:
    for dirpath, _, files in os.walk(root):
        for name in files:
            with open(os.path.join(dirpath, name), "rb") as f:
                os.fsync(f.fileno())


def update_last(ckpt_root: Path, name: str) -> None:
    link = ckpt_root / LAST_CHECKPOINT_LINK
    tmp = ckpt_root / f".last-{os.getpid()}"
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    tmp.symlink_to(name)
    os.replace(tmp, link)  # atomic on POSIX


def last_checkpoint(output_dir: Path) -> Path | None:
    """The checkpoint `last` points at; if the link is missing or dangling (a kill between the
    renames of a re-save), the newest complete step directory; None if there is none."""
    root = checkpoints_dir(output_dir)
    link = root / LAST_CHECKPOINT_LINK
    if link.exists():
        return link.resolve()
    if not root.is_dir():
        return None
    steps = sorted(
        (
            p
            for p in root.iterdir()
            if p.is_dir()
            and not p.is_symlink()
            and p.name.isdigit()
            and (p / TRAINING_STATE_DIR / TRAINING_STEP).is_file()
        ),
        key=lambda p: int(p.name),
    )
    return steps[-1].resolve() if steps else None


def prune(output_dir: Path, keep_last: int | None, protect: tuple[str, ...] = ()) -> None:
    """Keep the newest `keep_last` step checkpoints (plus `protect`)."""
    if keep_last is None:
        return
    root = checkpoints_dir(output_dir)
    steps = sorted(
        p for p in root.iterdir() if p.is_dir() and not p.is_symlink() and p.name.isdigit()
    )
    current = last_checkpoint(output_dir)
    for p in steps[: max(len(steps) - keep_last, 0)]:
        if p.name in protect or (current is not None and p.resolve() == current):
            continue
        shutil.rmtree(p, ignore_errors=True)


def load_training_state(
    ckpt: Path,
    optimizer: torch.optim.Optimizer,
    scheduler: Any | None,
    rank: int = 0,
    world_size: int = 1,
    load_optimizer: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[int, dict[str, Any] | None]:
    """Restore optimizer, scheduler and this rank's RNG from `ckpt/training_state`; returns
    (step, sampler state). load_optimizer: how to load the saved optimizer state (a sharded run
    loads its gathered state into the shards); default `optimizer.load_state_dict`."""
    state_dir = Path(ckpt) / TRAINING_STATE_DIR
    if not state_dir.is_dir():
        raise FileNotFoundError(f"{ckpt}: no {TRAINING_STATE_DIR}/ (not a resumable checkpoint)")
    step = int(json.loads((state_dir / TRAINING_STEP).read_text())["step"])
    saved = torch.load(state_dir / OPTIMIZER_STATE, map_location="cpu", weights_only=False)
    try:
        (load_optimizer or optimizer.load_state_dict)(saved)
    except (KeyError, ValueError, RuntimeError) as exc:
        raise ValueError(
            f"{state_dir / OPTIMIZER_STATE}: cannot restore the optimizer ({exc}); was the "
            "checkpoint written with another train.fsdp setting or other trainable parameters?"
        ) from exc
    if scheduler is not None and (state_dir / SCHEDULER_STATE).exists():
        scheduler.load_state_dict(json.loads((state_dir / SCHEDULER_STATE).read_text()))
    own = rng_state_of_rank(torch.load(state_dir / RNG_STATE, weights_only=False), rank, world_size)
    if own is not None:
        set_rng_state(own)
    else:
        logger.warning(
            "%s: saved by another number of processes; random generators not restored "
            "(data order is, from the sampler state)",
            ckpt,
        )
    sampler = state_dir / SAMPLER_STATE
    return step, (json.loads(sampler.read_text()) if sampler.exists() else None)


def pretrained_dir(ckpt: Path) -> Path:
    return Path(ckpt) / PRETRAINED_MODEL_DIR


def load_policy_weights(policy: Any, ckpt_or_model_dir: Path) -> None:
    """Initialize `policy` in place from a checkpoint's model.safetensors (strict)."""
    from safetensors.torch import load_file

    d = Path(ckpt_or_model_dir)
    if (d / PRETRAINED_MODEL_DIR).is_dir():
        d = d / PRETRAINED_MODEL_DIR
    path = d / "model.safetensors"
    if not path.exists():
        raise FileNotFoundError(f"{path}: stage-1 weights not found")
    state = load_file(str(path))
    missing, unexpected = policy.load_state_dict(state, strict=False)
    # safetensors drops tied/shared duplicates; anything else missing is a real mismatch
    if unexpected:
        raise KeyError(f"{path}: unexpected keys {unexpected[:5]}...")
    really_missing = [k for k in missing if not _is_tied(policy, k)]
    if really_missing:
        raise KeyError(f"{path}: missing keys {really_missing[:5]}...")


def _is_tied(policy: Any, key: str) -> bool:
    return any(
        k != key and v.data_ptr() == dict(policy.state_dict())[key].data_ptr()
        for k, v in policy.state_dict().items()
    )
