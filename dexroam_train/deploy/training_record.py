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
    lines: list[str] = field(default_factory=list)


def _node_line(label: str, node: dict[str, Any]) -> str:
    """`- optimizer: `torch.optim.AdamW` lr=`1e-4`, ...` from a _target_ node."""
    values = ", ".join(f"{k}=`{v}`" for k, v in node.items() if k != "_target_" and v is not None)
    return f"- {label}: `{node.get('_target_')}` {values}"


def _dexroam_record(path: Path) -> TrainingRecord:
    from dexroam_train.training.config import load_train_config, node_dict

    cfg = load_train_config(path)
    train, recipe = cfg.train, cfg.recipe
    lines = [f"- recipe: `{recipe.name}`"]
    for stage in ("stage1", "stage2"):
        weights = getattr(recipe, stage)
        if weights:
            lines.append(f"  - {stage} mixture weights: `{json.dumps(weights)}`")
    stage1 = f" (stage 1: `{cfg.pretrain.steps}`)" if recipe.two_stage else ""
    accumulation = f" x {train.grad_accum_steps} accumulation steps"
    lines += [
        f"- steps: `{train.steps}`{stage1}",
        f"- batch size: `{train.batch_size}` per process"
        + (accumulation if train.grad_accum_steps > 1 else ""),
        _node_line("optimizer", node_dict(cfg.optimizer)),
        _node_line("scheduler", node_dict(cfg.scheduler)),
        f"- gradient clipping: `{train.grad_clip_norm or 'off'}`; "
        f"mixed precision: `{train.mixed_precision}`",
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
        held_out = f"{robot.num_val_episodes} (val_seed {robot.val_seed})"
        lines.append(f"- held-out robot validation episodes: {held_out}")
    return TrainingRecord(path, "dexroam-train", cfg.to_dict(), lines)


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
    return TrainingRecord(path, "lerobot-train", cfg, lines)


def read_training_record(pretrained: Path) -> TrainingRecord | None:
    """The checkpoint's training config (dexroam-train's first), or None when it has none."""
    ours, lerobot = pretrained / DEXROAM_TRAIN_CONFIG, pretrained / LEROBOT_TRAIN_CONFIG
    if ours.is_file():
        return _dexroam_record(ours)
    if lerobot.is_file():
        return _lerobot_record(lerobot)
    return None


def no_record_lines() -> list[str]:
    names = f"{DEXROAM_TRAIN_CONFIG} / {LEROBOT_TRAIN_CONFIG}"
    return [f"No readable training config in the checkpoint ({names}: missing or unreadable)."]
