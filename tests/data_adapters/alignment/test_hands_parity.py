"""Hands against the public DexRoam alignment's output on the recorder fixtures.

episode0001 is the file whose public run started from the joint-limit midpoints, so retargeting it
fresh must agree with the public XHand joints (bar: mean absolute error <= 0.5 deg and max
<= 3 deg per side; measured about 1e-4 / 1e-3 deg). The public run carried the warm start into
episode0002; this project resets per episode, so episode0002's result does not depend on what was
converted before it, and continuing without a reset reproduces the public numbers.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from dexroam_train.data_adapters.alignment import hands as H


@pytest.fixture(scope="module")
def hand_matrices(capture):
    """Factory `hand_matrices(episode, side) -> (T, 25, 4, 4)`: the capture's hand key points."""

    def hand_matrices(episode: str, side: str) -> np.ndarray:
        with h5py.File(capture(episode), "r") as f:
            return f[f"body/{side}_hand_matrices_f32"][()]

    return hand_matrices


@pytest.fixture(scope="module")
def plain_public(capture_dir):
    """Factory `plain_public(episode, key)`: the public alignment's `plain` run's `key`."""

    def plain_public(episode: str, key: str) -> np.ndarray:
        with np.load(capture_dir / f"{episode}_public_alignment.npz") as z:
            return z[f"plain__{key}"]

    return plain_public


@pytest.fixture(scope="module")
def errors_deg(plain_public):
    """Factory `errors_deg(q_rad, episode, side) -> (mean, max)` against the public XHand joints."""

    def errors_deg(q_rad: np.ndarray, episode: str, side: str) -> tuple[float, float]:
        d = np.abs(np.rad2deg(q_rad) - plain_public(episode, f"xhand_{side}_deg"))
        return float(d.mean()), float(d.max())

    return errors_deg


@pytest.fixture(scope="module")
def retargeters() -> dict[str, H.HandRetargeter]:
    return H.build_hand_retargeters()


@pytest.mark.parametrize("side", H.SIDES)
def test_wrist_local_keypoints_equal_the_public_hand_positions(side, hand_matrices, plain_public):
    kp = H.wrist_local_keypoints(hand_matrices("episode0001", side), side)
    public = plain_public("episode0001", f"human_hand_{side}_pose7x25").reshape(-1, 25, 7)[..., :3]
    np.testing.assert_allclose(kp, public, atol=1e-6)


@pytest.mark.parametrize("side", H.SIDES)
def test_fresh_episode0001_matches_the_public_hands(retargeters, side, hand_matrices, errors_deg):
    q = retargeters[side].retarget_sequence(
        H.wrist_local_keypoints(hand_matrices("episode0001", side), side)
    )
    assert q.shape == (40, 12)
    mean, worst = errors_deg(q, "episode0001", side)
    assert mean <= 0.5 and worst <= 3.0, (side, mean, worst)


def test_torch_objective_matches_the_public_hands_too(hand_matrices, errors_deg):
    r = H.HandRetargeter("left", objective="torch")
    mean, worst = errors_deg(
        r.retarget_sequence(hand_matrices("episode0001", "left")), "episode0001", "left"
    )
    assert mean <= 0.5 and worst <= 3.0, (mean, worst)


@pytest.mark.parametrize("side", H.SIDES)
def test_result_does_not_depend_on_earlier_files(retargeters, side, hand_matrices, errors_deg):
    r = retargeters[side]
    first, second = hand_matrices("episode0001", side), hand_matrices("episode0002", side)
    alone = H.build_hand_retargeters()[side].retarget_sequence(second)
    r.retarget_sequence(first)
    after_first = r.retarget_sequence(second)
    np.testing.assert_array_equal(after_first, alone)

    # the public run's carried warm start, reproduced with reset=False, is a real difference
    r.retarget_sequence(first)
    carried = r.retarget_sequence(second, reset=False)
    mean, worst = errors_deg(carried, "episode0002", side)
    assert mean <= 0.5 and worst <= 3.0, (side, mean, worst)
    assert np.rad2deg(np.abs(carried - alone)).max() > 10.0
