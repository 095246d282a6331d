"""What a converted dataset records beside LeRobot's frames: the feature spec, one record per
episode (`meta/dexroam_episodes.jsonl` and flat `dexroam/*` columns of LeRobot's episodes
table), the GR00T-style `meta/modality.json`, and reading the episode records back.

`dexroam_train.core.dataset_meta` is what training and evaluation read (LeRobot's own columns,
which survive LeRobot's dataset tools); the sidecar here is the human-readable record of the
conversion."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core.dataset_meta import SOURCE_FEATURE
from dexroam_train.core.jsonable import to_jsonable
from dexroam_train.data_adapters.episode import Episode

EPISODES_SIDECAR = "meta/dexroam_episodes.jsonl"
MODALITY = "meta/modality.json"
METADATA_PREFIX = "dexroam/"  # extra columns in LeRobot's meta/episodes parquet


def dataset_features(image_hw: tuple[int, int]) -> dict[str, dict]:
    """LeRobot feature spec: two stereo video views, 53-D state, 56-D action (names: layout)."""
    h, w = int(image_hw[0]), int(image_hw[1])
    feats: dict[str, dict] = {
        key: {"dtype": "video", "shape": (h, w, 3), "names": ["height", "width", "channels"]}
        for key in layout.IMAGE_KEYS
    }
    feats[layout.STATE_KEY] = {
        "dtype": "float32",
        "shape": (layout.STATE_DIM,),
        "names": layout.state_names(),
    }
    feats[layout.ACTION_KEY] = {
        "dtype": "float32",
        "shape": (layout.ACTION_DIM,),
        "names": layout.action_names(),
    }
    # the episode's source on every frame: unlike per-episode columns, data columns survive all
    # of LeRobot's dataset tools (delete and split rebuild meta/episodes); dataset_meta reads it
    feats[SOURCE_FEATURE] = {"dtype": "int64", "shape": (1,), "names": None}
    return feats


def episode_record(episode: Episode, episode_index: int, task: str) -> dict[str, Any]:
    """One line of meta/dexroam_episodes.jsonl."""
    md = episode.metadata
    record = {
        "episode_index": episode_index,
        "source": episode.source,
        "task": task,
        "source_file": str(md.get("source_file", episode.name)),
        "demonstrator_id": str(md.get("demonstrator_id", "") or ""),
        "original_length": int(md.get("original_length", len(episode))),
        "resample_factor": float(md.get("resample_factor", 1.0)),
        "length": len(episode),
        "alignment": to_jsonable(md.get("alignment", {})),
    }
    extra = {k: to_jsonable(v) for k, v in md.items() if k not in record and k != "task"}
    if extra:
        record["extra"] = extra
    return record


def lerobot_columns(record: dict[str, Any]) -> dict[str, Any]:
    """The sidecar record as flat, fixed-type columns for LeRobot's episodes parquet."""
    return {
        METADATA_PREFIX + "source": record["source"],
        METADATA_PREFIX + "source_file": record["source_file"],
        METADATA_PREFIX + "demonstrator_id": record["demonstrator_id"],
        METADATA_PREFIX + "original_length": int(record["original_length"]),
        METADATA_PREFIX + "resample_factor": float(record["resample_factor"]),
        METADATA_PREFIX + "alignment": json.dumps(record["alignment"], sort_keys=True),
    }


def write_episode_records(root: Path, records: list[dict[str, Any]]) -> None:
    """meta/dexroam_episodes.jsonl: one sorted-key JSON line per episode."""
    with (Path(root) / EPISODES_SIDECAR).open("w") as f:
        for record in records:
            f.write(json.dumps(record, sort_keys=True) + "\n")


def write_modality(root: Path, space: ActionSpace) -> None:
    """meta/modality.json: the GR00T-style map of the state/action components."""
    (Path(root) / MODALITY).write_text(json.dumps(space.modality_json(), indent=2))


def read_episode_metadata(root: str | Path) -> list[dict]:
    """The converter's record of each episode (meta/dexroam_episodes.jsonl: source file,
    demonstrator, alignment details), ordered by episode_index. A human-readable record of the
    conversion; what training and evaluation read is `dexroam_train.core.dataset_meta` (LeRobot's
    own columns, which survive LeRobot's dataset tools, unlike this file)."""
    path = Path(root) / EPISODES_SIDECAR
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: no DexRoam episode metadata (not converted by dexroam-train?)"
        )
    rows = []
    with path.open() as f:
        for line_no, line in enumerate(f, 1):
            if line.strip():
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError as exc:
                    raise ValueError(f"{path}: line {line_no}: {exc}") from exc
    return sorted(rows, key=lambda r: r["episode_index"])
