"""The reader protocol every input source implements (DexRoam HDF5, human capture, robot teleop).

A reader turns files on disk into `Episode`s (absolute robot-space trajectories, see
`episode.py`). `dexroam_train.convert` builds one from `conf/convert/source/<name>.yaml`
(`reader: {_target_: ..., **params}`), asks it which files an input names (`discover`), then reads
them one at a time (`read`) and hands the episodes to `lerobot_writer`.

Contract for implementations:
- `discover(inputs)`: inputs are files and/or directories; return the episode files, sorted, with
  directories searched recursively. Raise `EpisodeReadError` for an input that does not exist or
  when nothing is found.
- `read(path)`: usually one episode per file; a reader that splits a recording returns several.
  Every problem with the input raises `EpisodeReadError` naming the file, the key/field and, where
  it applies, the frame index, so that `on_error=skip` can report it and carry on.
- Set `episode.source` ("robot" | "human", see `layout.SOURCES`) and `episode.name` (the file),
  and fill `episode.metadata` with the keys of `EPISODE_METADATA_KEYS` that are known.
- Keep images lazy (a `FrameSource` that decodes one frame per `__getitem__`) so that memory stays
  flat however long the episode is.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Protocol, runtime_checkable

from dexroam_train.data_adapters.episode import Episode

# Per-episode metadata the writer records in meta/dexroam_episodes.jsonl (and LeRobot's episodes
# table). `alignment` is a dict describing what the alignment stages did to this episode.
EPISODE_METADATA_KEYS = (
    "source",
    "task",
    "source_file",
    "demonstrator_id",
    "original_length",
    "resample_factor",
    "alignment",
)


class EpisodeReadError(ValueError):
    """Bad input: names the file, the key/field and, where it applies, the frame index."""

    def __init__(
        self, file: str | Path, message: str, key: str | None = None, frame: int | None = None
    ):
        self.file = str(file)
        self.key = key
        self.frame = frame
        self.reason = message
        parts = [self.file]
        if key is not None:
            parts.append(f"key {key!r}")
        if frame is not None:
            parts.append(f"frame {frame}")
        super().__init__(": ".join([", ".join(parts), message]))


@runtime_checkable
class EpisodeReader(Protocol):
    """What `dexroam_train.convert` needs from a source."""

    def discover(self, inputs: list[Path]) -> list[Path]: ...

    def read(self, path: Path) -> list[Episode]: ...


def _discover(
    inputs: Iterable[str | Path], expand: Callable[[Path], list[Path]], what: str
) -> list[Path]:
    """`expand` each existing input into episode paths; duplicates removed, input order kept."""
    found: list[Path] = []
    seen: set[Path] = set()
    for item in inputs:
        path = Path(item).expanduser()
        if not path.exists():
            raise EpisodeReadError(path, "input does not exist")
        for p in expand(path):
            key = p.resolve()
            if key not in seen:
                seen.add(key)
                found.append(p)
    if not found:
        names = ", ".join(str(i) for i in inputs) or "<no input>"
        raise EpisodeReadError(names, f"no {what} found")
    return found


def discover_files(inputs: Iterable[str | Path], suffixes: tuple[str, ...]) -> list[Path]:
    """Shared `discover` helper: files are kept as given, directories are searched recursively for
    files ending in one of `suffixes` (case-insensitive). Sorted within each directory, duplicates
    removed, order of `inputs` kept."""

    def expand(path: Path) -> list[Path]:
        if path.is_dir():
            return sorted(
                p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in suffixes
            )
        return [path]

    return _discover(inputs, expand, f"episode files ({'/'.join(suffixes)})")


def discover_dirs(
    inputs: Iterable[str | Path],
    marker: str,
    accept: Callable[[Path], bool] | None = None,
    what: str = "episode directories",
) -> list[Path]:
    """Shared `discover` helper for one-directory-per-episode formats: an input is an episode
    directory (it holds `marker`, e.g. meta.json), its `marker` file, or a folder searched
    recursively for `marker` files whose directory passes `accept`. Sorted within each folder,
    duplicates removed, order of `inputs` kept."""

    def expand(path: Path) -> list[Path]:
        if path.is_file():
            if path.name != marker:
                raise EpisodeReadError(path, f"not an episode directory or its {marker}")
            path = path.parent
        if (path / marker).is_file():
            return [path]
        return sorted(m.parent for m in path.rglob(marker) if accept is None or accept(m.parent))

    return _discover(inputs, expand, what)
