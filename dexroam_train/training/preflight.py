"""Checks a training run's settings and data before anything is built.

A run that would fail deep inside training (a 14-D state meeting the 53-D layout, 64x48 and
640x480 videos stacked into one batch, a budget larger than the data) fails here instead, at
start, with every problem in one error: which dataset (or setting), which feature, what was
expected and what was found. `python -m dexroam_train` turns the error into exit code 2.

- The settings are checked where they are declared (training/config.py: each field's range, by
  its key, e.g. `train.steps`, `recipe.stage2.robot`), when the typed config is built.
- `check_datasets(...)`: every dataset's metadata (no frames are decoded): state/action widths
  against `dexroam_train.core.layout`, camera keys and image sizes, fps and the converter's
  `action_mode` across datasets, the task list, and enough episodes per source for the
  validation hold-out, the budgets and the recipe's sources.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from dexroam_train.core import layout
from dexroam_train.core.action_space import ACTION_MODES
from dexroam_train.training.config import PreflightError, Problem, TrainConfig

__all__ = ["PreflightError", "Problem", "check_datasets", "check_run"]

DEXROAM_INFO = "meta/dexroam.json"
CAMERA_DTYPES = ("video", "image")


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
    from dexroam_train.core.dataset_meta import DatasetMetadataError, DexroamDatasetMetadata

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
        expected = f"shape ({dim},) (the {dim}-D layout of dexroam_train.core.layout)"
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


def check_run(config: TrainConfig) -> None:
    """The trainer's preflight of the data (the settings were checked when `config` was built);
    raises PreflightError."""
    data, recipe = config.data, config.recipe
    problems = check_datasets(
        {"robot": data.robot.roots, "human": data.human.roots},
        mixed_roots=data.mixed_roots,
        budgets={"robot": data.robot.num_episodes, "human": data.human.num_episodes},
        num_val_episodes=data.robot.num_val_episodes,
        per_task=data.budget_per_task,
        weights={"stage1": recipe.stage1, "stage2": recipe.stage2},
    )
    if problems:
        raise PreflightError("the datasets cannot be trained on together", problems)
