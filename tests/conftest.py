"""Fixtures shared by the whole suite: the offline environment, paths to the repository and to
tests/fixtures/, small LeRobot datasets written by the project's converter path, the composed
training config, tiny real checkpoints/bundles for the deploy side, synthetic S1-like episodes,
and the two-process trainer launch."""

import os
import tempfile

# Offline by default: nothing in the test-suite may reach a hub.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "offline")
# the stage-1 cache's default root (conf/train.yaml): the suite's own, never the user's cache
os.environ.setdefault("DEXROAM_CACHE_DIR", tempfile.mkdtemp(prefix="dexroam-test-cache-"))


import json  # noqa: E402  (after the environment above)
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dexroam_train.core import geometry as geo  # noqa: E402
from dexroam_train.core import layout  # noqa: E402

TESTS_ROOT = Path(__file__).resolve().parent


# ------------------------------------------------------------------------------------- paths
@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository checkout the tests belong to (the folder above tests/)."""
    return TESTS_ROOT.parent


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    """tests/fixtures/: the data files (recorder captures, checkpoint layouts, golden outputs)."""
    return TESTS_ROOT / "fixtures"


# ----------------------------------------------------------------------- training datasets
SYNTHETIC_FPS = 30  # synthetic_dexroam_arrays samples its trajectories at 30 Hz


def _make_dataset(
    root: Path,
    sources: list[str],
    length: int = 20,
    height: int = 48,
    width: int = 64,
    fps: int = SYNTHETIC_FPS,
    task: str = "pick the can",
    seed: int = 0,
    action_mode: str = "relative",
) -> Path:
    """One episode per entry of `sources` ("robot"/"human"), in that order, in one dataset."""
    from dexroam_train.data_adapters.dexroam_hdf5 import (
        DexRoamHDF5Reader,
        synthetic_dexroam_arrays,
        write_dexroam_hdf5,
    )
    from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset

    root = Path(root)
    raw = root.parent / f"{root.name}_hdf5"
    episodes = []
    for ep, source in enumerate(sources):
        path = write_dexroam_hdf5(
            raw / f"episode_{ep:03d}.hdf5",
            synthetic_dexroam_arrays(T=length, height=height, width=width, seed=seed * 1000 + ep),
        )
        episodes += DexRoamHDF5Reader(source_tag=source, task=task).read(path)
    write_lerobot_dataset(
        episodes,
        root,
        repo_id=f"test/{root.name}",
        fps=fps,
        task=task,
        action_mode=action_mode,
        encode_workers=1,
        show_progress=False,
    )
    return root


@pytest.fixture(scope="session")
def make_dataset():
    """Factory `make_dataset(root, sources, length=20, ...) -> root`: a small LeRobot v3.0 dataset
    written by the project's own converter path.

    Each episode is a synthetic DexRoam HDF5 file
    (`data_adapters.dexroam_hdf5.synthetic_dexroam_arrays`: smooth poses, BGR frames with a moving
    pattern, one zero-norm quaternion), read back by `DexRoamHDF5Reader` with the episode's source
    tag and converted by `data_adapters.lerobot_writer.write_lerobot_dataset` -- the same code
    `python -m dexroam_train.convert` runs. So the tests consume exactly what users train on:
    video features, 53-D state / 56-D action from the action-semantic stage, per-episode stats,
    and the `meta/dexroam_episodes.jsonl` sidecar with each episode's `source`. One episode per
    entry of `sources` ("robot"/"human"), in that order, in one dataset."""
    return _make_dataset


def _meta_only_dataset(root: Path, action_mode: str | None) -> Path:
    root = Path(root)
    (root / "meta").mkdir(parents=True)
    info = {
        "converter": "dexroam_train.convert",
        **({"action_mode": action_mode} if action_mode else {}),
    }
    (root / "meta" / "dexroam.json").write_text(json.dumps(info))
    return root


@pytest.fixture(scope="session")
def meta_only_dataset():
    """Factory `meta_only_dataset(root, action_mode) -> root`: a directory with just the
    converter's meta/dexroam.json (recording `action_mode`, or not, for None): enough for the code
    that reads a dataset's action semantics."""
    return _meta_only_dataset


def _compose(config_name: str, overrides: list[str]):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="dexroam_train.conf", version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides)


@pytest.fixture(scope="session")
def compose_config():
    """Factory `compose_config(config_name, overrides) -> DictConfig`: one of the apps' configs
    (conf/<config_name>.yaml) composed by Hydra, as its `python -m dexroam_train...` composes it."""
    return _compose


