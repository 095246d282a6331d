import os

# Offline by default: nothing in the test-suite may reach a hub.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "offline")


import socket  # noqa: E402  (after the environment above)
import subprocess  # noqa: E402
import sys  # noqa: E402

import pytest  # noqa: E402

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
