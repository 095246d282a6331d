"""Benchmark: hand retargeting speed (frames/s per hand), numpy objective vs dex-retargeting's own.

    python bench/hands.py                  # the recorder fixtures, 3 repeats
    python bench/hands.py --repeats 1 --synthetic-frames 300
    python bench/hands.py --smoke          # seconds: CI runs it so that it cannot rot

Per side, on the recorder fixtures shipped with the tests (wrist-local key points of every frame,
one warm-started SLSQP solve per frame, reset per episode): frames/s with the default numpy
objective and with dex-retargeting's torch objective (the baseline, same run), their ratio, and
the largest joint difference between the two (degrees). Optionally a longer known-answer
trajectory (`keypoints_from_xhand`) with its mean fingertip error.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per hand: what a converter worker gets

import h5py
import numpy as np

from dexroam_train.data_adapters.alignment import hands as H

FIXTURES = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "dexroam_capture"
# --smoke: every path of the benchmark in seconds (its figures mean nothing there)
SMOKE = {"repeats": 1, "synthetic_frames": 10}


def fixture_keypoints(side: str) -> list[np.ndarray]:
    episodes = []
    for path in sorted(FIXTURES.glob("episode*.h5")):
        with h5py.File(path, "r") as f:
            episodes.append(H.wrist_local_keypoints(f[f"body/{side}_hand_matrices_f32"][()], side))
    return episodes


def timed(retargeter: H.HandRetargeter, episodes: list[np.ndarray], repeats: int):
    best, out = float("inf"), None
    for _ in range(repeats):
        tic = time.perf_counter()
        out = [retargeter.retarget_sequence(kp) for kp in episodes]
        best = min(best, time.perf_counter() - tic)
    return sum(len(kp) for kp in episodes) / best, np.concatenate(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="best of N")
    ap.add_argument("--synthetic-frames", type=int, default=0, help="also a known-answer run")
    ap.add_argument("--smoke", action="store_true", help=f"a seconds-long run: {SMOKE}")
    args = ap.parse_args()
    if args.smoke:
        vars(args).update(SMOKE)
    for side in H.SIDES:
        episodes = fixture_keypoints(side)
        n = sum(len(kp) for kp in episodes)
        fast, q_fast = timed(H.HandRetargeter(side), episodes, args.repeats)
        ref, q_ref = timed(H.HandRetargeter(side, objective="torch"), episodes, args.repeats)
        diff = np.rad2deg(np.abs(q_fast - q_ref)).max()
        print(
            f"[hands] {side}: {len(episodes)} fixture episodes, {n} frames: numpy objective "
            f"{fast:,.0f} frames/s, dex-retargeting torch objective {ref:,.0f} frames/s, "
            f"ratio {fast / ref:.1f}x; max joint difference {diff:.2e} deg"
        )
        if args.synthetic_frames:
            res = H.time_retargeting(side, frames=args.synthetic_frames)
            print(
                f"[hands] {side}: known-answer trajectory, {int(res['frames'])} frames: "
                f"{res['frames_per_second']:,.0f} frames/s, mean fingertip error "
                f"{res['tip_error_mm']:.2f} mm"
            )


if __name__ == "__main__":
    main()
