"""Benchmark the distribution metrics at the paper's sizes: MMD and SWD on 4000 x 4000 samples in
56-D (target: both together under 2 s on the 2-core dev machine), against a straightforward
numpy/scipy implementation of the same formulas measured in the same run.

    python bench/metrics.py [--repeats 3] [--n 4000] [--dim 56]
    python bench/metrics.py --smoke     # seconds: CI runs it so that it cannot rot
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
from scipy.spatial.distance import cdist, pdist

from dexroam_train.eval import distribution as dist
from dexroam_train.eval import smoothness as sm

# --smoke: every measurement at a size that runs in seconds (its figures mean nothing there)
SMOKE = {"n": 200, "repeats": 1, "episodes": 4, "frames": 40}


def baseline_mmd(x: np.ndarray, y: np.ndarray) -> float:
    """The appendix formula written plainly: scipy distances, np.median, numpy exp."""
    b = float(np.median(pdist(np.concatenate([x, y]), "sqeuclidean")))

    def k(a, c):
        return np.exp(-cdist(a, c, "sqeuclidean") / (2 * b))

    return float(np.sqrt(max(k(x, x).mean() + k(y, y).mean() - 2 * k(x, y).mean(), 0.0)))


def baseline_swd(x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> float:
    """One direction at a time."""
    return float(np.mean([np.abs(np.sort(x @ t) - np.sort(y @ t)).mean() for t in theta]))


def best_of(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=4000)
    p.add_argument("--dim", type=int, default=56)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--episodes", type=int, default=40, help="per source, the stage protocol")
    p.add_argument("--frames", type=int, default=300, help="per episode")
    p.add_argument("--smoke", action="store_true", help=f"a seconds-long run: {SMOKE}")
    args = p.parse_args()
    if args.smoke:
        vars(args).update(SMOKE)
    rng = np.random.default_rng(0)
    x = rng.standard_normal((args.n, args.dim))
    y = rng.standard_normal((args.n, args.dim)) * 1.1 + 0.1
    theta = dist.random_directions(args.dim, dist.NUM_DIRECTIONS, np.random.default_rng(1))

    t_mmd, (mmd, b) = best_of(lambda: dist.mmd_rbf(x, y), args.repeats)
    t_mmd_1, _ = best_of(lambda: dist.mmd_rbf(x, y, threads=1), args.repeats)
    t_mmd_all, _ = best_of(lambda: dist.mmd_rbf(x, y, threads=os.cpu_count()), args.repeats)
    t_swd, swd = best_of(lambda: dist.sliced_wasserstein(x, y, directions=theta), args.repeats)
    t_base_mmd, mmd_ref = best_of(lambda: baseline_mmd(x, y), 1)
    t_base_swd, swd_ref = best_of(lambda: baseline_swd(x, y, theta), 1)
    total = t_mmd + t_swd
    print(
        f"samples: {args.n} x {args.n}, dim {args.dim}, {dist.NUM_DIRECTIONS} directions "
        f"(best of {args.repeats}); load average at start {os.getloadavg()[0]:.2f} on "
        f"{os.cpu_count()} cores, torch threads {torch.get_num_threads()}"
    )
    print(
        f"MMD  {t_mmd:7.3f} s   value {mmd:.6f} (bandwidth {b:.3f})   baseline {t_base_mmd:7.3f} s "
        f"value {mmd_ref:.6f}   speed-up {t_base_mmd / t_mmd:5.1f}x"
    )
    print(
        f"     MMD with 1 torch thread {t_mmd_1:.3f} s, with {os.cpu_count()} threads {t_mmd_all:.3f} s "
        f"(default picks by load)"
    )
    print(
        f"SWD  {t_swd:7.3f} s   value {swd:.6f}                       baseline {t_base_swd:7.3f} s "
        f"value {swd_ref:.6f}   speed-up {t_base_swd / t_swd:5.1f}x"
    )
    print(
        f"MMD + SWD: {total:.3f} s (target < 2 s: {'met' if total < 2.0 else 'NOT met'}); "
        f"|MMD - baseline| = {abs(mmd - mmd_ref):.2e}, |SWD - baseline| = {abs(swd - swd_ref):.2e}"
    )

    # The whole appendix protocol for one stage: 40 episodes x 300 frames per source.
    n_ep, n_fr = args.episodes, args.frames
    human = [rng.standard_normal((n_fr, args.dim)) + 0.2 for _ in range(n_ep)]
    robot = [rng.standard_normal((n_fr, args.dim)) for _ in range(n_ep)]
    t_stage, res = best_of(lambda: dist.compare_sources(human, robot, seed=0), 1)
    print(
        f"compare_sources (sampling, normalization, MMD, SWD, PCA; {res.n_per_source} per source): "
        f"{t_stage:.3f} s"
    )

    # Smoothness: 100 episodes x 29 channels x 300 frames at 30 Hz (2.5x the stage's episodes).
    n_sm = int(2.5 * n_ep)
    states = [np.cumsum(rng.standard_normal((n_fr, 53)) * 1e-3, axis=0) for _ in range(n_sm)]
    t_sm, _ = best_of(lambda: sm.dataset_smoothness(states, 30.0), 1)
    print(f"smoothness ({n_sm} episodes x 29 channels x {n_fr} frames): {t_sm:.3f} s")


if __name__ == "__main__":
    main()
