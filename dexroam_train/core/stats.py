"""Normalization statistics of a converted dataset, computed over its frames.

openpi normalizes with quantiles of the training frames (its norm-stats tool); averaging
per-episode quantiles, which is what aggregating LeRobot's per-episode stats gives, is not a
quantile of the frames (a short episode counts as much as a long one, and the mean of per-episode
1 % points is not the 1 % point of their union). So every stat here comes from the frames
themselves, exactly:

- `min`, `max`, `mean`, `std` (population, ddof=0, as LeRobot), `count`;
- the quantiles in `QUANTILES` by `numpy.quantile(..., method="linear")` over every frame
  (no histogram, no sampling). The state and action columns of a dataset are small (53 + 56
  float32 per frame: about 440 MB for a million frames), so exact is affordable.

Used by the dataset writer (`meta/stats.json` of a new dataset), by the trainer (stats over the
training episodes only, per source and pooled) and by `python -m dexroam_train.core.stats ROOT`, which
recomputes a dataset's `meta/stats.json` after it was edited (e.g. by `lerobot-edit-dataset`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from dexroam_train.core import layout

QUANTILES: dict[str, float] = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
QUANTILE_METHOD = "linear"
FRAME_FEATURES: tuple[str, ...] = (layout.STATE_KEY, layout.ACTION_KEY)
# What `meta/dexroam.json` records about the stats, so a reader knows what the quantiles are.
STATS_DESCRIPTION = {
    "features": list(FRAME_FEATURES),
    "over": "every frame of the dataset",
    "quantiles": {name: q for name, q in QUANTILES.items()},
    "method": f"exact: numpy.quantile(frames, q, axis=0, method={QUANTILE_METHOD!r})",
    "std": "population (ddof=0)",
}


def frame_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """LeRobot-style stats of one feature from its (N, D) frames."""
    x = np.asarray(frames, dtype=np.float64)
    if x.ndim != 2 or len(x) == 0:
        raise ValueError(f"frame_stats needs (N, D) frames with N >= 1, got shape {x.shape}")
    qs = np.quantile(x, list(QUANTILES.values()), axis=0, method=QUANTILE_METHOD)
    out = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([len(x)], dtype=np.int64),
    }
    out.update({name: q for name, q in zip(QUANTILES, qs)})
    return out


def features_stats(frames: Mapping[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    return {feature: frame_stats(values) for feature, values in frames.items()}


def read_frames(
    root: str | Path,
    episodes: Iterable[int] | None = None,
    features: Sequence[str] = FRAME_FEATURES,
) -> dict[str, np.ndarray]:
    """The (N, D) frames of `features` of a LeRobot v3.0 dataset at `root`, for `episodes` (all
    when None), read from its `data/` parquet files (columns only, no video decoding)."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    files = sorted((Path(root) / "data").glob("*/*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}: no data/*/*.parquet files (not a LeRobot v3.0 dataset?)")
    wanted = None if episodes is None else sorted({int(e) for e in episodes})
    parts: dict[str, list[np.ndarray]] = {f: [] for f in features}
    for path in files:
        table = pq.read_table(path, columns=[*features, "episode_index"])
        if wanted is not None:
            table = table.filter(pc.is_in(table["episode_index"], value_set=_int_array(wanted)))
        if table.num_rows == 0:
            continue
        for feature in features:
            column = table[feature].combine_chunks()
            parts[feature].append(np.asarray(column.flatten()).reshape(table.num_rows, -1))
    out = {f: np.concatenate(p) if p else np.zeros((0, 0), np.float32) for f, p in parts.items()}
    if any(len(v) == 0 for v in out.values()):
        raise ValueError(
            f"{root}: no frames for episodes {wanted if wanted is not None else 'all'}"
        )
    return out


def _int_array(values: list[int]):
    import pyarrow as pa

    return pa.array(values, type=pa.int64())


def dataset_frame_stats(
    root: str | Path, episodes: Iterable[int] | None = None
) -> dict[str, dict[str, np.ndarray]]:
    return features_stats(read_frames(root, episodes))


def to_json(stats: Mapping[str, Mapping[str, np.ndarray]]) -> dict:
    return {f: {k: np.asarray(v).tolist() for k, v in s.items()} for f, s in stats.items()}


def write_dataset_stats(root: str | Path, stats: Mapping[str, Mapping[str, np.ndarray]]) -> Path:
    """Replace the entries of `stats` in `root/meta/stats.json` (other features, e.g. LeRobot's
    image stats, are kept) and record what the quantiles are in `meta/dexroam.json`."""
    meta = Path(root) / "meta"
    stats_path = meta / "stats.json"
    current = json.loads(stats_path.read_text()) if stats_path.exists() else {}
    current.update(to_json(stats))
    tmp = stats_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(current, indent=4))
    tmp.replace(stats_path)
    info_path = meta / "dexroam.json"
    if info_path.exists():
        info = json.loads(info_path.read_text())
        info["stats"] = STATS_DESCRIPTION
        info_path.write_text(json.dumps(info, indent=2))
    return stats_path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m dexroam_train.core.stats",
        description="Recompute a converted dataset's meta/stats.json (state and action: exact "
        "quantiles, min/max/mean/std over every frame), e.g. after lerobot-edit-dataset.",
    )
    parser.add_argument("root", type=Path, help="LeRobot v3.0 dataset directory")
    args = parser.parse_args(argv)
    try:
        stats = dataset_frame_stats(args.root)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    path = write_dataset_stats(args.root, stats)
    count = int(stats[layout.STATE_KEY]["count"][0])
    print(f"wrote {path}: {', '.join(stats)} over {count} frames ({STATS_DESCRIPTION['method']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
