"""The bundled demo (`python -m dexroam_train` with no arguments), fully offline:

1. simulate robot teleop logs and DexRoam recorder captures (HDF5) of one task
   (data_adapters.synthetic: teleop_log, recorder);
2. convert both with the project's converters (robot teleop stream sync; human embodiment,
   temporal alignment to the robot episode length, action semantics) into LeRobot v3.0 datasets;
3. train a tiny GR00T-style policy with Human Pretrain + Cotrain FT (the paper's best recipe),
   validating on held-out robot episodes;
4. export the final checkpoint as a deployment bundle;
5. print what was written where.

`python -m dexroam_train.demo --out DIR --robot-episodes 6 --steps 40 ...` runs a
smaller or larger variant (the tests use a reduced one).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

TASK = "pick_place"
VIEW_W, VIEW_H = 64, 48  # per-view image size of the demo datasets (the point is not the image)


@dataclass
class DemoSettings:
    out: Path
    robot_episodes: int = 8
    human_episodes: int = 6
    robot_duration_s: float = 2.5
    steps: int = 60  # stage-2 budget; stage 1 uses the same
    batch_size: int = 4
    policy: str = "groot_tiny"
    chunk_size: int = 8  # the policy's action chunk
    seed: int = 0
    wandb: str = "offline"
    export: bool = True
    overrides: tuple[str, ...] = ()  # extra Hydra overrides of the training config


def _compose(config_name: str, overrides: list[str]):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="dexroam_train.conf", version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides)


def _convert(source: str, raw: Path, out: Path, extra: list[str]) -> Any:
    from dexroam_train.convert import run as convert_run

    cfg = _compose(
        "convert",
        [f"source={source}", f"input={raw}", f"output={out}", "fps=30", "progress=false", *extra],
    )
    return convert_run(cfg)


def make_demo_data(s: DemoSettings) -> tuple[Path, Path]:
    """Simulated robot + human demonstrations, converted to two LeRobot datasets."""
    from dexroam_train.data_adapters.synthetic.recorder import generate_human_captures
    from dexroam_train.data_adapters.synthetic.teleop_log import generate_teleop_dataset, tiny_sim

    raw_robot, raw_human = s.out / "raw" / "robot_teleop", s.out / "raw" / "human_capture"
    robot_root, human_root = s.out / "datasets" / "robot", s.out / "datasets" / "human"
    generate_teleop_dataset(
        raw_robot,
        tasks=(TASK,),
        episodes_per_task=s.robot_episodes,
        seed=s.seed,
        sim=tiny_sim(duration_s=s.robot_duration_s, sbs_width=2 * VIEW_W, sbs_height=VIEW_H),
    )
    _convert(
        "robot_teleop",
        raw_robot,
        robot_root,
        [
            f"source.reader.sbs_width={2 * VIEW_W}",
            f"source.reader.sbs_height={VIEW_H}",
            f"source.reader.view_width={VIEW_W}",
            f"source.reader.view_height={VIEW_H}",
        ],
    )
    # Human captures in the DexRoam recorder's HDF5 schema (a small side-by-side JPEG frame); the
    # reader crops/resizes each view to VIEW_WxVIEW_H, takes task and demonstrator from the
    # generator's mapping file (the recorder stores neither) and resamples each episode to the
    # mean robot episode length of its task (temporal alignment). The human performs the task
    # about 1.75x faster than the teleoperated robot (paper).
    generate_human_captures(
        raw_human,
        num_episodes=s.human_episodes,
        task=TASK,
        seed=s.seed + 1,
        image_size=(8 * VIEW_W, 2 * VIEW_H + 12),
        fps=30.0,
        duration_s=s.robot_duration_s / 1.75,
    )
    _convert(
        "human_capture",
        raw_human,
        human_root,
        [
            f"source.reader.image_size=[{VIEW_W},{VIEW_H}]",
            f"source.reader.temporal.robot_dataset={robot_root}",
            f"source.reader.task_map={raw_human / 'tasks.yaml'}",
        ],
    )
    return robot_root, human_root


def train_demo(s: DemoSettings, robot_root: Path, human_root: Path) -> dict[str, Any]:
    from dexroam_train.training.recipes import run

    val_eps = 2 if s.robot_episodes > 3 else 1
    cfg = _compose(
        "train",
        [
            f"policy={s.policy}",
            "recipe=pretrain_cotrain_ft",
            f"data.robot.roots=[{robot_root}]",
            f"data.human.roots=[{human_root}]",
            f"data.robot.num_val_episodes={val_eps}",
            f"policy.chunk_size={s.chunk_size}",
            f"train.steps={s.steps}",
            f"pretrain.steps={s.steps}",
            f"train.batch_size={s.batch_size}",
            "optimizer.lr=1e-3",
            "scheduler.warmup_ratio=0.1",
            f"train.save_every={max(s.steps // 2, 1)}",
            f"train.log_every={max(s.steps // 10, 1)}",
            f"validation.every={max(s.steps // 2, 1)}",
            "validation.max_batches=4",
            "validation.batch_size=8",
            f"seed={s.seed}",
            f"output_dir={s.out / 'train'}",
            f"pretrain.cache_dir={s.out / 'stage1_cache'}",
            f"wandb.mode={s.wandb}",
            "wandb.name=dexroam-demo",
            *s.overrides,
        ],
    )
    return run(cfg)


def export_demo(checkpoint: Path, out: Path) -> Path | None:
    try:
        from dexroam_train.deploy.export import export_bundle
    except ImportError:  # export not installed in this checkout
        return None
    return export_bundle(checkpoint, out, overwrite=True).bundle


def run_demo(s: DemoSettings) -> dict[str, Any]:
    os.environ.setdefault(
        "WANDB_SILENT", "true"
    )  # offline wandb files are written; keep the console short
    t0 = time.perf_counter()
    s.out.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    robot_root, human_root = make_demo_data(s)
    times["data"] = time.perf_counter() - t0
    result = train_demo(s, robot_root, human_root)
    times["train"] = time.perf_counter() - t0 - times["data"]
    bundle = export_demo(Path(result["checkpoint"]), s.out / "bundle") if s.export else None
    times["total"] = time.perf_counter() - t0
    summary = {
        "out": str(s.out),
        "robot_dataset": str(robot_root),
        "human_dataset": str(human_root),
        "train_dir": str(s.out / "train"),
        "stage1": result.get("stage1", {}).get("cache"),
        "checkpoint": result["checkpoint"],
        "bundle": str(bundle) if bundle else None,
        "val": result.get("val", {}),
        "episodes": result.get("episodes"),
        "seconds": times,
    }
    (s.out / "demo_summary.json").write_text(json.dumps(summary, indent=2))
    print_summary(summary)
    return summary


def print_summary(summary: dict[str, Any]) -> None:
    t = summary["seconds"]
    eps = summary["episodes"] or {}
    print("\n=== dexroam-train demo: Human Pretrain + Cotrain FT on synthetic data ===")
    print(
        f"  robot dataset   {summary['robot_dataset']}  ({eps.get('robot', '?')} train + {eps.get('val', '?')} val episodes)"
    )
    print(f"  human dataset   {summary['human_dataset']}  ({eps.get('human', '?')} episodes)")
    print(f"  stage 1 (human) {summary['stage1']}")
    print(f"  stage 2 run     {summary['train_dir']}  (metrics.jsonl, results.json, checkpoints/)")
    print(f"  checkpoint      {summary['checkpoint']}")
    print(f"  bundle          {summary['bundle'] or 'not exported'}")
    val = summary["val"]
    if val:
        print("  validation (held-out robot episodes, open-loop chunk error):")
        for k, v in val.items():
            print(f"      {k:22s} {v:10.4g}")
    print(
        f"  time            data {t['data']:.0f}s, training {t['train']:.0f}s, total {t['total']:.0f}s"
    )
    print(f"  summary         {Path(summary['out']) / 'demo_summary.json'}")
    print(
        "Next: python -m dexroam_train --help  (train on your own datasets, sweeps, paper configs)"
    )


def main(argv: list[str] | None = None) -> None:
    from dexroam_train.console import quiet_known_warnings

    quiet_known_warnings()
    ap = argparse.ArgumentParser(
        prog="python -m dexroam_train.demo", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument(
        "--out", default=None, help="output directory (default outputs/demo/<timestamp>)"
    )
    ap.add_argument("--robot-episodes", type=int, default=DemoSettings.robot_episodes)
    ap.add_argument("--human-episodes", type=int, default=DemoSettings.human_episodes)
    ap.add_argument("--robot-duration", type=float, default=DemoSettings.robot_duration_s)
    ap.add_argument("--steps", type=int, default=DemoSettings.steps)
    ap.add_argument("--batch-size", type=int, default=DemoSettings.batch_size)
    ap.add_argument("--policy", default=DemoSettings.policy, help="groot_tiny | pi05_tiny")
    ap.add_argument("--wandb", default=DemoSettings.wandb, help="offline | disabled | online")
    ap.add_argument("--no-export", action="store_true")
    ap.add_argument("overrides", nargs="*", help="extra Hydra overrides of the training config")
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else Path("outputs") / "demo" / time.strftime("%Y-%m-%d_%H-%M-%S")
    run_demo(
        DemoSettings(
            out=out.resolve(),
            robot_episodes=a.robot_episodes,
            human_episodes=a.human_episodes,
            robot_duration_s=a.robot_duration,
            steps=a.steps,
            batch_size=a.batch_size,
            policy=a.policy,
            wandb=a.wandb,
            export=not a.no_export,
            overrides=tuple(a.overrides),
        )
    )


if __name__ == "__main__":
    main()
