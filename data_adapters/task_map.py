"""Task and demonstrator of each capture: the recorder stores neither.

Sources, first that applies wins:
1. the reader's own `task` / `demonstrator_id` (source.reader.task=... : every file);
2. a mapping file (source.reader.task_map=tasks.yaml): file or folder -> task and demonstrator;
3. the converter's `task="..."` (every file the mapping does not name).

Mapping file (YAML or JSON). Keys are paths relative to the mapping file's folder (or absolute),
a file, a folder (everything under it), or a glob pattern (`*`, `?`, `[...]`, matched against the
path relative to the mapping file's folder). The most specific key wins: an exact file, then the
deepest folder, then the longest pattern. A value is the task text, or a mapping with `task` and
optionally `demonstrator` (or `demonstrator_id`):

    session_0101/:                      {task: "pick up the cup", demonstrator: alice}
    session_0101/episode0003.h5:        {task: "pour water", demonstrator: bob}
    "session_02*/*":                    "throw the trash"
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass
class TaskEntry:
    task: str
    demonstrator_id: str
    origin: str  # "reader", "mapping file <path>: <key>", "command line" or "" (none)


def _entry(value: Any, where: str) -> tuple[str, str]:
    if isinstance(value, str):
        return value, ""
    if isinstance(value, dict):
        unknown = set(value) - {"task", "demonstrator", "demonstrator_id"}
        if unknown or "task" not in value:
            raise ValueError(
                f"{where}: expected a task text or {{task, demonstrator}}, got {value!r}"
            )
        who = value.get("demonstrator", value.get("demonstrator_id")) or ""
        return str(value["task"]), str(who)
    raise ValueError(f"{where}: expected a task text or {{task, demonstrator}}, got {value!r}")


class TaskMap:
    """Resolves the task and demonstrator of a capture file (see module docstring)."""

    def __init__(
        self,
        task: str | None = None,
        default_task: str | None = None,
        mapping_file: str | Path | None = None,
        demonstrator_id: str | None = None,
    ):
        self.task = task or None
        self.default_task = default_task or None
        self.demonstrator_id = demonstrator_id or None
        self.mapping_file = Path(mapping_file).expanduser() if mapping_file else None
        self.entries: list[
            tuple[str, Path | None, str, str, str]
        ] = []  # kind, path, pattern, task, who
        if self.mapping_file is not None:
            self._load(self.mapping_file)

    def _load(self, path: Path) -> None:
        import yaml

        if not path.is_file():
            raise FileNotFoundError(f"task_map {path}: file not found")
        try:
            data = yaml.safe_load(path.read_text())  # YAML is a superset of JSON
        except yaml.YAMLError as exc:
            raise ValueError(f"task_map {path}: invalid YAML/JSON ({exc})") from exc
        if not isinstance(data, dict):
            raise ValueError(f"task_map {path}: expected a mapping of paths to tasks")
        base = path.parent.resolve()
        for key, value in data.items():
            task, who = _entry(value, f"task_map {path}: key {key!r}")
            key = str(key)
            if any(c in key for c in "*?["):
                self.entries.append(("glob", None, key, task, who))
                continue
            target = Path(key).expanduser()
            target = (target if target.is_absolute() else base / target).resolve()
            kind = "folder" if key.endswith("/") or target.is_dir() else "file"
            self.entries.append((kind, target, key, task, who))

    def _match(self, path: Path) -> tuple[str, str, str] | None:
        p = path.resolve()
        base = self.mapping_file.parent.resolve() if self.mapping_file else None
        best, rank = None, None
        for kind, target, key, task, who in self.entries:
            if kind == "file" and target == p:
                r = (3, 0)
            elif kind == "folder" and target is not None and target in p.parents:
                r = (2, len(target.parts))
            elif kind == "glob":
                rel = p.relative_to(base).as_posix() if base and base in p.parents else p.as_posix()
                if not fnmatch.fnmatch(rel, key):
                    continue
                r = (1, len(key))
            else:
                continue
            if rank is None or r > rank:
                best, rank = (task, who, key), r
        return best

    def lookup(self, path: Path) -> TaskEntry:
        """Task and demonstrator for one capture file."""
        match = self._match(path) if self.entries else None
        who = self.demonstrator_id or (match[1] if match else "") or ""
        if self.task:
            return TaskEntry(self.task, who, "reader")
        if match is not None:
            return TaskEntry(match[0], who, f"mapping file {self.mapping_file}: {match[2]}")
        if self.default_task:
            return TaskEntry(self.default_task, who, "command line")
        return TaskEntry("", who, "")
