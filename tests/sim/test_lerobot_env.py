"""The LeRobot 0.7 env plugin (`sim/lerobot_env.py`): gym registration and LeRobot's observation
conventions, the `dexroam_sim` EnvConfig through LeRobot's own `make_env`, and stock
`lerobot-eval` running the same seeded episode, with the same actions and success, as
`python -m dexroam_train.evaluate closed_loop`. Small: 48x64 views, one episode of 4 steps."""

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from dexroam_train.core import layout
from dexroam_train.eval import closed_loop as cl
from dexroam_train.sim import lerobot_env as le
from dexroam_train.sim.config import SimSettingError
from dexroam_train.sim.tasks import TASKS

# before any test of the session renders (see preload_triton): collection imports this module
cl.preload_triton()

POLICY_KEYS = {*layout.IMAGE_KEYS, layout.STATE_KEY}


@pytest.fixture(autouse=True)
def one_thread():
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_task_is_a_gym_id_with_lerobot_observations(task):
    from lerobot.sim.integrations.utils import canonical_observation

    assert le.gym_id(task) in gym.registry
    env = gym.make(le.gym_id(task), image_size=(48, 64), max_steps=2, disable_env_checker=True)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"pixels", "agent_pos"}
    assert set(obs["pixels"]) == {"head_stereo_left", "head_stereo_right"}
    assert obs["pixels"]["head_stereo_left"].shape == (48, 64, 3)
    canonical = canonical_observation(obs)  # what lerobot-eval hands the policy
    assert set(canonical) == POLICY_KEYS
    assert canonical[layout.STATE_KEY].shape == (layout.STATE_DIM,)
    hold = cl.hold_action(obs["agent_pos"], cl.ActionSpace.parse("relative"))
    obs, _, _, truncated, info = env.step(hold)
    assert isinstance(info["is_success"], bool) and not info["is_success"]
    assert info["metrics"] == {
        "progress": 0.0,
        **{f"milestone_{m}": 0.0 for m in TASKS[task].milestones},
    }
    assert env.unwrapped.task_description == TASKS[task].language
    env.close()


def test_env_config_builds_the_same_scene_through_lerobot_make_env():
    from lerobot.envs import make_env, make_env_config

    from dexroam_train.sim import DexRoamSimEnv

    config = make_env_config(
        "dexroam_sim",
        task="BoxLift-v0",
        image_height=48,
        image_width=64,
        episode_length=3,
        action_mode="relative",
    )
    assert config.task == "box_lift" and config.gym_id == "dexroam_sim/BoxLift-v0"
    envs = make_env(config, n_envs=1, use_async_envs=False)
    vector = envs["box_lift"][0]
    try:
        names = {f.name: f for f in vector.descriptor.features}
        assert set(names) == POLICY_KEYS
        assert names[layout.STATE_KEY].names == tuple(layout.state_names())
        assert vector.descriptor.action_feature.names == tuple(layout.action_names())
        assert vector.descriptor.control_mode == "delta"  # relative arm/torso motions
        assert vector.descriptor.max_episode_steps == 3
        obs, _ = vector.reset(seed=7)
        assert vector.call("task_description") == (TASKS["box_lift"].language,)
        direct = DexRoamSimEnv(task="box_lift", image_size=(48, 64))
        direct_obs, _ = direct.reset(seed=7)
        np.testing.assert_array_equal(obs[layout.STATE_KEY][0], direct_obs[layout.STATE_KEY])
        direct.close()
        hold = cl.hold_action(obs[layout.STATE_KEY][0], cl.ActionSpace.parse("relative"))
        for step in range(3):
            _, _, terminated, truncated, info = vector.step(hold[None].astype(np.float32))
        assert truncated.tolist() == [True] and info["is_success"].tolist() == [False]
        assert set(info["metrics"]) == {
            "progress",
            "milestone_reached",
            "milestone_grasped",
            "milestone_lifted",
            "milestone_held",
        }
    finally:
        vector.close()


def test_unknown_task_is_one_named_error():
    from lerobot.envs import make_env_config

    with pytest.raises(SimSettingError, match="box_lift") as error:
        make_env_config("dexroam_sim", task="FoldLaundry-v0")
    assert error.value.setting == "task"


def lerobot_eval(bundle: Path, out: Path, seed: int, steps: int) -> subprocess.CompletedProcess:
    """Stock lerobot-eval (this interpreter's console script) with the plugin, recording the
    episode as a LeRobot dataset (its actions)."""
    command = [
        str(Path(sys.executable).parent / "lerobot-eval"),
        f"--policy.path={bundle}",
        "--plugins.discover_packages_path=dexroam_train.policies",
        "--env.discover_packages_path=dexroam_train.sim",
        "--env.type=dexroam_sim",
        "--env.task=box_lift",
        f"--env.episode_length={steps}",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--eval.recording=true",
        f"--seed={seed}",
        "--policy.device=cpu",
        f"--output_dir={out}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        command, cwd=out.parent, env=env, capture_output=True, text=True, timeout=900
    )


def test_stock_lerobot_eval_runs_the_same_episode(deploy_kit, tmp_path):
    """One seeded episode of a tiny GR00T-style bundle under stock lerobot-eval and under our
    runner: the same seed, per-episode success, interval and, step by step, the same actions
    (so the same scene, observations, policy noise and decoding). Action mode (absolute) and
    camera size (48x64) come from the bundle in both."""
    import pyarrow.parquet as pq

    bundle, seed, steps = deploy_kit.bundle("dexroam_groot"), 3, 4
    run = lerobot_eval(bundle, tmp_path / "lerobot_eval", seed, steps)
    assert run.returncode == 0, run.stderr[-3000:]
    info = json.loads((tmp_path / "lerobot_eval" / "eval_info.json").read_text())
    (episode,) = info["per_task"][0]["metrics"]["per_episode"]
    recording = next((tmp_path / "lerobot_eval" / "recordings").rglob("data/*/*.parquet"))
    stock_actions = np.stack(pq.read_table(recording).column("action").to_pylist())

    settings = cl.ClosedLoopSettings(
        checkpoint=str(bundle),
        task="box_lift",
        episodes=1,
        seed=seed,
        max_steps=steps,
        videos=0,
        device="cpu",
        progress=False,
    )
    base = cl.make_actor(settings)
    actor = RecordingPolicyActor(base.policy, base.n_action_steps, base.prompt)
    ours = cl.evaluate(settings, actor=actor)

    assert episode["seed"] == ours.seeds[0] == seed
    assert episode["success"] == ours.per_episode[0]["success"]
    assert info["overall"]["pc_success"] == pytest.approx(100 * ours.success_rate)
    assert info["overall"]["pc_success_ci95"] == pytest.approx([100 * v for v in ours.success_ci95])
    assert episode["metrics"]["progress"] == pytest.approx(ours.per_episode[0]["progress"])
    assert stock_actions.shape == (steps, layout.ACTION_DIM)
    np.testing.assert_allclose(np.stack(actor.actions), stock_actions, rtol=0, atol=1e-6)


class RecordingPolicyActor(cl.PolicyActor):
    """The runner's policy actor, keeping every action it returns."""

    def act(self, observation):
        action = super().act(observation)
        self.actions = [*getattr(self, "actions", []), np.array(action)]
        return action
