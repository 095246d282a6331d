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


class SamplingStep:
    """A policy's step that sampling repeats (the DiT velocity, the cached expert step): eager, or
    compiled once on its first call while `config.compile_sampling` is set."""

    def __init__(self, fn: Callable[..., Any], config: Any) -> None:
        self.fn, self.config = fn, config
        self.compiled: Callable[..., Any] | None = None

    def __call__(self, *args: Any) -> Any:
        if not self.config.compile_sampling:
            return self.fn(*args)
        if self.compiled is None:
            self.compiled = compile_step(self.fn, self.config)
        return self.compiled(*args)
