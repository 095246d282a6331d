"""torch.compile of a policy's repeated sampling step, one place for both policies."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch


def compile_step(fn: Callable[..., Any], config: Any) -> Callable[..., Any]:
    """Compile `fn` with `config.compile_backend` / `compile_mode` and static shapes (the chunk
    and prompt sizes are fixed per policy). `mode` is an inductor option: other backends get none."""
    mode = config.compile_mode if config.compile_backend == "inductor" else None
    return torch.compile(fn, backend=config.compile_backend, mode=mode, dynamic=False)
