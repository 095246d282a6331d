"""Synthetic dataset stats and raw (pre-processor) batches shared by the policies' tests."""

from __future__ import annotations

import numpy as np
import torch

from dexroam_train import layout

TASKS = ["pick up the cup and place it on the table", "open the drawer"]


def stats(seed: int = 0, n: int = 400, loc: float = 0.0, scale: float = 1.0) -> dict:
    """LeRobot-style stats (min/max/mean/std/q01/q99/count) of Gaussian state and action samples."""
    rng = np.random.default_rng(seed)
    out = {}
    for key, dim in ((layout.STATE_KEY, layout.STATE_DIM), (layout.ACTION_KEY, layout.ACTION_DIM)):
        x = rng.normal(loc, scale, size=(n, dim)).astype(np.float32)
        out[key] = {
            "min": x.min(0),
            "max": x.max(0),
            "mean": x.mean(0),
            "std": x.std(0),
            "q01": np.quantile(x, 0.01, axis=0),
            "q99": np.quantile(x, 0.99, axis=0),
            "count": np.array([n]),
        }
    return out


def raw_batch(
    batch_size: int = 2,
    horizon: int = 8,
    seed: int = 0,
    hw: tuple[int, int] = (48, 64),
    source: list[int] | None = None,
) -> dict:
    """Both stereo views in [0, 1], state, action chunk, pad mask, task text (and source_id)."""
    g = torch.Generator().manual_seed(seed)
    batch = {key: torch.rand(batch_size, 3, *hw, generator=g) for key in layout.IMAGE_KEYS}
    batch[layout.STATE_KEY] = torch.randn(batch_size, layout.STATE_DIM, generator=g)
    batch[layout.ACTION_KEY] = torch.randn(batch_size, horizon, layout.ACTION_DIM, generator=g)
    batch["action_is_pad"] = torch.zeros(batch_size, horizon, dtype=torch.bool)
    batch["task"] = [TASKS[i % len(TASKS)] for i in range(batch_size)]
    if source is not None:
        batch[layout.SOURCE_ID_KEY] = torch.tensor(source)
    return batch