@pytest.fixture(scope="session")
def compose_train():
    """Factory `compose_train(overrides) -> DictConfig`: the training config (conf/train.yaml)."""
    return lambda overrides: _compose("train", overrides)


# ------------------------------------------------------------- deploy: checkpoints, bundles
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


class DeployKit:
    """Real tiny policy checkpoints and bundles for the export / serve tests (built once per test
    session, on first use), plus what clients send.

    A checkpoint is written exactly as training writes it (`training.checkpoints.save_checkpoint`:
    LeRobot layout, processors with per-source normalization state, `train_config.yaml`), from a
    tiny policy built by the policies' own factory, its config's `action_mode` set as the trainer
    sets it from the datasets' recorded mode (where export and the runtime read it). The "dataset"
    it names carries only the converter's `meta/dexroam.json`.
    """

    IMAGE_H, IMAGE_W = 48, 64
    HORIZON = 4

    # What clients send, written from the published DexRoam wire layouts (independently of the
    # servers' own mapping code): openpi's flat keys and Isaac-GR00T's modality config.
    OPENPI_KEYS = {
        layout.IMAGE_KEYS[0]: "observation/images/head_stereo_left",
        layout.IMAGE_KEYS[1]: "observation/images/head_stereo_right",
        layout.STATE_KEY: "observation/state",
        "task": "prompt",
    }
    GR00T_VIDEO = {
        "head_stereo_left": layout.IMAGE_KEYS[0],
        "head_stereo_right": layout.IMAGE_KEYS[1],
    }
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

    def __init__(self, root: Path):
        self.root = root
        self._checkpoints: dict[tuple[str, str], dict] = {}
        self._bundles: dict[tuple[str, str], Path] = {}

    def dataset_stats(self, seed: int = 0) -> dict:
        """Per-source stats, deliberately different for robot and human."""
        rng = np.random.default_rng(seed)
        return {
            src: {
                layout.STATE_KEY: _stats(layout.STATE_DIM, rng, shift),
                layout.ACTION_KEY: _stats(layout.ACTION_DIM, rng, shift),
            }
            for src, shift in (("robot", 0.0), ("human", 0.7))
        }

    def tiny_config(self, policy_type: str) -> Any:
        from lerobot.configs.types import FeatureType, PolicyFeature

        feats = {
            k: PolicyFeature(type=FeatureType.VISUAL, shape=(3, self.IMAGE_H, self.IMAGE_W))
            for k in layout.IMAGE_KEYS
        }
        feats[layout.STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(layout.STATE_DIM,))
        out = {
            layout.ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(layout.ACTION_DIM,))
        }
        common = {
            "chunk_size": self.HORIZON,
            "n_action_steps": self.HORIZON,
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

    def observation(self, seed: int = 0) -> dict:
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
            k: rng.integers(0, 256, size=(self.IMAGE_H, self.IMAGE_W, 3), dtype=np.uint8)
            for k in layout.IMAGE_KEYS
        }
        obs[layout.STATE_KEY] = state
        obs["task"] = "pick up the red cup"
        return obs

    def reference_actions(self, policy: Any, pre: Any, post: Any, obs: dict, seed: int):
        """Direct inference with the in-memory policy objects (what training had), LeRobot
        batching; (H, 56) numpy."""
        import torch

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

    def train_config(self, dataset_root: Path, policy_type: str) -> str:
        """A training config as the trainer saves it (train_config.yaml: the typed TrainConfig)."""
        from dexroam_train.training.config import (
            AdamWConfig,
            RecipeConfig,
            TrainConfig,
            WarmupCosineConfig,
        )

        config = TrainConfig(
            policy={"type": policy_type, "variant": "tiny", "chunk_size": self.HORIZON},
            recipe=RecipeConfig(
                name="pretrain_cotrain_ft",
                stage1={"human": 1.0},
                stage2={"robot": 0.5, "human": 0.5},
            ),
            optimizer=AdamWConfig(lr=1e-4, betas=[0.9, 0.95], weight_decay=1e-5),
            scheduler=WarmupCosineConfig(warmup_ratio=0.05),
            seed=7,
        )
        config.data.robot.roots = [str(dataset_root)]
        config.data.robot.num_episodes = 10
        config.train.steps, config.train.batch_size = 10, 2
        return config.to_yaml()

    def checkpoint(self, policy_type: str = "dexroam_pi05", action_mode: str = "absolute") -> dict:
        """{"run_dir", "policy", "pre", "post"}: a tiny real policy saved as training saves it
        (built on first use, then the same one for the rest of the session)."""
        key = (policy_type, action_mode)
        if key not in self._checkpoints:
            self._checkpoints[key] = self._build_checkpoint(policy_type, action_mode)
        return self._checkpoints[key]

    def _build_checkpoint(self, policy_type: str, action_mode: str) -> dict:
        import torch

        from dexroam_train.policies.factory import make_policy_and_processors
        from dexroam_train.training.checkpoints import save_checkpoint

        torch.manual_seed(0)
        base = self.root / f"{policy_type}_{action_mode}"
        ds = base / "robot_dataset"
        (ds / "meta").mkdir(parents=True)
        (ds / "meta" / "dexroam.json").write_text(
            json.dumps({"converter": "dexroam_train.convert", "action_mode": action_mode})
        )
        config = self.tiny_config(policy_type)
        config.action_mode = action_mode  # as the trainer does (recipes.policy_config_factory)
        policy, pre, post = make_policy_and_processors(config, self.dataset_stats())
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
            model_files={"train_config.yaml": self.train_config(ds, policy_type)},
        )
        return {"run_dir": run, "policy": policy, "pre": pre, "post": post}

    def bundle(self, policy_type: str = "dexroam_pi05", action_mode: str = "absolute") -> Path:
        """The exported bundle of `checkpoint(policy_type, action_mode)` (exported once)."""
        key = (policy_type, action_mode)
        if key not in self._bundles:
            from dexroam_train.deploy.export import export_bundle

            ck = self.checkpoint(policy_type, action_mode)
            out = self.root / f"bundle_{policy_type}_{action_mode}"
            export_bundle(ck["run_dir"], out)
            self._bundles[key] = out
        return self._bundles[key]

    def openpi_observation(self, obs: dict) -> dict:
        """A DexRoam robot's openpi client observation for the canonical `obs`."""
        return {self.OPENPI_KEYS[k]: v for k, v in obs.items()}

    def gr00t_observation(self, observations: list[dict], flat: bool = False) -> dict:
        """Isaac-GR00T's batched layout (B, T=1, ...) for a list of canonical observations."""
        video = {
            g: np.stack([o[k] for o in observations])[:, None] for g, k in self.GR00T_VIDEO.items()
        }
        states = np.stack([o[layout.STATE_KEY] for o in observations]).astype(np.float32)
        state, start = {}, 0
        for name, dim in self.GR00T_STATE:
            state[name] = states[:, None, start : start + dim]
            start += dim
        assert start == layout.STATE_DIM
        tasks = [o["task"] for o in observations]
        if flat:
            return {
                **{f"video.{k}": v for k, v in video.items()},
                **{f"state.{k}": v for k, v in state.items()},
                self.GR00T_LANGUAGE: tasks,
            }
        return {
            "video": video,
            "state": state,
            "language": {self.GR00T_LANGUAGE: [[t] for t in tasks]},
        }

    def gr00t_action_to_chunks(self, action: dict, flat: bool = False) -> np.ndarray:
        """(B, H, 56) from a GR00T action map, concatenated in the modality config's key order."""
        return np.concatenate(
            [action[f"action.{k}" if flat else k] for k, _ in self.GR00T_ACTION], axis=-1
        )


