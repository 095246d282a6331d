"""Shared by the policies' stock-`lerobot-train` tests: a converted dataset and the CLI run.

`converted_dataset` writes synthetic DexRoam HDF5 episodes (the package's own generator) and
converts them with the project's converter API (same code path as `python -m
dexroam_train.convert source=dexroam_hdf5`), so the policies train on what users will have.
`run_lerobot_train` runs the stock `lerobot-train` console script in a subprocess on CPU.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py

REPO_ID = "local/dexroam_policy_test"
FPS = 30


def converted_dataset(
    root: Path,
    lengths: tuple[int, ...] = (20, 24),
    hw: tuple[int, int] = (48, 64),
    sources: tuple[str, ...] | None = None,
) -> Path:
    """`sources`: the source tag of each episode (default all "robot", as the public release)."""
    from dexroam_train.data_adapters.dexroam_hdf5 import DexRoamHDF5Reader, synthetic_dexroam_arrays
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
        episodes, root, repo_id=REPO_ID, fps=FPS, task="pick up the red cup", show_progress=False
    )
    return root


def run_lerobot_train(
    dataset_root: Path,
    output_dir: Path,
    policy_args: list[str],
    *,
    steps: int = 2,
    batch_size: int = 2,
    timeout: int = 600,
) -> subprocess.CompletedProcess:
    # the console script of the interpreter running the tests (its venv need not be on PATH)
    beside = Path(sys.executable).parent / "lerobot-train"
    exe = str(beside) if beside.is_file() else shutil.which("lerobot-train")
    assert exe is not None, "lerobot-train console script not found (lerobot not installed?)"
    cmd = [
        exe,
        f"--dataset.repo_id={REPO_ID}",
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
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=output_dir.parent
    )
