"""Measure how far the simulated human's actions are from the robot's, per embodiment gap, before
and after alignment: the distribution evaluation (MMD, SWD) of the study in miniature, run for the
zero gap (`HumanGap.robot_like()`, with and without the Quest's tracking noise), the default gap
and a large one, against one set of robot demos.

    python bench/sim_gap.py                     # 10 robot + 10 human demos per gap, ~10 min
    python bench/sim_gap.py --episodes 20 --out /tmp/gap
    python bench/sim_gap.py --task pick_place   # the mobile task (box_lift by default)
    python bench/sim_gap.py --smoke             # 1 demo, the zero gap: the path (CI)

Every step is the study's own (`study.runner.StudyRunner`: sim.teleop, synthetic sim-human,
convert source=dexroam_hdf5 / source=human_capture, evaluate distribution), one root folder per
gap sharing the robot demos and their dataset. Prints one row per gap and writes gap_table.md,
gap_table.json and gap_swd_mmd.png in --out. A dialable gap reads as the stage-0 (retargeted,
absolute) distance growing with the gap, and alignment removing part of it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

# the large gap: every proportion near the end of its range (HUMAN_GAP_RANGES), twice the
# teleoperator's pace, a long walk-in and a head looking less far down than the robot's camera
LARGE_GAP = dict(
    height=1.95,
    arm_scale=1.2,
    shoulder_width=0.48,
    hand_scale=1.2,
    speed=2.5,
    walk_in=0.9,
    head_pitch=0.6,
)

SMOKE_GAPS = ("robot_like",)


def gaps() -> dict[str, tuple[dict, bool]]:
    """name -> (HumanGap fields, Quest tracking noise on the recorded joints)."""
    from dexroam_train.sim.human import HumanGap

    robot_like = dataclasses.asdict(HumanGap.robot_like())
    return {
        # the zero gap without the recorder's noise: what alignment cannot remove at all
        "robot_like_noiseless": (robot_like, False),
        "robot_like": (robot_like, True),
        "default": (dataclasses.asdict(HumanGap()), True),
        "large": (dict(LARGE_GAP), True),
    }


def settings(gap: dict, noise: bool, episodes: int, image_size: list[int], task: str = "box_lift"):
    from dexroam_train.study.config import StudyConfig

    return StudyConfig(
        size="default",
        task=task,
        recipes=["robot_only"],  # nothing is trained; the runner's first three phases only
        ablations=[],
        robot_budgets=[episodes],
        num_val_episodes=1,
        human_episodes=episodes,
        image_size=list(image_size),  # the views are written, not used by the distribution
        scene_spread=1.0,  # the task's own ranges
        action_mode="relative",  # the paper's aligned stage, without relative-action twins
        gap=gap,
        tracking_noise=noise,
        workers=1,
    ).resolved()


def link_robot(first: Path, root: Path) -> None:
    """Share the first gap's robot demos and dataset (the runner then skips those steps)."""
    for part in (("demos", "robot"), ("datasets", "robot")):
        target = root.joinpath(*part)
        target.parent.mkdir(parents=True, exist_ok=True)
        if not target.exists():
            target.symlink_to(first.joinpath(*part), target_is_directory=True)


def measure(
    name: str,
    gap: dict,
    noise: bool,
    root: Path,
    first: Path | None,
    episodes: int,
    size,
    task: str = "box_lift",
) -> dict:
    from dexroam_train.study.runner import StudyRunner

    if first is not None:
        link_robot(first, root)
    runner = StudyRunner(settings(gap, noise, episodes, size, task), root, say=lambda line: None)
    start = time.perf_counter()
    runner.generate()
    runner.convert()
    runner.distribution()
    row = json.loads((root / "distribution" / "distribution.json").read_text())["rows"][0]
    kept = json.loads((root / "demos" / "human" / "human_summary.json").read_text())
    return {
        "gap": name,
        "settings": gap,
        "tracking_noise": noise,
        "human_kept": kept["written"],
        "human_attempted": kept["attempts"],
        "mmd_stage0": row["stage0"]["mmd"],
        "mmd_aligned": row["aligned"]["mmd"],
        "swd_stage0": row["stage0"]["swd"],
        "swd_aligned": row["aligned"]["swd"],
        "seconds": time.perf_counter() - start,
    }


