"""Fixtures of the simulator tests (tests/sim/): small envs, and one scripted teleop episode
recorded through the teleop CLI as DexRoam HDF5 and converted by the project's converter in both
action modes."""

from __future__ import annotations

from pathlib import Path

import pytest

SMALL_IMAGES = (24, 32)  # (H, W): rendering is most of a step's cost; the tests need few pixels
REPLAY_TASK = "pick_place"  # drives, grasps, carries, places: every action component moves
REPLAY_SEED = 3


@pytest.fixture(scope="session")
def make_env():
    """Factory `make_env(**kwargs) -> DexRoamSimEnv` with small head views by default; the envs
    are closed at the end of the session."""
    from dexroam_train.sim import DexRoamSimEnv

    envs = []

    def make_env(**kwargs):
        kwargs.setdefault("image_size", SMALL_IMAGES)
        env = DexRoamSimEnv(**kwargs)
        envs.append(env)
        return env

    yield make_env
    for env in envs:
        env.close()


@pytest.fixture(scope="session")
def replay_case() -> dict:
    """The task and seed of the recorded episode."""
    return {"task": REPLAY_TASK, "seed": REPLAY_SEED}


@pytest.fixture(scope="session")
def recorded_episode(tmp_path_factory) -> Path:
    """The folder of one successful `pick_place` teleop episode (seed REPLAY_SEED), written by
    `python -m dexroam_train.sim.teleop` (called in-process)."""
    from dexroam_train.sim.teleop import main

    out = tmp_path_factory.mktemp("teleop") / "demos"
    argv = [str(out), "--task", REPLAY_TASK, "--episodes", "1", "--seed", str(REPLAY_SEED)]
    argv += ["--max-attempts", "1", "--image-size", *map(str, SMALL_IMAGES), "--no-progress"]
    assert main(argv) == 0
    return out


@pytest.fixture(scope="session")
def converted(recorded_episode, compose_config, tmp_path_factory):
    """Factory `converted(action_mode) -> dataset root`: the recorded episode converted by
    `dexroam_train.convert` (source=dexroam_hdf5, fps=10), once per mode."""
    from dexroam_train.convert import run

    roots: dict[str, Path] = {}

    def converted(action_mode: str) -> Path:
        if action_mode not in roots:
            root = tmp_path_factory.mktemp(f"ds_{action_mode}") / "ds"
            run(
                compose_config(
                    "convert",
                    [
                        "source=dexroam_hdf5",
                        f"input={recorded_episode}",
                        f"output={root}",
                        'task="drive to the counter, pick up the block and put it in the bin"',
                        "fps=10",
                        f"action_mode={action_mode}",
                        "progress=false",
                    ],
                )
            )
            roots[action_mode] = root
        return roots[action_mode]

    return converted
