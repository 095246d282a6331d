"""Mixture loader throughput against stock LeRobotDataset + torch DataLoader on the same data.

    python bench/loader.py [--root DIR] [--batches 30] [--batch-size 8] [--workers 0] [--horizon 32]
    python bench/loader.py --smoke     # seconds: CI runs it so that it cannot rot

Without --root it writes a small dataset (robot + human episodes, 64x48 stereo video) first.
Both loaders decode the same stereo frames and action chunks (`delta_timestamps`); the stock
baseline is `DataLoader(LeRobotDataset(...), shuffle=True)`, the mixture loader is this project's
`MixtureDataset` + `MixtureSampler` (50/50 source weights, held-out validation episodes). The two
are timed alternately (which goes first alternates too), several rounds; the best round of each
and the median per-round ratio are printed.
Target: ratio >= 0.95. Then the item cache (`data.item_cache_mb`): a stream that draws each
training frame `--draws` times, through the mixture loader without and with it.
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

# --smoke: the whole benchmark at a size that runs in seconds (its figures mean nothing there)
SMOKE = {
    "batches": 2,
    "batch_size": 2,
    "horizon": 8,
    "rounds": 2,
    "episodes": 4,
    "length": 20,
    "draws": 2,
}


def _make_data(root: Path, episodes: int, length: int) -> Path:
    """Synthetic DexRoam HDF5 episodes through the project converter (what the tests'
    `make_dataset` fixture writes): robot then human episodes, 64x48 stereo video at 30 fps."""
    from dexroam_train.data_adapters.dexroam_hdf5 import (
        DexRoamHDF5Reader,
        synthetic_dexroam_arrays,
        write_dexroam_hdf5,
    )
    from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset

    sources = ["robot"] * (episodes // 2) + ["human"] * (episodes - episodes // 2)
    raw = root.parent / f"{root.name}_hdf5"
    task = "pick the can"
    converted = []
    for ep, source in enumerate(sources):
        path = write_dexroam_hdf5(
            raw / f"episode_{ep:03d}.hdf5",
            synthetic_dexroam_arrays(T=length, height=48, width=64, seed=ep),
        )
        converted += DexRoamHDF5Reader(source_tag=source, task=task).read(path)
    write_lerobot_dataset(
        converted,
        root,
        repo_id=f"test/{root.name}",
        fps=30,
        task=task,
        action_mode="relative",
        encode_workers=1,
        show_progress=False,
    )
    return root


def _time(loader_iter, batches: int) -> tuple[float, float]:
    """(samples per wall second, samples per CPU second of this process). The CPU figure is the
    robust one on a busy machine with workers=0 (decoding runs in this process)."""
    next(loader_iter)  # warm-up (opens the video files)
    t, c = time.perf_counter(), time.process_time()
    n = 0
    for _ in range(batches):
        b = next(loader_iter)
        n += b["action"].shape[0]
    return n / (time.perf_counter() - t), n / max(time.process_time() - c, 1e-9)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=None)
    ap.add_argument("--batches", type=int, default=30)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--horizon", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--length", type=int, default=120)
    ap.add_argument("--item-cache-mb", type=int, default=512)
    ap.add_argument("--draws", type=int, default=4, help="item cache: reads per frame")
    ap.add_argument("--smoke", action="store_true", help=f"a seconds-long run: {SMOKE}")
    a = ap.parse_args(argv)
    if a.smoke:
        vars(a).update(SMOKE)

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexroam_train.training import mixture

    tmp = None
    if a.root is None:
        tmp = Path(tempfile.mkdtemp(prefix="bench_loader_"))
        root = _make_data(tmp / "ds", a.episodes, a.length)
    else:
        root = Path(a.root)
    try:
        fps = LeRobotDataset(repo_id="bench/x", root=root, video_backend="pyav").fps
        stock_ds = LeRobotDataset(
            repo_id="bench/x",
            root=root,
            video_backend="pyav",
            delta_timestamps={"action": [k / fps for k in range(a.horizon)]},
        )
        stock = torch.utils.data.DataLoader(
            stock_ds, batch_size=a.batch_size, shuffle=True, num_workers=a.workers, drop_last=True
        )

        cat = mixture.build_catalog({"robot": [root], "human": [root]}, horizon=a.horizon)
        split = mixture.split_episodes(cat, {"robot": None, "human": None}, 1, 0, 0)
        ds = mixture.MixtureDataset(cat)
        frames = {s: ds.global_indices(e) for s, e in split.train.items()}
        sampler = mixture.MixtureSampler(frames, {"robot": 0.5, "human": 0.5}, seed=0)
        mix = mixture.make_train_loader(ds, sampler, a.batch_size, a.workers)

        def forever(loader):
            while True:
                yield from loader

        s_it, m_it = forever(stock), forever(mix)
        best_s = best_m = 0.0
        ratios, cpu_s, cpu_m = [], [], []
        for r in range(a.rounds):
            # alternate which loader goes first, so that load drifting on a busy machine hits both
            if r % 2 == 0:
                (s, cs), (m, cm) = _time(s_it, a.batches), _time(m_it, a.batches)
            else:
                (m, cm), (s, cs) = _time(m_it, a.batches), _time(s_it, a.batches)
            best_s, best_m = max(best_s, s), max(best_m, m)
            ratios.append(m / s)
            cpu_s.append(cs)
            cpu_m.append(cm)
            print(
                f"round {r}: stock {s:8.1f} samples/s ({cs:6.1f}/CPU-s)   mixture {m:8.1f} samples/s "
                f"({cm:6.1f}/CPU-s)   ratio {m / s:.3f}"
            )
        # The same indices through both datasets: the mixture's own overhead, independent of the
        # sampling order and of the batch-level noise of a busy machine.
        idx = list(
            itertools.islice(
                iter(mixture.MixtureSampler(frames, {"robot": 0.5, "human": 0.5}, seed=1)),
                a.batches * a.batch_size,
            )
        )
        per_item_s, per_item_m = [], []
        for _ in range(3):
            c = time.process_time()
            for i in idx:
                stock_ds[ds.locate(i)[1]]
            per_item_s.append(len(idx) / (time.process_time() - c))
            c = time.process_time()
            for i in idx:
                ds[i]
            per_item_m.append(len(idx) / (time.process_time() - c))
        print(
            f"\nsame {len(idx)} indices, items per CPU-second: stock {max(per_item_s):.1f}, "
            f"mixture {max(per_item_m):.1f}, ratio {max(per_item_m) / max(per_item_s):.3f}"
        )
        # data.item_cache_mb: a training stream that draws each training frame `--draws` times on
        # average (1500 steps of 8 over 5 robot demos of ~100 frames draws each ~24 times),
        # through the loader without and with the cache
        n_frames = sum(len(f) for f in frames.values())
        n_batches = max(1, a.draws * n_frames // a.batch_size)
        rates = {}
        for cache_mb in (0, a.item_cache_mb):
            kept = mixture.MixtureDataset(cat, item_cache_mb=cache_mb)
            stream = mixture.MixtureSampler(frames, {"robot": 0.5, "human": 0.5}, seed=2)
            loader = mixture.make_train_loader(kept, stream, a.batch_size, a.workers)
            rates[cache_mb] = _time(forever(loader), n_batches)
        (plain_s, plain_c), (kept_s, kept_c) = rates[0], rates[a.item_cache_mb]
        print(
            f"\nitem cache: {n_batches} batches drawing each of {n_frames} frames ~{a.draws}x: "
            f"without {plain_s:.1f} samples/s ({plain_c:.1f}/CPU-s), with {a.item_cache_mb} MiB "
            f"{kept_s:.1f} ({kept_c:.1f}/CPU-s): ratio {kept_s / plain_s:.2f} "
            f"({kept_c / plain_c:.2f} per CPU-second)"
        )
        print(
            f"\ndataset {root} ({len(stock_ds)} frames, stereo video, action chunks of {a.horizon})"
        )
        print(
            f"batch {a.batch_size}, workers {a.workers}, {a.batches} batches x {a.rounds} rounds (best of each)"
        )
        print(f"stock LeRobotDataset + DataLoader : {best_s:8.1f} samples/s")
        print(f"mixture loader                    : {best_m:8.1f} samples/s")
        print(
            f"ratio mixture / stock             : {best_m / best_s:.3f} best-of, "
            f"{float(np.median(ratios)):.3f} median of rounds   (target >= 0.95)"
        )
        if a.workers == 0:
            print(
                f"ratio per CPU-second (load-robust): {np.median(cpu_m) / np.median(cpu_s):.3f} "
                f"(mixture {np.median(cpu_m):.1f} vs stock {np.median(cpu_s):.1f} samples/CPU-s)"
            )
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
