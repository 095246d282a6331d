"""Real tiny policy checkpoints and bundles for the export / serve tests (built once per process).

A checkpoint is written exactly as training writes it (`training.checkpoints.save_checkpoint`:
LeRobot layout, processors with per-source normalization state, `train_config.yaml`), from a
tiny policy built by the policies' own factory, its config's `action_mode` set as the trainer sets
it from the datasets' recorded mode (where export and the runtime read it). The "dataset" it
names carries only the converter's `meta/dexroam.json`.
"""

from __future__ import annotations

import atexit
import functools
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dexroam_train import geometry as geo
from dexroam_train import layout

IMAGE_H, IMAGE_W = 48, 64
HORIZON = 4
_ROOT = Path(tempfile.mkdtemp(prefix="dexroam_deploy_tests_"))
atexit.register(shutil.rmtree, _ROOT, ignore_errors=True)


def _stats(dim: int, rng: np.random.Generator, shift: float) -> dict[str, np.ndarray]:
    lo = shift - 1.0 - rng.random(dim)
    hi = shift + 1.0 + rng.random(dim)
    return {
        "min": lo,
        "max": hi,
        "mean": (lo + hi) / 2,
        "std": (hi - lo) / 4,
        "q01": lo * 0.9,
        "q99": hi * 0.9,
        "count": np.array([100]),
    }


def dataset_stats(seed: int = 0) -> dict:
    """Per-source stats, deliberately different for robot and human."""
    rng = np.random.default_rng(seed)
    return {
        src: {
            layout.STATE_KEY: _stats(layout.STATE_DIM, rng, shift),
            layout.ACTION_KEY: _stats(layout.ACTION_DIM, rng, shift),
        }
        for src, shift in (("robot", 0.0), ("human", 0.7))
    }


def tiny_config(policy_type: str) -> Any:
    from lerobot.configs.types import FeatureType, PolicyFeature

    feats = {
        k: PolicyFeature(type=FeatureType.VISUAL, shape=(3, IMAGE_H, IMAGE_W))
        for k in layout.IMAGE_KEYS
    }
    feats[layout.STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(layout.STATE_DIM,))
    out = {layout.ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(layout.ACTION_DIM,))}
    common = {
        "chunk_size": HORIZON,
        "n_action_steps": HORIZON,
        "input_features": feats,
        "output_features": out,
        "device": "cpu",
        "per_source_stats": True,
    }
    if policy_type == "dexroam_pi05":
        from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config

        return DexroamPi05Config.tiny(**common)
    if policy_type == "dexroam_groot":
        from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig

        return DexroamGrootConfig(preset="tiny", **common)
    raise ValueError(policy_type)


def observation(seed: int = 0) -> dict:
    """A valid robot observation: random images, a state with proper poses."""
    rng = np.random.default_rng(seed)
    state = np.zeros(layout.STATE_DIM, dtype=np.float32)
    for name in layout.POSE_COMPONENTS:
        R = geo.rot_z(rng.uniform(-np.pi, np.pi))
        state[layout.state_slice(name)] = geo.matrix_to_pose9(
            geo.make_pose(R, rng.normal(size=3) * 0.3)
        )
    for name in layout.HAND_COMPONENTS:
        lo, hi = layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1]
        state[layout.state_slice(name)] = rng.uniform(lo, hi)
    state[layout.state_slice("head")] = rng.uniform(-0.5, 0.5, size=2)
    obs = {
        k: rng.integers(0, 256, size=(IMAGE_H, IMAGE_W, 3), dtype=np.uint8)
        for k in layout.IMAGE_KEYS
    }
    obs[layout.STATE_KEY] = state
    obs["task"] = "pick up the red cup"
    return obs


def reference_actions(policy: Any, pre: Any, post: Any, obs: dict, seed: int) -> np.ndarray:
    """Direct inference with the in-memory policy objects (what training had), LeRobot batching."""
    batch = {
        k: torch.from_numpy(obs[k]).permute(2, 0, 1).float().div(255).unsqueeze(0)
        for k in layout.IMAGE_KEYS
    }
    batch[layout.STATE_KEY] = torch.from_numpy(obs[layout.STATE_KEY]).unsqueeze(0)
    batch["task"] = [obs["task"]]
    batch[layout.SOURCE_ID_KEY] = torch.tensor([layout.source_id("robot")])
    with torch.inference_mode():
        batch = pre(batch)
        torch.manual_seed(seed)
        chunk = post(policy.predict_action_chunk(batch))
    return chunk[0].float().numpy()


