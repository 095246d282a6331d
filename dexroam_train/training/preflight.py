"""Checks a training run's settings and data before anything is built.

A run that would fail deep inside training (a 14-D state meeting the 53-D layout, 64x48 and
640x480 videos stacked into one batch, a budget larger than the data) fails here instead, at
start, with every problem in one error: which dataset (or setting), which feature, what was
expected and what was found. `python -m dexroam_train` turns the error into exit code 2.

- `check_settings(cfg)`: each setting of conf/train.yaml (and its groups) against its allowed
  range, named by its key (`train.steps`, `recipe.stage2.robot`, ...).
- `check_datasets(...)`: every dataset's metadata (no frames are decoded): state/action widths
  against `dexroam_train.layout`, camera keys and image sizes, fps and the converter's
  `action_mode` across datasets, the task list, and enough episodes per source for the
  validation hold-out, the budgets and the recipe's sources.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from dexroam_train import layout
from dexroam_train.action_space import ACTION_MODES

DEXROAM_INFO = "meta/dexroam.json"
CAMERA_DTYPES = ("video", "image")


@dataclass(frozen=True)
class Problem:
    """One thing wrong: `where` is a dataset root (or "" for a setting), `feature` the feature,
    field or config key."""

    where: str
    feature: str
    expected: str
    found: str

    def __str__(self) -> str:
        head = f"{self.where}: {self.feature}" if self.where else self.feature
        return f"{head}: expected {self.expected}; found {self.found}"


class PreflightError(ValueError):
    """Every problem found before training, in one message (one line per problem)."""

    def __init__(self, what: str, problems: Sequence[Problem]):
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{what}: {len(self.problems)} problem(s) found before training:\n{lines}")


# ----------------------------------------------------------------------------------------------
# Settings
# ----------------------------------------------------------------------------------------------
def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return (isinstance(v, int | float) and not isinstance(v, bool)) and math.isfinite(float(v))


def _int_at_least(low: int, nullable: bool = False):
    def check(v: Any) -> str | None:
        if v is None and nullable:
            return None
        if not _is_int(v) or v < low:
            return f"an integer >= {low}" + (" or null" if nullable else "")
        return None

    return check


def _number_in(
    low: float, high: float | None = None, nullable: bool = False, open_low: bool = False
):
    def check(v: Any) -> str | None:
        if v is None and nullable:
            return None
        low_ok = _is_number(v) and (float(v) > low if open_low else float(v) >= low)
        if not low_ok or (high is not None and float(v) > high):
            lo = f"> {low}" if open_low else f">= {low}"
            rng = (
                f"a number {lo}"
                if high is None
                else f"a number in {'(' if open_low else '['}{low}, {high}]"
            )
            return rng + (" or null" if nullable else "")
        return None

    return check


def _one_of(*allowed: str):
    def check(v: Any) -> str | None:
        return None if str(v) in allowed else f"one of {', '.join(allowed)}"

    return check


def _betas(v: Any) -> str | None:
    if v is None:
        return None
    if not (OmegaConf.is_list(v) or isinstance(v, list | tuple)) or len(v) != 2:
        return "null or two numbers in [0, 1), e.g. [0.9, 0.999]"
    if not all(_is_number(b) and 0 <= float(b) < 1 for b in v):
        return "null or two numbers in [0, 1), e.g. [0.9, 0.999]"
    return None


# key -> check(value) -> what was expected, or None if the value is fine
SETTINGS = {
    "train.steps": _int_at_least(1),
    "train.batch_size": _int_at_least(1),
    "train.grad_accum_steps": _int_at_least(1),
    "train.lr": _number_in(0, nullable=True, open_low=True),
    "train.weight_decay": _number_in(0, nullable=True),
    "train.betas": _betas,
    "train.eps": _number_in(0, nullable=True, open_low=True),
    "train.warmup_ratio": _number_in(0, 1, nullable=True),
    "train.warmup_steps": _int_at_least(0, nullable=True),
    "train.min_lr_ratio": _number_in(0, 1),
    "train.grad_clip_norm": _number_in(0, nullable=True),
    "train.mixed_precision": _one_of("no", "bf16", "fp16"),
    "train.num_workers": _int_at_least(0),
    "train.log_every": _int_at_least(1),
    "train.save_every": _int_at_least(1),
    "train.keep_last": _int_at_least(0, nullable=True),
    "pretrain.steps": _int_at_least(1),
    "pretrain.batch_size": _int_at_least(1, nullable=True),
    "pretrain.lr": _number_in(0, nullable=True, open_low=True),
    "pretrain.warmup_ratio": _number_in(0, 1, nullable=True),
    "pretrain.warmup_steps": _int_at_least(0, nullable=True),
    "validation.every": _int_at_least(0),
    "validation.max_batches": _int_at_least(1),
    "validation.batch_size": _int_at_least(1),
    "data.horizon": _int_at_least(1, nullable=True),
    "data.normalization": _one_of("per_source", "pooled"),
    "data.drop_last_frames": _int_at_least(0),
    "data.robot.num_episodes": _int_at_least(0, nullable=True),
    "data.robot.num_val_episodes": _int_at_least(0),
    "data.human.num_episodes": _int_at_least(0, nullable=True),
    "device": _one_of("auto", "cpu", "cuda"),
}


def _recipe_problems(recipe: DictConfig) -> list[Problem]:
    problems = []
    for stage in ("stage1", "stage2"):
        spec = recipe.get(stage)
        key = f"recipe.{stage}"
        if spec is None and stage == "stage1":
            continue
        if not OmegaConf.is_dict(spec):
            problems.append(
                Problem(
                    "", key, "a mapping source -> sampling weight, e.g. {robot: 1.0}", repr(spec)
                )
            )
            continue
        for source, weight in spec.items():
            if source not in layout.SOURCES:
                problems.append(
                    Problem(
                        "",
                        f"{key}.{source}",
                        f"a source among {list(layout.SOURCES)}",
                        f"unknown source {source!r}",
                    )
                )
            elif not _is_number(weight) or float(weight) < 0:
                problems.append(
                    Problem("", f"{key}.{source}", "a sampling weight >= 0", repr(weight))
                )
        if not any(_is_number(w) and float(w) > 0 for w in spec.values()):
            problems.append(
                Problem("", key, "at least one source with a weight > 0", dict(spec).__repr__())
            )
    return problems


def _listed_twice(data: DictConfig) -> list[Problem]:
    """A dataset belongs to one list: a root holding both sources goes once in data.mixed_roots."""
    lists = {
        "data.robot.roots": data.robot.roots,
        "data.human.roots": data.human.roots,
        "data.mixed_roots": data.mixed_roots,
    }
    seen: dict[Path, str] = {}
    problems = []
    for key, roots in lists.items():
        for r in roots or []:
            p = Path(str(r)).expanduser().resolve()
            if p in seen and seen[p] != key:
                problems.append(
                    Problem(
                        str(p),
                        f"{seen[p]} and {key}",
                        "each dataset in one list (a dataset holding both sources: once in data.mixed_roots, "
                        "split by its episodes' source)",
                        "listed in both",
                    )
                )
            seen.setdefault(p, key)
    return problems


def check_settings(cfg: DictConfig) -> list[Problem]:
    """Every setting outside its range, by key."""
    problems = []
    two_stage = cfg.recipe.get("stage1") is not None
    for key, check in SETTINGS.items():
        if key.startswith("pretrain.") and not two_stage:  # stage-1 settings of a one-stage recipe
            continue
        value = OmegaConf.select(cfg, key, default=None)
        expected = check(value)
        if expected is not None:
            problems.append(Problem("", key, expected, repr(value)))
    problems += _recipe_problems(cfg.recipe)
    problems += _listed_twice(cfg.data)
    return problems


# ----------------------------------------------------------------------------------------------
# Datasets
# ----------------------------------------------------------------------------------------------
@dataclass
class DatasetSummary:
    """What the checks need from one dataset's metadata (meta/ only)."""

    root: Path
    fps: int
    features: dict[str, dict]
    tasks: list[str]
    action_mode: str
    # (index, source, task) of the listed sources' episodes; None: their sources could not be read
    episodes: list[tuple[int, str, str]] | None = field(default_factory=list)

    @property
    def cameras(self) -> dict[str, tuple[int, int]]:
        """{image key: (height, width)}."""
        out = {}
        for key, ft in self.features.items():
            if ft.get("dtype") in CAMERA_DTYPES:
                shape, names = list(ft.get("shape") or []), list(ft.get("names") or [])
                if "height" in names and "width" in names:
                    out[key] = (int(shape[names.index("height")]), int(shape[names.index("width")]))
                else:  # LeRobot's default order (height, width, channels)
                    out[key] = (int(shape[0]), int(shape[1])) if len(shape) >= 2 else (0, 0)
        return out


