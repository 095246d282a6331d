"""Simulated DexRoam data, to try the pipeline without hardware:

    python -m dexroam_train.synthetic robot-hdf5 OUT      # robot episodes, DexRoam HDF5 release
    python -m dexroam_train.synthetic recorder OUT        # human captures, DexRoam recorder HDF5
    python -m dexroam_train.synthetic robot-teleop OUT    # raw robot teleop logs
    python -m dexroam_train.synthetic sim-human OUT       # a simulated human (MuJoCo) doing a
                                                          # sim task, as recorder captures

Every generator plays the same parametric tasks (`--task`: walk, turn, reach, grasp, carry,
release; data_adapters.synthetic), the robot 1.75x slower than the human demonstrators, and
writes each task with the same instruction, so that the converter matches human captures to the
robot dataset of their task (temporal alignment). Each command ends with what it wrote where and
the `python -m dexroam_train.convert` command for its output. A bad command line is one line on
stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from dexroam_train.cli import OneLineParser, fail

# sim.human.HUMAN_GAP_RANGES's names and ranges (a test keeps them equal), spelled out so that
# --help does not import MuJoCo
HUMAN_GAP = {
    "height": ("m", 1.5, 2.0),
    "arm_scale": ("x", 0.8, 1.25),
    "shoulder_width": ("m", 0.30, 0.50),
    "hand_scale": ("x", 0.8, 1.25),
    "speed": ("x the robot teleoperator", 0.5, 3.0),
    "walk_in": ("m", 0.0, 1.0),
    "head_pitch": ("rad", 0.0, 0.9),
}
SIM_TASKS = ("box_lift", "pick_place")  # sim.human.HUMAN_TASKS (a test keeps them equal)

# the names of data_adapters.synthetic.tasks.TASKS (a test keeps them equal), spelled out so
# that --help does not import scipy through the task scripts
TASKS = ("carry_box", "pick_place", "pour_water", "throw_trash")
PROG = "python -m dexroam_train.synthetic"


# --------------------------------------------------------------------------- command line
def _size(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H), both positive and even (video frames are yuv420p)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 640x480, got {text!r}") from None
    if w <= 0 or h <= 0 or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be positive and even")
    return w, h


def _positive(kind: type) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if value <= 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


def _common(p: argparse.ArgumentParser, episodes: int, seed: int) -> None:
    p.add_argument("out", type=Path, metavar="OUT", help="folder to write (new or empty)")
    p.add_argument(
        "--episodes", type=_positive(int), default=episodes, help=f"(default {episodes})"
    )
    p.add_argument(
        "--seconds",
        type=_positive(float),
        default=None,
        help="length of each episode (default: the task's natural pace)",
    )
    p.add_argument("--seed", type=int, default=seed, help=f"(default {seed})")
    p.add_argument("--task", choices=TASKS, default="pick_place", help="(default pick_place)")


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog=PROG,
        description="Write simulated DexRoam data (robot episodes, human recorder captures) to "
        "try the pipeline without hardware; convert it with python -m dexroam_train.convert.",
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    robot = sub.add_parser(
        "robot-hdf5",
        help="robot episodes in the public DexRoam HDF5 schema (docs/dexroam_hdf5.md)",
        description="Simulated robot episodes in the public DexRoam HDF5 schema "
        "(docs/dexroam_hdf5.md), one <task>_NNN.hdf5 per episode; "
        "convert with source=dexroam_hdf5.",
    )
    _common(robot, episodes=4, seed=0)
    robot.add_argument(
        "--view-size", type=_size, default=(640, 480), help="each stereo view, WxH (640x480)"
    )
    robot.add_argument("--fps", type=_positive(int), default=30, help="(default 30)")
    recorder = sub.add_parser(
        "recorder",
        help="human captures in the DexRoam recorder's HDF5 (docs/human_capture_format.md)",
        description="Simulated human demonstrations as DexRoam recorder captures "
        "(docs/human_capture_format.md): episodeNNNN.h5 and tasks.yaml (the task and "
        "demonstrator of each, which the recorder does not store); "
        "convert with source=human_capture.",
    )
    _common(recorder, episodes=4, seed=1)
    recorder.add_argument(
        "--image-size",
        type=_size,
        default=(2560, 720),
        help="side-by-side ZED frame, WxH (default 2560x720, HD720)",
    )
    recorder.add_argument("--demonstrators", type=_positive(int), default=2, help="(default 2)")
    teleop = sub.add_parser(
        "robot-teleop",
        help="raw robot teleop logs (docs/robot_teleop_format.md)",
        description="Simulated raw Astribot-XHand teleop logs (docs/robot_teleop_format.md), "
        "one <task>_NNN/ folder per episode; convert with source=robot_teleop.",
    )
    _common(teleop, episodes=4, seed=0)
    teleop.add_argument(
        "--sbs-size",
        type=_size,
        default=(1280, 480),
        help="side-by-side camera frame, WxH (default 1280x480)",
    )
    _sim_human_parser(sub)
    return ap


def _sim_human_parser(sub: Any) -> None:
    human = sub.add_parser(
        "sim-human",
        help="a simulated human in the MuJoCo scene, as DexRoam recorder captures",
        description="A simulated human (its own proportions, five-finger hands, walking, a head "
        "camera at eye height) performs a simulator task in MuJoCo; each episode that succeeds "
        "in the human's scene is written as a DexRoam recorder capture (Quest 3 joint matrices, "
        "ZED side-by-side JPEGs rendered from its head): episodeNNNN.h5, tasks.yaml, "
        "human_summary.json; convert with source=human_capture (docs/sim_study.md).",
    )
    human.add_argument("out", type=Path, metavar="OUT", help="folder to write (new or empty)")
    human.add_argument("--task", choices=SIM_TASKS, default="box_lift", help="(default box_lift)")
    human.add_argument("--episodes", type=_positive(int), default=10, help="(default 10)")
    human.add_argument("--seed", type=int, default=5000, help="first scene seed (default 5000)")
    human.add_argument(
        "--view-size", type=_size, default=(128, 96), help="each head view, WxH (default 128x96)"
    )
    human.add_argument("--fps", type=_positive(float), default=30.0, help="(default 30)")
    human.add_argument(
        "--no-tracking-noise", action="store_true", help="exact joint poses (tests, zero gap)"
    )
    human.add_argument(
        "--scene-spread",
        type=float,
        default=1.0,
        help="fraction of the task's initial-condition ranges drawn, 0..1 (default 1)",
    )
    human.add_argument("--no-progress", action="store_true")
    gap = human.add_argument_group("embodiment gap (defaults: sim.human.HumanGap)")
    for name, (unit, lo, hi) in HUMAN_GAP.items():
        gap.add_argument(
            f"--{name.replace('_', '-')}", type=float, default=None, help=f"{unit}, [{lo}, {hi}]"
        )
    gap.add_argument(
        "--robot-like", action="store_true", help="the zero gap: the robot's proportions and pace"
    )


def _fresh_folder(out: Path) -> Path:
    """`out`, created; an existing non-empty folder (or a file) is refused."""
    out = out.expanduser()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        fail(f"{PROG}: error: {out} exists and is not an empty folder (choose a new OUT)")
    out.mkdir(parents=True, exist_ok=True)
    return out


# --------------------------------------------------------------------------- the commands
def _progress(total: int, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="episode")


def robot_hdf5(a: argparse.Namespace) -> list[str]:
    from dexroam_train.data_adapters.synthetic.robot_hdf5 import (
        RobotHDF5Params,
        generate_robot_hdf5,
    )
    from dexroam_train.data_adapters.synthetic.tasks import TASK_TEXT

    params = RobotHDF5Params(
        duration_s=a.seconds, fps=a.fps, view_width=a.view_size[0], view_height=a.view_size[1]
    )
    with _progress(a.episodes, "robot-hdf5") as bar:
        paths = generate_robot_hdf5(
            a.out, a.episodes, a.task, a.seed, params, on_written=lambda _: bar.update(1)
        )
    return [
        f"wrote {len(paths)} simulated robot episodes (DexRoam HDF5, task {a.task!r}: "
        f'"{TASK_TEXT[a.task]}", {_frames(paths)}, {a.fps} fps, two '
        f"{a.view_size[0]}x{a.view_size[1]} views) to {a.out}:",
        *_listing(paths),
        "convert them into a LeRobot dataset:",
        f"  python -m dexroam_train.convert source=dexroam_hdf5 input={a.out} "
        f"output=<robot dataset>{'' if a.fps == 30 else f' fps={a.fps}'}",
    ]


def recorder(a: argparse.Namespace) -> list[str]:
    from dexroam_train.data_adapters.synthetic.recorder import generate_human_captures
    from dexroam_train.data_adapters.synthetic.tasks import TASK_TEXT

    with _progress(a.episodes, "recorder") as bar:
        paths = generate_human_captures(
            a.out,
            num_episodes=a.episodes,
            task=a.task,
            seed=a.seed,
            image_size=a.image_size,
            duration_s=a.seconds,
            num_demonstrators=a.demonstrators,
            on_written=lambda _: bar.update(1),
        )
    tasks = a.out / "tasks.yaml"
    return [
        f"wrote {len(paths)} simulated recorder captures (task {a.task!r}: "
        f'"{TASK_TEXT[a.task]}", {a.demonstrators} demonstrators, '
        f"{a.image_size[0]}x{a.image_size[1]} side-by-side JPEG) to {a.out}:",
        *_listing(paths),
        f"  {tasks} (task and demonstrator of each capture)",
        "  (<name>.gt.npz beside each capture: its ground truth, which the converter ignores)",
        "convert them, resampled to the robot episodes of the same task:",
        f"  python -m dexroam_train.convert source=human_capture input={a.out} "
        f"output=<human dataset> source.reader.task_map={tasks} "
        "source.reader.temporal.robot_dataset=<robot dataset>",
    ]


def robot_teleop(a: argparse.Namespace) -> list[str]:
    from dexroam_train.data_adapters.synthetic.tasks import TASK_TEXT
    from dexroam_train.data_adapters.synthetic.teleop_log import (
        TeleopSimParams,
        generate_teleop_dataset,
    )

    w, h = a.sbs_size
    sim = TeleopSimParams(duration_s=a.seconds, sbs_width=w, sbs_height=h)
    with _progress(a.episodes, "robot-teleop") as bar:
        paths = generate_teleop_dataset(
            a.out, (a.task,), a.episodes, a.seed, sim, on_written=lambda _: bar.update(1)
        )
    # the reader expects 1280x480 frames unless told otherwise
    size = (
        ""
        if (w, h) == (1280, 480)
        else f" source.reader.sbs_width={w} source.reader.sbs_height={h}"
    )
    return [
        f"wrote {len(paths)} simulated robot teleop logs (task {a.task!r}: "
        f'"{TASK_TEXT[a.task]}", {w}x{h} side-by-side JPEG at ~30 Hz) to {a.out}:',
        *_listing(paths),
        "convert them into a LeRobot dataset:",
        f"  python -m dexroam_train.convert source=robot_teleop input={a.out} "
        f"output=<robot dataset>{size}",
    ]


def _frames(paths: Sequence[Path]) -> str:
    import h5py

    counts = []
    for p in paths:
        with h5py.File(p, "r") as f:
            counts.append(len(f["time"]))
    lo, hi = min(counts), max(counts)
    return f"{lo} frames each" if lo == hi else f"{lo}-{hi} frames each"


def _listing(paths: Sequence[Path], shown: int = 6) -> list[str]:
    lines = [f"  {p}" for p in paths[:shown]]
    if len(paths) > shown:
        lines.append(f"  ... and {len(paths) - shown} more")
    return lines


def sim_human(a: argparse.Namespace) -> list[str]:
    import dataclasses

    from tqdm.auto import tqdm

    from dexroam_train.sim.errors import SimSettingError
    from dexroam_train.sim.human import HumanGap
    from dexroam_train.sim.tasks import check_scene_spread
    from dexroam_train.study.human_captures import record_human_captures

    given = {k: getattr(a, k) for k in HUMAN_GAP if getattr(a, k) is not None}
    gap = dataclasses.replace(HumanGap.robot_like() if a.robot_like else HumanGap(), **given)
    try:
        gap.check()
        check_scene_spread(a.scene_spread)
    except SimSettingError as e:
        fail(f"{PROG} sim-human: error: {e}")
    w, h = a.view_size
    with tqdm(total=a.episodes, desc="sim-human", unit="episode", disable=a.no_progress) as bar:
        try:
            summary = record_human_captures(
                a.out,
                task=a.task,
                episodes=a.episodes,
                seed=a.seed,
                gap=gap,
                image_size=(h, w),
                fps=a.fps,
                tracking_noise=not a.no_tracking_noise,
                scene_spread=a.scene_spread,
                on_attempt=lambda row: bar.update(int(row["success"])),
            )
        except RuntimeError as e:  # too few episodes succeeded: what was kept stays, exit 1
            print(f"{PROG} sim-human: {e}", file=sys.stderr)
            sys.exit(1)
    tasks = a.out / "tasks.yaml"
    return [
        f"wrote {summary['written']} simulated-human recorder captures ({a.task}: "
        f'"{summary["language"]}", {summary["attempts"]} attempts, '
        f"{100 * summary['success_rate']:.0f}% successful in the human's scene, failed seeds "
        f"{summary['failed_seeds'] or 'none'}; {summary['frames']} frames at {a.fps:g} Hz, "
        f"views {w}x{h}) to {a.out} in {summary['seconds']:.1f} s",
        f"  gap: {summary['gap']}",
        "convert them, resampled to the robot demonstrations of the task:",
        f"  python -m dexroam_train.convert source=human_capture input={a.out} "
        f"output=<human dataset> source.reader.task_map={tasks} "
        f"source.reader.temporal.robot_dataset=<robot dataset> source.reader.crop_size=null "
        f"source.reader.image_size=[{w},{h}] fps=10",
    ]


COMMANDS = {
    "robot-hdf5": robot_hdf5,
    "recorder": recorder,
    "robot-teleop": robot_teleop,
    "sim-human": sim_human,
}


def main(argv: Sequence[str] | None = None) -> None:
    a = build_parser().parse_args(argv)
    a.out = _fresh_folder(a.out)
    print("\n".join(COMMANDS[a.command](a)))


if __name__ == "__main__":
    main(sys.argv[1:])
