"""The episodes a training run trained on and held out, saved with every checkpoint.

`pretrained_model/dexroam_split.json` is written by the trainer beside `config.json`, so whatever
evaluates a checkpoint reads the run's own split instead of rebuilding it from settings:

    {"datasets": ["/abs/root/a", ...],                 index -> dataset root
     "train": {"robot": [[0, 3], ...], "human": [...]}, [dataset index, episode index] per source
     "val": [[0, 0], [0, 4]],                           the held-out robot episodes
     "init": {...}}                                     the stage-1 record this stage started from

A directory without the file was not written by this trainer (stock lerobot-train has no split):
`read_split` returns None and the caller asks for explicit episodes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

SPLIT_FILE = "dexroam_split.json"


@dataclass(frozen=True)
class SplitRecord:
    datasets: tuple[str, ...]
    train: Mapping[str, tuple[tuple[int, int], ...]]
    val: tuple[tuple[int, int], ...]
    init: SplitRecord | None = field(default=None)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "datasets": list(self.datasets),
            "train": {s: [list(e) for e in eps] for s, eps in self.train.items()},
            "val": [list(e) for e in self.val],
        }
        if self.init is not None:
            out["init"] = self.init.to_json()
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any], where: str) -> SplitRecord:
        try:
            datasets = tuple(str(d) for d in data["datasets"])
            train = {s: _pairs(eps, len(datasets)) for s, eps in data["train"].items()}
            val = _pairs(data["val"], len(datasets))
            init = data.get("init")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: not a split record ({type(exc).__name__}: {exc})") from None
        return cls(datasets, train, val, cls.from_json(init, f"{where}: init") if init else None)

    def episodes_of(self, root: str | Path, pairs: Sequence[tuple[int, int]]) -> list[int]:
        """The episode indices of `pairs` that belong to dataset `root`."""
        wanted = str(Path(root).expanduser().resolve())
        return sorted(ep for d, ep in pairs if self.datasets[d] == wanted)

    def held_out(self, root: str | Path) -> list[int]:
        return self.episodes_of(root, self.val)

    def trained_on(self, root: str | Path) -> list[int]:
        """Episodes of `root` that this stage or the stage it started from trained on."""
        episodes = {ep for eps in self.train.values() for ep in self.episodes_of(root, eps)}
        if self.init is not None:
            episodes |= set(self.init.trained_on(root))
        return sorted(episodes)


def _pairs(items: Sequence[Sequence[int]], n_datasets: int) -> tuple[tuple[int, int], ...]:
    pairs = tuple((int(d), int(e)) for d, e in items)
    if any(not 0 <= d < n_datasets for d, _ in pairs):
        raise ValueError(f"dataset index outside 0..{n_datasets - 1}")
    return pairs


def write_split(directory: Path, record: SplitRecord) -> Path:
    path = Path(directory) / SPLIT_FILE
    path.write_text(json.dumps(record.to_json(), indent=1))
    return path


def read_split(directory: str | Path) -> SplitRecord | None:
    """The split record saved in a `pretrained_model/` directory, or None when it has none."""
    path = Path(directory) / SPLIT_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    return SplitRecord.from_json(data, str(path))
