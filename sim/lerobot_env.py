"""`DexRoamSimEnv` as a LeRobot 0.7 env plugin: `lerobot-eval --env.type=dexroam_sim`.

    lerobot-eval --policy.path=<bundle or pretrained_model> \\
        --policy.discover_packages_path=dexroam_train.policies \\
        --env.discover_packages_path=dexroam_train.sim --env.type=dexroam_sim \\
        --env.task=box_lift --eval.n_episodes=20 --eval.batch_size=1 --seed=0

Importing this module (LeRobot's `--env.discover_packages_path=dexroam_train.sim` imports every
module of the package) registers:
- the `EnvConfig` subclass `dexroam_sim` (`DexRoamSimEnvConfig`): LeRobot builds the env with
  its gym integration (`sim_settings()`: `gym.make(gym_id, **gym_kwargs)`, the task's
  instruction as the prompt);
- one gym id per task, `dexroam_sim/<Task>-v0` (`BoxLift-v0`, `PickPlace-v0`), whose entry point
  is `LeRobotDexRoamEnv`: observations `{"pixels": {"head_stereo_left", "head_stereo_right"},
  "agent_pos": 53-D state}`, which LeRobot's `canonical_observation` names
  `observation.images.head_stereo_left|right` and `observation.state`, the keys the policies
  were trained on; `info["is_success"]` and `info["metrics"]` (progress and each milestone,
  0/1), which lerobot-eval records per episode.

The policy decides two settings the env cannot see: its action mode (how the arm/torso slots
are decoded) and its camera size. Unset (`--env.action_mode`, `--env.image_height/width`), they
are read from the policy lerobot-eval was given (`--policy.path`: its config.json's
`action_mode` and `input_features`), as `python -m dexroam_train.evaluate closed_loop` reads
them from the checkpoint; an explicit value wins.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from lerobot.envs.configs import EnvConfig

from dexroam_train.core import layout
from dexroam_train.sim.config import SimSettingError
from dexroam_train.sim.env import DexRoamSimEnv
from dexroam_train.sim.tasks import TASKS

logger = logging.getLogger(__name__)

ENV_TYPE = "dexroam_sim"
GYM_NAMESPACE = "dexroam_sim"  # the part of the gym id before "/" (EnvConfig.package_name)
DEFAULT_FPS = 10  # the simulator's control rate, the fps the scripted demos are converted at
DEFAULT_IMAGE_SIZE = (96, 128)  # DexRoamSimEnv's default (height, width)
# LeRobot names `pixels[name]` observation.images.<name>: the camera names are the last part of
# the dataset's image keys.
CAMERA_NAMES = tuple(key.rsplit(".", 1)[-1] for key in layout.IMAGE_KEYS)
CONTROL_MODES = {"relative": "delta", "absolute": "eef_pose"}  # LeRobot's words for the modes


def gym_task_name(task: str) -> str:
    """`box_lift` -> `BoxLift-v0`: the gym id's task part, in gym's CamelCase convention."""
    return "".join(part.capitalize() for part in task.split("_")) + "-v0"


def gym_id(task: str) -> str:
    return f"{GYM_NAMESPACE}/{gym_task_name(task)}"


def task_of(name: str) -> str:
    """The project task behind `--env.task`: a task name (`box_lift`) or its gym task part
    (`BoxLift-v0`); anything else is the one named error."""
    by_gym = {gym_task_name(t): t for t in TASKS}
    if name in TASKS:
        return name
    if name in by_gym:
        return by_gym[name]
    raise SimSettingError("task", name, f"one of {sorted(TASKS)} (or {sorted(by_gym)})")


def default_episode_length(task: str, fps: float) -> int:
    """Control steps of the task's own duration at `fps` (DexRoamSimEnv's default)."""
    return int(round(TASKS[task].max_duration_s * fps))


# ---------------------------------------------------------------------- the gym env
class LeRobotDexRoamEnv(gym.Env):
    """`DexRoamSimEnv` with LeRobot's observation and info conventions (see the module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": DEFAULT_FPS}

    def __init__(self, task: str = "box_lift", render_mode: str | None = "rgb_array", **sim: Any):
        self.sim = DexRoamSimEnv(task=task_of(task), **sim)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.sim.control_hz}
        self.task = self.sim.task.name
        self.task_description = self.sim.language
        state = self.sim.observation_space[layout.STATE_KEY]
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Dict(
                    {
                        name: self.sim.observation_space[key]
                        for name, key in zip(CAMERA_NAMES, layout.IMAGE_KEYS)
                    }
                ),
                "agent_pos": state,
            }
        )
        self.action_space = self.sim.action_space
        self._last_obs: dict[str, np.ndarray] | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        obs, info = self.sim.reset(seed=seed, options=options)
        return self._observation(obs), self._info(info)

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.sim.step(action)
        return self._observation(obs), reward, terminated, truncated, self._info(info)

    def render(self) -> np.ndarray | None:
        """The head's left view of the last observation (what lerobot-eval's videos show)."""
        if self._last_obs is None:
            return None
        return self._last_obs[layout.IMAGE_KEYS[0]]

    def close(self) -> None:
        self.sim.close()

    def _observation(self, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        self._last_obs = obs
        return {
            "pixels": {name: obs[key] for name, key in zip(CAMERA_NAMES, layout.IMAGE_KEYS)},
            "agent_pos": obs[layout.STATE_KEY],
        }

    @staticmethod
    def _info(info: dict[str, Any]) -> dict[str, Any]:
        return {**info, "metrics": episode_metrics(info)}


def episode_metrics(info: dict[str, Any]) -> dict[str, float]:
    """What lerobot-eval records per episode besides success: progress and each milestone."""
    metrics = {"progress": float(info["progress"])}
    metrics.update({f"milestone_{k}": float(v) for k, v in info["milestones"].items()})
    return metrics


def register_gym_envs() -> None:
    """`dexroam_sim/<Task>-v0` for every task (idempotent: a re-import keeps the registration)."""
    for task in TASKS:
        if gym_id(task) in gym.registry:
            continue
        gym.register(
            gym_id(task),
            entry_point=f"{__name__}:LeRobotDexRoamEnv",
            max_episode_steps=default_episode_length(task, DEFAULT_FPS),
            kwargs={"task": task},
        )


register_gym_envs()


# ---------------------------------------------------------------------- the EnvConfig
def _policy_config_from_cli() -> dict | None:
    """The config.json of the policy `lerobot-eval --policy.path=...` was given, if any."""
    from lerobot.configs.parser import get_path_arg

    path = get_path_arg("policy")
    if not path:
        return None
    for candidate in (Path(path), Path(path) / "pretrained_model"):
        file = candidate / "config.json"
        if file.is_file():
            return json.loads(file.read_text())
    return None


def _policy_image_size(policy_cfg: dict) -> tuple[int, int] | None:
    shape = ((policy_cfg.get("input_features") or {}).get(layout.IMAGE_KEYS[0]) or {}).get("shape")
    return (int(shape[-2]), int(shape[-1])) if shape and len(shape) == 3 else None


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class DexRoamSimEnvConfig(EnvConfig):
    """`--env.type=dexroam_sim`: the simulated DexRoam robot in one task.

    task: `box_lift` | `pick_place` (or the gym task part, `BoxLift-v0`).
    fps: control steps per second (the dataset's fps; the scripted demos are converted at 10).
    episode_length: control steps before truncation (None: the task's duration at fps).
    image_height / image_width: each head view (None: the policy's, else 96 x 128).
    action_mode: relative | absolute, as the policy was trained (None: the policy's record).
    terminate_on_success: end an episode at its first successful step (the success lerobot-eval
        reports is "any step succeeded" either way).
    """

    task: str | None = "box_lift"
    fps: int = DEFAULT_FPS
    episode_length: int | None = None
    image_height: int | None = None
    image_width: int | None = None
    action_mode: str | None = None
    terminate_on_success: bool = True
    physics_dt: float = 0.002

    def __post_init__(self) -> None:
        self.task = task_of(self.task or "box_lift")
        policy_cfg = None
        if self.action_mode is None or self.image_height is None or self.image_width is None:
            policy_cfg = _policy_config_from_cli()
        if self.action_mode is None:
            self.action_mode = (policy_cfg or {}).get("action_mode") or "relative"
            if policy_cfg is None:
                logger.warning("env.action_mode unset and no --policy.path: using 'relative'")
        size = _policy_image_size(policy_cfg or {}) or DEFAULT_IMAGE_SIZE
        self.image_height = self.image_height or size[0]
        self.image_width = self.image_width or size[1]
        if self.episode_length is None:
            self.episode_length = default_episode_length(self.task, self.fps)

    @property
    def package_name(self) -> str:
        return GYM_NAMESPACE

    @property
    def gym_id(self) -> str:
        return gym_id(self.task)

    @property
    def gym_kwargs(self) -> dict:
        return {
            "max_episode_steps": self.episode_length,  # gym.make's TimeLimit
            "max_steps": self.episode_length,  # the env's own truncation, the same step
            "image_size": (self.image_height, self.image_width),
            "action_mode": self.action_mode,
            "control_hz": float(self.fps),
            "physics_dt": self.physics_dt,
            "terminate_on_success": self.terminate_on_success,
        }

    def sim_settings(self) -> dict[str, Any]:
        """LeRobot's gym integration (`lerobot.sim.integrations.gym`): `gym.make(gym_id,
        **gym_kwargs)`, the task's instruction as each env's `task_description` (the prompt)."""
        control_mode = CONTROL_MODES[self.action_mode]
        return {
            "type": "gym",
            "task": self.task,
            "fps": self.fps,
            "control_mode": control_mode,
            "semantics": f"{ENV_TYPE}-{self.action_mode}-v1",
            "state_names": tuple(layout.state_names()),
            "action_names": tuple(layout.action_names()),
            "robot_type": ENV_TYPE,
            "kwargs": {
                "gym_id": self.gym_id,
                "gym_kwargs": self.gym_kwargs,
                "disable_env_checker": self.disable_env_checker,
                "instruction": TASKS[self.task].language,
            },
        }
