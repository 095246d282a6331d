"""Task Completion Score (TCS) and success rate (SR) from rollout logs (paper appendix).

Each task has five ordered milestones with weights summing to 1.0 (`conf/eval/tasks.yaml`, the
paper's table). TCS of a rollout = sum of the weights of the milestones it completed; with
`ordered=True` a milestone only counts when all earlier ones were reached too (a stricter
reading, off by default because the paper sums completed milestones). SR = fraction of rollouts
whose `success` is true; a log without an explicit `success` succeeds when it reached the task's
success milestone (default: the last one).

A rollout log is one trial:
- JSON: {"task": "pick_chips_can", "strategy": "cotrain", "policy": "groot", "trial": 3,
  "milestones": ["move_to_table", "hand_in_envelope"] | {"move_to_table": true, ...} |
  [true, true, false, false, false] | 2 (the number of leading milestones reached),
  "success": optional bool}
- CSV: one row per trial with columns task, strategy, [policy], [trial], [success] and either a
  `milestones` column (ids separated by ';') or one 0/1 column per milestone id.
Task keys may be given by key (`pick_chips_can`) or display name (`Pick Chips Can`).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.eval.plotting import pyplot, save_figure

_TRUE = {"1", "true", "yes", "y", "t", "x"}
_FALSE = {"0", "false", "no", "n", "f", "", "-"}


@dataclass(frozen=True)
class Milestone:
    id: str
    weight: float
    description: str = ""


@dataclass(frozen=True)
class TaskSpec:
    key: str
    name: str
    milestones: tuple[Milestone, ...]
    success_milestone: str

    @property
    def ids(self) -> list[str]:
        return [m.id for m in self.milestones]


def load_task_specs(path: str | Path | None = None) -> dict[str, TaskSpec]:
    """Task specs from a YAML file (default: the packaged conf/eval/tasks.yaml); checks that the
    weights sum to 1 and ids are unique."""
    import yaml

    if path is None:
        text = resources.files("dexroam_train.conf").joinpath("eval/tasks.yaml").read_text()
        where = "conf/eval/tasks.yaml"
    else:
        text, where = Path(path).read_text(), str(path)
    raw = yaml.safe_load(text) or {}
    specs = {}
    for key, body in raw.items():
        if not isinstance(body, dict) or "milestones" not in body:
            raise ValueError(f"{where}: task {key!r} needs a 'milestones' list")
        ms = tuple(
            Milestone(str(m["id"]), float(m["weight"]), str(m.get("description", "")))
            for m in body["milestones"]
        )
        if len({m.id for m in ms}) != len(ms):
            raise ValueError(f"{where}: task {key!r} has duplicate milestone ids")
        total = sum(m.weight for m in ms)
        if abs(total - 1.0) > 1e-6:
            raise ValueError(f"{where}: task {key!r} weights sum to {total}, expected 1.0")
        success = str(body.get("success_milestone", ms[-1].id))
        if success not in {m.id for m in ms}:
            raise ValueError(f"{where}: task {key!r} success_milestone {success!r} is no milestone")
        specs[key] = TaskSpec(key, str(body.get("name", key)), ms, success)
    return specs


def resolve_task(task: str, specs: dict[str, TaskSpec], where: str = "") -> TaskSpec:
    if task in specs:
        return specs[task]
    norm = task.strip().lower().replace("&", "and")
    for spec in specs.values():
        for cand in (spec.key, spec.name):
            if cand.lower().replace("&", "and") == norm or cand.lower().replace(
                " ", "_"
            ) == norm.replace(" ", "_"):
                return spec
    raise KeyError(f"{where}: unknown task {task!r}; known: {sorted(specs)}")


# --------------------------------------------------------------------------- one trial
@dataclass(frozen=True)
class Trial:
    task: str  # spec key
    strategy: str
    policy: str
    trial: str
    reached: tuple[bool, ...]  # per milestone, spec order
    success: bool
    tcs: float
    source: str = ""


def tcs(reached: Sequence[bool], spec: TaskSpec, ordered: bool = False) -> float:
    """Sum of the weights of the completed milestones (prefix only with ordered=True)."""
    if len(reached) != len(spec.milestones):
        raise ValueError(
            f"task {spec.key}: {len(reached)} milestone flags, expected {len(spec.milestones)}"
        )
    total = 0.0
    for flag, m in zip(reached, spec.milestones):
        if flag:
            total += m.weight
        elif ordered:
            break
    return round(total, 10)


def _flag(value: Any, where: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)) and value in (0, 1):
        return bool(value)
    s = str(value).strip().lower()
    if s in _TRUE:
        return True
    if s in _FALSE:
        return False
    raise ValueError(f"{where}: cannot read {value!r} as reached/not reached")


def _reached(milestones: Any, spec: TaskSpec, where: str) -> tuple[bool, ...]:
    ids = spec.ids
    if isinstance(milestones, bool):
        raise ValueError(f"{where}: 'milestones' must be a list, mapping or count")
    if isinstance(milestones, int):
        if not 0 <= milestones <= len(ids):
            raise ValueError(f"{where}: milestone count {milestones} outside 0..{len(ids)}")
        return tuple(i < milestones for i in range(len(ids)))
    if isinstance(milestones, str):
        milestones = [m for m in milestones.replace(",", ";").split(";") if m.strip()]
    if isinstance(milestones, dict):
        unknown = set(milestones) - set(ids)
        if unknown:
            raise ValueError(
                f"{where}: unknown milestones {sorted(unknown)} for task {spec.key}; known: {ids}"
            )
        return tuple(_flag(milestones.get(i, False), f"{where}: milestone {i!r}") for i in ids)
    milestones = list(milestones)
    if milestones and all(isinstance(m, bool) for m in milestones):
        if len(milestones) != len(ids):
            raise ValueError(
                f"{where}: {len(milestones)} flags, task {spec.key} has {len(ids)} milestones"
            )
        return tuple(milestones)
    names = [str(m).strip() for m in milestones]
    unknown = [n for n in names if n not in ids]
    if unknown:
        raise ValueError(f"{where}: unknown milestones {unknown} for task {spec.key}; known: {ids}")
    return tuple(i in names for i in ids)


def make_trial(
    record: dict, specs: dict[str, TaskSpec], where: str, ordered: bool = False
) -> Trial:
    for key in ("task", "strategy"):
        if key not in record or record[key] in (None, ""):
            raise KeyError(f"{where}: field {key!r} missing")
    spec = resolve_task(str(record["task"]), specs, where)
    if "milestones" in record:
        reached = _reached(record["milestones"], spec, where)
    else:  # one column per milestone (CSV)
        missing = [i for i in spec.ids if i not in record]
        if missing:
            raise KeyError(
                f"{where}: no 'milestones' field and milestone columns {missing} missing"
            )
        reached = tuple(_flag(record[i], f"{where}: column {i!r}") for i in spec.ids)
    success_raw = record.get("success")
    if success_raw is None or (isinstance(success_raw, str) and not success_raw.strip()):
        # the goal is reached when every milestone up to and including the success one is: a log
        # that names only the last milestone (e.g. "bin undisturbed") is no success
        success = all(reached[: spec.ids.index(spec.success_milestone) + 1])
    else:
        success = _flag(success_raw, f"{where}: field 'success'")
    return Trial(
        spec.key,
        str(record["strategy"]),
        str(record.get("policy", "") or ""),
        str(record.get("trial", "") or ""),
        reached,
        success,
        tcs(reached, spec, ordered),
        where,
    )


# --------------------------------------------------------------------------- logs
def read_logs(
    paths: Iterable[str | Path], specs: dict[str, TaskSpec] | None = None, ordered: bool = False
) -> list[Trial]:
    """Trials from JSON/CSV files or directories of them (searched recursively)."""
    specs = specs or load_task_specs()
    files: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            files += sorted(f for f in p.rglob("*") if f.suffix.lower() in (".json", ".csv"))
        elif p.is_file():
            files.append(p)
        else:
            raise FileNotFoundError(f"{p}: no such log file or directory")
    trials = []
    for f in files:
        if f.suffix.lower() == ".json":
            try:
                record = json.loads(f.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"{f}: invalid JSON at line {exc.lineno}: {exc.msg}") from exc
            records = record if isinstance(record, list) else [record]
            for i, r in enumerate(records):
                where = str(f) if len(records) == 1 else f"{f}[{i}]"
                trials.append(make_trial(r, specs, where, ordered))
        else:
            with f.open(newline="") as fh:
                for line_no, row in enumerate(csv.DictReader(fh), start=2):
                    row = {
                        k.strip(): (v.strip() if isinstance(v, str) else v)
                        for k, v in row.items()
                        if k
                    }
                    trials.append(make_trial(row, specs, f"{f}: line {line_no}", ordered))
    if not trials:
        raise ValueError(f"no rollout logs (*.json, *.csv) found in {[str(p) for p in paths]}")
    return trials


def _spread(x: np.ndarray) -> tuple[float, float, float]:
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if len(x) > 1 else 0.0
    return mean, std, std / np.sqrt(len(x))


def summarize(trials: Sequence[Trial]) -> list[dict]:
    """One row per (task, policy, strategy): trials, SR and TCS mean, std (ddof=1), sem, and
    the per-milestone completion rate."""
    groups: dict[tuple[str, str, str], list[Trial]] = {}
    for t in trials:
        groups.setdefault((t.task, t.policy, t.strategy), []).append(t)
    rows = []
    for (task, policy, strategy), ts in groups.items():
        sr = np.array([t.success for t in ts], dtype=np.float64)
        sc = np.array([t.tcs for t in ts], dtype=np.float64)
        sr_m, sr_s, sr_e = _spread(sr)
        tc_m, tc_s, tc_e = _spread(sc)
        rows.append(
            {
                "task": task,
                "policy": policy,
                "strategy": strategy,
                "trials": len(ts),
                "sr": sr_m,
                "sr_std": sr_s,
                "sr_sem": sr_e,
                "tcs": tc_m,
                "tcs_std": tc_s,
                "tcs_sem": tc_e,
                "milestone_rates": np.mean([t.reached for t in ts], axis=0).round(4).tolist(),
            }
        )
    return rows


def format_table(rows: Sequence[dict], specs: dict[str, TaskSpec] | None = None) -> str:
    specs = specs or load_task_specs()
    lines = [
        "| Task | Policy | Strategy | Trials | SR | TCS | milestone rates |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = specs[r["task"]].name if r["task"] in specs else r["task"]
        rates = " / ".join(f"{v:.2f}" for v in r["milestone_rates"])
        lines.append(
            f"| {name} | {r['policy'] or '-'} | {r['strategy']} | {r['trials']} | "
            f"{r['sr']:.2f} ± {r['sr_std']:.2f} | {r['tcs']:.2f} ± {r['tcs_std']:.2f} | {rates} |"
        )
    return "\n".join(lines)


def write_csv(rows: Sequence[dict], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = [
        "task",
        "policy",
        "strategy",
        "trials",
        "sr",
        "sr_std",
        "sr_sem",
        "tcs",
        "tcs_std",
        "tcs_sem",
    ]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys + ["milestone_rates"])
        for r in rows:
            w.writerow([r[k] for k in keys] + [";".join(str(v) for v in r["milestone_rates"])])
    return path


def plot_bars(
    rows: Sequence[dict], path: str | Path, specs: dict[str, TaskSpec] | None = None
) -> Path:
    """Grouped bars like the paper's main figure: SR (left) and TCS (right) per task, one bar
    per strategy, error bars = std over trials; one figure row per policy."""
    plt = pyplot()
    specs = specs or load_task_specs()
    policies = sorted({r["policy"] for r in rows})
    tasks = [k for k in specs if any(r["task"] == k for r in rows)]
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    fig, axes = plt.subplots(len(policies), 2, figsize=(12, 3.4 * len(policies)), squeeze=False)
    width = 0.8 / max(len(strategies), 1)
    x = np.arange(len(tasks))
    for pi, policy in enumerate(policies):
        for ci, (metric, label, unit) in enumerate(
            (("sr", "Success rate", "fraction of trials"), ("tcs", "Task completion score", "0-1"))
        ):
            ax = axes[pi, ci]
            for si, strategy in enumerate(strategies):
                vals, errs = [], []
                for task in tasks:
                    match = [
                        r
                        for r in rows
                        if r["task"] == task and r["policy"] == policy and r["strategy"] == strategy
                    ]
                    vals.append(match[0][metric] if match else np.nan)
                    errs.append(match[0][metric + "_std"] if match else 0.0)
                ax.bar(
                    x + (si - (len(strategies) - 1) / 2) * width,
                    vals,
                    width,
                    yerr=errs,
                    capsize=2,
                    label=strategy,
                )
            ax.set_xticks(x, [specs[t].name for t in tasks], rotation=15, fontsize=8)
            ax.set_ylim(0, 1.05)
            ax.set_ylabel(f"{label} ({unit})")
            ax.set_xlabel("task")
            ax.set_title(f"{label}{' - ' + policy if policy else ''}", fontsize=10)
            if pi == 0 and ci == 0:
                ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)
