"""Benchmark the simulated human's pipeline against the robot's, stage by stage, in one process:
an episode of the scripted human (with and without its head views) against an episode of the
robot's scripted teleoperator in the same scenes, writing it as a recorder capture (JPEG
side-by-side frames) against writing the robot's HDF5 file, and reading it back through the
converter's reader (`source=human_capture`: embodiment, hand retargeting, temporal alignment, per
stage) against reading the robot file (`source=dexroam_hdf5`).

    python bench/sim_human.py                    # box_lift, 48x64 views, 3 episodes
    python bench/sim_human.py --image-size 96 128 --episodes 5
    python bench/sim_human.py --task pick_place  # the mobile task
    python bench/sim_human.py --smoke            # seconds (plus imports): CI runs it

One thread (OMP_NUM_THREADS=1), MUJOCO_GL=egl. The numbers are per episode (seconds) and per
recorded frame (frames/s); the robot's are the baseline each human figure is divided by.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import argparse
import statistics
import tempfile
import time
from pathlib import Path

SMOKE = {"episodes": 1, "image_size": (24, 32)}
SEED = 1000


def timed(fn, *args, **kwargs):
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - start


def language(task: str) -> str:
    from dexroam_train.sim.tasks import TASKS

    return TASKS[task].language


def robot_side(
    task: str, episodes: int, image_size: tuple[int, int], out: Path
) -> dict[str, list[float]]:
    from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader
    from dexroam_train.sim.env import DexRoamSimEnv
    from dexroam_train.sim.teleop import episode_attrs, run_episode

    env = DexRoamSimEnv(task=task, image_size=image_size)
    rows: dict[str, list[float]] = {"episode_s": [], "frames": [], "write_s": [], "read_s": []}
    reader = DexRoamHDF5Reader(task=language(task))
    try:
        for i in range(episodes):
            (result, recorder), seconds = timed(run_episode, env, SEED + i)
            path = out / f"robot_{i}.hdf5"
            _, write = timed(recorder.write, path, episode_attrs(env, result))
            _, read = timed(reader.read, path)
            rows["episode_s"].append(seconds)
            rows["frames"].append(len(recorder))
            rows["write_s"].append(write)
            rows["read_s"].append(read)
    finally:
        env.close()
    return rows


def human_side(
    task: str, episodes: int, image_size: tuple[int, int], out: Path, robot_frames: int
) -> tuple[dict, dict]:
    from dexroam_train.data_adapters.human_capture import HumanCaptureReader
    from dexroam_train.sim.human import HumanDemonstrator
    from dexroam_train.study.human_captures import write_human_capture

    human = HumanDemonstrator(task=task, image_size=image_size)
    h, w = image_size
    reader = HumanCaptureReader(
        task=language(task),
        crop_size=None,
        image_size=(w, h),
        temporal={"target_length": robot_frames},  # the robot episodes' length at 10 Hz
    )
    rows: dict[str, list[float]] = {
        "episode_s": [],
        "episode_no_views_s": [],
        "frames": [],
        "write_s": [],
        "read_s": [],
    }
    try:
        for i in range(episodes):
            _, blind = timed(human.run, SEED + i, render=False)
            episode, seconds = timed(human.run, SEED + i)
            path = out / f"episode{i + 1:04d}.h5"
            _, write = timed(write_human_capture, path, episode)
            _, read = timed(reader.read, path)
            rows["episode_s"].append(seconds)
            rows["episode_no_views_s"].append(blind)
            rows["frames"].append(len(episode))
            rows["write_s"].append(write)
            rows["read_s"].append(read)
    finally:
        human.close()
    stages = reader.pipeline.times
    return rows, {k: (stages.seconds[k], stages.frames[k]) for k in stages.seconds}


def mean(values: list[float]) -> float:
    return statistics.fmean(values)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--image-size", type=int, nargs=2, default=(48, 64), metavar=("H", "W"))
    p.add_argument("--task", choices=("box_lift", "pick_place"), default="box_lift")
    p.add_argument("--smoke", action="store_true", help=f"seconds: {SMOKE}")
    a = p.parse_args()
    episodes, size = (
        (SMOKE["episodes"], SMOKE["image_size"]) if a.smoke else (a.episodes, a.image_size)
    )
    size = tuple(size)
    with tempfile.TemporaryDirectory(prefix="sim_human_") as tmp:
        robot = robot_side(a.task, episodes, size, Path(tmp))
        robot_frames = round(mean(robot["frames"]))
        human, stages = human_side(a.task, episodes, size, Path(tmp), robot_frames)
    rf, hf = mean(robot["frames"]), mean(human["frames"])
    print(f"{a.task}, {episodes} episode(s) from seed {SEED}, views {size[0]}x{size[1]}")
    print(f"  frames per episode: robot {rf:.0f} at 10 Hz, human {hf:.0f} at 30 Hz (recorder rate)")
    rows = [
        ("play an episode (physics, views)", "episode_s"),
        ("write it (robot HDF5 | recorder capture)", "write_s"),
        ("read + align it (the reader; frames decode lazily)", "read_s"),
    ]
    print(f"  {'per episode':48s} {'robot s':>8s} {'human s':>8s} {'human/robot':>12s}")
    for label, key in rows:
        r, h = mean(robot[key]), mean(human[key])
        print(f"  {label:48s} {r:8.2f} {h:8.2f} {h / r:11.2f}x")
    blind = mean(human["episode_no_views_s"])
    print(
        f"  human episode without its head views: {blind:.2f} s "
        f"({hf / blind:.0f} frames/s; with views {hf / mean(human['episode_s']):.0f} frames/s, "
        f"robot {rf / mean(robot['episode_s']):.0f} frames/s)"
    )
    print("  human alignment stages (frames/s):")
    for name, (seconds, frames) in stages.items():
        print(f"    {name:16s} {frames / seconds if seconds else float('inf'):10.0f}")


if __name__ == "__main__":
    main()
