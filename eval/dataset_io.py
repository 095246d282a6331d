"""Read the state/action columns of converted LeRobot v3.0 datasets for the metrics.

Metrics need only `observation.state` and `action`, so this reads the parquet data through stock
`LeRobotDataset(...).hf_dataset` (no video decoding) and groups it by episode. The per-episode
`source` and `task` come from `dexroam_train.core.dataset_meta` (LeRobot's own columns, so they
survive LeRobot's dataset tools); episodes without a source tag get `default_source`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexroam_train.core import layout
from dexroam_train.core.dataset_meta import DexroamDatasetMetadata


@dataclass
class EpisodeData:
    index: int
    task: str
    source: str
    state: np.ndarray  # (T, 53) float64
    action: np.ndarray  # (T, 56) float64
    dataset: str = ""

    @property
    def name(self) -> str:
        return f"{self.dataset}#episode {self.index}"


def load_episodes(
    root: str | Path,
    sources: Sequence[str] | None = None,
    default_source: str = "robot",
    tasks: Sequence[str] | None = None,
) -> tuple[list[EpisodeData], float]:
    """All episodes of the dataset at `root` (optionally only the given sources / tasks) and
    the dataset's fps."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise FileNotFoundError(f"{root}: not a LeRobot dataset (meta/info.json missing)")
    ds = LeRobotDataset("local/" + root.name, root=root, video_backend="pyav")
    for key in (layout.STATE_KEY, layout.ACTION_KEY):
        if key not in ds.meta.features:
            raise KeyError(f"{root}: feature {key!r} missing")
    hf = ds.hf_dataset.select_columns(["episode_index", layout.STATE_KEY, layout.ACTION_KEY])
    hf = hf.with_format("numpy")
    episode_index = np.asarray(hf["episode_index"]).reshape(-1)
    state = np.asarray(np.stack(hf[layout.STATE_KEY]), dtype=np.float64)
    action = np.asarray(np.stack(hf[layout.ACTION_KEY]), dtype=np.float64)
    for key, arr, dim in (
        (layout.STATE_KEY, state, layout.STATE_DIM),
        (layout.ACTION_KEY, action, layout.ACTION_DIM),
    ):
        if arr.ndim != 2 or arr.shape[1] != dim:
            raise ValueError(
                f"{root}: feature {key!r} has shape {arr.shape[1:]}, expected ({dim},)"
            )
    info = {
        e.index: e for e in DexroamDatasetMetadata(root, default_source=default_source).episodes
    }
    out = []
    for ep in np.unique(episode_index):
        rows = np.flatnonzero(episode_index == ep)
        source, task = info[int(ep)].source, info[int(ep)].task
        if sources is not None and source not in sources:
            continue
        if tasks is not None and task not in tasks:
            continue
        out.append(EpisodeData(int(ep), task, source, state[rows], action[rows], str(root)))
    return out, float(ds.meta.fps)


def group_by_task(episodes: Sequence[EpisodeData]) -> dict[str, list[EpisodeData]]:
    out: dict[str, list[EpisodeData]] = {}
    for e in episodes:
        out.setdefault(e.task, []).append(e)
    return out
