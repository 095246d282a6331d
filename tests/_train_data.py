"""Small LeRobot v3.0 datasets for the training tests, written by the project's own converter path.

Each episode is a synthetic DexRoam HDF5 file (`data_adapters.dexroam_hdf5.synthetic_dexroam_arrays`:
smooth poses, BGR frames with a moving pattern, one zero-norm quaternion), read back by
`DexRoamHDF5Reader` with the episode's source tag and converted by
`data_adapters.lerobot_writer.write_lerobot_dataset` -- the same code `python -m dexroam_train.convert`
runs. So the training tests consume exactly what users train on: video features, 53-D state / 56-D
action from the action-semantic stage, per-episode stats, and the `meta/dexroam_episodes.jsonl`
sidecar with each episode's `source`.
"""

from __future__ import annotations

import json
from pathlib import Path

from dexroam_train.data_adapters.dexroam_hdf5 import (
    DexRoamHDF5Reader,
    synthetic_dexroam_arrays,
    write_dexroam_hdf5,
)
from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset

SYNTHETIC_FPS = 30  # synthetic_dexroam_arrays samples its trajectories at 30 Hz


def make_dataset(
    root: Path,
    sources: list[str],
    length: int = 20,
    height: int = 48,
    width: int = 64,
    fps: int = SYNTHETIC_FPS,
    task: str = "pick the can",
    seed: int = 0,
    action_mode: str = "relative",
) -> Path:
    """One episode per entry of `sources` ("robot"/"human"), in that order, in one dataset."""
    root = Path(root)
    raw = root.parent / f"{root.name}_hdf5"
    episodes = []
    for ep, source in enumerate(sources):
        path = write_dexroam_hdf5(
            raw / f"episode_{ep:03d}.hdf5",
            synthetic_dexroam_arrays(T=length, height=height, width=width, seed=seed * 1000 + ep),
        )
        episodes += DexRoamHDF5Reader(source_tag=source, task=task).read(path)
    write_lerobot_dataset(
        episodes,
        root,
        repo_id=f"test/{root.name}",
        fps=fps,
        task=task,
        action_mode=action_mode,
        encode_workers=1,
        show_progress=False,
    )
    return root


def meta_only_dataset(root: Path, action_mode: str | None) -> Path:
    """A directory with just the converter's meta/dexroam.json (recording `action_mode`, or not):
    enough for the code that reads a dataset's action semantics."""
    root = Path(root)
    (root / "meta").mkdir(parents=True)
    info = {
        "converter": "dexroam_train.convert",
        **({"action_mode": action_mode} if action_mode else {}),
    }
    (root / "meta" / "dexroam.json").write_text(json.dumps(info))
    return root
