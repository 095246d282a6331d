"""`python -m dexroam_train.evaluate <command> key=value ...`: the paper's measurements.

Commands (defaults in conf/eval/<command>.yaml; any key can be overridden with Hydra's override
grammar, key=value, lists as key=[a,b]; an unknown key is refused, docs/cli.md):

  distribution human=<root> robot=<root> [human_stage0=<root> robot_stage0=<root>]
      MMD and SWD (appendix protocol) of the retargeted-absolute and the fully aligned stage per
      task, % reduction, PCA scatter PNGs with marginals.
  smoothness human=<root> robot=<root>
      LDLJ and SPARC of torso, arm and head channels, human vs robot per task.
  replay dataset=<root> [sources=[human]] [targets=states|actions_closed_loop|actions_open_loop]
      Kinematic replay on the S1-like model: IK failures, completed, errors in mm and degrees.
  tcs logs=<dir or files>
      Task Completion Score and success rate per task and strategy, CSV and PNG bars.
  offline checkpoint=<pretrained_model dir> dataset=<root>
      Open-loop per-component errors per horizon step, predicted-vs-recorded plots.
  closed_loop checkpoint=<bundle or pretrained_model dir> task=box_lift episodes=20 seed=0
      The policy (or baseline=zero|replay) in the simulated robot: success rate with its 95%
      Wilson interval, milestone rates, PNG, MP4 rollouts.

`--cfg job` prints the composed config and exits; `--help` prints this and the command's
defaults; both may stand anywhere on the line. Every metric is a plain
function in dexroam_train.eval.*; this module only reads data, calls them and writes results.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from dexroam_train.cli import USAGE_ERROR, split_argv, unknown_key_errors
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core.jsonable import to_jsonable

COMMANDS = ("distribution", "smoothness", "replay", "tcs", "offline", "closed_loop")


class UsageError(ValueError):
    pass


def load_config(command: str, overrides: list[str]) -> DictConfig:
    """conf/eval/<command>.yaml with Hydra-grammar `key=value` overrides (the grammar of
    `python -m dexroam_train` and `.convert`); an unknown key is refused, `+key=` included,
    naming the nearest valid key."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException

    if command not in COMMANDS:
        raise UsageError(f"unknown command {command!r}; expected one of {', '.join(COMMANDS)}")
    bad = [o for o in overrides if "=" not in o and not o.startswith("~")]
    if bad:
        raise UsageError(f"{command}: arguments must be key=value, got {bad}")
    directory = resources.files("dexroam_train.conf") / "eval"
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(str(directory), version_base="1.3"):
            defaults = OmegaConf.to_container(compose(command), resolve=False)
            errors = unknown_key_errors(overrides, defaults, groups=())
            if errors:
                raise UsageError(f"{command}: " + "; ".join(errors))
            return compose(command, overrides=list(overrides))
    except HydraException as exc:  # a bad value for its type, a grammar error
        raise UsageError(f"{command}: {exc}") from None
    finally:
        GlobalHydra.instance().clear()


def _require(cfg: DictConfig, *keys: str) -> None:
    missing = [k for k in keys if cfg.get(k) in (None, "")]
    if missing:
        raise UsageError(
            f"missing required argument(s): {', '.join(k + '=<...>' for k in missing)}"
        )


def _out_dir(cfg: DictConfig) -> Path:
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _write(out: Path, name: str, text: str) -> Path:
    path = out / name
    path.write_text(text + "\n")
    return path


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name).strip("_") or "all"


# --------------------------------------------------------------------------- distribution
@dataclass
class DistributionInputs:
    """The episodes a distribution run compares, and how each stage reads them."""

    human: list
    robot: list
    column: Callable  # episode -> (T, D) of `key` (state or action)
    stage0: tuple[list, list] | None = None  # the retargeted-absolute stage's episodes
    stage0_column: tuple[Callable, Callable] | None = None
    stage0_origin: str | None = None  # "given" datasets, or "derived" from the aligned states
    raw_relative: list | None = None  # human relative actions before temporal resampling


