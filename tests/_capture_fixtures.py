"""Shared helpers for the recorder-capture tests: the fixture files (recorder captures and the
public alignment's outputs for them, tests/fixtures/dexroam_capture/README.md) and small edits of
copies of them."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np

from dexroam_train import geometry as geo

FIXTURES = Path(__file__).parent / "fixtures" / "dexroam_capture"
EPISODES = ("episode0001", "episode0002", "episode0003")
RUNS = ("plain", "robotdir", "target30")


def capture(name: str) -> Path:
    return FIXTURES / f"{name}.h5"


def public(name: str) -> dict[str, np.ndarray]:
    """What the public alignment wrote for `name`, keys `<run>__<quantity>`."""
    with np.load(FIXTURES / f"{name}_public_alignment.npz") as z:
        return {k: z[k] for k in z.files}


def copy_capture(name: str, dst: Path) -> Path:
    """A writable copy of a fixture capture at dst (a folder or a file path)."""
    dst = dst / f"{name}.h5" if dst.suffix == "" else dst
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(capture(name), dst)
    dst.chmod(0o644)
    return dst


def edit(path: Path, fn) -> Path:
    with h5py.File(path, "r+") as f:
        fn(f)
    return path


def replace(f: h5py.File, key: str, data, **kw) -> None:
    attrs = dict(f[key].attrs)
    del f[key]
    f.create_dataset(key, data=data, **kw)
    f[key].attrs.update(attrs)


def pose7_error(matrices: np.ndarray, pose7: np.ndarray) -> tuple[float, float]:
    """(max position error, max quaternion error up to sign) of (T, 4, 4) against (T, 7)."""
    mine = geo.matrix_to_pose7(matrices)
    dq = np.minimum(
        np.abs(mine[:, 3:] - pose7[:, 3:]).max(1), np.abs(mine[:, 3:] + pose7[:, 3:]).max(1)
    )
    return float(np.abs(mine[:, :3] - pose7[:, :3]).max()), float(dq.max())
