"""The read side of a converted dataset: one reader, modelled on LeRobot's
`LeRobotDatasetMetadata` (and built on it), used by the trainer, the evaluations and export.

What it gives: the episodes with their source (`robot` / `human`), task and frame range, the
episodes by source, the action mode the converter recorded, fps, tasks, a content fingerprint
and the stats.

Where an episode's source comes from, so that it survives LeRobot's own dataset tools
(`lerobot-edit-dataset`: delete, split, merge):
1. the `dexroam/source` column of LeRobot's `meta/episodes` table (kept by merge);
2. else the per-frame `dexroam.source_id` feature of the episode's frames (an index into
   `layout.SOURCES`; kept by every tool, which copy the data columns);
3. else, only when the caller says which source the whole dataset is (`default_source`, e.g. a
   dataset listed under `data.robot.roots`), that source.
An episode whose source cannot be found otherwise is an error, never silently `robot`.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

from dexroam_train.core import layout
from dexroam_train.core.action_space import DEFAULT_ACTION_MODE, ActionSpace

DEXROAM_INFO = "meta/dexroam.json"
SOURCE_COLUMN = "dexroam/source"  # in LeRobot's meta/episodes table
SOURCE_FEATURE = "dexroam.source_id"  # per frame, int64 index into layout.SOURCES


class DatasetMetadataError(ValueError):
    """A converted dataset whose metadata cannot be read as the trainer needs it."""


@dataclass(frozen=True)
class EpisodeInfo:
    index: int
    source: str
    task: str
    start: int  # first frame's global index (dataset_from_index)
    stop: int  # exclusive
    source_origin: str  # "episodes column" | "frame feature" | "listed"

    @property
    def length(self) -> int:
        return self.stop - self.start


class DexroamDatasetMetadata:
    """A converted LeRobot v3.0 dataset's metadata; `lerobot` is LeRobot's own reader."""

    def __init__(self, root: str | Path, default_source: str | None = None):
        self.root = Path(root).expanduser().resolve()
        if default_source is not None:
            layout.source_id(default_source)  # validates the name
        self.default_source = default_source

    @cached_property
    def lerobot(self):
        """LeRobot's own `LeRobotDatasetMetadata` (read on first use: the converter's record,
        e.g. `action_mode`, needs none of it)."""
        from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

        if not (self.root / "meta" / "info.json").is_file():
            raise FileNotFoundError(f"{self.root}: not a LeRobot dataset (missing meta/info.json)")
        return LeRobotDatasetMetadata(repo_id=f"local/{self.root.name}", root=self.root)

    # ---- LeRobot's own fields --------------------------------------------------------------
    @property
    def fps(self) -> int:
        return int(self.lerobot.fps)

    @property
    def features(self) -> dict[str, dict]:
        return self.lerobot.features

    @property
    def tasks(self) -> list[str]:
        tasks = self.lerobot.tasks
        return [] if tasks is None else [str(t) for t in tasks.index]

    @property
    def stats(self) -> dict[str, Any] | None:
        return self.lerobot.stats

    # ---- what the converter recorded ----------------------------------------------------------
    @cached_property
    def info(self) -> dict[str, Any]:
        """meta/dexroam.json ({} for datasets not written by this project's converter)."""
        path = self.root / DEXROAM_INFO
        if not path.is_file():
            return {}
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise DatasetMetadataError(f"{path}: invalid JSON ({exc})") from exc

    @property
    def action_mode(self) -> str | None:
        """relative | absolute, as converted; None when the dataset does not say."""
        mode = self.info.get("action_mode")
        if mode is not None:
            try:
                ActionSpace.parse(mode, where=str(self.root / DEXROAM_INFO))
            except ValueError as exc:
                raise DatasetMetadataError(str(exc)) from None
        return mode

    @property
    def action_space(self) -> ActionSpace:
        """The dataset's action space; a dataset that does not record its mode (not written by
        our converters) has the converters' default, relative."""
        return ActionSpace(self.action_mode or DEFAULT_ACTION_MODE)

    # ---- episodes -------------------------------------------------------------------------------
    @cached_property
    def episodes(self) -> list[EpisodeInfo]:
        table = self.lerobot.episodes
        frame_sources = None
        out = []
        for i in range(len(table)):
            row = table[i]
            index = int(row["episode_index"])
            source, origin = row.get(SOURCE_COLUMN), "episodes column"
            if not source:
                if frame_sources is None:
                    frame_sources = self._frame_sources()
                source, origin = frame_sources.get(index), "frame feature"
            if not source and self.default_source is not None:
                source, origin = self.default_source, "listed"
            if not source:
                raise DatasetMetadataError(
                    f"{self.root}: episode {index} has no source (neither the meta/episodes column "
                    f"{SOURCE_COLUMN!r} nor the frame feature {SOURCE_FEATURE!r}); list the dataset "
                    "under data.robot.roots or data.human.roots to say which source it is"
                )
            if source not in layout.SOURCES:
                raise DatasetMetadataError(
                    f"{self.root}: episode {index}: unknown source {source!r} ({origin}); "
                    f"expected one of {layout.SOURCES}"
                )
            tasks = row.get("tasks") or []
            out.append(
                EpisodeInfo(
                    index,
                    str(source),
                    str(tasks[0]) if len(tasks) else "",
                    int(row["dataset_from_index"]),
                    int(row["dataset_to_index"]),
                    origin,
                )
            )
        return out

    def _frame_sources(self) -> dict[int, str]:
        """{episode_index: source} from the per-frame feature (first frame of each episode)."""
        if SOURCE_FEATURE not in self.features:
            return {}
        import pyarrow.parquet as pq

        found: dict[int, str] = {}
        for path in sorted((self.root / "data").glob("*/*.parquet")):
            table = pq.read_table(path, columns=["episode_index", SOURCE_FEATURE]).to_pydict()
            for ep, sid in zip(table["episode_index"], table[SOURCE_FEATURE]):
                if int(ep) not in found:
                    sid = int(sid[0] if isinstance(sid, list) else sid)
                    if not 0 <= sid < len(layout.SOURCES):
                        raise DatasetMetadataError(
                            f"{path}: column {SOURCE_FEATURE!r}: episode {ep}: source id {sid} "
                            f"out of range [0, {len(layout.SOURCES)})"
                        )
                    found[int(ep)] = layout.SOURCES[sid]
        return found

    def episodes_by_source(self) -> dict[str, list[int]]:
        out: dict[str, list[int]] = {s: [] for s in layout.SOURCES}
        for ep in self.episodes:
            out[ep.source].append(ep.index)
        return out

    # ---- identity ----------------------------------------------------------------------------
    def fingerprint(self) -> list:
        """What identifies the content cheaply: counts, a hash of the (small) meta/ files (the
        per-episode stats change with any frame's state or action) and the data files' sizes."""
        info = json.loads((self.root / "meta" / "info.json").read_text())
        digest = hashlib.sha256()
        for p in sorted(q for q in (self.root / "meta").rglob("*") if q.is_file()):
            digest.update(str(p.relative_to(self.root)).encode())
            digest.update(p.read_bytes())
        data = sorted(
            (str(p.relative_to(self.root)), p.stat().st_size)
            for p in (self.root / "data").rglob("*.parquet")
        )
        return [
            info.get("total_episodes"),
            info.get("total_frames"),
            info.get("fps"),
            digest.hexdigest(),
            data,
        ]