def run_distribution(cfg: DictConfig) -> dict:
    from tqdm.auto import tqdm

    inputs = _distribution_inputs(cfg)
    kw = dict(
        max_per_episode=cfg.max_frames_per_episode,
        max_per_source=cfg.max_frames_per_source,
        num_directions=cfg.num_directions,
        max_pca_samples=cfg.max_pca_samples,
    )
    out = _out_dir(cfg)
    rows, figures = [], []
    groups = _task_groups(inputs.human, inputs.robot, cfg.per_task)
    for task, tasks in tqdm(groups, desc="distribution (MMD, SWD, PCA)", unit="task"):
        row, figure = _compare_task(inputs, task, tasks, cfg.seed, kw, out)
        rows.append(row)
        figures.append(figure)
    figures += _distribution_figures(rows, out)
    table = _distribution_table(rows, inputs.stage0_origin)
    results = {
        "rows": [
            {k: (v.summary() if k != "task" and v is not None else v) for k, v in r.items()}
            for r in rows
        ],
        "stage0_origin": inputs.stage0_origin,
        "figures": figures,
    }
    print(table)
    _write(out, "distribution.md", table)
    _write(out, "distribution.json", json.dumps(to_jsonable(results), indent=2))
    results["written"] = [str(out / "distribution.md"), str(out / "distribution.json")] + figures
    return results


def _distribution_inputs(cfg: DictConfig) -> DistributionInputs:
    from dexroam_train.eval.dataset_io import load_episodes

    _require(cfg, "human", "robot")
    if cfg.robot_stage0 and not cfg.human_stage0:
        raise UsageError(
            "robot_stage0 needs human_stage0 (the human retargeted-absolute dataset) too"
        )
    human, _ = load_episodes(cfg.human, sources=["human"], default_source="human")
    robot, _ = load_episodes(cfg.robot, sources=["robot"], default_source="robot")
    if not human:
        raise UsageError(f"{cfg.human}: no human episodes")
    if not robot:
        raise UsageError(f"{cfg.robot}: no robot episodes")
    column = (lambda e: e.action) if cfg.key == "action" else (lambda e: e.state)
    inputs = DistributionInputs(human, robot, column)

    def absolute(e):  # the absolute representation from an episode's own states
        return ActionSpace().absolute_from_states(e.state, e.action)

    if cfg.human_stage0:
        h0, _ = load_episodes(cfg.human_stage0, sources=["human"], default_source="human")
        r0 = robot
        if cfg.robot_stage0:
            r0, _ = load_episodes(cfg.robot_stage0, sources=["robot"], default_source="robot")
        inputs.stage0, inputs.stage0_origin = (h0, r0), "given"
        inputs.stage0_column = (column, column if cfg.robot_stage0 else absolute)
    elif cfg.derive_stage0 and cfg.key == "action":
        inputs.stage0, inputs.stage0_origin = (human, robot), "derived"
        inputs.stage0_column = (absolute, absolute)
    if cfg.human_raw_relative:
        inputs.raw_relative, _ = load_episodes(
            cfg.human_raw_relative, sources=["human"], default_source="human"
        )
    return inputs


def _task_groups(human: list, robot: list, per_task: bool) -> list[tuple[str, set[str] | None]]:
    """(name, tasks) rows: each task both sources have, then all of them pooled."""
    from dexroam_train.eval.dataset_io import group_by_task

    groups: list[tuple[str, set[str] | None]] = []
    all_tasks: set[str] | None = None
    if per_task:
        common = sorted(set(group_by_task(human)) & set(group_by_task(robot)))
        groups += [(t, {t}) for t in common]
        if common:  # pool the tasks both sources have, as the per-task rows do
            all_tasks = set(common)
        else:
            print(
                "warning: no task name is shared by the human and robot datasets; "
                "'all tasks' compares every episode of each source",
                file=sys.stderr,
            )
    if len(groups) != 1:
        groups.append(("all tasks", all_tasks))
    return groups


def _compare_task(
    inputs: DistributionInputs, task: str, tasks: set[str] | None, seed: int, kw: dict, out: Path
) -> tuple[dict[str, Any], str]:
    """One row (stage0, raw_relative, aligned comparisons) and its PCA figure."""
    from dexroam_train.eval import distribution as dist

    def pick(eps, col):
        return [col(e) for e in eps if tasks is None or e.task in tasks]

    row: dict[str, Any] = {"task": task, "stage0": None}
    if inputs.stage0 is not None:
        h0 = pick(inputs.stage0[0], inputs.stage0_column[0])
        r0 = pick(inputs.stage0[1], inputs.stage0_column[1])
        if h0 and r0:
            row["stage0"] = dist.compare_sources(h0, r0, "retargeted absolute", seed=seed, **kw)
    robot = pick(inputs.robot, inputs.column)
    row["aligned"] = dist.compare_sources(
        pick(inputs.human, inputs.column), robot, "fully aligned", seed=seed + 1, **kw
    )
    row["raw_relative"] = None
    if inputs.raw_relative is not None:  # relative actions before resampling: in the aligned
        h1 = pick(inputs.raw_relative, inputs.column)  # stage's normalized space, same bandwidth
        if h1:
            row["raw_relative"] = dist.compare_sources(
                h1,
                robot,
                "raw relative",
                seed=seed + 2,
                bandwidth=row["aligned"].bandwidth,
                stats=row["aligned"].stats,
                **kw,
            )
    stages = [r for r in (row["stage0"], row["raw_relative"], row["aligned"]) if r is not None]
    figure = dist.plot_pca(
        stages, out / f"pca_{_safe(task)}.png", [f"{task}: {s.name}" for s in stages]
    )
    return row, str(figure)


