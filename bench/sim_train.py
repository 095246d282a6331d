"""Robot-only learning closed loop, end to end as a user runs it: scripted demonstrations of the
simulated robot -> the real converter -> a tiny policy trained with `recipe=robot_only` -> the
closed-loop evaluation of that policy and of the zero-action and replay-of-one-demo baselines on
the same seeds (disjoint from the demonstrations'). Every phase is the project's own command line
(printed), run as a subprocess; the figures are read from what the commands write.

    python bench/sim_train.py                      # the settings of docs/simulation.md
    python bench/sim_train.py --demos 50 --steps 1500 --out outputs/bench/sim_train
    python bench/sim_train.py --smoke              # a minute or two: CI runs it so it cannot rot

Printed: demonstrations written (and the teleoperator's success), training steps, minutes per
phase, tiny-policy training steps/s on the simulated dataset (the trainer's own window rates,
data loading included), and each actor's success rate with its 95% Wilson interval. One torch
thread per process (OMP_NUM_THREADS=1; the machine's cores are shared); MUJOCO_GL=egl.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

TASK = "box_lift"
LANGUAGE = "lift the box with both hands"  # sim.tasks.BoxLift.language: the converted task
CONTROL_HZ = 10  # the simulator's control rate: the dataset's fps
ENV = {"MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}


@dataclass(frozen=True)
class Settings:
    """One run of the whole path (the defaults: docs/simulation.md's table)."""

    demos: int = 100
    demo_seed: int = 1000  # demonstrations: consecutive seeds from here
    eval_seed: int = 0  # evaluation: seeds eval_seed .. eval_seed + eval_episodes - 1
    eval_episodes: int = 20
    image_size: tuple[int, int] = (96, 128)  # the env's head views = the converted frames
    action_mode: str = "absolute"  # the converter's action_mode (absolute: no drift to integrate)
    policy: str = "groot_tiny"
    tune_vision: bool = True  # train the tiny VLM (vision + LLM); frozen, it is random init
    steps: int = 6000
    batch_size: int = 8
    chunk_size: int = 16
    n_action_steps: int = 8
    lr: float = 2e-3
    num_val_episodes: int = 2
    eval_max_steps: int | None = None  # None: the task's duration (200 steps)
    videos: int = 2
    item_cache_mb: int = 2048  # data.item_cache_mb: each frame is drawn many times here
    train_overrides: tuple[str, ...] = ()

    def check(self) -> None:
        if self.demos <= self.num_val_episodes:
            raise SystemExit(f"--demos {self.demos}: more than {self.num_val_episodes} needed")
        if self.demo_seed < self.eval_seed + self.eval_episodes and self.eval_seed < (
            self.demo_seed + 2 * self.demos
        ):
            raise SystemExit("the demonstration seeds overlap the evaluation seeds")


# --smoke: the whole path at a size that runs in a minute or two (its figures mean nothing)
SMOKE = {
    "demos": 2,
    "num_val_episodes": 1,
    "eval_episodes": 1,
    "eval_max_steps": 5,
    "image_size": (48, 64),
    "steps": 2,
    "batch_size": 2,
    "chunk_size": 4,
    "n_action_steps": 2,
    "videos": 0,
}


@dataclass
class Phase:
    name: str
    command: list[str]
    seconds: float = 0.0
    log: Path | None = None


@dataclass
class Run:
    settings: Settings
    out: Path
    phases: list[Phase] = field(default_factory=list)

    @property
    def hdf5(self) -> Path:
        return self.out / "demos_hdf5"

    @property
    def dataset(self) -> Path:
        return self.out / "dataset"

    @property
    def train_dir(self) -> Path:
        return self.out / "train"

    @property
    def checkpoint(self) -> Path:
        return self.train_dir / "checkpoints" / "last" / "pretrained_model"

    def eval_dir(self, actor: str) -> Path:
        return self.out / "eval" / actor


# ---------------------------------------------------------------------- the commands
def python_module(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def teleop_command(run: Run) -> list[str]:
    s = run.settings
    h, w = s.image_size
    return python_module(
        "dexroam_train.sim.teleop",
        str(run.hdf5),
        f"--task={TASK}",
        f"--episodes={s.demos}",
        f"--seed={s.demo_seed}",
        "--image-size",
        str(h),
        str(w),
        "--no-progress",
    )


def convert_command(run: Run) -> list[str]:
    h, w = run.settings.image_size
    return python_module(
        "dexroam_train.convert",
        "source=dexroam_hdf5",
        f"input={run.hdf5}",
        f"output={run.dataset}",
        f"task={LANGUAGE}",
        f"fps={CONTROL_HZ}",
        f"resize=[{h},{w}]",
        f"action_mode={run.settings.action_mode}",
        "progress=false",
    )


def train_command(run: Run) -> list[str]:
    s = run.settings
    return python_module(
        "dexroam_train",
        f"policy={s.policy}",
        "recipe=robot_only",
        f"data.robot.roots=[{run.dataset}]",
        f"data.robot.num_val_episodes={s.num_val_episodes}",
        f"data.item_cache_mb={s.item_cache_mb}",
        f"policy.chunk_size={s.chunk_size}",
        f"policy.n_action_steps={s.n_action_steps}",
        *tune_vision_overrides(s),
        f"train.steps={s.steps}",
        f"train.batch_size={s.batch_size}",
        f"optimizer.lr={s.lr}",
        f"train.save_every={s.steps}",
        f"validation.every={s.steps}",
        "train.progress=false",
        "wandb.mode=disabled",
        f"output_dir={run.train_dir}",
        *s.train_overrides,
    )


def tune_vision_overrides(s: Settings) -> list[str]:
    """Train the VLM too: the tiny presets' vision and LLM start from random weights, and frozen
    they do not localize the box well enough (docs/simulation.md)."""
    if not s.tune_vision:
        return []
    if s.policy.startswith("groot"):
        return ["policy.tune_visual=true", "policy.tune_llm=true"]
    return []  # pi0.5 trains its whole network


def eval_command(run: Run, actor: str) -> list[str]:
    s = run.settings
    if actor == "policy":
        who = [f"checkpoint={run.checkpoint}"]
    elif actor == "replay":
        who = ["baseline=replay", f"dataset={run.dataset}", "replay_episode=0"]
    else:
        who = ["baseline=zero", f"action_mode={s.action_mode}"]
    h, w = s.image_size
    return python_module(
        "dexroam_train.evaluate",
        "closed_loop",
        *who,
        f"task={TASK}",
        f"episodes={s.eval_episodes}",
        f"seed={s.eval_seed}",
        f"image_size=[{h},{w}]",
        *([f"max_steps={s.eval_max_steps}"] if s.eval_max_steps else []),
        f"videos={s.videos}",
        "device=cpu",
        "progress=false",
        f"out_dir={run.eval_dir(actor)}",
    )


# ---------------------------------------------------------------------- running
def shown(command: list[str]) -> str:
    """The command as a user types it (the interpreter as `python`)."""
    return shlex.join(["python", *command[1:]])


def run_phase(run: Run, name: str, command: list[str]) -> Phase:
    """Run one command, its output to out/logs/<name>.log; a failure ends the benchmark with the
    log's tail."""
    log = run.out / "logs" / f"{name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    print(f"[{name}] {shown(command)}", flush=True)
    start = time.perf_counter()
    with log.open("w") as f:
        status = subprocess.call(command, stdout=f, stderr=subprocess.STDOUT, env=child_env())
    phase = Phase(name, command, time.perf_counter() - start, log)
    run.phases.append(phase)
    if status != 0:
        tail = "\n".join(log.read_text().splitlines()[-30:])
        raise SystemExit(f"{name} failed (exit {status}); {log}:\n{tail}")
    print(f"[{name}] {phase.seconds / 60:.2f} min", flush=True)
    return phase


def child_env() -> dict[str, str]:
    return {**os.environ, **ENV}


def run_all(run: Run) -> None:
    run_phase(run, "generate", teleop_command(run))
    run_phase(run, "convert", convert_command(run))
    run_phase(run, "train", train_command(run))
    for actor in ("policy", "zero", "replay"):
        run_phase(run, f"eval_{actor}", eval_command(run, actor))


# ---------------------------------------------------------------------- reading the results
def teleop_summary(run: Run) -> dict:
    return json.loads((run.hdf5 / "teleop_summary.json").read_text())


def training_rates(run: Run) -> tuple[int, float, float]:
    """(steps trained, median steps/s of the trainer's log windows after the first, steps/s over
    the whole loop)."""
    rows = [json.loads(line) for line in (run.train_dir / "metrics.jsonl").read_text().splitlines()]
    windows = [r for r in rows if "steps_per_s" in r and not r.get("final")]
    steps = max(r["step"] for r in rows)
    rates = [r["steps_per_s"] for r in windows[1:]] or [r["steps_per_s"] for r in windows]
    gaps = [r["step"] - p["step"] for p, r in zip(windows, windows[1:])]
    loop_s = sum(g / r["steps_per_s"] for g, r in zip(gaps, windows[1:]))
    return steps, statistics.median(rates), (sum(gaps) / loop_s if loop_s else float("nan"))


def closed_loop_result(run: Run, actor: str) -> dict:
    return json.loads((run.eval_dir(actor) / "closed_loop.json").read_text())


def success_line(name: str, result: dict) -> str:
    lo, hi = result["success_ci95"]
    milestones = ", ".join(f"{k} {v:.0%}" for k, v in result["milestone_rates"].items())
    return (
        f"  {name:28s} {result['successes']:3d}/{result['episodes']:<3d} = "
        f"{result['success_rate']:5.0%}  95% Wilson [{lo:.0%}, {hi:.0%}]  "
        f"(progress {result['mean_progress']:.2f}; {milestones})"
    )


def report(run: Run) -> None:
    s = run.settings
    teleop = teleop_summary(run)
    steps, median_rate, loop_rate = training_rates(run)
    print(f"\nrobot-only learning closed loop ({TASK}, {s.policy}, out {run.out})")
    print(
        f"  demonstrations: {teleop['written']} (seeds from {s.demo_seed}; teleoperator "
        f"{teleop['success_rate']:.0%} successful over {teleop['attempts']} attempts), "
        f"{teleop['frames']} frames at {CONTROL_HZ} Hz, head views {s.image_size[0]}x"
        f"{s.image_size[1]}; {s.num_val_episodes} held out for validation"
    )
    print(
        f"  training: {steps} steps, batch {s.batch_size}, chunk {s.chunk_size}, "
        f"{s.n_action_steps} executed per chunk, lr {s.lr:g}"
        + (f", {' '.join(s.train_overrides)}" if s.train_overrides else "")
    )
    print(
        f"  training speed on the simulated dataset: {median_rate:.2f} steps/s (median window), "
        f"{loop_rate:.2f} steps/s over the loop = {loop_rate * s.batch_size:.1f} samples/s "
        "(data loading included)"
    )
    print("  minutes per phase: " + ", ".join(f"{p.name} {p.seconds / 60:.1f}" for p in run.phases))
    total = sum(p.seconds for p in run.phases) / 60
    print(f"  total {total:.1f} min")
    print(f"closed loop, seeds {s.eval_seed}-{s.eval_seed + s.eval_episodes - 1}:")
    names = {"policy": f"{s.policy} (robot_only)", "zero": "zero-action baseline"}
    names["replay"] = "replay of demo 0 baseline"
    for actor in ("policy", "zero", "replay"):
        print(success_line(names[actor], closed_loop_result(run, actor)))


# ---------------------------------------------------------------------- CLI
def parse_args(argv: list[str] | None = None) -> tuple[Settings, Path | None]:
    d = Settings()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demos", type=int, default=d.demos, help="demonstrations to record")
    p.add_argument("--demo-seed", type=int, default=d.demo_seed)
    p.add_argument("--eval-seed", type=int, default=d.eval_seed)
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    p.add_argument("--image-size", type=int, nargs=2, default=d.image_size, metavar=("H", "W"))
    p.add_argument("--policy", default=d.policy, choices=("groot_tiny", "pi05_tiny"))
    p.add_argument("--steps", type=int, default=d.steps, help="training steps")
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--chunk-size", type=int, default=d.chunk_size)
    p.add_argument("--n-action-steps", type=int, default=d.n_action_steps)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--videos", type=int, default=d.videos, help="rollout MP4s per evaluation")
    p.add_argument(
        "--train-override",
        action="append",
        default=[],
        help="an extra `python -m dexroam_train` override (repeatable)",
    )
    p.add_argument("--out", type=Path, default=None, help="keep everything here (default: temp)")
    p.add_argument("--smoke", action="store_true", help=f"a minute or two: {SMOKE}")
    args = p.parse_args(argv)
    settings = Settings(
        demos=args.demos,
        demo_seed=args.demo_seed,
        eval_seed=args.eval_seed,
        eval_episodes=args.eval_episodes,
        image_size=tuple(args.image_size),
        policy=args.policy,
        steps=args.steps,
        batch_size=args.batch_size,
        chunk_size=args.chunk_size,
        n_action_steps=args.n_action_steps,
        lr=args.lr,
        videos=args.videos,
        train_overrides=tuple(args.train_override),
    )
    if args.smoke:
        settings = replace(settings, **SMOKE)
    settings.check()
    return settings, args.out


def main(argv: list[str] | None = None) -> None:
    settings, out = parse_args(argv)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        run = Run(settings, out.resolve())
        run_all(run)
        report(run)
        return
    with tempfile.TemporaryDirectory(prefix="sim_train_") as tmp:
        run = Run(settings, Path(tmp))
        run_all(run)
        report(run)


if __name__ == "__main__":
    main()
