"""Learning-rate schedules, built from the config's `scheduler` node (a `_target_` here).

Every builder takes the optimizer, the stage's number of optimizer steps and the policy config
(`hydra.utils.instantiate(cfg.scheduler, optimizer=..., total_steps=..., policy_config=...)`)
and returns a torch LR scheduler stepped once per optimizer step.
"""

from __future__ import annotations

import math
from typing import Any

from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR, LRScheduler


def warmup_steps_for(steps: int, warmup_steps: int | None, warmup_ratio: float | None) -> int:
    """warmup_steps when set, else round(warmup_ratio * steps)."""
    if warmup_steps is not None:
        return int(warmup_steps)
    return int(round(float(warmup_ratio or 0.0) * steps))


def lr_lambda(warmup: int, total: int, min_ratio: float):
    """Linear warmup to 1, then cosine decay to `min_ratio` at `total` (a LambdaLR factor)."""

    def factor(step: int) -> float:
        if warmup > 0 and step < warmup:
            return (step + 1) / warmup
        progress = min(1.0, (step - warmup) / max(1, total - warmup))
        return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))

    return factor


def warmup_cosine(
    optimizer: Optimizer,
    total_steps: int,
    warmup_steps: int | None = None,
    warmup_ratio: float = 0.05,
    min_lr_ratio: float = 0.0,
    policy_config: Any = None,
) -> LRScheduler:
    """Linear warmup to the optimizer's lr, cosine decay to lr * min_lr_ratio at total_steps."""
    warmup = warmup_steps_for(total_steps, warmup_steps, warmup_ratio)
    return LambdaLR(optimizer, lr_lambda(warmup, total_steps, float(min_lr_ratio)))


def policy_preset(optimizer: Optimizer, total_steps: int, policy_config: Any) -> LRScheduler:
    """The policy config's LeRobot scheduler preset, built by LeRobot (as lerobot-train does)."""
    preset = policy_config.get_scheduler_preset()
    if preset is None:
        raise ValueError(
            f"scheduler=policy_preset: policy {policy_config.type} has no scheduler preset"
        )
    return preset.build(optimizer, total_steps)