def _distribution_figures(rows: list[dict], out: Path) -> list[str]:
    """The paper's PCA grid (stages x tasks) and the MMD/SWD bars."""
    from dexroam_train.eval import distribution as dist

    per_task = [r for r in rows if r["task"] != "all tasks"] or rows
    stage_keys = [
        k for k in ("stage0", "raw_relative", "aligned") if any(r[k] is not None for r in per_task)
    ]
    titles = {
        "stage0": "retargeted absolute",
        "raw_relative": "raw relative",
        "aligned": "fully aligned",
    }
    grid = dist.plot_pca_grid(
        [[r[k] for r in per_task] for k in stage_keys],
        out / "pca_tasks.png",
        [titles[k] for k in stage_keys],
        [r["task"] for r in per_task],
    )
    return [str(grid), str(dist.plot_metric_bars(rows, out / "mmd_swd_bars.png"))]


def _distribution_table(rows: list[dict], stage0_origin: str | None) -> str:
    from dexroam_train.eval import distribution as dist

    table = dist.format_table(rows)
    if stage0_origin == "derived":
        table += (
            "\n\nretargeted-abs was DERIVED from the aligned datasets (absolute actions rebuilt "
            "from their resampled states): the reductions show the relative-action change only, "
            "not temporal alignment. Give human_stage0=<dataset converted with "
            "source.reader.stage=retargeted_absolute> for the paper's stage."
        )
    with_reduction = [r for r in rows if r["stage0"] is not None and r["task"] != "all tasks"]
    if with_reduction:
        mmd_red = np.mean(
            [dist.reduction_percent(r["stage0"].mmd, r["aligned"].mmd) for r in with_reduction]
        )
        swd_red = np.mean(
            [dist.reduction_percent(r["stage0"].swd, r["aligned"].swd) for r in with_reduction]
        )
        table += f"\n\nAverage reduction over tasks: MMD {mmd_red:.1f}%, SWD {swd_red:.1f}%"
    raw_rows = [r for r in rows if r["raw_relative"] is not None]
    if raw_rows:
        table += "\n\nRaw relative (no temporal resampling; the aligned stage's bandwidth):\n"
        table += (
            "| task | MMD raw relative | MMD aligned | SWD raw relative | SWD aligned |\n"
            "|---|---|---|---|---|"
        )
        for r in raw_rows:
            table += (
                f"\n| {r['task']} | {r['raw_relative'].mmd:.4f} | {r['aligned'].mmd:.4f} | "
                f"{r['raw_relative'].swd:.4f} | {r['aligned'].swd:.4f} |"
            )
    return table


# --------------------------------------------------------------------------- smoothness
def run_smoothness(cfg: DictConfig) -> dict:
    from tqdm.auto import tqdm

    from dexroam_train.eval import smoothness as sm
    from dexroam_train.eval.dataset_io import group_by_task, load_episodes

    if not cfg.human and not cfg.robot:
        raise UsageError("give human=<root> and/or robot=<root>")
    results: dict[str, dict[str, dict]] = {}
    for source in ("human", "robot"):
        root = cfg.get(source)
        if not root:
            continue
        eps, fps = load_episodes(root, sources=[source], default_source=source)
        if not eps:
            raise UsageError(f"{root}: no {source} episodes")
        fs = float(cfg.fps or fps)
        by_task = group_by_task(eps)
        for task, task_eps in tqdm(
            by_task.items(), total=len(by_task), desc=f"smoothness ({source})", unit="task"
        ):
            results.setdefault(task, {})[source] = sm.dataset_smoothness(
                [e.state for e in task_eps],
                fs,
                list(cfg.components),
                cutoff_hz=cfg.cutoff_hz,
                amplitude_threshold=cfg.amplitude_threshold,
                ldlj_kind=cfg.ldlj_kind,
            )
    table = sm.format_table(results)
    print(table)
    out = _out_dir(cfg)
    summary = {
        t: {s: {k: v for k, v in r.items() if k != "per_episode"} for s, r in by.items()}
        for t, by in results.items()
    }
    _write(out, "smoothness.md", table)
    _write(out, "smoothness.json", json.dumps(to_jsonable(summary), indent=2))
    return {
        "results": summary,
        "written": [str(out / "smoothness.md"), str(out / "smoothness.json")],
    }