def _read_summary(root: Path, sources: set[str], problems: list[Problem]) -> DatasetSummary | None:
    """Read one dataset's metadata (the project's reader of converted datasets, on LeRobot's);
    what cannot be read becomes a problem (and None)."""
    from dexroam_train.dataset_meta import DatasetMetadataError, DexroamDatasetMetadata

    where = str(root)
    if not (root / "meta" / "info.json").is_file():
        found = "no such directory" if not root.exists() else "no meta/info.json"
        problems.append(Problem(where, "meta/info.json", "a local LeRobot v3.0 dataset", found))
        return None
    listed = next(iter(sources)) if len(sources) == 1 else None
    try:
        meta = DexroamDatasetMetadata(root, default_source=listed)
    except Exception as exc:  # any unreadable metadata is reported with the others
        problems.append(
            Problem(where, "meta/", "metadata LeRobot can read", f"{type(exc).__name__}: {exc}")
        )
        return None
    try:
        mode = meta.action_space.mode
    except DatasetMetadataError as exc:
        problems.append(
            Problem(where, f"{DEXROAM_INFO} action_mode", " or ".join(ACTION_MODES), str(exc))
        )
        mode = "?"
    summary = DatasetSummary(root, meta.fps, dict(meta.features), meta.tasks, mode)
    try:
        episodes = meta.episodes
    except DatasetMetadataError as exc:
        problems.append(
            Problem(
                where, "episode source", "a source for every episode of a mixed dataset", str(exc)
            )
        )
        summary.episodes = None
        return summary
    summary.episodes = [(e.index, e.source, e.task) for e in episodes if e.source in sources]
    return summary