@pytest.fixture(scope="session")
def deploy_kit(tmp_path_factory) -> DeployKit:
    """The session's `DeployKit`: tiny real checkpoints (`.checkpoint(policy_type, action_mode)`)
    and bundles (`.bundle(...)`), built once per session on first use, observations
    (`.observation(seed)`), the in-memory reference (`.reference_actions(...)`), the client
    layouts (`.openpi_observation`, `.gr00t_observation`, `.gr00t_action_to_chunks`) and their
    constants (`.HORIZON`, `.IMAGE_H`, `.IMAGE_W`, `.OPENPI_KEYS`, `.GR00T_*`)."""
    return DeployKit(tmp_path_factory.mktemp("dexroam_deploy_tests"))


# ------------------------------------------------------------------ synthetic S1-like episodes
# Small synthetic data for the eval tests: smooth joint trajectories of the S1-like model turned
# into Episodes (so every pose target is reachable) and written with the project's LeRobot writer.
@pytest.fixture(scope="session")
def s1_robot():
    """The S1-like robot model of the replay evaluation (`eval.replay.S1Like`), built once."""
    from dexroam_train.eval import replay as rp

    return rp.S1Like()


@pytest.fixture(scope="session")
def s1_joint_trajectory(s1_robot):
    """Factory `s1_joint_trajectory(rng, T, margin=0.15) -> (T, nq)`: a smooth (minimum-jerk
    blend) path between two random in-limit configurations of the S1-like model."""

    def joint_trajectory(rng: np.random.Generator, T: int, margin: float = 0.15) -> np.ndarray:
        r = s1_robot
        qa, qb = r.random_configuration(rng, margin), r.random_configuration(rng, margin)
        tau = np.linspace(0.0, 1.0, T)[:, None]
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        return qa + (qb - qa) * s

    return joint_trajectory


