"""Fixtures of the policy tests (tests/policies/): synthetic dataset stats and raw (pre-processor)
batches, one intra-op thread, the tiny pi0.5-style policy, and the stock `lerobot-train` run on a
dataset written by the project's converter."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dexroam_train.core import layout

TASKS = ["pick up the cup and place it on the table", "open the drawer"]


# -------------------------------------------------------------------------- stats and batches
def _stats(seed: int = 0, n: int = 400, loc: float = 0.0, scale: float = 1.0) -> dict:
    rng = np.random.default_rng(seed)
    out = {}
    for key, dim in ((layout.STATE_KEY, layout.STATE_DIM), (layout.ACTION_KEY, layout.ACTION_DIM)):
        x = rng.normal(loc, scale, size=(n, dim)).astype(np.float32)
        out[key] = {
            "min": x.min(0),
            "max": x.max(0),
            "mean": x.mean(0),
            "std": x.std(0),
            "q01": np.quantile(x, 0.01, axis=0),
            "q99": np.quantile(x, 0.99, axis=0),
            "count": np.array([n]),
        }
    return out


@pytest.fixture(scope="session")
def policy_stats():
    """Factory `policy_stats(seed=0, n=400, loc=0.0, scale=1.0) -> dict`: LeRobot-style stats
    (min/max/mean/std/q01/q99/count) of Gaussian state and action samples."""
    return _stats


def _raw_batch(
    batch_size: int = 2,
    horizon: int = 8,
    seed: int = 0,
    hw: tuple[int, int] = (48, 64),
    source: list[int] | None = None,
) -> dict:
    g = torch.Generator().manual_seed(seed)
    batch = {key: torch.rand(batch_size, 3, *hw, generator=g) for key in layout.IMAGE_KEYS}
    batch[layout.STATE_KEY] = torch.randn(batch_size, layout.STATE_DIM, generator=g)
    batch[layout.ACTION_KEY] = torch.randn(batch_size, horizon, layout.ACTION_DIM, generator=g)
    batch["action_is_pad"] = torch.zeros(batch_size, horizon, dtype=torch.bool)
    batch["task"] = [TASKS[i % len(TASKS)] for i in range(batch_size)]
    if source is not None:
        batch[layout.SOURCE_ID_KEY] = torch.tensor(source)
    return batch


@pytest.fixture(scope="session")
def raw_batch():
    """Factory `raw_batch(batch_size=2, horizon=8, seed=0, hw=(48, 64), source=None) -> dict`:
    a raw (pre-processor) batch: both stereo views in [0, 1], state, action chunk, pad mask, task
    text (and source_id if `source` is given)."""
    return _raw_batch


@pytest.fixture
def single_thread():
    """One intra-op thread: on the shared 2-core machine, OpenMP spinning across busy cores
    makes tiny models 10x slower than one thread."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


# -------------------------------------------------------------------------- tiny pi0.5 policy
def _tiny_pi05_config(**overrides):
    from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config

    kw = dict(chunk_size=8, n_action_steps=8, device="cpu")
    kw.update(overrides)
    return DexroamPi05Config.tiny(**kw)


@pytest.fixture(scope="session")
def tiny_pi05_config():
    """Factory `tiny_pi05_config(**overrides) -> DexroamPi05Config`: the tiny preset, chunk 8,
    CPU."""
    return _tiny_pi05_config


@pytest.fixture(scope="session")
def tiny_pi05_policy():
    """Factory `tiny_pi05_policy(seed=0, **config_overrides) -> (policy, pre, post)`: a tiny
    pi0.5-style policy (seeded init) and its processors for `policy_stats()`."""
    from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy
    from dexroam_train.policies.pi05.processor_pi05 import make_dexroam_pi05_pre_post_processors

    def tiny_policy(seed: int = 0, **overrides):
        torch.manual_seed(seed)
        cfg = _tiny_pi05_config(**overrides)
        policy = DexroamPi05Policy(cfg)
        pre, post = make_dexroam_pi05_pre_post_processors(cfg, dataset_stats=_stats())
        return policy, pre, post

    return tiny_policy


def _randomize_adarms(policy, seed: int = 0) -> None:
    from dexroam_train.policies.pi05.backbone import AdaRMSNorm

    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in policy.modules():
            if isinstance(module, AdaRMSNorm):
                module.dense.weight.copy_(
                    0.05 * torch.randn(module.dense.weight.shape, generator=g)
                )
                module.dense.bias.copy_(0.5 * torch.randn(module.dense.bias.shape, generator=g))


@pytest.fixture(scope="session")
def randomize_adarms():
    """Factory `randomize_adarms(policy, seed=0)`: open the pi0.5 expert's zero-initialized gates
    so the prefix actually matters (what training does after a few steps); tests of
    caching/isolation would be trivial otherwise."""
    return _randomize_adarms


# ------------------------------------------------------------------------- stock lerobot-train
# Shared by the policies' stock-`lerobot-train` tests: a converted dataset and the CLI run.
LEROBOT_REPO_ID = "local/dexroam_policy_test"
LEROBOT_FPS = 30


