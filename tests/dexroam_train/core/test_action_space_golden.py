"""Golden outputs of the action semantics: `ActionSpace.encode` / `decode` against what the code
computed before the ActionSpace owner existed (tests/fixtures/golden/action_space.npz, recorded
from `build_state` / `build_action` / `ActionDecoder.decode` of that time, in float32)."""

from __future__ import annotations

import numpy as np
import pytest

from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core.action_space import encode_state
from dexroam_train.data_adapters.dexroam_hdf5 import (
    DexRoamHDF5Reader,
    synthetic_dexroam_arrays,
    write_dexroam_hdf5,
)

FLOAT32_TOLERANCE = 2e-6  # the recorded arrays were float32; today's are float64


@pytest.fixture(scope="module")
def golden(fixtures_dir):
    return dict(np.load(fixtures_dir / "golden" / "action_space.npz"))


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    path = tmp_path_factory.mktemp("golden_episode") / "episode_000.hdf5"
    write_dexroam_hdf5(path, synthetic_dexroam_arrays(T=12, seed=3))
    return DexRoamHDF5Reader(source_tag="robot", task="t").read(path)[0]


@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_encode_and_decode_reproduce_the_recorded_arrays(mode, golden, episode):
    state = encode_state(episode, dtype=np.float64)
    np.testing.assert_allclose(state, golden["state"], atol=FLOAT32_TOLERANCE)
    space = ActionSpace(mode)
    actions = space.encode(episode)
    np.testing.assert_allclose(actions, golden[f"{mode}_action"], atol=FLOAT32_TOLERANCE)
    commands = space.decode(actions[2:10], state[2]).to_dict()
    prefix = f"{mode}_decode_"
    recorded = {k.removeprefix(prefix): v for k, v in golden.items() if k.startswith(prefix)}
    assert len(recorded) == 11 and set(recorded) <= set(
        commands
    )  # 3 poses (+ pose7), hands, head, base
    for key, value in recorded.items():
        np.testing.assert_allclose(commands[key], value, atol=FLOAT32_TOLERANCE, err_msg=key)
