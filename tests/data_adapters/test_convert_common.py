"""Shared helpers for tests/test_convert_*.py: write DexRoam HDF5 episodes with h5py and compute
the expected 53-D state / 56-D action straight from the raw arrays (independently of the reader
and the action-semantic stage, with the geometry functions only)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from dexroam_train import geometry as geo
from dexroam_train.data_adapters.dexroam_hdf5 import synthetic_dexroam_arrays

ARMS = ("astribot_arm_left", "astribot_arm_right", "astribot_torso")
LEFT_IMG = "/images_dict/stereo_left/rgb"
RIGHT_IMG = "/images_dict/stereo_right/rgb"


def raw_arrays(T: int = 24, seed: int = 0, height: int = 48, width: int = 64) -> dict:
    return synthetic_dexroam_arrays(T=T, height=height, width=width, seed=seed)


def write_h5(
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


def expected_state_action(a: dict, action_mode: str = "relative") -> tuple[np.ndarray, np.ndarray]:
    """From raw HDF5 arrays: state = [3 x pose9 from state poses, hands (deg -> rad), head];
    action = [next hands, 3 x pose9 of the RECORDED relative poses, next head, recorded base]."""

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


def leftovers(parent: Path) -> list[Path]:
    """Temporary build directories left next to an output."""
    return [p for p in parent.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


def test_reader_matches_raw_arrays(tmp_path):
    """The reader's episode gives exactly the independently computed state/action; the zero-norm
    quaternion of frame 0 reads as identity; images come back RGB."""
    from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
    from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader
    from dexroam_train.layout import IMAGE_KEYS

    a = raw_arrays(T=12)
    assert np.allclose(a[f"/fk_poses_dict_from_state/{ARMS[0]}"][0, 3:], 0.0)
    path = write_h5(tmp_path / "ep.hdf5", a, attrs={"task": "stack the cups"})
    (episode,) = DexRoamHDF5Reader(source_tag="human").read(path)
    np.testing.assert_allclose(episode.arm_left[0, :3, :3], np.eye(3))
    state, action = episode_to_arrays(episode)
    exp_state, exp_action = expected_state_action(a)
    np.testing.assert_allclose(state, exp_state, atol=1e-6)
    np.testing.assert_allclose(action, exp_action, atol=1e-6)
    np.testing.assert_array_equal(episode.images[IMAGE_KEYS[0]][3], a[LEFT_IMG][3][..., ::-1])
    assert episode.source == "human" and episode.task == "stack the cups"
    assert episode.metadata["original_length"] == 12
    assert episode.metadata["source_file"] == str(path)
    # the recorded relative at frame t is T_t^-1 T_{t+1} of the state poses: the check says so
    for dev in episode.metadata["alignment"]["recorded_relative_vs_state"].values():
        assert dev["max_translation_m"] < 1e-6 and dev["max_rotation_rad"] < 1e-6


def test_relative_consistency_flags_a_lagging_recording(tmp_path):
    """Relative poses recorded one frame late (T_{t-1}^-1 T_t at t) show up in the metadata."""
    from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader

    a = raw_arrays(T=12)
    for n in ARMS:
        rel = a[f"/fk_poses_relative_action/{n}"]
        a[f"/fk_poses_relative_action/{n}"] = np.concatenate([rel[:1], rel[:-1]])
    (episode,) = DexRoamHDF5Reader().read(write_h5(tmp_path / "lag.hdf5", a))
    dev = episode.metadata["alignment"]["recorded_relative_vs_state"]["torso"]
    assert dev["max_rotation_rad"] > 1e-3
