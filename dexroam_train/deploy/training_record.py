"""What a checkpoint records about its training, read typed.

- `train_config.yaml` (dexroam-train's trainer): the typed `TrainConfig` it trained with, read
  back by `dexroam_train.training.config.load_train_config`.
- `train_config.json` (stock lerobot-train): LeRobot's `TrainPipelineConfig`, by its own fields
  (steps, batch_size, seed, optimizer, scheduler, dataset).

Both sit in the checkpoint's `pretrained_model/` directory; nothing else is searched.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


DEXROAM_TRAIN_CONFIG = "train_config.yaml"
LEROBOT_TRAIN_CONFIG = "train_config.json"


@dataclass
class TrainingRecord:
    """A checkpoint's training config: where it is, all of it, and the model card's lines."""

    path: Path
    trainer: str  # "dexroam-train" | "lerobot-train"
    config: dict[str, Any]  # the whole config (the bundle's train_config.json)
    action_mode: str | None = None  # data.action_mode, recorded by dexroam-train's trainer
    lines: list[str] = field(default_factory=list)


def _dexroam_record(path: Path) -> TrainingRecord:
    from dexroam_train.training.config import load_train_config, node_dict

    cfg = load_train_config(path)
    optimizer, scheduler = node_dict(cfg.optimizer), node_dict(cfg.scheduler)
    lines = [f"- recipe: `{cfg.recipe.name}`"]
    for stage in ("stage1", "stage2"):
        weights = getattr(cfg.recipe, stage)
        if weights:
            lines.append(f"  - {stage} mixture weights: `{json.dumps(weights)}`")
    lines += [
        f"- steps: `{cfg.train.steps}`"
        + (f" (stage 1: `{cfg.pretrain.steps}`)" if cfg.recipe.two_stage else ""),
        f"- batch size: `{cfg.train.batch_size}` per process"
        + (
            f" x {cfg.train.grad_accum_steps} accumulation steps"
            if cfg.train.grad_accum_steps > 1
            else ""
        ),
        f"- optimizer: `{optimizer.get('_target_')}` "
        + ", ".join(
            f"{k}=`{v}`" for k, v in optimizer.items() if k != "_target_" and v is not None
        ),
        f"- scheduler: `{scheduler.get('_target_')}` "
        + ", ".join(
            f"{k}=`{v}`" for k, v in scheduler.items() if k != "_target_" and v is not None
        ),
        f"- gradient clipping: `{cfg.train.grad_clip_norm or 'off'}`; mixed precision: `{cfg.train.mixed_precision}`",
        f"- seed: `{cfg.seed}`",
    ]
    robot, human = cfg.data.robot, cfg.data.human
    for source, spec in (("robot", robot), ("human", human)):
        if spec.roots:
            n = spec.num_episodes if spec.num_episodes is not None else "all"
            lines.append(f"- {source} data: `{spec.roots}` (training episodes: {n})")
    if cfg.data.mixed_roots:
        lines.append(f"- mixed human+robot data: `{cfg.data.mixed_roots}`")
    if robot.num_val_episodes:
        lines.append(
            f"- held-out robot validation episodes: {robot.num_val_episodes} (val_seed {robot.val_seed})"
        )
    return TrainingRecord(path, "dexroam-train", cfg.to_dict(), cfg.data.action_mode, lines)


def _lerobot_record(path: Path) -> TrainingRecord:
    try:
        cfg = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable lerobot-train config: {exc}") from exc
    if not isinstance(cfg, dict):
        raise ValueError(f"{path}: not a lerobot-train config (a JSON object expected)")
    optimizer = cfg.get("optimizer") or {}
    scheduler = cfg.get("scheduler") or {}
    dataset = cfg.get("dataset") or {}
    lines = ["- trained with stock lerobot-train"]
    for label, value in (
        ("steps", cfg.get("steps")),
        ("batch size", cfg.get("batch_size")),
        ("optimizer", optimizer.get("type")),
        ("learning rate", optimizer.get("lr")),
        ("weight decay", optimizer.get("weight_decay")),
        ("scheduler", scheduler.get("type")),
        ("warmup steps", scheduler.get("num_warmup_steps")),
        ("seed", cfg.get("seed")),
    ):
        if value is not None:
            lines.append(f"- {label}: `{value}`")
    if dataset.get("repo_id") or dataset.get("root"):
        lines.append(f"- dataset: `{dataset.get('repo_id')}` at `{dataset.get('root')}`")
    return TrainingRecord(path, "lerobot-train", cfg, None, lines)


def read_training_record(pretrained: Path) -> TrainingRecord | None:
    """The checkpoint's training config (dexroam-train's first), or None when it has none."""
    ours, lerobot = pretrained / DEXROAM_TRAIN_CONFIG, pretrained / LEROBOT_TRAIN_CONFIG
    if ours.is_file():
        return _dexroam_record(ours)
    if lerobot.is_file():
        return _lerobot_record(lerobot)
    return None


def no_record_lines() -> list[str]:
    return [
        f"No training config was saved with the checkpoint ({' / '.join((DEXROAM_TRAIN_CONFIG, LEROBOT_TRAIN_CONFIG))})."
    ]