def train_config(dataset_root: Path, policy_type: str) -> str:
    """A training config as the trainer saves it (train_config.yaml: the typed TrainConfig)."""
    from dexroam_train.training.config import (
        AdamWConfig,
        RecipeConfig,
        TrainConfig,
        WarmupCosineConfig,
    )

    config = TrainConfig(
        policy={"type": policy_type, "variant": "tiny", "chunk_size": HORIZON},
        recipe=RecipeConfig(
            name="pretrain_cotrain_ft", stage1={"human": 1.0}, stage2={"robot": 0.5, "human": 0.5}
        ),
        optimizer=AdamWConfig(lr=1e-4, betas=[0.9, 0.95], weight_decay=1e-5),
        scheduler=WarmupCosineConfig(warmup_ratio=0.05),
        seed=7,
    )
    config.data.robot.roots = [str(dataset_root)]
    config.data.robot.num_episodes = 10
    config.train.steps, config.train.batch_size = 10, 2
    return config.to_yaml()


def checkpoint(policy_type: str = "dexroam_pi05", action_mode: str = "absolute") -> dict:
    """{"run_dir", "policy", "pre", "post"}: a tiny real policy saved as training saves it."""
    return _checkpoint(policy_type, action_mode)


@functools.cache
def _checkpoint(policy_type: str, action_mode: str) -> dict:
    from dexroam_train.policies.factory import make_policy_and_processors
    from dexroam_train.training.checkpoints import save_checkpoint

    torch.manual_seed(0)
    base = _ROOT / f"{policy_type}_{action_mode}"
    ds = base / "robot_dataset"
    (ds / "meta").mkdir(parents=True)
    (ds / "meta" / "dexroam.json").write_text(
        json.dumps({"converter": "dexroam_train.convert", "action_mode": action_mode})
    )
    config = tiny_config(policy_type)
    config.action_mode = action_mode  # as the trainer does (recipes.policy_config_factory)
    policy, pre, post = make_policy_and_processors(config, dataset_stats())
    policy.eval()
    run = base / "run"
    save_checkpoint(
        run,
        step=10,
        total_steps=10,
        policy=policy,
        preprocessor=pre,
        postprocessor=post,
        optimizer=None,
        scheduler=None,
        sampler_state=None,
        config_yaml=train_config(ds, policy_type),
    )
    return {"run_dir": run, "policy": policy, "pre": pre, "post": post}


def bundle(policy_type: str = "dexroam_pi05", action_mode: str = "absolute") -> Path:
    return _bundle(policy_type, action_mode)


@functools.cache
def _bundle(policy_type: str, action_mode: str) -> Path:
    from dexroam_train.export import export_bundle

    ck = checkpoint(policy_type, action_mode)
    out = _ROOT / f"bundle_{policy_type}_{action_mode}"
    export_bundle(ck["run_dir"], out)
    return out


# ---------------------------------------------------------------------------- client layouts
# What clients send, written from the published DexRoam wire layouts (independently of the
# servers' own mapping code): openpi's flat keys and Isaac-GR00T's modality config.
OPENPI_KEYS = {
    layout.IMAGE_KEYS[0]: "observation/images/head_stereo_left",
    layout.IMAGE_KEYS[1]: "observation/images/head_stereo_right",
    layout.STATE_KEY: "observation/state",
    "task": "prompt",
}
GR00T_VIDEO = {"head_stereo_left": layout.IMAGE_KEYS[0], "head_stereo_right": layout.IMAGE_KEYS[1]}
GR00T_STATE = [
    ("left_arm", 9),
    ("right_arm", 9),
    ("torso", 9),
    ("left_dex_hand", 12),
    ("right_dex_hand", 12),
    ("head_joint", 2),
]
GR00T_ACTION = [
    ("left_dex_hand", 12),
    ("right_dex_hand", 12),
    ("left_arm", 9),
    ("right_arm", 9),
    ("torso", 9),
    ("head_joint", 2),
    ("mobile_relative", 3),
]
GR00T_LANGUAGE = "annotation.human.task_description"


def openpi_observation(obs: dict) -> dict:
    """A DexRoam robot's openpi client observation for the canonical `obs`."""
    return {OPENPI_KEYS[k]: v for k, v in obs.items()}


def gr00t_observation(observations: list[dict], flat: bool = False) -> dict:
    """Isaac-GR00T's batched layout (B, T=1, ...) for a list of canonical observations."""
    video = {g: np.stack([o[k] for o in observations])[:, None] for g, k in GR00T_VIDEO.items()}
    states = np.stack([o[layout.STATE_KEY] for o in observations]).astype(np.float32)
    state, start = {}, 0
    for name, dim in GR00T_STATE:
        state[name] = states[:, None, start : start + dim]
        start += dim
    assert start == layout.STATE_DIM
    tasks = [o["task"] for o in observations]
    if flat:
        return {
            **{f"video.{k}": v for k, v in video.items()},
            **{f"state.{k}": v for k, v in state.items()},
            GR00T_LANGUAGE: tasks,
        }
    return {"video": video, "state": state, "language": {GR00T_LANGUAGE: [[t] for t in tasks]}}


def gr00t_action_to_chunks(action: dict, flat: bool = False) -> np.ndarray:
    """(B, H, 56) from a GR00T action map, concatenated in the modality config's key order."""
    return np.concatenate([action[f"action.{k}" if flat else k] for k, _ in GR00T_ACTION], axis=-1)
