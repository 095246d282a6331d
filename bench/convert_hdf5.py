"""Benchmark: DexRoam HDF5 -> LeRobot v3.0, ours vs LeRobot's default add_frame/save_episode path.

    python bench/convert_hdf5.py                       # 10 episodes x 300 frames, stereo 640x480
    python bench/convert_hdf5.py --episodes 2 --frames 60 --height 240 --width 320   # quick
    python bench/convert_hdf5.py --smoke               # seconds: CI runs it so that it cannot rot

Both paths read the same synthetic HDF5 files through the same `DexRoamHDF5Reader` and the same
action-semantic stage, in the same run; only the writing differs:
- ours: `write_lerobot_dataset` (frames streamed into one PyAV encoder per view, views encoded in
  parallel threads, h264 `ultrafast` GOP 2 by default; `--vcodec libsvtav1` for LeRobot's codec);
- LeRobot default: `LeRobotDataset.create(...)` with its defaults (libsvtav1, synchronous PNG
  writes), `add_frame` per frame, `save_episode` per episode (PNG -> mp4 in 2 processes).
Prints stereo frames/s for both and the ratio. Both outputs are read back once with stock
`LeRobotDataset(video_backend="pyav")` to check they are valid.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np

from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
from dexroam_train.data_adapters.dexroam_hdf5 import IMAGE_KEYS as HDF5_IMAGE_KEYS
from dexroam_train.data_adapters.dexroam_hdf5 import (
    DexRoamHDF5Reader,
    synthetic_dexroam_arrays,
    write_dexroam_hdf5,
)
from dexroam_train.core.dataset_meta import SOURCE_FEATURE
from dexroam_train.data_adapters.lerobot_builder import VideoSettings
from dexroam_train.data_adapters.lerobot_records import dataset_features
from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset
from dexroam_train.core.layout import ACTION_DIM, ACTION_KEY, IMAGE_KEYS, STATE_KEY, source_id

TASK = "pick up the cup and place it on the tray"
# --smoke: the whole benchmark at a size that runs in seconds (its figures mean nothing there)
SMOKE = {"episodes": 1, "frames": 8, "height": 48, "width": 64}


def cpu_seconds() -> float:
    """CPU time of this process (all threads) and its finished children (LeRobot encodes in
    worker processes): on a busy machine wall-clock rates depend on the load, CPU time
    per frame does not."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def load_average() -> str:
    try:
        return "%.1f %.1f %.1f" % os.getloadavg()
    except OSError:
        return "n/a"


