"""Benchmark the simulated robot and closed-loop evaluation: physics steps/s, rendered control
steps/s, rollout episodes/min (zero policy and a tiny untrained policy), and where the time of an
evaluation goes (physics + IK, head-camera rendering, policy inference, video).

    python bench/sim.py                          # box_lift, 96x128 views, 2 episodes x 100 steps
    python bench/sim.py --task pick_place --image-size 240 320 --episodes 3 --steps 200
    python bench/sim.py --smoke     # seconds (plus imports): CI runs it so that it cannot rot

Baselines measured in the same run: real time (the physics and control rates the simulator must
sustain: 1 / physics_dt and control_hz), and the zero-policy rollout (the simulator alone) under
the tiny policy's rollout (simulator + inference). One torch thread (the machine's cores are
shared); MUJOCO_GL=egl (software rendering without a GPU).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dexroam_train.core import layout
from dexroam_train.eval import closed_loop as cl
from dexroam_train.eval.closed_loop_report import ClosedLoopSummary


# --smoke: every measurement at a size that runs in seconds (its figures mean nothing there)
SMOKE = {"image_size": (48, 64), "episodes": 1, "steps": 4, "physics_steps": 200}


class Timed:
    """A callable that adds its wall time to `seconds` (instruments one env method)."""

    def __init__(self, fn: Callable):
        self.fn, self.seconds, self.calls = fn, 0.0, 0

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - start
            self.calls += 1


def physics_rate(task: str, physics_steps: int) -> float:
    """Raw mj_step calls per second with the robot holding still in the task's scene."""
    import mujoco

    from dexroam_train.sim import DexRoamSimEnv

    env = DexRoamSimEnv(task=task, image_size=(48, 64))
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(physics_steps):
        mujoco.mj_step(env.model, env.data)
    rate = physics_steps / (time.perf_counter() - start)
    env.close()
    return rate


def control_rates(task: str, image_size: tuple[int, int], steps: int) -> dict[str, float]:
    """env.step (decode + IK + physics + both head views) per second, and its parts."""
    from dexroam_train.sim import DexRoamSimEnv

    env = DexRoamSimEnv(task=task, image_size=image_size, max_steps=steps + 1)
    obs, _ = env.reset(seed=0)
    render = env._render_views = Timed(env._render_views)  # instrumentation, same object
    ik = env.ik.solve = Timed(env.ik.solve)
    actor = cl.ZeroActor("relative")
    start = time.perf_counter()
    for _ in range(steps):
        obs, *_ = env.step(actor.act(obs))
    total = time.perf_counter() - start
    env.close()
    return {
        "control_steps_per_s": steps / total,
        "render_ms": 1e3 * render.seconds / render.calls,
        "ik_ms": 1e3 * ik.seconds / ik.calls,
        "physics_ms": 1e3 * (total - render.seconds - ik.seconds) / steps,
        "substeps": env.config.substeps,
    }