def reduction(before: float, after: float) -> str:
    return f"{100 * (before - after) / before:.1f}%" if before else "-"


def table(rows: list[dict], episodes: int, task: str = "box_lift") -> list[str]:
    lines = [
        f"Human vs robot actions per embodiment gap ({episodes} robot demos, {episodes} human "
        f"demos attempted per gap, {task}; stage 0 = retargeted, absolute, not resampled)",
        "",
        "| gap | human kept | MMD stage 0 | MMD aligned | MMD reduction | SWD stage 0 "
        "| SWD aligned | SWD reduction |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['gap']} | {r['human_kept']}/{r['human_attempted']} | {r['mmd_stage0']:.4f} "
            f"| {r['mmd_aligned']:.4f} | {reduction(r['mmd_stage0'], r['mmd_aligned'])} "
            f"| {r['swd_stage0']:.3f} | {r['swd_aligned']:.3f} "
            f"| {reduction(r['swd_stage0'], r['swd_aligned'])} |"
        )
    lines += ["", "Gap settings (sim.human.HumanGap):"]
    for r in rows:
        shown = ", ".join(f"{k}={v:.3g}" for k, v in r["settings"].items())
        noise = "" if r["tracking_noise"] else "; no tracking noise"
        lines.append(f"- {r['gap']}: {shown}{noise}")
    return lines


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    for ax, metric in zip(axes, ("swd", "mmd"), strict=True):
        ax.bar(x - 0.2, [r[f"{metric}_stage0"] for r in rows], 0.4, label="stage 0")
        ax.bar(x + 0.2, [r[f"{metric}_aligned"] for r in rows], 0.4, label="aligned")
        ax.set_xticks(x, [r["gap"] for r in rows])
        ax.set_title(f"{metric.upper()} human vs robot actions")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=10, help="robot and human demos per gap")
    p.add_argument("--image-size", type=int, nargs=2, default=(24, 32), metavar=("H", "W"))
    p.add_argument("--out", type=Path, default=None, help="keep the folders and the table here")
    p.add_argument("--task", choices=("box_lift", "pick_place"), default="box_lift")
    p.add_argument("--smoke", action="store_true", help="1 demo, the zero gap only")
    a = p.parse_args()
    episodes = 1 if a.smoke else a.episodes
    with tempfile.TemporaryDirectory(prefix="sim_gap_") as tmp:
        out = (a.out or Path(tmp)).resolve()
        rows, first = [], None
        chosen = {k: v for k, v in gaps().items() if not a.smoke or k in SMOKE_GAPS}
        for name, (gap, noise) in chosen.items():
            rows.append(
                measure(name, gap, noise, out / name, first, episodes, a.image_size, a.task)
            )
            first = first or out / name
            r = rows[-1]
            print(
                f"{name:10s} kept {r['human_kept']}/{r['human_attempted']}  "
                f"SWD {r['swd_stage0']:.3f} -> {r['swd_aligned']:.3f}  "
                f"MMD {r['mmd_stage0']:.4f} -> {r['mmd_aligned']:.4f}  ({r['seconds']:.0f} s)"
            )
        lines = table(rows, episodes, a.task)
        print("\n".join(lines))
        if a.out is not None:
            (out / "gap_table.md").write_text("\n".join(lines) + "\n")
            (out / "gap_table.json").write_text(json.dumps(rows, indent=2))
            plot(rows, out / "gap_swd_mmd.png")
            print(f"wrote {out / 'gap_table.md'}, gap_table.json, gap_swd_mmd.png")


if __name__ == "__main__":
    main()
