"""The DexRoam HDF5 reader against the raw arrays: the state / action computed from them
independently (the `expected_state_action` fixture, tests/data_adapters/conftest.py), the
recorded relative poses checked against the state poses."""

from __future__ import annotations


import numpy as np


ARMS = ("astribot_arm_left", "astribot_arm_right", "astribot_torso")
LEFT_IMG = "/images_dict/stereo_left/rgb"


def test_reader_matches_raw_arrays(tmp_path, raw_arrays, write_h5, expected_state_action):
    """The reader's episode gives exactly the independently computed state/action; the zero-norm
    quaternion of frame 0 reads as identity; images come back RGB."""
    from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
    from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader
    from dexroam_train.core.layout import IMAGE_KEYS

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


def test_relative_consistency_flags_a_lagging_recording(tmp_path, raw_arrays, write_h5):
    """Relative poses recorded one frame late (T_{t-1}^-1 T_t at t) show up in the metadata."""
    from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader

    a = raw_arrays(T=12)
    for n in ARMS:
        rel = a[f"/fk_poses_relative_action/{n}"]
        a[f"/fk_poses_relative_action/{n}"] = np.concatenate([rel[:1], rel[:-1]])
    (episode,) = DexRoamHDF5Reader().read(write_h5(tmp_path / "lag.hdf5", a))
    dev = episode.metadata["alignment"]["recorded_relative_vs_state"]["torso"]
    assert dev["max_rotation_rad"] > 1e-3
