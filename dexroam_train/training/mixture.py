"""The mixture loader: several stock `LeRobotDataset`s, per-source sampling weights, deterministic
episode budgets, held-out validation episodes, resumable episode-aware sampling.

Pieces, each small:
- `EpisodeCatalog`   every episode of every root with its source ("robot"/"human"), task, frames.
- `split_episodes`   held-out robot validation episodes (fixed by `val_seed`, independent of the
                     budget) and the training budget per source (nested: for one seed the 10
                     episodes are a subset of the 25, which are a subset of the 50).
- `MixtureDataset`   global index -> the stock dataset's item (action chunk of `horizon` steps with
                     `action_is_pad` from `delta_timestamps`) + `source_id` (int64).
- `MixtureSampler`   an infinite, counter-based stream of indices: sample i's source is drawn with
                     the source weights, its frame comes from a per-source shuffled epoch over the
                     training episodes only. The stream is a pure function of (seed, position), so
                     the sampler's whole state is the number of samples consumed; resuming skips to
                     that position. DDP ranks take interleaved positions of the one global stream.
- `training_stats`   per-source (or pooled) normalization stats over the frames of the training
                     episodes only (exact quantiles, `dexroam_train.core.stats`).
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from dexroam_train.core import layout
from dexroam_train.core.dataset_meta import DexroamDatasetMetadata
from dexroam_train.core.split_record import SplitRecord
from dexroam_train.core.stats import features_stats, read_frames

logger = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------------
# Catalog of episodes
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EpisodeRef:
    dataset: int  # index into the mixture's dataset list
    episode_index: int  # the episode's index inside its dataset
    source: str
    start: int  # absolute frame index in its dataset (dataset_from_index)
    stop: int  # exclusive
    task: str = ""

    @property
    def length(self) -> int:
        return self.stop - self.start

    @property
    def key(self) -> str:
        return f"{self.dataset}:{self.episode_index}"


@dataclass
class EpisodeCatalog:
    """Episodes of all datasets, by source. `datasets[i]` is a stock LeRobotDataset."""

    datasets: list[Any]
    roots: list[Path]
    episodes: dict[str, list[EpisodeRef]] = field(default_factory=dict)

    def of(self, source: str) -> list[EpisodeRef]:
        return self.episodes.get(source, [])


def open_dataset(root: Path, horizon: int, video_backend: str = "pyav") -> Any:
    """A stock LeRobotDataset whose `action` is a chunk of `horizon` steps (with `action_is_pad`)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise FileNotFoundError(f"{root}: not a LeRobot dataset (missing meta/info.json)")
    meta = LeRobotDatasetMetadata(repo_id=f"local/{root.name}", root=root)
    for key in (layout.STATE_KEY, layout.ACTION_KEY):
        if key not in meta.features:
            raise KeyError(
                f"{root}/meta/info.json: feature {key!r} missing (have {sorted(meta.features)})"
            )
    delta = {layout.ACTION_KEY: [k / meta.fps for k in range(horizon)]}
    return LeRobotDataset(
        repo_id=f"local/{root.name}", root=root, delta_timestamps=delta, video_backend=video_backend
    )


