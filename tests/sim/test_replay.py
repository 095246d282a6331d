"""Closing the loop on the action semantics: a scripted teleop episode written as DexRoam HDF5,
converted by the project's converter (relative and absolute action modes), read back from the
LeRobot dataset, its 56-D actions decoded and replayed open loop in a fresh env with the same
seed, reproduces the recorded end-effector trajectory."""

from __future__ import annotations

import numpy as np
import pytest

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout

# Replay tolerance per action mode, max flange error over the episode (mm, deg). Measured
# (docs/simulation.md), seeds 0-3: relative 1.2-6.6 mm / 0.2-1.4 deg (pick_place), 2.9-5.0 mm
# (box_lift); absolute 0.3-0.6 mm / 0.05-0.11 deg (pick_place), 1.2-1.7 mm (box_lift). Relative
# mode integrates what the replay does differently (contact deflections); absolute mode does not.
# A convention bug (rot6d rows vs columns, composition order, base frame) is centimetres and more.
TOLERANCE = {"relative": (10.0, 3.0), "absolute": (2.5, 0.5)}


def read_dataset(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/dexroam", root=root, video_backend="pyav")
    frames = ds.hf_dataset.with_format("numpy")
    return np.stack(frames[layout.STATE_KEY]), np.stack(frames[layout.ACTION_KEY])


def pose_errors(recorded: np.ndarray, replayed: np.ndarray) -> tuple[float, float]:
    """Max position (mm) and rotation (deg) differences of two (T, 9) pose9 trajectories."""
    a, b = geo.pose9_to_matrix(recorded), geo.pose9_to_matrix(replayed)
    mm = 1000.0 * np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=-1)
    deg = np.degrees(geo.rotation_angle(geo.relative(a, b)[:, :3, :3]))
    return float(mm.max()), float(deg.max())


@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_replayed_actions_reproduce_the_recorded_trajectory(converted, replay_case, make_env, mode):
    states, actions = read_dataset(converted(mode))
    env = make_env(task=replay_case["task"], action_mode=mode)
    obs, _ = env.reset(seed=replay_case["seed"])
    # the converted first state is what the env observes (no shortcut, the same frames)
    np.testing.assert_allclose(obs[layout.STATE_KEY], states[0], atol=1e-6)
    replayed = [env.exact_state()]
    for action in actions[:-1]:  # the last frame's action has no next frame to compare with
        obs, _, _, _, info = env.step(action)
        replayed.append(env.exact_state())
    replayed = np.stack(replayed)
    for arm in ("arm_left", "arm_right"):
        sl = layout.state_slice(arm)
        mm, deg = pose_errors(states[:, sl].astype(np.float64), replayed[:, sl])
        max_mm, max_deg = TOLERANCE[mode]
        assert mm < max_mm and deg < max_deg, f"{mode} {arm}: {mm:.2f} mm, {deg:.2f} deg"
    # the replay does the task too: actions, decoded as the env decodes them, mean what they meant
    assert info["is_success"], info["milestones"]


def test_converted_views_are_the_env_views(converted, replay_case, make_env):
    """The recorded head views (BGR in the HDF5, as a recorder stores them) decode from the
    dataset's videos as the RGB frames the env showed (up to video compression)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/dexroam", root=converted("relative"), video_backend="pyav")
    env = make_env(task=replay_case["task"])
    obs, _ = env.reset(seed=replay_case["seed"])
    for key in layout.IMAGE_KEYS:
        decoded = ds[0][key].permute(1, 2, 0).numpy()  # (H, W, 3) in [0, 1]
        shown = obs[key].astype(np.float32) / 255.0
        error = np.abs(decoded - shown).mean()
        swapped = np.abs(decoded[..., ::-1] - shown).mean()
        assert error < 0.03 and error < 0.6 * swapped, (key, error, swapped)