def tiny_policy(out: Path, image_size: tuple[int, int]) -> Path:
    """A tiny untrained GR00T-style checkpoint as training saves it (relative actions)."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature

    from dexroam_train.policies.factory import make_policy_and_processors
    from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig
    from dexroam_train.training.checkpoints import save_checkpoint

    torch.manual_seed(0)
    rng = np.random.default_rng(0)

    def stats(dim: int) -> dict:
        lo, hi = -1 - rng.random(dim), 1 + rng.random(dim)
        return {
            "min": lo,
            "max": hi,
            "mean": (lo + hi) / 2,
            "std": (hi - lo) / 4,
            "q01": lo,
            "q99": hi,
        }

    h, w = image_size
    feats = {k: PolicyFeature(type=FeatureType.VISUAL, shape=(3, h, w)) for k in layout.IMAGE_KEYS}
    feats[layout.STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(layout.STATE_DIM,))
    action = {layout.ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(layout.ACTION_DIM,))}
    config = DexroamGrootConfig(
        preset="tiny",
        input_features=feats,
        output_features=action,
        device="cpu",
        chunk_size=8,
        n_action_steps=8,
    )
    config.action_mode = "relative"
    policy, pre, post = make_policy_and_processors(
        config,
        {layout.STATE_KEY: stats(layout.STATE_DIM), layout.ACTION_KEY: stats(layout.ACTION_DIM)},
    )
    save_checkpoint(out / "run", 1, 1, policy, pre, post, None, None, None)
    return out / "run" / "checkpoints" / "last"


def rollout(settings: cl.ClosedLoopSettings, out: Path) -> tuple[ClosedLoopSummary, dict, float]:
    """An evaluation with the env's head cameras and IK timed during steps: (summary,
    {"render", "ik"} seconds inside env.step, wall s). Resets render too; that stays in
    env_reset."""
    actor = cl.make_actor(settings)
    env = cl.make_env(settings, actor, render=cl.wants_overview(settings, out))
    render = env._render_views = Timed(env._render_views)  # instrumentation, same methods
    ik = env.ik.solve = Timed(env.ik.solve)
    reset, in_resets = env.reset, [0.0]

    def timed_reset(**kwargs):
        before = render.seconds
        try:
            return reset(**kwargs)
        finally:
            in_resets[0] += render.seconds - before

    env.reset = timed_reset
    start = time.perf_counter()
    summary = cl.evaluate(settings, out_dir=out, actor=actor, env=env)
    inside_steps = {"render": render.seconds - in_resets[0], "ik": ik.seconds}
    return summary, inside_steps, time.perf_counter() - start


def breakdown(summary: ClosedLoopSummary, inside_steps: dict, wall: float) -> list[str]:
    t = summary.time_s
    parts = {
        "physics (+ action decoding)": t["env_step"] - inside_steps["render"] - inside_steps["ik"],
        "IK (arms + torso, per control step)": inside_steps["ik"],
        "head cameras (2 views per step)": inside_steps["render"],
        "env reset (0.3 s settling physics, first render)": t["env_reset"],
        "policy inference": t["policy"],
        "video: overview render": t["video_render"],
        "video: encode + write (PyAV)": t["video_write"],
    }
    parts["other (imports, video setup, bookkeeping)"] = max(0.0, wall - sum(parts.values()))
    return [f"    {name:48s} {sec:7.2f} s  {100 * sec / wall:5.1f}%" for name, sec in parts.items()]


def report_rollout(name: str, summary: ClosedLoopSummary, inside_steps: dict, wall: float) -> float:
    steps = sum(e["steps"] for e in summary.per_episode)
    per_min = 60.0 * summary.episodes / wall
    print(
        f"  {name}: {summary.episodes} episodes, {steps} control steps in {wall:.1f} s = "
        f"{per_min:.2f} episodes/min, {steps / wall:.1f} control steps/s"
    )
    print("\n".join(breakdown(summary, inside_steps, wall)))
    return per_min


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="box_lift")
    p.add_argument("--image-size", type=int, nargs=2, default=(96, 128), metavar=("H", "W"))
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--steps", type=int, default=100, help="control steps per episode")
    p.add_argument("--physics-steps", type=int, default=5000)
    p.add_argument("--videos", type=int, default=1, help="episodes recorded as MP4 (overview)")
    p.add_argument("--smoke", action="store_true", help=f"a seconds-long run: {SMOKE}")
    args = p.parse_args()
    if args.smoke:
        vars(args).update(SMOKE)
    import torch

    torch.set_num_threads(1)
    cl.preload_triton()
    size = tuple(args.image_size)

    print(f"simulated robot, {args.task}, head views {size[0]}x{size[1]}")
    physics = physics_rate(args.task, args.physics_steps)
    from dexroam_train.sim import DexRoamSimEnv

    probe = DexRoamSimEnv(task=args.task, image_size=size)
    dt, hz = probe.config.physics_dt, probe.control_hz
    probe.close()
    print(
        f"  physics: {physics:,.0f} mj_step/s = {physics * dt:.1f}x real time "
        f"(baseline: real time, {1 / dt:,.0f} steps/s at physics_dt {dt} s)"
    )
    control = control_rates(args.task, size, max(args.steps, 5))
    print(
        f"  rendered control steps: {control['control_steps_per_s']:.1f}/s = "
        f"{control['control_steps_per_s'] / hz:.1f}x real time (baseline: {hz:g} Hz); per step "
        f"{control['physics_ms']:.1f} ms {control['substeps']} physics steps (+ decode), "
        f"{control['ik_ms']:.1f} ms IK, {control['render_ms']:.1f} ms both head views"
    )

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        common = dict(
            task=args.task,
            episodes=args.episodes,
            max_steps=args.steps,
            image_size=size,
            videos=args.videos,
            device="cpu",
            progress=False,
            terminate_on_success=False,
        )
        print(f"rollouts ({args.episodes} x {args.steps} steps, {args.videos} overview video)")
        zero = rollout(cl.ClosedLoopSettings(baseline="zero", **common), tmp / "zero")
        zero_rate = report_rollout("zero policy (the simulator alone)", *zero)
        start = time.perf_counter()
        checkpoint = tiny_policy(tmp / "policy", size)
        print(f"  (tiny GR00T-style policy built in {time.perf_counter() - start:.1f} s)")
        tiny = rollout(cl.ClosedLoopSettings(checkpoint=str(checkpoint), **common), tmp / "tiny")
        tiny_rate = report_rollout("tiny policy, 8-step chunks, all 8 executed", *tiny)
        chunks = tiny[0].settings["chunks_predicted"]
        print(
            f"  tiny policy: {1e3 * tiny[0].time_s['policy'] / chunks:.1f} ms per chunk; "
            f"{tiny_rate / zero_rate:.2f}x the zero policy's episodes/min"
        )


if __name__ == "__main__":
    main()