# --------------------------------------------------------------------------- replay
def _no_replay_episodes(cfg: DictConfig) -> str:
    """What to pass when the dataset has no episode of the requested sources (the default,
    sources=[human], on a robot dataset): the sources it does have."""
    from dexroam_train.eval.dataset_io import load_episodes

    every, _ = load_episodes(cfg.dataset, sources=None, default_source=cfg.default_source)
    counts: dict[str, int] = {}
    for e in every:
        counts[e.source] = counts.get(e.source, 0) + 1
    wanted = list(cfg.sources)
    msg = f"{cfg.dataset}: no episodes of sources={wanted}"
    if not counts:
        return msg + " (the dataset has no episodes at all)"
    have = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    return (
        f"{msg}; the dataset has {have} episode(s): pass sources=[{','.join(sorted(counts))}] "
        f"(e.g. python -m dexroam_train.evaluate replay dataset={cfg.dataset} "
        f"sources=[{sorted(counts)[0]}])"
    )


def _replay_action_space(cfg: DictConfig):
    """The dataset's recorded action space (meta/dexroam.json; unrecorded: relative, the
    converters' default), unless `action_mode` is given."""
    from dexroam_train.core.action_space import ActionSpace
    from dexroam_train.core.dataset_meta import DexroamDatasetMetadata

    if cfg.get("action_mode") is not None:
        return ActionSpace.parse(cfg.action_mode, where="action_mode=")
    return DexroamDatasetMetadata(cfg.dataset).action_space


def run_replay(cfg: DictConfig) -> dict:
    from tqdm.auto import tqdm

    from dexroam_train.eval import replay as rp
    from dexroam_train.eval.dataset_io import group_by_task, load_episodes

    _require(cfg, "dataset")
    eps, _ = load_episodes(
        cfg.dataset, sources=list(cfg.sources), default_source=cfg.default_source
    )
    if not eps:
        raise UsageError(_no_replay_episodes(cfg))
    ik = OmegaConf.to_container(cfg.ik, resolve=True)
    settings = rp.IKSettings(**ik)
    robot = rp.S1Like(cfg.urdf)
    by_task: dict[str, list] = {}
    selected = []
    for task, task_eps in group_by_task(eps).items():
        selected += task_eps[: cfg.max_episodes] if cfg.max_episodes else task_eps
    space = _replay_action_space(cfg)
    for e in tqdm(selected, desc="replay", unit="episode"):
        if cfg.targets == "states":
            tg = rp.targets_from_states(e.state, e.name, e.task)
        elif cfg.targets in ("actions_closed_loop", "actions_open_loop"):
            tg = rp.targets_from_actions(
                e.state,
                e.action,
                mode=cfg.targets.replace("actions_", ""),
                semantics=space,
                name=e.name,
                task=e.task,
            )
        else:
            raise UsageError(
                f"targets must be states|actions_closed_loop|actions_open_loop, got {cfg.targets!r}"
            )
        by_task.setdefault(e.task, []).append(rp.replay(tg, robot, settings))
    table = rp.format_table(by_task)
    print(table)
    out = _out_dir(cfg)
    summary = {t: rp.summarize(r) for t, r in by_task.items()}
    summary["all"] = rp.summarize([x for r in by_task.values() for x in r])
    summary["episodes"] = [rp.episode_report(x) for r in by_task.values() for x in r]
    _write(out, "replay.md", table)
    _write(out, "replay.json", json.dumps(to_jsonable(summary), indent=2))
    return {"summary": summary, "written": [str(out / "replay.md"), str(out / "replay.json")]}


