"""Open-loop validation during training: the held-out robot episodes' per-component action
errors (`dexroam_train.eval.action_errors`, the project's one error definition)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import torch

from dexroam_train.core import layout
from dexroam_train.eval.action_errors import ErrorAccumulator


@torch.no_grad()
def validate(
    policy: Any,
    preprocessor: Any,
    postprocessor: Any,
    batches: Iterable[Mapping[str, Any]],
    seed: int = 0,
    device: torch.device | str = "cpu",
) -> dict[str, float]:
    """Open-loop validation: predict each sample's action chunk from its observation and compare
    (unnormalized) with the recorded chunk. Runs under a forked RNG with a fixed seed, so that the
    sampling noise is the same at every validation and the training RNG is untouched."""
    acc = ErrorAccumulator()
    was_training = policy.training
    policy.eval()
    devices = [torch.device(device)] if torch.device(device).type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        for batch in batches:
            target = batch[layout.ACTION_KEY]
            is_pad = batch.get(f"{layout.ACTION_KEY}_is_pad")
            obs = {
                k: v
                for k, v in batch.items()
                if k not in (layout.ACTION_KEY, f"{layout.ACTION_KEY}_is_pad")
            }
            obs = preprocessor(obs)
            chunk = policy.predict_action_chunk(obs)
            chunk = postprocessor(chunk)
            chunk = chunk[:, : target.shape[1]]
            acc.update(chunk, target, None if is_pad is None else is_pad[:, : chunk.shape[1]])
    if was_training:
        policy.train()
    return acc.result()
