"""The scripted teleoperator: its success rate in its own scenes, the HDF5 episodes it writes
(the DexRoam robot format the converter reads) and its CLI."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.sim import SimSettingError
from dexroam_train.sim.teleop import main, record_episodes, run_episode

# Measured over seeds 0-19 (docs/simulation.md): box_lift 20/20, pick_place 20/20. The tests
# run the first seeds and keep the bar (>= 90%).
BARS = {"box_lift": (range(10), 9), "pick_place": (range(5), 5)}


@pytest.mark.parametrize("task", sorted(BARS))
def test_teleoperator_succeeds_in_its_own_scene(make_env, task):
    seeds, bar = BARS[task]
    env = make_env(task=task)
    results = [run_episode(env, seed)[0] for seed in seeds]
    successes = [r.seed for r in results if r.success]
    assert len(successes) >= bar, f"{task}: succeeded on seeds {successes} of {list(seeds)}"
    for r in results:  # a success is the last milestone; the milestones before it held in order
        if r.success:
            assert all(r.milestones.values()), r.milestones


def test_recorded_episode_is_the_dexroam_robot_format(recorded_episode):
    files = sorted(recorded_episode.glob("*.hdf5"))
    assert [f.name for f in files] == ["pick_place_seed00003.hdf5"]
    with h5py.File(files[0], "r") as f:
        T = len(f["/time"])
        assert T > 100
        np.testing.assert_allclose(np.diff(f["/time"][()]), 0.1)
        for name in ("astribot_arm_left", "astribot_arm_right", "astribot_torso"):
            state = f[f"/fk_poses_dict_from_state/{name}"][()]
            relative = f[f"/fk_poses_relative_action/{name}"][()]
            assert state.shape == relative.shape == (T, 7)
            np.testing.assert_allclose(np.linalg.norm(state[:, 3:], axis=1), 1.0, atol=1e-9)
            # the recorded relative pose is T_t^-1 T_{t+1} of the recorded poses
            T_state = geo.pose7_to_matrix(state)
            np.testing.assert_allclose(
                geo.pose7_to_matrix(relative[:-1]), geo.consecutive_relative(T_state), atol=1e-9
            )
        limits_deg = np.rad2deg(layout.XHAND_LIMITS)
        hands = {side: f[f"/dex_hand_dict/{side}/state"][()] for side in ("left", "right")}
        for joints in hands.values():
            assert joints.shape == (T, 12)
            assert np.all(joints >= limits_deg[:, 0] - 1e-6)
            assert np.all(joints <= limits_deg[:, 1] + 1e-6)
        # degrees, not radians: the right hand closed on the block, the left one stayed open
        assert hands["right"].max() > 60 and hands["left"].max() < 1
        joints = f["/joints_dict/joints_position_command"][()]
        assert joints.shape == (T, 20)
        base = f["/mobile_dict/relative_position"][()]
        assert base.shape == (T, 3)
        assert np.abs(base[:, 0]).sum() >= 0.5  # drove at least half a metre forward
        for view in ("stereo_left", "stereo_right"):
            assert f[f"/images_dict/{view}/rgb"].shape == (T, 24, 32, 3)
        assert f.attrs["task"] == "drive to the counter, pick up the block and put it in the bin"
        assert f.attrs["sim_seed"] == 3 and f.attrs["success"] == 1
    summary = (recorded_episode / "teleop_summary.json").read_text()
    assert '"written": 1' in summary


def test_record_episodes_refuses_zero_episodes(tmp_path):
    with pytest.raises(SimSettingError, match="^episodes: 0 is not allowed") as info:
        record_episodes(tmp_path / "out", episodes=0)
    assert info.value.setting == "episodes"
    assert not (tmp_path / "out").exists()


def test_cli_help_and_bad_task(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    assert "--episodes" in capsys.readouterr().out
    with pytest.raises(SystemExit) as done:
        main(["out", "--task", "open_door"])
    assert done.value.code == 2
    assert "invalid choice: 'open_door'" in capsys.readouterr().err