@pytest.fixture(scope="session")
def make_s1_episode(s1_robot, s1_joint_trajectory):
    """Factory `make_s1_episode(rng, T, source, task, speed=1.0, image_hw=(48, 64)) -> Episode`:
    the forward kinematics of an `s1_joint_trajectory` (so every pose target is reachable), hands
    opening and closing within the XHand limits, a base moving at `speed`, flat grey frames."""
    from dexroam_train.data_adapters.episode import Episode
    from dexroam_train.eval import replay as rp

    def make_episode(
        rng: np.random.Generator,
        T: int,
        source: str,
        task: str,
        speed: float = 1.0,
        image_hw: tuple[int, int] = (48, 64),
    ) -> Episode:
        r = s1_robot
        q = s1_joint_trajectory(rng, T)
        poses = {c: np.stack([r.fk(qt, c) for qt in q]) for c in rp.POSE_TARGETS}
        head = q[:, r.joint_idx["head"]]
        lo, hi = layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1]
        phase = np.linspace(0, np.pi, T)[:, None]
        hands = lo + (hi - lo) * (0.2 + 0.6 * np.sin(phase) ** 2) * rng.uniform(0.5, 1.0, 12)
        t = np.arange(T) / 30.0
        base = np.stack([speed * 0.3 * t, 0.05 * np.sin(t), 0.2 * t], axis=1)
        frames = np.full((T,) + image_hw + (3,), 100, dtype=np.uint8)
        return Episode(
            timestamps=t,
            arm_left=poses["arm_left"],
            arm_right=poses["arm_right"],
            torso=poses["torso"],
            hand_left=hands,
            hand_right=hands.copy(),
            head=head,
            images={k: frames for k in layout.IMAGE_KEYS},
            task=task,
            source=source,
            base_pose=base,
            name=f"{source}_{task}",
        )

    return make_episode


@pytest.fixture(scope="session")
def write_episodes():
    """Factory `write_episodes(path, episodes) -> path`: the episodes written as a LeRobot dataset
    at 30 fps with the project's writer."""

    def write_dataset(path: Path, episodes: list) -> Path:
        from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset

        write_lerobot_dataset(episodes, path, fps=30, show_progress=False)
        return path

    return write_dataset


# ------------------------------------------------------------------ multi-process training
# accelerate's own config file, as `accelerate config` writes it for one machine with 2 GPUs;
# with device=cpu every rank is a CPU process (gloo), so multi-process runs need no GPU
ACCELERATE_CONFIG = """\
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
num_machines: 1
machine_rank: 0
num_processes: 2
main_process_port: {port}
mixed_precision: 'no'
use_cpu: false
gpu_ids: all
rdzv_backend: static
same_network: true
"""

# what every multi-process test run of the trainer shares: tiny batches and validation, quiet
QUICK_TRAIN = (
    "train.batch_size=2",
    "policy.chunk_size=4",
    "validation.max_batches=1",
    "validation.batch_size=2",
    "wandb.mode=disabled",
    "train.progress=false",
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def launch_two_processes(tmp_path):
    """Run `accelerate launch --config_file <2-process config> -m dexroam_train device=cpu
    <overrides>` in `tmp_path` (a free rendezvous port per call); returns the CompletedProcess."""

    def launch(*overrides: str, timeout: int = 900) -> subprocess.CompletedProcess:
        port = _free_port()
        config = tmp_path / f"accelerate-{port}.yaml"
        config.write_text(ACCELERATE_CONFIG.format(port=port))
        cmd = [
            *(sys.executable, "-m", "accelerate.commands.launch", "--config_file", str(config)),
            *("-m", "dexroam_train", "device=cpu", *QUICK_TRAIN, *overrides),
        ]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        return subprocess.run(
            cmd, cwd=tmp_path, capture_output=True, text=True, timeout=timeout, env=env
        )

    return launch