def build_catalog(
    roots_by_source: Mapping[str, Sequence[str | Path]],
    mixed_roots: Sequence[str | Path] = (),
    horizon: int = 32,
    video_backend: str = "pyav",
) -> EpisodeCatalog:
    """Open every root once. A root listed under a source contributes that source's episodes (their
    source read by `DexroamDatasetMetadata` from LeRobot's own columns; a dataset without source
    tags counts as the one source it is listed under); a dataset holding both sources is listed
    once in `mixed_roots` (the trainer's preflight refuses one listed under both)."""
    wanted: dict[Path, set[str]] = {}
    order: list[Path] = []
    for source, roots in roots_by_source.items():
        layout.source_id(source)  # validates the name
        for r in roots or []:
            p = Path(r).expanduser().resolve()
            if p not in wanted:
                wanted[p] = set()
                order.append(p)
            wanted[p].add(source)
    for r in mixed_roots or []:
        p = Path(r).expanduser().resolve()
        if p not in wanted:
            wanted[p] = set()
            order.append(p)
        wanted[p].update(layout.SOURCES)

    cat = EpisodeCatalog(datasets=[], roots=[], episodes={s: [] for s in layout.SOURCES})
    for d, root in enumerate(order):
        sources = wanted[root]
        # a dataset listed under one source only says what its untagged episodes are
        meta = DexroamDatasetMetadata(
            root, default_source=next(iter(sources)) if len(sources) == 1 else None
        )
        episodes = meta.episodes  # every episode's source, or an error naming the episode
        cat.datasets.append(open_dataset(root, horizon, video_backend))
        cat.roots.append(root)
        for ep in episodes:
            if ep.source in sources:
                cat.episodes[ep.source].append(
                    EpisodeRef(d, ep.index, ep.source, ep.start, ep.stop, ep.task)
                )
    return cat


# ----------------------------------------------------------------------------------------------
# Budgets and the validation split
# ----------------------------------------------------------------------------------------------
@dataclass
class Split:
    train: dict[str, list[EpisodeRef]]
    val: list[EpisodeRef]

    def describe(self) -> dict[str, Any]:
        return {
            "train": {s: [e.key for e in eps] for s, eps in self.train.items()},
            "val": [e.key for e in self.val],
        }


def split_record(catalog: EpisodeCatalog, split: Split) -> SplitRecord:
    """The split as saved with checkpoints: dataset roots and (dataset, episode) pairs."""
    return SplitRecord(
        datasets=tuple(str(r) for r in catalog.roots),
        train={
            s: tuple((e.dataset, e.episode_index) for e in eps) for s, eps in split.train.items()
        },
        val=tuple((e.dataset, e.episode_index) for e in split.val),
    )


def _take(episodes: list[EpisodeRef], n: int | None, seed: int, what: str) -> list[EpisodeRef]:
    """The first n of a seeded permutation (so budgets are nested), returned in catalog order."""
    if n is None:
        return list(episodes)
    if n < 0:
        raise ValueError(f"{what}: budget must be >= 0, got {n}")
    if n > len(episodes):
        raise ValueError(f"{what}={n} but only {len(episodes)} episodes are available")
    perm = np.random.default_rng(seed).permutation(len(episodes))
    keep = sorted(perm[:n].tolist())
    return [episodes[i] for i in keep]


def _task_seed(seed: int, task: str) -> int:
    """A stable per-task stream of `seed` (Python's hash() is salted per process)."""
    return seed * 7919 + int.from_bytes(hashlib.sha256(task.encode()).digest()[:4], "little")


def _take_per_task(
    episodes: list[EpisodeRef], n: int | None, seed: int, what: str
) -> list[EpisodeRef]:
    """`_take` within each task (n per task; nested and deterministic per task), catalog order."""
    by_task: dict[str, list[EpisodeRef]] = {}
    for e in episodes:
        by_task.setdefault(e.task, []).append(e)
    keep = {
        e.key
        for task, eps in by_task.items()
        for e in _take(eps, n, _task_seed(seed, task), f"{what} (task {task!r})")
    }
    return [e for e in episodes if e.key in keep]