def _layout_problems(ds: DatasetSummary) -> list[Problem]:
    problems = []
    for key, dim, names in (
        (layout.STATE_KEY, layout.STATE_DIM, layout.state_names()),
        (layout.ACTION_KEY, layout.ACTION_DIM, layout.action_names()),
    ):
        ft = ds.features.get(key)
        expected = f"shape ({dim},) (the {dim}-D layout of dexroam_train.layout)"
        if ft is None:
            problems.append(Problem(str(ds.root), key, expected, "no such feature"))
            continue
        shape = tuple(int(s) for s in ft.get("shape") or ())
        if shape != (dim,):
            problems.append(Problem(str(ds.root), key, expected, f"shape {shape}"))
        elif ft.get("names") and list(ft["names"]) != names:
            first = next(i for i, (a, b) in enumerate(zip(ft["names"], names)) if a != b)
            problems.append(
                Problem(
                    str(ds.root),
                    f"{key} names[{first}]",
                    repr(names[first]),
                    repr(ft["names"][first]),
                )
            )
    return problems


def _agreement_problems(datasets: Sequence[DatasetSummary]) -> list[Problem]:
    """Cameras, image sizes, fps and action mode: every dataset as the first one."""
    if not datasets:
        return []
    ref = datasets[0]
    problems = []
    if not ref.cameras:
        problems.append(
            Problem(str(ref.root), "camera keys", "at least one image/video feature", "none")
        )
    for ds in datasets[1:]:
        as_ref = f"(as in {ref.root})"
        if sorted(ds.cameras) != sorted(ref.cameras):
            problems.append(
                Problem(
                    str(ds.root),
                    "camera keys",
                    f"{sorted(ref.cameras)} {as_ref}",
                    str(sorted(ds.cameras)),
                )
            )
        for key, (h, w) in ds.cameras.items():
            if key in ref.cameras and ref.cameras[key] != (h, w):
                rh, rw = ref.cameras[key]
                problems.append(
                    Problem(
                        str(ds.root),
                        f"{key} image size",
                        f"{rw}x{rh} (width x height) {as_ref}",
                        f"{w}x{h}",
                    )
                )
        if ds.fps != ref.fps:
            problems.append(Problem(str(ds.root), "fps", f"{ref.fps} {as_ref}", str(ds.fps)))
        if ds.action_mode != ref.action_mode and ds.action_mode in ACTION_MODES:
            problems.append(
                Problem(
                    str(ds.root),
                    f"{DEXROAM_INFO} action_mode",
                    f"{ref.action_mode!r} {as_ref}; reconvert with one action_mode",
                    repr(ds.action_mode),
                )
            )
    for ds in datasets:
        if not ds.tasks:
            problems.append(Problem(str(ds.root), "meta/tasks", "at least one task", "none"))
        elif any(not t.strip() for t in ds.tasks):
            problems.append(
                Problem(str(ds.root), "meta/tasks", "non-empty task descriptions", str(ds.tasks))
            )
    return problems


