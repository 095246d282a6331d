"""Fixtures of the data-adapter tests (tests/data_adapters/, alignment/ included): the recorder
captures in tests/fixtures/dexroam_capture/ (its README says what they are) and the public
alignment's outputs for them, small edits of copies of them; DexRoam HDF5 episodes written with
h5py and the state/action expected of them; the composed converter config."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from dexroam_train.core import geometry as geo


# ------------------------------------------------------------------------- recorder captures
@pytest.fixture(scope="session")
def capture_dir(fixtures_dir) -> Path:
    """tests/fixtures/dexroam_capture/: recorder captures episode0001-0004 (0004 an aborted
    `.error.h5`) and `<name>_public_alignment.npz`, what the public alignment wrote for each."""
    return fixtures_dir / "dexroam_capture"


@pytest.fixture(scope="session")
def capture(capture_dir):
    """Factory `capture(name) -> Path` of the fixture capture `name` (e.g. "episode0001")."""

    def capture(name: str) -> Path:
        return capture_dir / f"{name}.h5"

    return capture


@pytest.fixture(scope="session")
def public_alignment(capture_dir):
    """Factory `public_alignment(name) -> dict`: what the public alignment wrote for `name`, keys
    `<run>__<quantity>` (runs `plain`, `robotdir`, `target30`)."""

    def public(name: str) -> dict[str, np.ndarray]:
        with np.load(capture_dir / f"{name}_public_alignment.npz") as z:
            return {k: z[k] for k in z.files}

    return public


@pytest.fixture(scope="session")
def copy_capture(capture):
    """Factory `copy_capture(name, dst) -> Path`: a writable copy of a fixture capture at dst (a
    folder or a file path)."""

    def copy_capture(name: str, dst: Path) -> Path:
        dst = dst / f"{name}.h5" if dst.suffix == "" else dst
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(capture(name), dst)
        dst.chmod(0o644)
        return dst

    return copy_capture


def _edit(path: Path, fn) -> Path:
    with h5py.File(path, "r+") as f:
        fn(f)
    return path


@pytest.fixture(scope="session")
def edit_capture():
    """Factory `edit_capture(path, fn) -> path`: `fn(h5py.File)` applied to the file, opened r+."""
    return _edit


def _replace(f: h5py.File, key: str, data, **kw) -> None:
    attrs = dict(f[key].attrs)
    del f[key]
    f.create_dataset(key, data=data, **kw)
    f[key].attrs.update(attrs)


@pytest.fixture(scope="session")
def replace_dataset():
    """Factory `replace_dataset(f, key, data, **create_dataset_kw)`: dataset `key` of the open
    h5py file rewritten with `data`, its attributes kept."""
    return _replace


def _pose7_error(matrices: np.ndarray, pose7: np.ndarray) -> tuple[float, float]:
    mine = geo.matrix_to_pose7(matrices)
    dq = np.minimum(
        np.abs(mine[:, 3:] - pose7[:, 3:]).max(1), np.abs(mine[:, 3:] + pose7[:, 3:]).max(1)
    )
    return float(np.abs(mine[:, :3] - pose7[:, :3]).max()), float(dq.max())


@pytest.fixture(scope="session")
def pose7_error():
    """Factory `pose7_error(matrices, pose7) -> (max position error, max quaternion error up to
    sign)` of (T, 4, 4) against (T, 7)."""
    return _pose7_error


# ----------------------------------------------------------------------- DexRoam HDF5 episodes
# Write DexRoam HDF5 episodes with h5py and compute the expected 53-D state / 56-D action straight
# from the raw arrays (independently of the reader and the action-semantic stage, with the
# geometry functions only).
ARMS = ("astribot_arm_left", "astribot_arm_right", "astribot_torso")


@pytest.fixture(scope="session")
def raw_arrays():
    """Factory `raw_arrays(T=24, seed=0, height=48, width=64) -> dict`: the raw arrays of one
    synthetic DexRoam HDF5 episode (`synthetic_dexroam_arrays`), keyed by HDF5 path."""
    from dexroam_train.data_adapters.dexroam_hdf5 import synthetic_dexroam_arrays

    def raw_arrays(T: int = 24, seed: int = 0, height: int = 48, width: int = 64) -> dict:
        return synthetic_dexroam_arrays(T=T, height=height, width=width, seed=seed)

    return raw_arrays


def _write_h5(
    path: Path, arrays: dict, attrs: dict | None = None, compress_images: bool = False
) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            if compress_images and np.ndim(value) == 4:  # several frames per gzip chunk
                f.create_dataset(key, data=value, chunks=(8,) + value.shape[1:], compression="gzip")
            else:
                f.create_dataset(key, data=value)
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
    return path


@pytest.fixture(scope="session")
def write_h5():
    """Factory `write_h5(path, arrays, attrs=None, compress_images=False) -> path`: the arrays
    (and file attributes) written with h5py; images gzip-compressed in chunks of 8 frames if
    asked."""
    return _write_h5


def _expected_state_action(a: dict, action_mode: str = "relative") -> tuple[np.ndarray, np.ndarray]:
    def nxt(x):
        return np.concatenate([x[1:], x[-1:]], axis=0)

    poses = [geo.pose7_to_matrix(a[f"/fk_poses_dict_from_state/{n}"]) for n in ARMS]
    rel = [geo.pose7_to_matrix(a[f"/fk_poses_relative_action/{n}"]) for n in ARMS]
    hl = np.deg2rad(a["/dex_hand_dict/left/state"])
    hr = np.deg2rad(a["/dex_hand_dict/right/state"])
    head = a["/joints_dict/joints_position_command"][:, -2:]
    state = np.concatenate([geo.matrix_to_pose9(p) for p in poses] + [hl, hr, head], axis=1)
    if action_mode == "relative":
        arm_parts = [geo.matrix_to_pose9(r) for r in rel]
    else:
        arm_parts = [geo.matrix_to_pose9(nxt(p)) for p in poses]
    action = np.concatenate(
        [nxt(hl), nxt(hr)] + arm_parts + [nxt(head), a["/mobile_dict/relative_position"]], axis=1
    )
    return state.astype(np.float32), action.astype(np.float32)


@pytest.fixture(scope="session")
def expected_state_action():
    """Factory `expected_state_action(arrays, action_mode="relative") -> (state, action)` from raw
    HDF5 arrays: state = [3 x pose9 from state poses, hands (deg -> rad), head]; action = [next
    hands, 3 x pose9 of the RECORDED relative poses (absolute: the next state poses), next head,
    recorded base]."""
    return _expected_state_action


def _leftovers(parent: Path) -> list[Path]:
    return [p for p in parent.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


@pytest.fixture(scope="session")
def leftovers():
    """Factory `leftovers(parent) -> [Path]`: temporary build directories left next to an
    output."""
    return _leftovers


# ---------------------------------------------------------------------------- converter config
@pytest.fixture(scope="session")
def compose_convert(compose_config):
    """Factory `compose_convert(overrides) -> DictConfig`: the converter's config (conf/convert.yaml)
    composed by Hydra, as `python -m dexroam_train.convert` composes it."""
    return lambda overrides: compose_config("convert", overrides)