def split_episodes(
    catalog: EpisodeCatalog,
    budgets: Mapping[str, int | None],
    num_val_episodes: int,
    val_seed: int,
    seed: int,
    per_task: bool = False,
) -> Split:
    """Validation episodes (robot, by `val_seed`) and the training budgets per source. With
    `per_task` (the paper's "50 human demos per task") every count applies to each task: the
    budgets and the validation hold-out are drawn task by task."""
    robot = catalog.of("robot")
    take = _take_per_task if per_task else _take
    if not per_task and num_val_episodes > len(robot):
        raise ValueError(
            f"data.robot.num_val_episodes={num_val_episodes} but only {len(robot)} robot episodes exist "
            f"in {[str(r) for r in catalog.roots]} (validation needs held-out robot episodes)"
        )
    val = take(robot, num_val_episodes, val_seed, "data.robot.num_val_episodes")
    val_keys = {e.key for e in val}
    pool = {
        "robot": [e for e in robot if e.key not in val_keys],
        "human": list(catalog.of("human")),
    }
    # Each source gets its own stream of the seed so that changing one budget leaves the other alone.
    train = {
        s: take(
            pool[s], budgets.get(s), seed * 1009 + layout.source_id(s), f"data.{s}.num_episodes"
        )
        for s in layout.SOURCES
    }
    return Split(train=train, val=val)


# ----------------------------------------------------------------------------------------------
# Dataset and sampler
# ----------------------------------------------------------------------------------------------
class ItemCache:
    """Items kept in memory as they are first read, up to `limit_mb` (0: off). The sampler draws
    each frame of a small dataset many times (1500 steps of 8 over 5 episodes of 100 frames: ~24
    reads a frame), and most of a read is decoding one video frame, so a kept item saves the
    repeats. It never evicts: a random stream over data larger than the cache would hit a
    least-recently-used cache as rarely as this one. Each DataLoader worker holds its own. The
    kept tensors are shared with every later read: the loaders' collate stacks them into new
    batch tensors, so nothing writes into them."""

    def __init__(self, limit_mb: int = 0):
        if limit_mb < 0:
            raise ValueError(f"data.item_cache_mb={limit_mb}: must be >= 0 (0 turns the cache off)")
        self.limit_bytes = int(limit_mb * 2**20)
        self.used_bytes = 0
        self.hits = 0
        self.misses = 0
        self._items: dict[int, dict[str, Any]] = {}

    def get(self, index: int) -> dict[str, Any] | None:
        item = self._items.get(index)
        if item is None:
            self.misses += 1
            return None
        self.hits += 1
        return dict(item)  # a new dict: a consumer adding keys never changes the kept item

    @staticmethod
    def item_bytes(item: Mapping[str, Any]) -> int:
        return sum(v.numel() * v.element_size() for v in item.values() if torch.is_tensor(v))

    def put(self, index: int, item: dict[str, Any]) -> None:
        size = self.item_bytes(item)
        if not self.limit_bytes or self.used_bytes + size > self.limit_bytes:
            return
        self._items[index] = dict(item)
        self.used_bytes += size


class MixtureDataset(Dataset):
    """Global index = offsets[dataset] + absolute frame index in that dataset."""

    def __init__(self, catalog: EpisodeCatalog, item_cache_mb: int = 0):
        self.catalog = catalog
        self.cache = ItemCache(item_cache_mb)
        self.datasets = catalog.datasets
        sizes = [len(ds.hf_dataset) for ds in self.datasets]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        # frame -> source id, per dataset (episodes of one dataset may differ in source)
        self._source = [np.full(n, -1, dtype=np.int64) for n in sizes]
        for eps in catalog.episodes.values():
            for e in eps:
                self._source[e.dataset][e.start : e.stop] = layout.source_id(e.source)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def global_indices(self, episodes: Sequence[EpisodeRef], drop_last: int = 0) -> np.ndarray:
        """Window starts of `episodes` (optionally skipping the last `drop_last` frames of each)."""
        parts = [
            np.arange(e.start, max(e.start + 1, e.stop - drop_last), dtype=np.int64)
            + self.offsets[e.dataset]
            for e in episodes
        ]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)

    def locate(self, index: int) -> tuple[int, int]:
        d = int(np.searchsorted(self.offsets, index, side="right") - 1)
        return d, int(index - self.offsets[d])

    def __getitem__(self, index: int) -> dict[str, Any]:
        index = int(index)
        item = self.cache.get(index)
        if item is None:
            item = self._read(index)
            self.cache.put(index, item)  # kept while it fits (never with the cache off)
        return item

    def _read(self, index: int) -> dict[str, Any]:
        d, frame = self.locate(index)
        item = self.datasets[d][frame]
        sid = int(self._source[d][frame])
        if sid < 0:
            raise IndexError(
                f"{self.catalog.roots[d]}: frame {frame} belongs to no selected episode"
            )
        item[layout.SOURCE_ID_KEY] = torch.tensor(sid, dtype=torch.int64)
        return item


