"""The study's report: closed-loop success against robot budget per recipe (pooled over training
seeds, 95% Wilson intervals), the alignment ablation, the distribution gap before and after
alignment, and where the time went; `report/study.md`, `study.json`, `success_vs_budget.png`.

The verdict is read from the numbers, not assumed: a recipe "helps" at a budget only when its
interval lies above robot-only's at that budget; overlapping intervals are reported as no
measurable difference.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from dexroam_train.core.jsonable import to_jsonable
from dexroam_train.eval.closed_loop_report import wilson_interval
from dexroam_train.study import plan
from dexroam_train.study.config import StudyConfig

LABELS = {
    "robot_only": "Robot-only",
    "cotrain": "Cotrain",
    "pretrain_ft": "Human Pretrain + Robot FT",
    "pretrain_cotrain_ft": "Human Pretrain + Cotrain FT",
}
ABLATION_LABELS = {
    None: "all alignment stages",
    "no_temporal": "without temporal alignment",
    "no_hands": "without hand retargeting",
}


@dataclass
class Cell:
    """One recipe at one budget, its seeds pooled."""

    recipe: str
    budget: int
    ablation: str | None
    successes: int
    episodes: int
    per_seed: dict[int, float]
    mean_progress: float

    @property
    def rate(self) -> float:
        return self.successes / self.episodes

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.episodes)


def collect(s: StudyConfig, p: plan.Paths) -> tuple[list[Cell], list[plan.Job]]:
    """The cells of the evaluated runs, and the runs not evaluated (yet: a study in progress or
    stopped is reported as far as it got)."""
    groups: dict[tuple, list[tuple[int, dict]]] = {}
    missing = []
    for job in plan.jobs(s):
        path = p.eval(job) / "closed_loop.json"
        if not path.exists():
            missing.append(job)
            continue
        result = json.loads(path.read_text())
        groups.setdefault((job.recipe, job.budget, job.ablation), []).append((job.seed, result))
    cells = []
    for (recipe, budget, ablation), rows in groups.items():
        k = sum(r["successes"] for _, r in rows)
        n = sum(r["episodes"] for _, r in rows)
        cells.append(
            Cell(
                recipe,
                budget,
                ablation,
                k,
                n,
                {seed: r["success_rate"] for seed, r in rows},
                sum(r["mean_progress"] * r["episodes"] for _, r in rows) / n,
            )
        )
    return cells, missing


def verdict(cells: list[Cell], budgets: list[int]) -> list[str]:
    """Sentences comparing each human recipe with robot-only, from the intervals."""
    main = {(c.recipe, c.budget): c for c in cells if c.ablation is None}
    lines = []
    for b in budgets:
        base = main.get(("robot_only", b))
        if base is None:
            continue
        for recipe in ("cotrain", "pretrain_ft", "pretrain_cotrain_ft"):
            c = main.get((recipe, b))
            if c is None:
                continue
            lo, hi = c.ci95
            blo, bhi = base.ci95
            if lo > bhi:
                word = "better than"
            elif hi < blo:
                word = "worse than"
            else:
                word = "not measurably different from"
            lines.append(
                f"- {b} robot demos: {LABELS[recipe]} {_pct(c.rate)} [{_pct(lo)}, {_pct(hi)}] is "
                f"{word} Robot-only {_pct(base.rate)} [{_pct(blo)}, {_pct(bhi)}]."
            )
        double = main.get(("robot_only", 2 * b))
        best = max(
            (main[(r, b)] for r in LABELS if r != "robot_only" and (r, b) in main),
            key=lambda c: c.rate,
            default=None,
        )
        if double is not None and best is not None:
            lo, hi = best.ci95
            dlo, dhi = double.ci95
            if hi < dlo:
                reading = f"intervals do not overlap: below {2 * b} robot demos alone."
            elif lo > dhi:
                reading = f"intervals do not overlap: above {2 * b} robot demos alone."
            else:
                reading = "intervals overlap (comparable)."
            lines.append(
                f"- the paper's claim in miniature: {b} robot demos + human data "
                f"({LABELS[best.recipe]}, {_pct(best.rate)}) vs {2 * b} robot demos alone "
                f"({_pct(double.rate)}): {reading}"
            )
            if double.rate < base.rate:
                lines.append(
                    f"- careful: Robot-only succeeds less with {2 * b} robot demos "
                    f"({_pct(double.rate)}) than with {b} ({_pct(base.rate)}); more robot data "
                    "should not lower it, so the comparison above may read noise or training "
                    "as much as data."
                )
    if not lines:
        lines.append("- no recipe with human data to compare with Robot-only.")
    return lines


def _embodiment(s: StudyConfig) -> str:
    if not s.policy.startswith("groot"):
        return "one action head"
    if s.embodiment == "shared":
        return "robot and human under one embodiment id"
    return "the human under its own embodiment id"


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def replay_baseline(p: plan.Paths) -> Cell | None:
    """The no-policy reference (robot demo 0 replayed open loop in every scene), if evaluated."""
    path = p.replay / "closed_loop.json"
    if not path.exists():
        return None
    r = json.loads(path.read_text())
    return Cell("replay", 0, None, r["successes"], r["episodes"], {}, r["mean_progress"])


def plot(cells: list[Cell], s: StudyConfig, path: Path, replay: Cell | None = None) -> Path:
    from dexroam_train.eval.plotting import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    offsets = {r: (i - 1.5) * 0.012 for i, r in enumerate(LABELS)}
    span = (max(s.robot_budgets) - min(s.robot_budgets)) or max(s.robot_budgets)
    for recipe in LABELS:
        row = sorted(
            (c for c in cells if c.recipe == recipe and c.ablation is None), key=lambda c: c.budget
        )
        if not row:
            continue
        x = [c.budget + offsets[recipe] * span for c in row]
        y = [c.rate for c in row]
        err = [[c.rate - c.ci95[0] for c in row], [c.ci95[1] - c.rate for c in row]]
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=LABELS[recipe])
    for c in cells:
        if c.ablation is not None:
            shift = 0.05 if c.ablation == "no_temporal" else 0.08
            ax.errorbar(
                [c.budget + shift * span],
                [c.rate],
                yerr=[[c.rate - c.ci95[0]], [c.ci95[1] - c.rate]],
                marker="x" if c.ablation == "no_temporal" else "s",
                linestyle="none",
                capsize=3,
                label=f"Cotrain, human data {ABLATION_LABELS[c.ablation]}",
            )
    if replay is not None:  # the no-policy reference: a band across the budgets
        lo, hi = replay.ci95
        ax.axhspan(lo, hi, color="grey", alpha=0.15)
        ax.axhline(replay.rate, color="grey", linestyle="--", label="replay of one robot demo")
    ax.set_xlabel("robot demonstrations (budget)")
    ax.set_ylabel("closed-loop success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xticks(s.robot_budgets)
    ax.set_title(
        f"{s.task}: {s.human_episodes} human demos, {len(s.seeds)} seed(s) x "
        f"{s.eval_episodes} rollouts per cell, 95% Wilson intervals"
    )
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def _phase_table(timeline: Any) -> list[str]:
    rows = timeline.by_phase()
    lines = ["| phase | steps run (of) | process time | wall clock |", "|---|---|---|---|"]
    shared = "training + evaluation"  # one pool runs both: their wall clock is shared
    for phase, r in rows.items():
        wall = (
            "(see below)"
            if phase in ("training", "evaluation")
            else (f"{r['wall_seconds'] / 60:.1f} min")
        )
        lines.append(
            f"| {phase} | {r['run']} ({r['steps']}) | {r['cpu_seconds'] / 60:.1f} min | {wall} |"
        )
    if shared in timeline.wall:
        lines.append(f"| {shared} | | | {timeline.wall[shared] / 60:.1f} min |")
    if "total" in timeline.wall:
        lines.append(f"| total | | | {timeline.wall['total'] / 60:.1f} min |")
    return lines


def _distribution_lines(p: plan.Paths) -> list[str]:
    md = p.distribution / "distribution.md"
    if not md.exists():
        return ["(not run)"]
    lines = [line for line in md.read_text().splitlines() if line.startswith("|")]
    # the distribution evaluation's own plots, beside this report's folder
    plots = [
        (
            "pca_tasks.png",
            "PCA of human and robot actions: retargeted absolute, raw relative, aligned",
        ),
        ("mmd_swd_bars.png", "MMD and SWD per alignment stage"),
    ]
    for name, caption in plots:
        if (p.distribution / name).exists():
            lines += ["", f"![{caption}](../{p.distribution.name}/{name})"]
    return lines


def write_report(s: StudyConfig, p: plan.Paths, timeline: Any) -> dict[str, Path]:
    cells, missing = collect(s, p)
    out = p.report
    out.mkdir(parents=True, exist_ok=True)
    human = json.loads((p.demos_human / "human_summary.json").read_text())
    robot = json.loads((p.demos_robot / "teleop_summary.json").read_text())
    replay = replay_baseline(p)
    png = plot(cells, s, out / "success_vs_budget.png", replay)
    table = [
        "| recipe | human data | robot demos | success (seeds pooled) | 95% Wilson | per seed "
        "| mean progress |",
        "|---|---|---|---|---|---|---|",
    ]
    order = {r: i for i, r in enumerate(LABELS)}
    for c in sorted(cells, key=lambda c: (c.ablation is not None, order[c.recipe], c.budget)):
        lo, hi = c.ci95
        seeds = ", ".join(f"s{k}: {_pct(v)}" for k, v in sorted(c.per_seed.items()))
        human_data = "-" if c.recipe == "robot_only" else ABLATION_LABELS[c.ablation]
        table.append(
            f"| {LABELS[c.recipe]} | {human_data} | {c.budget} | {c.successes}/{c.episodes} = "
            f"{_pct(c.rate)} | [{_pct(lo)}, {_pct(hi)}] | {seeds} | {c.mean_progress:.2f} |"
        )
    lines = [
        f"# Study in miniature: {s.task} (size {s.size})",
        "",
        f"Robot demonstrations: {robot['written']} scripted teleop episodes (teleoperator "
        f"{_pct(robot['success_rate'])} successful), budgets {s.robot_budgets} "
        f"(+{s.num_val_episodes} held out for validation). Human demonstrations: "
        f"{human['written']} simulated-human recorder captures kept of {human['attempts']} "
        f"attempts ({_pct(human['success_rate'])} succeeded in the human's own scene; never "
        f"tried on the robot), gap {human['gap']}.",
        f"Policy {s.policy}, {s.action_mode} actions, {_embodiment(s)}, {s.steps} steps "
        f"(stage 1: "
        f"{s.pretrain_steps}), batch {s.batch_size}, chunk {s.chunk_size} / {s.n_action_steps} "
        f"executed, views {s.image_size[0]}x{s.image_size[1]}; training seeds {s.seeds}; each "
        f"checkpoint evaluated closed loop on scene seeds {s.eval_seed}.."
        f"{s.eval_seed + s.eval_episodes - 1}. Scenes drawn from {_pct(s.scene_spread)} of "
        f"the task's initial-condition ranges (demos and rollouts alike).",
        "",
        "## Success against robot budget",
        "",
        *table,
        *(
            [
                "",
                f"Reference without a policy: robot demo 0's actions replayed open loop in the "
                f"same scenes, {replay.successes}/{replay.episodes} = {_pct(replay.rate)} "
                f"[{_pct(replay.ci95[0])}, {_pct(replay.ci95[1])}] (mean progress "
                f"{replay.mean_progress:.2f}): a policy at or below it has not learned to use "
                "its cameras.",
            ]
            if replay is not None
            else []
        ),
        *(["", f"Not evaluated (yet): {', '.join(j.name for j in missing)}."] if missing else []),
        "",
        f"![success vs budget]({png.name})",
        "",
        "## What the numbers say",
        "",
        *verdict(cells, s.robot_budgets),
        "",
        "## Human vs robot actions before and after alignment (MMD, SWD, PCA)",
        "",
        *(
            [
                "Aligned = the human and robot demos converted again with relative actions "
                "(datasets/*_relative), the paper's aligned stage; the policies trained on "
                "absolute ones.",
                "",
            ]
            if plan.has_relative_twins(s)
            else []
        ),
        *_distribution_lines(p),
        "",
        "## Time",
        "",
        *_phase_table(timeline),
        "",
    ]
    md = out / "study.md"
    md.write_text("\n".join(lines))
    data = {
        "settings": asdict(s),
        "cells": [{**asdict(c), "rate": c.rate, "ci95": list(c.ci95)} for c in cells],
        "verdict": verdict(cells, s.robot_budgets),
        "not_evaluated": [j.name for j in missing],
        "replay_baseline": None if replay is None else {**asdict(replay), "ci95": replay.ci95},
        "human_demos": {k: v for k, v in human.items() if k != "episodes"},
        "robot_demos": {k: v for k, v in robot.items() if k != "episodes"},
        "time": timeline.by_phase(),
        "wall_seconds": timeline.wall,
        "steps": [asdict(st) | {"command": plan.shown(st.command)} for st in timeline.steps],
    }
    js = out / "study.json"
    js.write_text(json.dumps(to_jsonable(data), indent=2))
    return {"markdown": md, "json": js, "plot": png}
