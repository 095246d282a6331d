"""Benchmark: human-capture alignment throughput.

    python bench/align.py                 # 1 h of capture at 30 Hz (108k frames), defaults below
    python bench/align.py --hours 0.1 --hand-frames 100 --episodes 2   # quick

Measured in one run:
1. Body path without video (the reader's own `raw_capture_from_arrays` + `align_capture_body`:
   column-major parse, validity, gap filling, WebXR -> z-up, root frame, calibrated torso/arm
   poses, head yaw/pitch, base pose) on one hour of synthetic capture, frames/s; baseline: the
   same math frame by frame in a Python loop over a subset (ratio = vectorized / per-frame).
   Target: >= 20k frames/s.
2. Hand retargeting through `alignment.hands.HandRetargeter` (dex-retargeting's vector optimizer,
   one warm-started NLopt solve per frame and hand, on our XHand URDF), frames/s per hand and the
   projected time for the hour (both hands).
3. Whole-episode alignment (read capture + stereo probe, body, both hands with dex-retargeting,
   temporal resampling, action-semantic arrays, decoding + crop/resize of every stereo frame) of
   N episodes serially vs in a 2-process pool over episodes (alternating rounds, medians);
   speed-up = serial / parallel, with the CPU time and cores each mode obtained; then the real
   converter with HumanCaptureReader(workers=1) vs (workers=2).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# one BLAS/OpenMP thread per process (inherited by the pool's workers): the episode comparison
# measures process-level parallelism, not oversubscribed library threads on a 2-core machine
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np

from dexroam_train import geometry as geo
from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
from dexroam_train.data_adapters.alignment.embodiment import EmbodimentConfig
from dexroam_train.data_adapters.episode import LEFT_VIEW, RIGHT_VIEW
from dexroam_train.data_adapters.human_capture import (
    BODY_JOINTS,
    HumanCaptureReader,
    align_capture_body,
    capture_hand_joints,
    raw_capture_from_arrays,
)
from dexroam_train.data_adapters.synthetic import (
    DemonstratorParams,
    generate_human_captures,
    human_capture_arrays,
    simulate_task_motion,
)


def per_frame_body(arrays: dict, cfg: EmbodimentConfig, n: int) -> None:
    """Baseline: the body path written frame by frame (what a non-vectorized port would do)."""
    M = geo.make_pose(cfg.world_from_webxr, np.zeros(3))
    hips, chest = BODY_JOINTS.index("hips"), BODY_JOINTS.index("chest")
    cal = {c: k.joint_to_link for c, k in cfg.components.items()}
    yaw_prev = None
    for t in range(n):
        m = lambda a: M @ a.reshape(4, 4).T.astype(np.float64)
        pelvis = m(arrays["body"][t, hips])
        f = pelvis[:3, :3] @ cfg.pelvis_forward_axis
        x = np.array([f[0], f[1], 0.0]) / np.hypot(f[0], f[1])
        R = np.stack([x, np.cross([0, 0, 1.0], x), [0, 0, 1.0]], axis=1)
        H = np.linalg.inv(geo.make_pose(R, [pelvis[0, 3], pelvis[1, 3], 0.0]))
        _ = H @ m(arrays["body"][t, chest]) @ cal["torso"]
        _ = H @ m(arrays["left_hand"][t, 0]) @ cal["arm_left"]
        _ = H @ m(arrays["right_hand"][t, 0]) @ cal["arm_right"]
        head = H @ m(arrays["head"][t]) @ cal["head"]
        _ = np.clip(geo.yaw_pitch_of(head[:3, :3]), cfg.head_limits[:, 0], cfg.head_limits[:, 1])
        yaw = np.arctan2(R[1, 0], R[0, 0])
        if yaw_prev is not None:
            yaw = yaw_prev + geo.wrap_angle(yaw - yaw_prev)
        yaw_prev = yaw


def bench_body(hours: float, fps: float, baseline_frames: int, tile_minutes: float) -> dict:
    cfg = EmbodimentConfig.load("s1")
    params = DemonstratorParams(dropout_rate=0.1, dropout_max_frames=3)  # gaps get filled too
    tic = time.perf_counter()
    # a few minutes of synthetic capture, tiled to the requested length (generation is the slow
    # part here, not what is measured; the tiles' pose jumps do not change the cost)
    total = int(round(hours * 3600.0 * fps)) + 1
    chunk_s = min(hours * 3600.0, tile_minutes * 60.0)
    motion = simulate_task_motion("carry_box", duration_s=chunk_s, fps=fps, params=params, rng=0)
    chunk = human_capture_arrays(motion, params, rng=1, embodiment=cfg)
    reps = -(-total // len(motion))
    arrays = {}
    for key, value in chunk.items():
        if key == "timestamps":
            step = value[-1] + 1.0 / fps
            value = (value[None, :] + step * np.arange(reps)[:, None]).reshape(-1)
        else:
            value = np.concatenate([value] * reps, axis=0)
        arrays[key] = value[:total]
    gen_s = time.perf_counter() - tic
    T = total
    print(f"[body] generated {T} frames ({hours:g} h at {fps:g} Hz, {chunk_s / 60:.0f}-min tiles) "
          f"in {gen_s:.1f} s")
    meta: dict = {}
    tic = time.perf_counter()
    raw = raw_capture_from_arrays(arrays, meta)
    aligned = align_capture_body(raw, cfg)
    body_s = time.perf_counter() - tic
    assert aligned.torso.shape == (T, 4, 4) and np.isfinite(aligned.base_pose).all()
    gaps = sum(int((~v).sum()) for v in raw.valid.values())

    n = min(baseline_frames, T)
    tic = time.perf_counter()
    per_frame_body(arrays, cfg, n)
    loop_s = time.perf_counter() - tic
    fps_vec, fps_loop = T / body_s, n / loop_s
    print(f"[body] vectorized: {T} frames in {body_s:.2f} s = {fps_vec:,.0f} frames/s "
          f"({gaps} lost stream-frames filled) -> target >= 20,000: "
          f"{'PASS' if fps_vec >= 20000 else 'FAIL'}")
    print(f"[body] per-frame loop baseline: {n} frames in {loop_s:.2f} s = {fps_loop:,.0f} frames/s;"
          f" ratio {fps_vec / fps_loop:.0f}x")
    return {"arrays": arrays, "raw": raw, "cfg": cfg, "fps": fps_vec}


def bench_hands(raw, cfg, frames: int, total_frames: int) -> None:
    from dexroam_train.data_adapters.alignment.hands import HandRetargeter

    for side in ("left", "right"):
        tic = time.perf_counter()
        retargeter = HandRetargeter(side)
        build_s = time.perf_counter() - tic
        joints = capture_hand_joints(raw, side, cfg, slice(0, frames))
        tic = time.perf_counter()
        q = retargeter.retarget_sequence(joints, np.ones(frames, bool))
        s = time.perf_counter() - tic
        assert q.shape == (frames, 12)
        print(f"[hands] {side}: dex-retargeting ({retargeter.retargeting_type} optimizer, "
              f"warm-started) {frames} frames in {s:.2f} s = {frames / s:,.0f} frames/s "
              f"(build {build_s:.1f} s); the capture ({total_frames} frames) would take "
              f"{total_frames / (frames / s) / 60:.1f} min per hand on one core")


_READER: HumanCaptureReader | None = None


def _init_worker(kwargs: dict) -> None:
    """One reader per process; OpenCV's own thread pool off so that the comparison measures
    process-level parallelism (serial and parallel run with the same per-process settings)."""
    import cv2

    global _READER
    cv2.setNumThreads(1)
    _READER = HumanCaptureReader(**kwargs)
    _READER.retargeter_factory("left")  # build the retargeters once per process, untimed


def _warm(_: int) -> int:
    time.sleep(0.2)  # hold this worker so that the next task lands on another one
    return os.getpid()


def align_episode(path: str) -> tuple[int, float, float]:
    """Read + align one episode, build its arrays, decode every stereo frame; returns
    (frames, digest, CPU seconds this process spent on it, all its threads)."""
    assert _READER is not None
    cpu = time.process_time()
    total = 0.0
    frames = 0
    for ep in _READER.read(Path(path)):
        state, action = episode_to_arrays(ep, _READER.action_mode)
        for key in (LEFT_VIEW, RIGHT_VIEW):
            src = ep.images[key]
            for i in range(len(src)):
                total += float(src[i][0, 0, 0])
        total += float(state.sum() + action.sum())
        frames += len(ep)
    return frames, total, time.process_time() - cpu


def bench_parallel(episodes: int, fps: float, sbs: tuple[int, int], workers: int,
                   rounds: int = 2) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        paths = [str(p) for p in generate_human_captures(
            tmp, num_episodes=episodes, task="pick_place", seed=0, image_size=sbs, fps=fps)]
        kwargs = dict(stereo_size=sbs, temporal={"length_ratio": 1.75})
        _init_worker(kwargs)
        ctx = mp.get_context("spawn")
        serial_s, parallel_s, cpu_serial, cpu_parallel = [], [], [], []
        with ctx.Pool(workers, initializer=_init_worker, initargs=(kwargs,)) as pool:
            # every worker has finished its initializer (imports, retargeter builds) before timing
            while len(set(pool.map(_warm, range(workers), chunksize=1))) < workers:
                pass
            # alternating rounds: the load of a shared machine drifts, so neither mode always
            # runs at the busier moment; one episode per task keeps both workers busy
            for _ in range(rounds):
                tic = time.perf_counter()
                serial = [align_episode(p) for p in paths]
                serial_s.append(time.perf_counter() - tic)
                tic = time.perf_counter()
                parallel = pool.map(align_episode, paths, chunksize=1)
                parallel_s.append(time.perf_counter() - tic)
                assert [r[0] for r in serial] == [r[0] for r in parallel]
                assert np.allclose([r[1] for r in serial], [r[1] for r in parallel])
                cpu_serial.append(sum(r[2] for r in serial))
                cpu_parallel.append(sum(r[2] for r in parallel))
        frames = sum(r[0] for r in serial)
        s_med, p_med = float(np.median(serial_s)), float(np.median(parallel_s))
        print(f"[episodes] alignment only: {episodes} episodes, {frames} aligned frames, SBS "
              f"{sbs[0]}x{sbs[1]} -> 2 x 640x480, median of {rounds} alternating rounds: serial "
              f"{s_med:.1f} s ({frames / s_med:.1f} frames/s), {workers}-process pool (warm) "
              f"{p_med:.1f} s ({frames / p_med:.1f} frames/s); speed-up {s_med / p_med:.2f}x "
              f"(best rounds: {min(serial_s) / min(parallel_s):.2f}x)")
        cs, cp = float(np.median(cpu_serial)), float(np.median(cpu_parallel))
        print(f"[episodes] CPU time: serial {cs:.1f} s, pool {cp:.1f} s for the same work; cores "
              f"obtained: serial {cs / s_med:.2f}, pool {cp / p_med:.2f} of {workers}; speed-up = "
              f"cores ratio {(cp / p_med) / (cs / s_med):.2f} / CPU-time ratio {cp / cs:.2f} (ideal "
              f"{workers} / 1.00; a busy shared machine caps the cores ratio)")

        # the real converter: HumanCaptureReader(workers=N) reads ahead while the writer encodes
        from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset

        times = {}
        for n in (1, workers):
            tic = time.perf_counter()
            summary = write_lerobot_dataset(
                HumanCaptureReader(workers=n, **kwargs), Path(tmp) / f"out_w{n}", inputs=[tmp],
                repo_id="bench/human", fps=30, show_progress=False)
            times[n] = time.perf_counter() - tic
            del summary
        print(f"[episodes] full convert (python -m dexroam_train.convert path, incl. worker start-up "
              f"and retargeter builds): workers=1 {times[1]:.1f} s, workers={workers} "
              f"{times[workers]:.1f} s; speed-up {times[1] / times[workers]:.2f}x on "
              f"{os.cpu_count()} cores (load average now {os.getloadavg()[0]:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--baseline-frames", type=int, default=3000)
    ap.add_argument("--tile-minutes", type=float, default=5.0)
    ap.add_argument("--hand-frames", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--episode-fps", type=float, default=15.0)
    ap.add_argument("--sbs", type=int, nargs=2, default=(1920, 540),
                    help="side-by-side frame size of the episodes (the real ZED Mini is 3840 1080)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2, help="alternating serial/pool rounds")
    ap.add_argument("--parts", default="body,hands,episodes", help="comma-separated subset to run")
    args = ap.parse_args()

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared machine: "
          "timings scale with it)")
    parts = set(args.parts.split(","))
    if parts & {"body", "hands"}:
        body = bench_body(args.hours, args.fps, args.baseline_frames, args.tile_minutes)
        if "hands" in parts:
            bench_hands(body["raw"], body["cfg"], args.hand_frames, len(body["raw"].timestamps))
        del body
    if "episodes" in parts:
        bench_parallel(args.episodes, args.episode_fps, tuple(args.sbs), args.workers, args.rounds)


if __name__ == "__main__":
    main()