def _count_problems(
    datasets: Sequence[DatasetSummary],
    budgets: Mapping[str, int | None],
    num_val_episodes: int,
    per_task: bool,
    weights: Mapping[str, Mapping[str, float] | None],
) -> list[Problem]:
    """Enough episodes for the validation hold-out, the budgets and the recipe's sources."""
    by_source: dict[str, list[tuple[Path, str]]] = {s: [] for s in layout.SOURCES}
    roots: dict[str, list[str]] = {s: [] for s in layout.SOURCES}
    for ds in datasets:
        for _, source, task in ds.episodes:
            by_source[source].append((ds.root, task))
            if str(ds.root) not in roots[source]:
                roots[source].append(str(ds.root))
    where = {s: ", ".join(roots[s]) or "(no dataset)" for s in layout.SOURCES}
    problems = []

    # groups the counts apply to: every task on its own with budget_per_task, else everything
    def groups(source: str) -> dict[str, int]:
        out: dict[str, int] = {}
        for _, task in by_source[source]:
            out[task if per_task else ""] = out.get(task if per_task else "", 0) + 1
        return out or {"": 0}

    def suffix(task: str) -> str:
        return f" (task {task!r})" if per_task else ""

    uses = {
        s: [stage for stage, w in weights.items() if w and float(w.get(s, 0) or 0) > 0]
        for s in layout.SOURCES
    }
    for task, n in groups("robot").items():
        if num_val_episodes > n:
            problems.append(
                Problem(
                    where["robot"],
                    "data.robot.num_val_episodes" + suffix(task),
                    f"at most the {n} robot episodes there are",
                    str(num_val_episodes),
                )
            )
            continue
        left = n - num_val_episodes
        budget = budgets.get("robot")
        if budget is not None and budget > left:
            problems.append(
                Problem(
                    where["robot"],
                    "data.robot.num_episodes" + suffix(task),
                    f"at most the {left} robot episodes left after {num_val_episodes} "
                    "validation episodes",
                    str(budget),
                )
            )
        elif left == 0 and budget != 0 and uses["robot"]:
            problems.append(
                Problem(
                    where["robot"],
                    "data.robot.num_val_episodes" + suffix(task),
                    f"fewer than the {n} robot episodes (all of them went to validation; "
                    f"recipe {'/'.join(uses['robot'])} trains on robot episodes)",
                    str(num_val_episodes),
                )
            )
    for task, n in groups("human").items():
        budget = budgets.get("human")
        if budget is not None and budget > n:
            problems.append(
                Problem(
                    where["human"],
                    "data.human.num_episodes" + suffix(task),
                    f"at most the {n} human episodes there are",
                    str(budget),
                )
            )
        elif n == 0 and budget != 0 and "stage1" in uses["human"]:
            problems.append(
                Problem(
                    where["human"],
                    "human episodes",
                    "human episodes for the recipe's stage 1 (human pretraining): set "
                    "data.human.roots=[...] or data.mixed_roots=[...]",
                    "none",
                )
            )
    return problems


def check_datasets(
    roots_by_source: Mapping[str, Sequence[str | Path]],
    mixed_roots: Sequence[str | Path] = (),
    budgets: Mapping[str, int | None] | None = None,
    num_val_episodes: int = 0,
    per_task: bool = False,
    weights: Mapping[str, Mapping[str, float] | None] | None = None,
) -> list[Problem]:
    """Every problem of the datasets of one run (empty: fine). `weights` are the recipe's
    {stage: {source: weight}} (which sources must have episodes)."""
    wanted: dict[Path, set[str]] = {}
    for source, roots in roots_by_source.items():
        for r in roots or []:
            wanted.setdefault(Path(str(r)).expanduser().resolve(), set()).add(source)
    for r in mixed_roots or []:
        wanted.setdefault(Path(str(r)).expanduser().resolve(), set()).update(layout.SOURCES)
    problems: list[Problem] = []
    datasets = [
        ds for root, sources in wanted.items() if (ds := _read_summary(root, sources, problems))
    ]
    for ds in datasets:
        problems += _layout_problems(ds)
    problems += _agreement_problems(datasets)
    # counts over unreadable datasets would only repeat their problem
    if len(datasets) == len(wanted) and all(ds.episodes is not None for ds in datasets):
        problems += _count_problems(
            datasets, budgets or {}, num_val_episodes, per_task, weights or {}
        )
    # dataset by dataset, in the order given (settings-like problems without a root last)
    order = {str(root): i for i, root in enumerate(wanted)}
    return sorted(problems, key=lambda p: order.get(p.where, len(order)))


def check_run(cfg: DictConfig) -> None:
    """The trainer's preflight: the settings, then the data; raises PreflightError."""
    problems = check_settings(cfg)
    if problems:  # the data checks read budgets and counts from these settings
        raise PreflightError("invalid settings", problems)
    data = cfg.data
    weights = {
        s: (
            None
            if cfg.recipe.get(s) is None
            else {str(k): float(v) for k, v in cfg.recipe[s].items()}
        )
        for s in ("stage1", "stage2")
    }
    problems = check_datasets(
        {"robot": list(data.robot.roots), "human": list(data.human.roots)},
        mixed_roots=list(data.mixed_roots),
        budgets={"robot": data.robot.num_episodes, "human": data.human.num_episodes},
        num_val_episodes=int(data.robot.num_val_episodes),
        per_task=bool(data.get("budget_per_task", False)),
        weights=weights,
    )
    if problems:
        raise PreflightError("the datasets cannot be trained on together", problems)