@pytest.fixture(scope="session")
def converted_dataset():
    """Factory `converted_dataset(root, lengths=(20, 24), hw=(48, 64), sources=None) -> root`.

    Writes synthetic DexRoam HDF5 episodes (the package's own generator) and converts them with
    the project's converter API (same code path as `python -m dexroam_train.convert
    source=dexroam_hdf5`), so the policies train on what users will have. `sources`: the source
    tag of each episode (default all "robot", as the public release). The dataset's repo id is
    `converted_dataset.repo_id`."""
    import h5py

    def converted_dataset(
        root: Path,
        lengths: tuple[int, ...] = (20, 24),
        hw: tuple[int, int] = (48, 64),
        sources: tuple[str, ...] | None = None,
    ) -> Path:
        from dexroam_train.data_adapters.dexroam_hdf5 import (
            DexRoamHDF5Reader,
            synthetic_dexroam_arrays,
        )
        from dexroam_train.data_adapters.lerobot_writer import write_lerobot_dataset

        sources = sources or ("robot",) * len(lengths)
        episodes = []
        for i, (length, source) in enumerate(zip(lengths, sources, strict=True)):
            reader = DexRoamHDF5Reader(source)
            path = root.parent / f"{root.name}_raw" / f"ep{i}.hdf5"
            path.parent.mkdir(parents=True, exist_ok=True)
            with h5py.File(path, "w") as f:
                for key, value in synthetic_dexroam_arrays(
                    T=length, height=hw[0], width=hw[1], seed=i
                ).items():
                    f.create_dataset(key, data=value)
            episodes.extend(reader.read(path))
        write_lerobot_dataset(
            episodes,
            root,
            repo_id=LEROBOT_REPO_ID,
            fps=LEROBOT_FPS,
            task="pick up the red cup",
            show_progress=False,
        )
        return root

    converted_dataset.repo_id = LEROBOT_REPO_ID
    return converted_dataset


def _run_lerobot_train_args(
    args: list[str], cwd: Path, timeout: int = 600
) -> subprocess.CompletedProcess:
    # the console script of the interpreter running the tests (its venv need not be on PATH)
    beside = Path(sys.executable).parent / "lerobot-train"
    exe = str(beside) if beside.is_file() else shutil.which("lerobot-train")
    assert exe is not None, "lerobot-train console script not found (lerobot not installed?)"
    env = {
        **os.environ,
        "HF_HUB_OFFLINE": "1",
        "WANDB_MODE": "offline",
        "OMP_NUM_THREADS": "1",
    }
    return subprocess.run(
        [exe, *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd
    )


@pytest.fixture(scope="session")
def run_lerobot_train_args():
    """Factory `run_lerobot_train_args(args, cwd, timeout=600) -> CompletedProcess`: the stock
    `lerobot-train` console script with exactly `args` (nothing added), in a subprocess,
    offline, one OpenMP thread."""
    return _run_lerobot_train_args


@pytest.fixture(scope="session")
def run_lerobot_train():
    """Factory `run_lerobot_train(dataset_root, output_dir, policy_args, *, steps=2,
    batch_size=2, timeout=600) -> CompletedProcess`: the stock `lerobot-train` console script in
    a subprocess on CPU, on a `converted_dataset`."""

    def run_lerobot_train(
        dataset_root: Path,
        output_dir: Path,
        policy_args: list[str],
        *,
        steps: int = 2,
        batch_size: int = 2,
        timeout: int = 600,
    ) -> subprocess.CompletedProcess:
        args = [
            f"--dataset.repo_id={LEROBOT_REPO_ID}",
            f"--dataset.root={dataset_root}",
            "--dataset.video_backend=pyav",
            "--policy.discover_packages_path=dexroam_train.policies",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            *policy_args,
            f"--steps={steps}",
            f"--batch_size={batch_size}",
            "--num_workers=0",
            f"--save_freq={steps}",
            "--log_freq=1",
            "--env_eval_freq=0",
            "--trackio.enable=false",
            f"--output_dir={output_dir}",
        ]
        return _run_lerobot_train_args(args, output_dir.parent, timeout)

    return run_lerobot_train


def _lerobot_train_commands(markdown: str) -> list[list[str]]:
    """Every `lerobot-train` command of the fenced code blocks of `markdown`, continuation lines
    joined, split as the shell splits it (comments dropped), program name first."""
    commands = []
    for block in re.findall(r"^```[^\n]*\n(.*?)^```", markdown, flags=re.M | re.S):
        for line in block.replace("\\\n", " ").splitlines():
            if line.strip().startswith("lerobot-train"):
                commands.append(shlex.split(line, comments=True))
    return commands


@pytest.fixture(scope="session")
def lerobot_train_commands(repo_root):
    """Factory `lerobot_train_commands(relative_path) -> [argv]`: the `lerobot-train` commands
    written in the code blocks of one markdown file of the repository (README.md, docs/...)."""

    def commands_in(relative_path: str) -> list[list[str]]:
        return _lerobot_train_commands((repo_root / relative_path).read_text())

    return commands_in
