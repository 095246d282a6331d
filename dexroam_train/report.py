"""`python -m dexroam_train.report sweep_dir=<dir> [out_dir=<dir>]`: the data-budget study as CSV,
markdown and PNG.

Reads every `results.json` the training app wrote under the sweep directory (one per run of a
Hydra multirun), and writes next to them (or to `out_dir`):

- `report.csv`  one row per (policy, recipe, robot budget), metrics averaged over seeds;
- `report.md`   the same as a markdown table (units in the header), "not applicable" where a
                setting cannot run (robot-only with 0 robot episodes);
- `report.png`  validation action error per component against the robot budget, one line per
                recipe (one panel per metric).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any


def _metric_units() -> dict[str, str]:
    """Validation metric name -> unit, in report order. Imported when needed: the metrics'
    module brings torch, which `--help` should not wait for."""
    from dexroam_train.eval.action_errors import METRIC_UNITS

    return METRIC_UNITS


RECIPE_ORDER = ("robot_only", "cotrain", "pretrain_ft", "pretrain_cotrain_ft")
RECIPE_LABELS = {
    "robot_only": "Robot-only",
    "cotrain": "Human-Robot Cotrain",
    "pretrain_ft": "Human Pretrain + Robot FT",
    "pretrain_cotrain_ft": "Human Pretrain + Cotrain FT",
}
NOT_APPLICABLE = "not applicable"


def find_results(sweep_dir: Path) -> list[tuple[Path, dict[str, Any]]]:
    out = []
    for path in sorted(Path(sweep_dir).rglob("results.json")):
        if "stage1_cache" in path.parts:
            continue
        try:
            out.append((path.parent, json.loads(path.read_text())))
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: invalid JSON ({e})") from e
    return out


def _budget(result: dict[str, Any]) -> int:
    b = (result.get("budgets") or {}).get("robot")
    return int(b) if b is not None else int((result.get("episodes") or {}).get("robot", 0))


def _human_used(result: dict[str, Any]) -> int:
    """Human episodes the run trained on: 0 for a recipe without human data (robot-only), even
    though the sweep passed human datasets."""
    if "weights" in result or "stage1" in result:  # what the run recorded it trained on
        uses_human = bool(result.get("stage1")) or "human" in (result.get("weights") or {})
    else:  # e.g. a not-applicable run: by the recipe
        uses_human = result.get("recipe") != "robot_only"
    return int((result.get("episodes") or {}).get("human", 0)) if uses_human else 0


def build_rows(results: list[tuple[Path, dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per (policy, recipe, robot budget); metrics averaged over runs (seeds)."""
    groups: dict[tuple[str, str, int], list[tuple[Path, dict]]] = defaultdict(list)
    for run_dir, r in results:
        groups[(r.get("policy", "?"), r["recipe"], _budget(r))].append((run_dir, r))
    rows = []
    order = {name: i for i, name in enumerate(RECIPE_ORDER)}
    for (policy, recipe, budget), runs in sorted(
        groups.items(), key=lambda kv: (kv[0][0], order.get(kv[0][1], 99), kv[0][2])
    ):
        ok = [r for _, r in runs if r.get("status") == "ok" and r.get("val")]
        row: dict[str, Any] = {
            "policy": policy,
            "recipe": recipe,
            "robot_episodes": budget,
            "human_episodes": _human_used(runs[0][1]),
            "runs": len(runs),
            "status": "ok" if ok else (runs[0][1].get("status") or "failed"),
            "run_dirs": ";".join(str(d) for d, _ in runs),
        }
        for m in _metric_units():
            vals = [float(r["val"][m]) for r in ok if m in r["val"]]
            row[m] = sum(vals) / len(vals) if vals else None
        rows.append(row)
    return rows


def _cell(row: dict[str, Any], metric: str) -> str:
    if row["status"] == "not_applicable":
        return NOT_APPLICABLE
    v = row.get(metric)
    return "-" if v is None else f"{v:.3g}"


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    metrics = tuple(_metric_units())
    fields = [
        "policy",
        "recipe",
        "robot_episodes",
        "human_episodes",
        "runs",
        "status",
        *metrics,
        "run_dirs",
    ]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for row in rows:
            w.writerow(
                {
                    k: (
                        NOT_APPLICABLE
                        if row["status"] == "not_applicable" and k in metrics
                        else ("" if row.get(k) is None else row.get(k))
                    )
                    for k in fields
                }
            )


def write_markdown(rows: list[dict[str, Any]], path: Path) -> str:
    metrics = tuple(_metric_units())
    header = ["Policy", "Recipe", "Robot eps", "Human eps"] + list(metrics)
    lines = [
        "# Data-budget study: validation action error on held-out robot episodes",
        "",
        "Open-loop per-component error of the predicted action chunk (lower is better).",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---"] * len(header)) + "|",
    ]
    for row in rows:
        cells = [
            row["policy"],
            RECIPE_LABELS.get(row["recipe"], row["recipe"]),
            str(row["robot_episodes"]),
            str(row["human_episodes"]),
        ] + [_cell(row, m) for m in metrics]
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    return text


QUANTITY = {"pos_mm": "position error", "rot_deg": "rotation error", "joint_rad": "joint error"}


def metric_title(metric: str) -> str:
    """'arm_left.pos_mm' -> 'arm left: position error (mm)'."""
    component, quantity = metric.split(".", 1)
    return f"{component.replace('_', ' ')}: {QUANTITY.get(quantity, quantity)} ({_metric_units()[metric]})"


