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
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.sim import robot_model as rm
from dexroam_train.sim.config import SimSettingError
from dexroam_train.sim.env import DexRoamSimEnv
from dexroam_train.sim.operator import (
    SmoothNoise,
    Target,
    encode_action,
    interpolate,
    jitter_pose,
    min_jerk,
)
from dexroam_train.sim.recorder import EpisodeRecorder
from dexroam_train.sim.tasks import TASKS

# Hand shapes (SDK order: thumb_bend, thumb_rota1, thumb_rota2, index_bend, then the four long
# fingers' joint1/joint2). The closed shape asks for more than the object allows: the series
# springs then squeeze.
OPEN_HAND = np.zeros(12)
PRESHAPE = np.array([0.6, 0.2, 0.2, 0.0] + [0.05] * 8)  # thumb half under, behind an object
PRESHAPE_SIDE = np.array([0.2, 0.0, 0.0, 0.0] + [0.15] * 8)  # thumb kept out of the way
POWER_GRASP = np.array([1.2, 0.7, 0.9, 0.0] + [1.5] * 8)
RELEASE = np.array([0.6, 0.2, 0.2, 0.0] + [0.0] * 8)  # fingers open, thumb still tucked (walls)

# Palm-down, fingers-forward flange orientation in the base frame (columns: flange x, y, z):
# the palm (flange -x) faces down, the fingers (flange -z) point forward.
PALM_DOWN = np.column_stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# Palm facing the body's midline, fingers forward (a handshake), thumb up: per side.
PALM_INWARD = {
    "left": np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]),
    "right": np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]),
}
BOX_TOE_IN = 0.1  # rad the fingers point toward the body's midline when holding the box
HAND_MOUNT = geo.rot_y(np.array(np.pi))  # flange -> hand frame (robot_model.HAND_MOUNT_RPY)
PALM_FACE_X = 0.018  # the palm surface along the hand's +x
PALM_CENTRE_Y = {"left": 0.0045, "right": -0.0045}  # the palm box's centre along the hand's y


@dataclass(frozen=True)
class OperatorStyle:
    """How the simulated operator deviates from the plan (all seeded)."""

    speed: tuple[float, float] = (0.85, 1.2)  # per-episode factor on every duration
    segment_speed: float = 0.1  # +- per-segment factor on top
    tremor_m: float = 0.001  # smooth hand tremor, position std (m)
    tremor_rad: float = 0.004  # and rotation std (rad)
    aim_error_m: float = 0.005  # first approach to a grasp misses by this std (m), then corrects
    pause_probability: float = 0.35  # chance of a pause between phases
    pause_s: tuple[float, float] = (0.2, 0.8)
    head_noise_rad: float = 0.02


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


