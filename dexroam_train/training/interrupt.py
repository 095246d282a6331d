"""Ctrl-C / SIGTERM during training: stop at the next step boundary, say where the run is.

The entry point (`python -m dexroam_train`) installs `STOP`'s handlers; the training loop asks
`STOP.requested` after every optimizer step (under DDP the ranks agree on it, so every rank stops
at the same step) and raises `TrainingInterrupted`, which the entry point turns into a short
message (the step, the last checkpoint, the exact resume command) and exit status 130. A second
signal exits at once.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

INTERRUPTED_EXIT = 130  # 128 + SIGINT, as a shell reports a Ctrl-C


class StopRequest:
    """Whether a stop was asked for (by SIGINT or SIGTERM), and by which."""

    def __init__(self) -> None:
        self.signal_name: str | None = None

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, _frame: object) -> None:
        if self.signal_name is not None:  # the second one: the user does not want to wait
            os._exit(INTERRUPTED_EXIT)
        self.signal_name = signal.Signals(signum).name
        print(
            f"\n[dexroam_train] {self.signal_name}: stopping after the current step "
            "(again to exit at once)",
            flush=True,
        )

    @property
    def requested(self) -> bool:
        return self.signal_name is not None


STOP = StopRequest()


class TrainingInterrupted(Exception):
    """The loop stopped at a step boundary because a stop was requested."""

    def __init__(self, stage: str, step: int, output_dir: Path, checkpoint: Path | None) -> None:
        self.stage, self.step, self.output_dir, self.checkpoint = (
            stage,
            step,
            output_dir,
            checkpoint,
        )
        where = f"last checkpoint {checkpoint}" if checkpoint else "no checkpoint saved yet"
        super().__init__(f"{stage} stopped at step {step}; {where}")
