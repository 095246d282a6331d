"""Benchmark: converting DexRoam recorder captures (source=human_capture), per stage and end to end.

    python bench/align.py                      # 2 captures of 2 minutes at 30 fps, HD1080 JPEG
    python bench/align.py --minutes 0.5 --captures 2 --stage-frames 300   # quick
    python bench/align.py --smoke              # seconds: CI runs it so that it cannot rot

Measured in one run on synthetic recorder files (data_adapters.synthetic: 3840x1080 side-by-side
JPEGs with the recorder's colour quirk, 30 Hz poses; `--distinct-frames` different images are
encoded and cycled so that generating hours of capture stays cheap):
1. frames/s per stage on one capture: decode (JPEG -> true RGB, split, 1280x720 center crop,
   640x480 resize, both views), embodiment (reading + checking the pose datasets, gap filling,
   root frame, chassis, torso/arm/head), hands (both XHand retargeters, dex-retargeting vector
   optimizer, built beforehand), temporal (resampling to N_r = N_h / speed_factor), write (both
   views encoded to mp4 from decoded frames, with LeRobot's image statistics);
2. end to end, `python -m dexroam_train.convert source=human_capture` on the whole directory
   (LeRobot v3.0 dataset written; not resampled unless --speed-factor, as the public alignment's
   default), single process (workers=1) and with episodes in parallel (workers=N), frames/s of
   captured frames; ratio = parallel / single process.
Target: >= 60 captured frames/s end to end with 2 workers on 2 cores. The machine may be shared:
the load average is printed, and the single-process run also reports its CPU time per frame and
the rate that CPU cost gives on 2 cores of its own.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one library thread per process: process-level parallelism

import numpy as np  # noqa: E402  (after the thread settings above)

SPEED_FACTOR = 1 / 1.75  # the human is ~1.75x faster than the teleoperated robot (paper)
# --smoke: the whole benchmark at a size that runs in seconds (its figures mean nothing there)
SMOKE = {"captures": 2, "minutes": 0.01, "distinct_frames": 2, "stage_frames": 6}


def generate(
    out: Path, captures: int, minutes: float, distinct: int, size: tuple[int, int]
) -> list[Path]:
    from dexroam_train.data_adapters.synthetic.recorder import generate_human_captures

    return generate_human_captures(
        out,
        num_episodes=captures,
        task="pick_place",
        seed=0,
        image_size=size,
        fps=30.0,
        duration_s=60.0 * minutes,
        distinct_frames=distinct,
    )


def rate(frames: int, seconds: float) -> str:
    return f"{frames / seconds:9.1f} frames/s ({frames} frames in {seconds:.2f} s)"


def stage_rates(path: Path, frames: int) -> dict[str, float]:
    """frames/s of each stage on (the first `frames` frames of) one capture."""
    from dexroam_train.data_adapters.frames import encode_view
    from dexroam_train.data_adapters.human_capture import HumanCaptureReader
    from dexroam_train.data_adapters.lerobot_builder import VideoSettings

    import lerobot.datasets.compute_stats  # noqa: F401  (imported once by the writer, not counted)

    reader = HumanCaptureReader(default_task="t", temporal={"speed_factor": SPEED_FACTOR})
    embodiment, hands, temporal, _ = reader.pipeline.stages
    hands.retargeters()  # build once (URDF + optimizers), not counted
    out: dict[str, float] = {}

    tic = time.perf_counter()
    capture = reader.read_capture(path)
    episode = embodiment(capture, None)
    out["embodiment"] = len(capture) / (time.perf_counter() - tic)
    n = min(frames, len(capture))

    tic = time.perf_counter()
    pairs = [(capture.frames.view(i, 0), capture.frames.view(i, 1)) for i in range(n)]
    views = [np.stack([p[w] for p in pairs]) for w in (0, 1)]
    out["decode"] = n / (time.perf_counter() - tic)

    short = capture_window(capture, n)
    tic = time.perf_counter()
    hands(short, embodiment(short, None))
    out["hands"] = n / (time.perf_counter() - tic)

    tic = time.perf_counter()
    temporal(capture, episode)
    out["temporal"] = len(capture) / (time.perf_counter() - tic)

    video = VideoSettings()
    tmp = Path(tempfile.mkdtemp())
    try:
        from concurrent.futures import ThreadPoolExecutor

        tic = time.perf_counter()
        with ThreadPoolExecutor(2) as pool:  # both views in parallel, as the writer does
            futs = [
                pool.submit(encode_view, v, tmp / f"{k}.mp4", 30, v.shape[1:3], video)
                for k, v in enumerate(views)
            ]
            [f.result() for f in futs]
        out["write"] = n / (time.perf_counter() - tic)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        capture.frames.close()
    return out


def capture_window(capture, n: int):
    """The first n frames of a capture (same object type, so the stages run unchanged)."""
    import dataclasses

    return dataclasses.replace(
        capture,
        time_ns=capture.time_ns[:n],
        joints={k: v[:n] for k, v in capture.joints.items()},
        head=capture.head[:n],
        hands={k: v[:n] for k, v in capture.hands.items()},
        frame_index=capture.frame_index[:n],
    )


def convert_dir(
    inp: Path, out: Path, workers: int, speed_factor: float | None
) -> tuple[int, float]:
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from dexroam_train.convert import run

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="dexroam_train.conf", version_base="1.3"):
        cfg = compose(
            config_name="convert",
            overrides=[
                "source=human_capture",
                f"input={inp}",
                f"output={out}",
                "progress=false",
                "overwrite=true",
                f"workers={workers}",
                'task="pick up the cup"',
                *([f"source.reader.temporal.speed_factor={speed_factor}"] if speed_factor else []),
            ],
        )
    cpu0 = _cpu_seconds()
    tic = time.perf_counter()
    summary = run(cfg)
    seconds = time.perf_counter() - tic
    cpu = _cpu_seconds() - cpu0
    frames = sum(int(r["original_length"]) for r in _rows(out))
    print(f"    {summary}".replace("\n", "\n    "))
    if workers == 1:  # workers are children of the fork server: not in this process's rusage
        print(
            f"    CPU time {cpu:.1f} s (all threads): {1000 * cpu / frames:.1f} ms per captured "
            f"frame -> {2 * frames / cpu:.1f} frames/s if 2 cores were all ours"
        )
    return frames, seconds


def _cpu_seconds() -> float:
    """User + system CPU time of this process (all threads) and its finished children."""
    import resource

    own, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _rows(root: Path) -> list[dict]:
    from dexroam_train.data_adapters.lerobot_records import read_episode_metadata

    return read_episode_metadata(root)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--captures", type=int, default=2)
    ap.add_argument("--minutes", type=float, default=2.0, help="length of each capture")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--distinct-frames", type=int, default=90)
    ap.add_argument("--stage-frames", type=int, default=600, help="frames for decode/hands/write")
    ap.add_argument("--sbs", type=int, nargs=2, default=(3840, 1080), metavar=("W", "H"))
    ap.add_argument(
        "--speed-factor",
        type=float,
        default=None,
        help="end to end: resample to N_h / speed_factor (default: no resampling, the "
        "public alignment's default; 0.571 = the robot's ~1.75x longer episodes)",
    )
    ap.add_argument(
        "--input",
        type=Path,
        default=None,
        help="a folder of recorder captures to measure instead of synthetic ones",
    )
    ap.add_argument("--dir", type=Path, default=None, help="work folder (default: a temp dir)")
    ap.add_argument("--smoke", action="store_true", help=f"a seconds-long run: {SMOKE}")
    args = ap.parse_args()
    if args.smoke:
        vars(args).update(SMOKE)
    import cv2

    cv2.setNumThreads(1)
    work = args.dir or Path(tempfile.mkdtemp(prefix="bench-align-"))
    try:
        print(
            f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; captures: {args.captures} x {args.minutes} min at "
            f"30 fps, side-by-side {args.sbs[0]}x{args.sbs[1]} JPEG -> 2 x 640x480 views"
        )
        captures = work / "captures"
        if args.input is not None:  # real recorder files instead of synthetic ones
            captures = args.input
            paths = sorted(p for p in captures.rglob("episode*.h5") if p.name.count(".") == 1)
            print(f"using {len(paths)} recorder files under {captures}")
        else:
            tic = time.perf_counter()
            paths = generate(
                captures, args.captures, args.minutes, args.distinct_frames, tuple(args.sbs)
            )
            print(f"generated {len(paths)} recorder files in {time.perf_counter() - tic:.1f} s")

        print("\n1. per stage, one capture (single process)")
        rates = stage_rates(paths[0], args.stage_frames)
        for name in ("decode", "embodiment", "hands", "temporal", "write"):
            print(f"  {name:<11}{rates[name]:10.1f} frames/s")
        serial_est = 1.0 / sum(1.0 / r for r in rates.values())
        print(f"  all stages in sequence: {serial_est:.1f} frames/s (one core)")

        resampling = (
            f"resampled to N_h / {args.speed_factor}" if args.speed_factor else "not resampled"
        )
        print(
            f"\n2. end to end: python -m dexroam_train.convert source=human_capture ({resampling})"
        )
        f1, s1 = convert_dir(captures, work / "ds_single", 1, args.speed_factor)
        print(f"  single process (workers=1): {rate(f1, s1)}")
        fn, sn = convert_dir(captures, work / "ds_parallel", args.workers, args.speed_factor)
        print(f"  episodes in parallel (workers={args.workers}): {rate(fn, sn)}")
        print(f"  load average now {os.getloadavg()[0]:.1f} (other processes share the cores)")
        print(
            f"  parallel / single process = {(fn / sn) / (f1 / s1):.2f}x; target >= 60 frames/s: "
            f"{'met' if fn / sn >= 60 else 'NOT met'}"
        )
    finally:
        if args.dir is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