class ScriptedTeleoperator:
    """Drives an env, right after `reset`, through one task script; records every frame."""

    def __init__(self, env: DexRoamSimEnv, rng: np.random.Generator, style: OperatorStyle):
        self.env, self.rng, self.style = env, rng, style
        self.speed = rng.uniform(*style.speed)
        self.tremor = {
            arm: (
                SmoothNoise(rng, 3, style.tremor_m),
                SmoothNoise(rng, 3, style.tremor_rad),
            )
            for arm in rm.ARMS
        }
        state = layout.split_state(env.exact_state())
        self.current = Target(
            arms=env.ee_poses(),
            torso=env.torso_pose(),
            hands={h: state[h].copy() for h in ("hand_left", "hand_right")},
            head=state["head"].copy(),
            base=env.base_pose(),
        )
        self.commanded_base = env.base_pose()  # what the operator's own base commands add up to
        self.recorder = EpisodeRecorder(env)
        self.info: dict = {}
        self.phases: list[str] = []
        self.done = False

    # ------------------------------------------------------------------ motions
    def start(self, observation: dict) -> None:
        self.recorder.record(observation)

    def go(self, goal: Target, seconds: float, phase: str) -> None:
        """Move to `goal` along a minimum-jerk path in about `seconds`."""
        self.phases.append(phase)
        scale = self.speed * (1.0 + self.rng.uniform(-1, 1) * self.style.segment_speed)
        steps = max(1, int(round(seconds * scale * self.env.control_hz)))
        start = self.current
        for k in range(steps):
            if self.done:
                return
            self._step(interpolate(start, goal, min_jerk((k + 1) / steps)))
        self.current = goal

    def hold(self, seconds: float, phase: str = "hold") -> None:
        self.go(self.current, seconds, phase)

    def maybe_pause(self) -> None:
        if self.rng.uniform() < self.style.pause_probability:
            self.hold(self.rng.uniform(*self.style.pause_s), "pause")

    def approach(self, goal: Target, arms: tuple[str, ...], seconds: float, phase: str) -> None:
        """Go to `goal` the way an operator does: aim, miss by a few millimetres (and stop a
        little high), pause, correct."""
        missed = goal
        for arm in arms:
            error = self.rng.normal(0.0, self.style.aim_error_m, 3)
            error[2] = abs(error[2]) + 0.003
            missed = missed.with_arm(arm, jitter_pose(goal.arms[arm], np.r_[error, 0, 0, 0]))
        self.go(missed, seconds, phase)
        self.hold(self.rng.uniform(0.1, 0.4), "pause")
        self.go(goal, 0.5, f"{phase}_correction")

    def _step(self, target: Target) -> None:
        arms = {}
        for arm, (position, rotation) in self.tremor.items():
            arms[arm] = jitter_pose(target.arms[arm], np.r_[position(), rotation()])
        noisy = replace(target, arms=arms)
        delta = geo.planar_delta_xyyaw(self.commanded_base, target.base)
        self.commanded_base = target.base.copy()
        action = encode_action(self.env.action_space_decoder, self.env.exact_state(), noisy, delta)
        observation, _, terminated, truncated, self.info = self.env.step(action)
        self.recorder.record(observation)
        self.done = terminated or truncated

    # ------------------------------------------------------------------ scene helpers
    def to_base(self, world_pose: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """A world pose in the base frame (of the measured base, or of planar pose `base`)."""
        frame = (
            self.env.binding.base_pose(self.env.data)
            if base is None
            else geo.planar_to_matrix(base)
        )
        return geo.relative(frame, world_pose)

    def flange_for(
        self, side: str, point_in_hand: np.ndarray, at: np.ndarray, R_flange
    ) -> np.ndarray:
        """World flange pose that puts `point_in_hand` (hand frame) at world point `at`."""
        R_hand = R_flange @ HAND_MOUNT
        return geo.make_pose(R_flange, at - R_hand @ point_in_hand)

    def look_at(self, point_world: np.ndarray) -> np.ndarray:
        """Head (yaw, pitch) that points the head's forward axis at a world point."""
        d = self.env.data
        head = d.xpos[self.env.model.body("head_link").id]
        local = geo.inverse(self.env.binding.base_pose(d))[:3, :3] @ (point_world - head)
        yaw = np.arctan2(local[1], local[0])
        pitch = np.arctan2(-local[2], np.hypot(local[0], local[1]))
        noise = self.rng.normal(0.0, self.style.head_noise_rad, 2)
        return np.clip(
            np.array([yaw, pitch]) + noise, layout.HEAD_LIMITS[:, 0], layout.HEAD_LIMITS[:, 1]
        )


# ---------------------------------------------------------------------- task scripts
def _palm_down(yaw: float, pitch: float) -> np.ndarray:
    """Palm down, fingers forward, yawed about the world z and pitched fingers-down."""
    return geo.rot_z(np.array(yaw)) @ geo.rot_y(np.array(pitch)) @ PALM_DOWN


def _shifted(T: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """T moved by (dx, dy) in the frame it is given in."""
    out = T.copy()
    out[:2, 3] += (dx, dy)
    return out


def _raised(T: np.ndarray, dz: float) -> np.ndarray:
    out = T.copy()
    out[2, 3] += dz
    return out


def box_lift_script(op: ScriptedTeleoperator) -> None:
    env, task = op.env, op.env.task
    d = env.data
    sides = {"arm_left": "left", "arm_right": "right"}
    hands = {"arm_left": "hand_left", "arm_right": "hand_right"}

    def grasp(up: float) -> dict[str, np.ndarray]:
        # The bars are vertical cylinders: a hand wraps one at any yaw, so the hands keep a
        # comfortable one (fingers slightly toward each other, in the base frame) whatever the
        # box's yaw; the wrists then stay clear of their limits when lifting.
        base_yaw = env.base_pose()[2]
        out = {}
        for arm, side in sides.items():
            # palm against the outside of the vertical bar, the bar just short of the knuckles
            toe_in = -BOX_TOE_IN if side == "left" else BOX_TOE_IN
            R = geo.rot_z(np.array(base_yaw + toe_in)) @ PALM_INWARD[side]
            in_hand = np.array([PALM_FACE_X + task.handle_radius + 0.001, 0.0, 0.078])
            at = task.handle(d, side)
            out[arm] = _raised(op.to_base(op.flange_for(side, in_hand, at, R)), up)
        return out

    def with_arms(target: Target, arms: dict[str, np.ndarray], hand: np.ndarray) -> Target:
        for arm, pose in arms.items():
            target = target.with_arm(arm, pose).with_hand(hands[arm], hand)
        return target

    box_centre = task.box_pose(d)[:3, 3]
    op.current = replace(op.current, head=op.look_at(box_centre))
    op.maybe_pause()
    # from behind and outside the bars, above the box, then down, then forward and in onto them
    outward = {"arm_left": 1.0, "arm_right": -1.0}
    behind = {arm: _shifted(T, -0.08, 0.04 * outward[arm]) for arm, T in grasp(0.0).items()}
    above = {arm: _raised(T, 0.14) for arm, T in behind.items()}
    op.go(with_arms(op.current, above, PRESHAPE_SIDE), 2.0, "pregrasp")
    op.go(with_arms(op.current, behind, PRESHAPE_SIDE), 1.2, "lower")
    op.approach(with_arms(op.current, grasp(0.0), PRESHAPE_SIDE), tuple(sides), 1.2, "reach")
    op.go(with_arms(op.current, grasp(0.0), POWER_GRASP), 1.0, "close")
    op.maybe_pause()
    lift = 0.11
    lifted = {arm: _raised(op.current.arms[arm], lift) for arm in sides}
    goal = replace(
        with_arms(op.current, lifted, POWER_GRASP), head=op.look_at(box_centre + [0, 0, lift])
    )
    op.go(goal, 2.0, "lift")
    op.hold(1.5, "hold")


def pick_place_script(op: ScriptedTeleoperator) -> None:
    env, task = op.env, op.env.task
    d = env.data
    pitch = 0.15  # fingers a little down: enough to wrap the block, the tips clear of the counter

    def grasp(up: float) -> np.ndarray:
        block = task.block_pose(d)
        R = _palm_down(geo.wrap_angle(geo.yaw_of(block[:3, :3])), pitch)
        # the palm a few millimetres above the block: the fingers and thumb hold it, the palm
        # does not press it into the counter
        in_hand = np.array([PALM_FACE_X + task.block_half[2] + 0.004, PALM_CENTRE_Y["right"], 0.07])
        return _raised(op.to_base(op.flange_for("right", in_hand, block[:3, 3], R)), up)

    # drive: stop where the block is in front of the right shoulder
    block = task.block_pose(d)[:3, 3]
    standoff = np.array([block[0] - 0.47, block[1] + 0.2, 0.0])
    op.maybe_pause()
    distance = float(np.linalg.norm(standoff[:2] - op.current.base[:2]))
    op.go(
        replace(op.current, base=standoff, head=op.look_at(block)), 1.0 + distance / 0.25, "drive"
    )
    op.maybe_pause()
    op.go(
        op.current.with_arm("arm_right", grasp(0.08)).with_hand("hand_right", PRESHAPE),
        2.0,
        "pregrasp",
    )
    op.approach(op.current.with_arm("arm_right", grasp(0.0)), ("arm_right",), 1.2, "descend")
    op.go(op.current.with_hand("hand_right", POWER_GRASP), 1.0, "close")
    op.maybe_pause()
    op.go(
        op.current.with_arm("arm_right", _raised(op.current.arms["arm_right"], 0.12)), 1.5, "lift"
    )
    # carry: the base steps left while the hand moves the block over the bin
    bin_centre = task.bin_position(d)
    held = (
        task.block_pose(d)[:3, 3]
        - env.binding.site_pose(d, env.binding.ee_site["arm_right"])[:3, 3]
    )
    # the base steps most of the way to the bin, so that the right arm stays well within reach
    step_left = bin_centre[1] - task.block_pose(d)[1, 3] - 0.08
    new_base = op.current.base + np.array([0.0, step_left, 0.0])
    above_bin = bin_centre + np.array([0.0, 0.0, task.bin_wall[0] + task.block_half[2] + 0.07])
    # keep the grasp's orientation in the world, so that the held offset stays what it is
    R_world = (env.binding.base_pose(d) @ op.current.arms["arm_right"])[:3, :3]
    over = op.to_base(geo.make_pose(R_world, above_bin - held), base=new_base)
    op.go(
        replace(op.current.with_arm("arm_right", over), base=new_base, head=op.look_at(bin_centre)),
        3.0,
        "carry",
    )
    op.go(op.current.with_arm("arm_right", _raised(over, -0.045)), 1.2, "lower")
    op.go(op.current.with_hand("hand_right", RELEASE), 0.8, "release")
    op.go(
        op.current.with_arm("arm_right", _raised(over, 0.06)).with_hand("hand_right", OPEN_HAND),
        1.2,
        "retract",
    )
    op.hold(1.0, "hold")


SCRIPTS: dict[str, Callable[[ScriptedTeleoperator], None]] = {
    "box_lift": box_lift_script,
    "pick_place": pick_place_script,
}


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
    env = DexRoamSimEnv(task=task, action_mode=action_mode, image_size=image_size)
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