# --------------------------------------------------------------------------- tcs
def run_tcs(cfg: DictConfig) -> dict:
    from dexroam_train.eval import task_completion as tc

    _require(cfg, "logs")
    logs = cfg.logs
    paths = list(logs) if OmegaConf.is_list(logs) else [p for p in str(logs).split(",") if p]
    specs = tc.load_task_specs(cfg.tasks_file)
    trials = tc.read_logs(paths, specs, ordered=cfg.ordered)
    rows = tc.summarize(trials)
    table = tc.format_table(rows, specs)
    print(table)
    out = _out_dir(cfg)
    written = [
        str(_write(out, "tcs.md", table)),
        str(tc.write_csv(rows, out / "tcs.csv")),
        str(tc.plot_bars(rows, out / "tcs.png", specs)),
    ]
    return {"rows": rows, "trials": len(trials), "written": written}


# --------------------------------------------------------------------------- offline
def run_offline(cfg: DictConfig) -> dict:
    from dexroam_train.eval import offline as off

    _require(cfg, "checkpoint", "dataset")
    out = _out_dir(cfg)
    res = off.evaluate_checkpoint(
        cfg.checkpoint,
        cfg.dataset,
        episodes=cfg.episodes if isinstance(cfg.episodes, str) else list(cfg.episodes),
        sources=list(cfg.sources),
        horizon=cfg.horizon,
        stride=cfg.stride,
        batch_size=cfg.batch_size,
        compose=cfg.compose,
        action_mode=cfg.action_mode,
        seed=cfg.seed,
        device=cfg.device,
        plot_dir=out,
        max_plots=cfg.max_plots,
    )
    table = off.format_table(res["per_step"])
    trained = res["episodes_trained_on"]
    table += (
        f"\n\nepisodes {res['episodes']} ({res['episodes_chosen']}); trained on: "
        + (
            "unknown (no split record)"
            if trained is None
            else (str(trained) if trained else "none")
        )
        + "\n"
    )
    print(table)
    _write(out, "offline.md", table)
    arrays = ("pred", "target", "is_pad", "episode_of_chunk")
    np.savez_compressed(out / "offline_chunks.npz", **{k: res[k] for k in arrays})
    _write(
        out,
        "offline.json",
        json.dumps(to_jsonable({k: v for k, v in res.items() if k not in arrays}), indent=2),
    )
    res["written"] = [str(out / f) for f in ("offline.md", "offline.json", "offline_chunks.npz")]
    res["written"] += res["plots"]
    return res


# --------------------------------------------------------------------------- closed_loop
def run_closed_loop(cfg: DictConfig) -> dict:
    from dexroam_train.eval import closed_loop as cl

    fields = {f: cfg[f] for f in cl.ClosedLoopSettings.__dataclass_fields__ if f in cfg}
    if fields.get("image_size") is not None:
        fields["image_size"] = list(fields["image_size"])
    settings = cl.check_settings(cl.ClosedLoopSettings(**fields))
    actor = cl.make_actor(settings)  # every setting and the policy checked before out_dir exists
    out = _out_dir(cfg)
    summary = cl.evaluate(settings, out_dir=out, actor=actor)
    table = cl.format_markdown(summary)
    print(table)
    written = cl.write_outputs(summary, out)
    return {"summary": summary, "written": [str(w) for w in written]}


RUNNERS: dict[str, Callable[[DictConfig], dict]] = {
    "distribution": run_distribution,
    "smoothness": run_smoothness,
    "replay": run_replay,
    "tcs": run_tcs,
    "offline": run_offline,
    "closed_loop": run_closed_loop,
}


def run(command: str, overrides: list[str] | None = None) -> dict:
    """Programmatic entry: run one command with key=value overrides, return its results."""
    cfg = load_config(command, list(overrides or []))
    return RUNNERS[command](cfg)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    flags, rest = split_argv(argv)  # --help / --cfg job may stand anywhere on the line
    if not rest or rest[0] == "help":
        print(__doc__)
        return 0
    command, overrides = rest[0], rest[1:]
    from dexroam_train.console import quiet_known_warnings

    quiet_known_warnings()
    try:
        if "--help" in flags or "-h" in flags:
            print(__doc__)
            print(OmegaConf.to_yaml(load_config(command, [])))
            return 0
        cfg = load_config(command, overrides)
        if "--cfg" in flags or "-c" in flags:
            print(OmegaConf.to_yaml(cfg))
            return 0
        start = time.perf_counter()
        result = RUNNERS[command](cfg)
    except (UsageError, FileNotFoundError, KeyError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return USAGE_ERROR
    written = result.get("written", [])
    print(
        f"\n{command}: done in {time.perf_counter() - start:.1f} s; wrote {len(written)} file(s):"
    )
    for w in written:
        print(f"  {w}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