class MixtureSampler(Sampler[int]):
    """Infinite, deterministic, resumable stream of global indices.

    Position i of the global stream: source ~ Categorical(weights) (drawn in blocks from
    `default_rng([seed, block])`), frame = the next entry of that source's current shuffled epoch
    (`default_rng([seed, 7919 + source, epoch]).permutation`). Rank r of `world` yields positions
    r, r + world, ... starting at `start` (the number of global samples already consumed)."""

    BLOCK = 8192

    def __init__(
        self,
        frames_by_source: Mapping[str, np.ndarray],
        weights: Mapping[str, float],
        seed: int,
        rank: int = 0,
        world_size: int = 1,
    ):
        active = [s for s in layout.SOURCES if weights.get(s, 0) > 0]
        for s in active:
            if len(frames_by_source.get(s, [])) == 0:
                raise ValueError(
                    f"source {s!r} has sampling weight {weights[s]} but no training frames"
                )
        if not active:
            raise ValueError(
                f"no source with a positive weight and frames (weights {dict(weights)})"
            )
        self.sources = active
        self.frames = [np.asarray(frames_by_source[s], dtype=np.int64) for s in active]
        w = np.array([float(weights[s]) for s in active])
        self.probs = w / w.sum()
        self.seed = int(seed)
        self.rank, self.world_size = rank, world_size
        self.start = 0

    # --- state -------------------------------------------------------------------------------
    def state_dict(self, consumed: int) -> dict[str, Any]:
        return {
            "consumed": int(consumed),
            "seed": self.seed,
            "sources": self.sources,
            "probs": self.probs.tolist(),
            "num_frames": [len(f) for f in self.frames],
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        mine = self.state_dict(0)
        for key in ("seed", "sources", "num_frames"):
            if state[key] != mine[key]:
                raise ValueError(
                    f"sampler state mismatch on {key!r}: checkpoint {state[key]} vs run {mine[key]}"
                )
        if "probs" in state and not np.allclose(state["probs"], mine["probs"], rtol=0, atol=1e-9):
            raise ValueError(
                f"sampler state mismatch on the mixture weights: checkpoint {state['probs']} vs run "
                f"{mine['probs']} (resuming would change the data stream; start a new run)"
            )
        self.start = int(state["consumed"])

    # --- stream ------------------------------------------------------------------------------
    def _block_sources(self, block: int) -> np.ndarray:
        rng = np.random.default_rng([self.seed, block])
        return rng.choice(len(self.sources), size=self.BLOCK, p=self.probs)

    def _perm(self, s: int, epoch: int) -> np.ndarray:
        return np.random.default_rng([self.seed, 7919 + s, epoch]).permutation(len(self.frames[s]))

    def stream(self, start: int = 0) -> Iterator[int]:
        """Global stream from position `start` (all ranks' samples)."""
        block = start // self.BLOCK
        # per-source draw counts before `block` (cheap: one vectorized pass per earlier block)
        counts = np.zeros(len(self.sources), dtype=np.int64)
        for b in range(block):
            counts += np.bincount(self._block_sources(b), minlength=len(self.sources))
        perms: dict[tuple[int, int], np.ndarray] = {}
        pos = block * self.BLOCK
        while True:
            choice = self._block_sources(block)
            for s in choice:
                k = counts[s]
                counts[s] += 1
                if pos >= start:
                    n = len(self.frames[s])
                    key = (int(s), int(k // n))
                    if key not in perms:
                        if len(perms) > 8:  # keep memory bounded: old epochs are never revisited
                            perms.clear()
                        perms[key] = self._perm(int(s), key[1])
                    yield int(self.frames[s][perms[key][k % n]])
                pos += 1
            block += 1

    def __iter__(self) -> Iterator[int]:
        for i, index in enumerate(self.stream(self.start)):
            if (self.start + i) % self.world_size == self.rank:
                yield index


# ----------------------------------------------------------------------------------------------
# Normalization stats over the training episodes
# ----------------------------------------------------------------------------------------------
def training_stats(
    catalog: EpisodeCatalog, split: Split, mode: str = "per_source"
) -> dict[str, Any]:
    """Stats for the policy processors: `{"robot": stats, "human": stats}` (per_source) or one
    pooled LeRobot-style stats dict, computed from the frames of the training episodes only
    (validation excluded): exact quantiles, as openpi's norm stats (`dexroam_train.core.stats`).
    A source without training episodes borrows the other's stats."""
    if mode not in ("per_source", "pooled"):
        raise ValueError(f"data.normalization must be per_source or pooled, got {mode!r}")
    frames_by_source: dict[str, dict[str, list[np.ndarray]]] = {}
    for source, eps in split.train.items():
        by_dataset: dict[int, list[int]] = {}
        for e in eps:
            by_dataset.setdefault(e.dataset, []).append(e.episode_index)
        for dataset, episode_indices in by_dataset.items():
            frames = read_frames(catalog.roots[dataset], episode_indices)
            for feature, values in frames.items():
                frames_by_source.setdefault(source, {}).setdefault(feature, []).append(values)
    if not frames_by_source:
        raise ValueError("no training episodes in any source: nothing to compute stats from")
    if mode == "pooled":
        pooled: dict[str, list[np.ndarray]] = {}
        for per_feature in frames_by_source.values():
            for feature, parts in per_feature.items():
                pooled.setdefault(feature, []).extend(parts)
        return features_stats({f: np.concatenate(p) for f, p in pooled.items()})
    per_source = {
        source: features_stats({f: np.concatenate(p) for f, p in per_feature.items()})
        for source, per_feature in frames_by_source.items()
    }
    for s in layout.SOURCES:
        if s not in per_source:
            other = next(iter(per_source))
            logger.info("no %s training episodes: %s uses the %s stats", s, s, other)
            per_source[s] = per_source[other]
    return per_source


# ----------------------------------------------------------------------------------------------
# Loaders
# ----------------------------------------------------------------------------------------------
def make_train_loader(
    dataset: MixtureDataset,
    sampler: MixtureSampler,
    batch_size: int,
    num_workers: int = 0,
    pin_memory: bool = False,
) -> torch.utils.data.DataLoader:
    # A private generator keeps DataLoader iterator creation from touching the global torch RNG,
    # so that a resumed run draws the same training noise as an uninterrupted one.
    return torch.utils.data.DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        num_workers=num_workers,
        pin_memory=pin_memory,
        persistent_workers=False,
        generator=torch.Generator().manual_seed(0),
        prefetch_factor=2 if num_workers > 0 else None,
    )


def validation_indices(
    dataset: MixtureDataset, episodes: Sequence[EpisodeRef], max_samples: int
) -> list[int]:
    """Evenly spaced window starts over the validation episodes (deterministic, no shuffling)."""
    frames = dataset.global_indices(episodes)
    if len(frames) <= max_samples:
        return frames.tolist()
    pick = np.linspace(0, len(frames) - 1, max_samples).round().astype(np.int64)
    return frames[pick].tolist()


def make_val_loader(
    dataset: MixtureDataset, indices: list[int], batch_size: int
) -> torch.utils.data.DataLoader:
    subset = torch.utils.data.Subset(dataset, indices)
    return torch.utils.data.DataLoader(subset, batch_size=batch_size, shuffle=False, num_workers=0)