def _line_label(policy: str, recipe: str, several_policies: bool) -> str:
    return RECIPE_LABELS.get(recipe, recipe) + (f" ({policy})" if several_policies else "")


def write_plot(rows: list[dict[str, Any]], path: Path) -> None:
    """One panel per metric; x = robot budget, one line per (policy, recipe). A setting that
    cannot run is drawn as a hollow 'n/a' marker on the panel's x axis in its line's colour, and
    listed under the legend (which takes the spare panel)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    units = _metric_units()
    ncols = 4
    nrows = math.ceil((len(units) + 1) / ncols)  # +1: a panel for the legend and notes
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.4 * ncols, 3.3 * nrows), squeeze=False)
    by_line: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for row in rows:
        by_line[(row["policy"], row["recipe"])].append(row)
    several = len({policy for policy, _ in by_line}) > 1
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    order = {name: i for i, name in enumerate(RECIPE_ORDER)}
    colors = {
        key: palette[(order.get(key[1], len(order) + i)) % len(palette)]
        for i, key in enumerate(by_line)
    }
    budgets = sorted({r["robot_episodes"] for r in rows})
    handles: dict[str, Any] = {}
    for ax, metric in zip(axes.flat, units):
        for key, line in by_line.items():
            label = _line_label(*key, several)
            pts = sorted(
                (r["robot_episodes"], r[metric])
                for r in line
                if r["status"] == "ok" and r.get(metric) is not None
            )
            if pts:
                (h,) = ax.plot(
                    [x for x, _ in pts],
                    [y for _, y in pts],
                    marker="o",
                    color=colors[key],
                    label=label,
                )
                handles.setdefault(label, h)
            for r in line:
                if r["status"] == "not_applicable":  # on the x axis, below any data
                    ax.plot(
                        [r["robot_episodes"]],
                        [0.0],
                        marker="X",
                        markersize=9,
                        markerfacecolor="white",
                        markeredgecolor=colors[key],
                        linestyle="none",
                        clip_on=False,
                        transform=ax.get_xaxis_transform(),
                        zorder=5,
                    )
        ax.set_title(metric_title(metric), fontsize=10)
        ax.set_xlabel("robot episodes (training budget)", fontsize=9)
        ax.set_ylabel(
            f"{QUANTITY.get(metric.split('.', 1)[1], 'error')} ({units[metric]})", fontsize=9
        )
        ax.set_xticks(budgets)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    spare = list(axes.flat)[len(units) :]
    for ax in spare:
        ax.axis("off")
    legend_ax = spare[0]
    na = [
        f"{_line_label(r['policy'], r['recipe'], several)} @ {r['robot_episodes']} robot episodes"
        for r in rows
        if r["status"] == "not_applicable"
    ]
    if na:
        from matplotlib.lines import Line2D

        handles["not applicable"] = Line2D(
            [],
            [],
            marker="X",
            markersize=9,
            markerfacecolor="white",
            markeredgecolor="0.3",
            linestyle="none",
        )
    if handles:
        legend_ax.legend(
            list(handles.values()),
            list(handles),
            loc="upper left",
            fontsize=9,
            frameon=False,
            title="recipe",
            title_fontsize=9,
        )
    if na:
        legend_ax.text(
            0.0,
            0.25,
            "X on the x axis = not applicable:\n" + "\n".join(na),
            fontsize=8.5,
            style="italic",
            va="top",
            transform=legend_ax.transAxes,
        )
    fig.suptitle(
        "Validation action error on held-out robot episodes vs robot demonstration budget (lower is better)",
        fontsize=12,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_report(sweep_dir: str | Path, out: str | Path | None = None) -> dict[str, Path]:
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"{sweep_dir}: not a directory")
    results = find_results(sweep_dir)
    if not results:
        raise FileNotFoundError(
            f"{sweep_dir}: no results.json found (is this a dexroam_train sweep directory?)"
        )
    out_dir = Path(out) if out else sweep_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = build_rows(results)
    paths = {
        "csv": out_dir / "report.csv",
        "markdown": out_dir / "report.md",
        "png": out_dir / "report.png",
    }
    write_csv(rows, paths["csv"])
    write_markdown(rows, paths["markdown"])
    write_plot(rows, paths["png"])
    return paths


def main(argv: list[str] | None = None) -> int:
    """The command line: Hydra-grammar settings of conf/report.yaml (docs/cli.md)."""
    from omegaconf import OmegaConf

    from dexroam_train.cli import USAGE_ERROR, compose_settings, split_argv

    flags, overrides = split_argv(list(sys.argv[1:] if argv is None else argv))
    prog = "python -m dexroam_train.report"
    if "--help" in flags or "-h" in flags:
        print(__doc__)
        print(OmegaConf.to_yaml(compose_settings("report", [], prog)))
        return 0
    cfg = compose_settings("report", overrides, prog)
    if "--cfg" in flags or "-c" in flags:
        print(OmegaConf.to_yaml(cfg))
        return 0
    if OmegaConf.is_missing(cfg, "sweep_dir"):
        print(f"{prog}: error: missing sweep_dir=<a sweep directory> (see --help)", file=sys.stderr)
        return USAGE_ERROR
    try:
        paths = make_report(cfg.sweep_dir, cfg.out_dir)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return USAGE_ERROR
    n = len(find_results(Path(cfg.sweep_dir)))
    print(f"report of {n} runs in {cfg.sweep_dir}:")
    for what, p in paths.items():
        print(f"  {what:9s} {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
