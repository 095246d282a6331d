"""`resume=true output_dir=<run>`: continue a run with the settings it was started with.

A run writes its typed config to `<output_dir>/train_config.yaml` before training. Resuming
reloads it, so `python -m dexroam_train resume=true output_dir=runs/x` alone continues the run.
Settings given on the command line beside it are compared with the saved ones: a few are safe to
change (`RESUMABLE`: extend the run with `train.steps`, logging, checkpoint cadence, workers, the
wandb record, the device); any other one that differs is refused before anything is built,
naming the key and both values, so a resumed run never trains with settings its checkpoints do
not record (a changed recipe or dataset list included).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from dexroam_train.training.config import (
    PreflightError,
    Problem,
    TrainConfig,
    from_hydra,
    load_train_config,
)

RUN_CONFIG = "train_config.yaml"  # <output_dir>/train_config.yaml: the run's typed config

# settings a resumed run may change: how long it runs and how it reports, not what it learns
RESUMABLE = (
    "train.steps",
    "train.log_every",
    "train.save_every",
    "train.keep_last",
    "train.progress",
    "train.num_workers",
    "validation.every",
    "wandb",
    "device",
)
_NOT_SETTINGS = ("resume", "output_dir", "hydra")  # what names the run, and Hydra's own


def override_keys(overrides: Sequence[str]) -> list[str]:
    """The config keys named by command-line overrides (`a.b=1`, `+a.b=1`, `~a.b`, `group=x`)."""
    keys = []
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+~")
        key = key.split("@", 1)[0]  # group@package=option names the group
        keys.append(key)
    return keys


def _leaf_keys(tree: dict[str, Any], prefix: str = "") -> list[str]:
    keys = []
    for name, value in tree.items():
        path = f"{prefix}{name}"
        keys += _leaf_keys(value, path + ".") if isinstance(value, dict) and value else [path]
    return keys


def _resumable(key: str) -> bool:
    return any(key == safe or key.startswith(safe + ".") for safe in RESUMABLE)


def _select(tree: Any, key: str) -> Any:
    return OmegaConf.select(OmegaConf.create(tree), key, default=None)


def resume_config(composed: TrainConfig, overrides: Sequence[str] | None) -> TrainConfig:
    """The config to continue the run in `composed.output_dir` with: the saved one, with the
    resumable settings given in `overrides` applied. Raises PreflightError naming every other
    given setting whose value differs from the run's. overrides None (a config built in code):
    every setting counts as given."""
    keys = _leaf_keys(composed.to_dict()) if overrides is None else override_keys(overrides)
    if overrides is not None and "output_dir" not in keys:
        raise PreflightError(
            "resume=true",
            [Problem("", "output_dir", "the directory of the run to continue", "not given")],
        )
    path = Path(composed.output_dir) / RUN_CONFIG
    if not path.is_file():
        raise PreflightError(
            "resume=true",
            [
                Problem(
                    "",
                    "output_dir",
                    f"a run directory of this trainer (holding {RUN_CONFIG})",
                    f"{composed.output_dir!r} (no {path})",
                )
            ],
        )
    saved, given = load_train_config(path).to_dict(), composed.to_dict()
    merged = OmegaConf.create(saved)
    problems = []
    for key in sorted(set(keys)):
        if key.split(".", 1)[0] in _NOT_SETTINGS:
            continue
        before, after = _select(saved, key), _select(given, key)
        if _resumable(key):
            OmegaConf.update(merged, key, after, force_add=True)
        elif before != after:
            problems.append(
                Problem(
                    "",
                    key,
                    f"the run's own value {before!r} (a resumed run keeps its settings; "
                    f"only {', '.join(RESUMABLE)} may change)",
                    repr(after),
                )
            )
    if problems:
        raise PreflightError(f"resume=true output_dir={composed.output_dir}", problems)
    merged.resume = True
    merged.output_dir = composed.output_dir
    return from_hydra(merged)


def write_run_config(config: TrainConfig) -> Path:
    path = Path(config.output_dir) / RUN_CONFIG
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(config.to_yaml())
    tmp.replace(path)
    return path


def resume_command(output_dir: str | Path) -> str:
    return f"python -m dexroam_train resume=true output_dir={output_dir}"
