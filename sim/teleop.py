"""A scripted teleoperator that records robot demonstrations as users record them.

The operator drives `DexRoamSimEnv` through its normal 56-D action interface (targets encoded
against the state the env reports, in the env's action mode), following task waypoints computed
from the scene as an operator sees it when each phase starts (object poses, handle positions).
It behaves like a person: durations vary, the hands tremble (smooth noise), the first approach
to a grasp misses by a few millimetres and is then corrected, and it pauses now and then. Every
episode is recorded frame by frame in the DexRoam robot HDF5 format (`recorder`); only
successful episodes are written (a failed attempt is reported, not kept).

    python -m dexroam_train.sim.teleop OUT_DIR --task box_lift --episodes 20 --seed 0

then convert with the project's converter, as real recordings are:

    python -m dexroam_train.convert source=dexroam_hdf5 input=OUT_DIR output=DATASET \\
        task="lift the box with both hands" fps=10
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from dexroam_train.sim.config import SimSettingError
from dexroam_train.sim.env import DexRoamSimEnv
from dexroam_train.sim.operator import OperatorStyle, ScriptedTeleoperator
from dexroam_train.sim.recorder import EpisodeRecorder
from dexroam_train.sim.task_scripts import SCRIPTS
from dexroam_train.sim.tasks import TASKS


@dataclass
class EpisodeResult:
    seed: int
    success: bool
    steps: int
    milestones: dict[str, bool]
    progress: float
    seconds: float
    path: str | None = None
    phases: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------- episodes
def run_episode(
    env: DexRoamSimEnv, seed: int, style: OperatorStyle | None = None
) -> tuple[EpisodeResult, EpisodeRecorder]:
    """One scripted episode from `env.reset(seed=seed)`; the operator's noise is seeded by
    `seed` too (a different stream from the scene's)."""
    started = time.perf_counter()
    observation, info = env.reset(seed=seed)
    rng = np.random.default_rng([seed, 0x7E1E0])
    op = ScriptedTeleoperator(env, rng, style or OperatorStyle())
    op.start(observation)
    SCRIPTS[env.task.name](op)
    info = op.info or info
    result = EpisodeResult(
        seed=seed,
        success=bool(info["is_success"]),
        steps=env.steps,
        milestones=dict(info["milestones"]),
        progress=float(info["progress"]),
        seconds=time.perf_counter() - started,
        phases=op.phases,
    )
    return result, op.recorder


def episode_attrs(env: DexRoamSimEnv, result: EpisodeResult) -> dict[str, object]:
    return {
        "task": env.language,
        "demonstrator_id": "sim_scripted_teleop",
        "sim_task": env.task.name,
        "sim_seed": result.seed,
        "control_hz": env.control_hz,
        "physics_dt": env.config.physics_dt,
        "action_mode": env.config.action_mode,
        "success": int(result.success),
        "milestones": result.milestones,
    }


def record_episodes(
    out_dir: str | Path,
    task: str = "box_lift",
    episodes: int = 20,
    seed: int = 0,
    max_attempts: int | None = None,
    image_size: tuple[int, int] = (96, 128),
    action_mode: str = "relative",
    progress: bool = True,
    scene_spread: float = 1.0,
) -> dict:
    """Attempt consecutive seeds from `seed` until `episodes` successful episodes are written to
    `out_dir` (at most `max_attempts`, default 2 * episodes); failed attempts are not kept.
    Returns the summary (also written to `out_dir/teleop_summary.json`)."""
    if not isinstance(episodes, int) or episodes < 1:
        raise SimSettingError("episodes", episodes, "an integer > 0")
    max_attempts = 2 * episodes if max_attempts is None else max_attempts
    if not isinstance(max_attempts, int) or max_attempts < episodes:
        raise SimSettingError("max_attempts", max_attempts, f"an integer >= episodes ({episodes})")
    out_dir = Path(out_dir)
    env = DexRoamSimEnv(
        task=task, action_mode=action_mode, image_size=image_size, scene_spread=scene_spread
    )
    from tqdm import tqdm

    started = time.perf_counter()
    results: list[EpisodeResult] = []
    written = 0
    bar = tqdm(total=episodes, desc=f"teleop {task}", unit="episode", disable=not progress)
    try:
        for s in range(seed, seed + max_attempts):
            if written >= episodes:
                break
            result, recorder = run_episode(env, s)
            if result.success:
                path = out_dir / f"{task}_seed{s:05d}.hdf5"
                result.path = str(recorder.write(path, episode_attrs(env, result)))
                written += 1
                bar.update(1)
            results.append(result)
            bar.set_postfix(success=f"{sum(r.success for r in results)}/{len(results)}")
    finally:
        bar.close()
        env.close()
    summary = {
        "task": task,
        "language": TASKS[task].language,
        "out_dir": str(out_dir),
        "written": written,
        "attempts": len(results),
        "success_rate": sum(r.success for r in results) / max(len(results), 1),
        "failed_seeds": [r.seed for r in results if not r.success],
        "frames": sum(r.steps + 1 for r in results if r.success),
        "control_hz": env.control_hz,
        "image_size": list(image_size),
        "scene_spread": env.config.scene_spread,
        "seconds": round(time.perf_counter() - started, 1),
        "episodes": [asdict(r) for r in results],
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "teleop_summary.json").write_text(json.dumps(summary, indent=1))
    return summary


# ---------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m dexroam_train.sim.teleop",
        description="Record scripted teleoperation demos of the simulated DexRoam robot as "
        "DexRoam robot HDF5 files (successful episodes only), ready for "
        "`python -m dexroam_train.convert source=dexroam_hdf5`.",
    )
    p.add_argument("out_dir", type=Path, help="folder for the HDF5 episodes (created)")
    p.add_argument("--task", default="box_lift", choices=sorted(TASKS))
    p.add_argument("--episodes", type=int, default=20, help="successful episodes to write")
    p.add_argument("--seed", type=int, default=0, help="first seed; attempts use consecutive seeds")
    p.add_argument(
        "--max-attempts",
        type=int,
        default=None,
        help="seeds to try at most (default: 2 x episodes)",
    )
    p.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=(96, 128),
        metavar=("H", "W"),
        help="head view size (default 96 128)",
    )
    p.add_argument(
        "--action-mode",
        default="relative",
        choices=("relative", "absolute"),
        help="how the operator's targets are sent to the env (the recording is the same "
        "state trajectory format either way)",
    )
    p.add_argument(
        "--scene-spread",
        type=float,
        default=1.0,
        help="fraction of the task's initial-condition ranges drawn, 0..1 (default 1: the task)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        summary = record_episodes(
            args.out_dir,
            task=args.task,
            episodes=args.episodes,
            seed=args.seed,
            max_attempts=args.max_attempts,
            image_size=tuple(args.image_size),
            action_mode=args.action_mode,
            progress=not args.no_progress,
            scene_spread=args.scene_spread,
        )
    except SimSettingError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rate = summary["success_rate"]
    print(
        f"wrote {summary['written']} episodes, {summary['frames']} frames ({args.task}, "
        f"{summary['attempts']} attempts, {rate:.0%} successful; failed seeds: "
        f"{summary['failed_seeds'] or 'none'}; failures are not kept) -> {summary['out_dir']} "
        f"in {summary['seconds']} s"
    )
    print(
        "convert: python -m dexroam_train.convert source=dexroam_hdf5 "
        f'input={summary["out_dir"]} output=<dataset> task="{summary["language"]}" '
        f"fps={summary['control_hz']:g}"
    )
    return 0 if summary["written"] == args.episodes else 1


if __name__ == "__main__":
    raise SystemExit(main())