def make_inputs(root: Path, episodes: int, frames: int, height: int, width: int) -> list[Path]:
    """Synthetic episodes; images are generated once at small size per episode and tiled, so that
    generating 10 x 300 stereo 640x480 frames takes seconds, not minutes."""
    paths = []
    for e in range(episodes):
        arrays = synthetic_dexroam_arrays(T=frames, height=8, width=8, seed=e)
        rng = np.random.default_rng(e)
        # smooth random blobs (camera-like, not white noise, which no codec compresses)
        import cv2

        coarse = rng.integers(0, 256, (max(1, height // 24), max(1, width // 24), 3), np.uint8)
        base = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
        for key in HDF5_IMAGE_KEYS.values():
            video = np.empty((frames, height, width, 3), dtype=np.uint8)
            for k in range(frames):  # a moving textured scene: realistic work for the encoder
                video[k] = np.roll(base, shift=(2 * k, 3 * k), axis=(0, 1))
                video[k, : height // 4, : width // 4] = (k * 5) % 256
            arrays[key] = video
            base = np.roll(base, 7, axis=1)  # right view differs from left
        paths.append(write_dexroam_hdf5(root / f"episode_{e:04d}.hdf5", arrays))
    return paths


def run_ours(inputs: list[Path], out: Path, fps: int, video: VideoSettings) -> tuple[float, int]:
    t0 = time.perf_counter()
    summary = write_lerobot_dataset(
        DexRoamHDF5Reader(),
        out,
        inputs=inputs,
        repo_id="bench/ours",
        fps=fps,
        task=TASK,
        video=video,
        show_progress=False,
    )
    return time.perf_counter() - t0, summary.frames


def run_lerobot_default(inputs: list[Path], out: Path, fps: int) -> tuple[float, int]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    t0 = time.perf_counter()
    reader = DexRoamHDF5Reader()
    ds = None
    frames = 0
    for path in inputs:
        episode = reader.read(path)[0]
        state, action = episode_to_arrays(episode)
        if ds is None:
            h, w = episode.images[IMAGE_KEYS[0]][0].shape[:2]
            ds = LeRobotDataset.create(
                "bench/lerobot",
                fps,
                dataset_features((h, w)),
                root=out,
                robot_type="astribot_s1_xhand",
                use_videos=True,
            )
        source = np.array([source_id(episode.source)], dtype=np.int64)  # as our writer tags it
        for i in range(len(episode)):
            frame = {STATE_KEY: state[i], ACTION_KEY: action[i], SOURCE_FEATURE: source}
            frame["task"] = TASK
            for key in IMAGE_KEYS:
                frame[key] = episode.images[key][i]
            ds.add_frame(frame)
        ds.save_episode()
        frames += len(episode)
    ds.finalize()
    return time.perf_counter() - t0, frames


def check_readable(root: Path, repo_id: str, fps: int) -> int:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(
        repo_id,
        root=root,
        video_backend="pyav",
        delta_timestamps={ACTION_KEY: [k / fps for k in range(32)]},
    )
    item = ds[len(ds) // 2]
    assert item[IMAGE_KEYS[0]].shape[0] == 3 and item[ACTION_KEY].shape == (32, ACTION_DIM)
    return len(ds)


def measure(label: str, convert, out: Path, repo_id: str, fps: int) -> tuple[float, float]:
    """Run one conversion path, print its rate, check its output reads back; returns
    (stereo frames/s, cpu seconds)."""
    c0 = cpu_seconds()
    seconds, frames = convert(out)
    cpu = cpu_seconds() - c0
    rate = frames / seconds
    print(
        f"{label}: {frames} stereo frames in {seconds:.1f} s = {rate:.1f} stereo frames/s "
        f"({cpu / frames * 1e3:.1f} cpu-ms per stereo frame)"
    )
    check_readable(out, repo_id, fps)
    return rate, cpu


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--vcodec", default="h264", help="our codec (h264 | hevc | libsvtav1)")
    p.add_argument("--preset", default=None, help="our encoder preset (default: h264 ultrafast)")
    p.add_argument("--skip-baseline", action="store_true")
    p.add_argument("--workdir", type=Path, default=None, help="default: a temporary directory")
    p.add_argument("--smoke", action="store_true", help=f"a seconds-long run: {SMOKE}")
    args = p.parse_args(argv)
    if args.smoke:
        vars(args).update(SMOKE)

    work = Path(tempfile.mkdtemp(prefix="dexroam-bench-", dir=args.workdir))
    try:
        t0 = time.perf_counter()
        inputs = make_inputs(work / "hdf5", args.episodes, args.frames, args.height, args.width)
        size_gb = sum(f.stat().st_size for f in inputs) / 1e9
        print(
            f"generated {args.episodes} x {args.frames} stereo {args.width}x{args.height} "
            f"frames ({size_gb:.2f} GB HDF5) in {time.perf_counter() - t0:.1f} s"
        )
        import lerobot.datasets.lerobot_dataset  # noqa: F401 - import cost outside the timings

        preset = (
            args.preset
            if args.preset is not None
            else ("ultrafast" if args.vcodec in ("h264", "hevc") else 12)
        )
        video = VideoSettings(vcodec=args.vcodec, preset=preset)
        print(f"load average before: {load_average()} (cpu cores: {os.cpu_count()})")
        ours_fps, ours_cpu = measure(
            f"ours ({args.vcodec}, preset {preset}, gop {video.gop})",
            lambda out: run_ours(inputs, out, args.fps, video),
            work / "ours",
            "bench/ours",
            args.fps,
        )
        if args.skip_baseline:
            return
        base_fps, base_cpu = measure(
            "lerobot add_frame/save_episode (its defaults: libsvtav1, PNG frames)",
            lambda out: run_lerobot_default(inputs, out, args.fps),
            work / "lerobot",
            "bench/lerobot",
            args.fps,
        )
        print(
            f"ratio ours / lerobot default: {ours_fps / base_fps:.2f}x wall-clock, "
            f"{base_cpu / ours_cpu:.2f}x cpu time; load average after: {load_average()}"
        )
        sys.stdout.flush()
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
