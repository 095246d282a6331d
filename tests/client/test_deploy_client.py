"""The light client distribution (client/, `dexroam-client`) installed alone into a fresh virtualenv
without torch, LeRobot or dexroam-train, talking to served bundles over both protocols."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dexroam_train.core import layout
from dexroam_train.policies.runtime import load_policy
from dexroam_train.deploy.websocket_server import WebsocketPolicyServer
from dexroam_train.deploy.zmq_server import ZmqPolicyServer


@pytest.fixture(scope="session")
def client_python(tmp_path_factory, repo_root) -> Path:
    """A plain venv (no system site-packages) with only `pip install client/` (numpy, msgpack,
    websockets, pyzmq from the package index / pip cache); built once per test session."""
    root = tmp_path_factory.mktemp("light_client")
    src = root / "client"  # installed from a copy: the shared tree gets no build/ or egg-info
    shutil.copytree(
        repo_root / "client",
        src,
        ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"),
    )
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    proc = subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--disable-pip-version-check", str(src)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return python


SCRIPT = textwrap.dedent("""
    import importlib.util, json, sys
    import numpy as np
    for heavy in ("torch", "lerobot", "dexroam_train", "transformers"):
        assert importlib.util.find_spec(heavy) is None, heavy + " is installed in the client venv"
    from dexroam_client import Gr00tClient, OpenpiClient, codec
    from dexroam_client.keys import GR00T_ACTION_KEYS, GR00T_LANGUAGE_KEY, GR00T_STATE_DIMS, GR00T_STATE_KEYS
    ws_port, zmq_port, obs_file, out_file = sys.argv[1:5]
    data = np.load(obs_file)
    left, right, state = data["left"], data["right"], data["state"]
    task = "pick up the red cup"
    policy = OpenpiClient("127.0.0.1", int(ws_port), timeout_s=300)
    reply = policy.infer({"observation/images/head_stereo_left": left,
                          "observation/images/head_stereo_right": right,
                          "observation/state": state, "prompt": task, "seed": 7})
    policy.close()
    gr00t = Gr00tClient("127.0.0.1", int(zmq_port), timeout_ms=300_000)
    assert gr00t.ping()
    config = gr00t.get_modality_config()
    assert config["action"]["as_json"]["modality_keys"] == list(GR00T_ACTION_KEYS)
    parts, start = {}, 0
    for key, dim in zip(GR00T_STATE_KEYS, GR00T_STATE_DIMS):
        parts[key] = state[None, None, start:start + dim]
        start += dim
    action, info = gr00t.get_action({
        "video": {"head_stereo_left": left[None, None], "head_stereo_right": right[None, None]},
        "state": parts, "language": {GR00T_LANGUAGE_KEY: [[task]]}}, {"seed": 7})
    gr00t.close()
    np.savez(out_file, openpi=reply["actions"],
             gr00t=np.concatenate([action[k] for k in GR00T_ACTION_KEYS], axis=-1)[0])
    print("MODULES=" + json.dumps(sorted({m.split(".")[0] for m in sys.modules})))
    print("CLIENT=" + codec.__file__)
""")


def test_light_client_alone_talks_to_both_servers(client_python, tmp_path, deploy_kit):
    policy = load_policy(deploy_kit.bundle("dexroam_pi05"), device="cpu")
    obs = deploy_kit.observation(51)
    direct = policy.infer(obs, seed=7)["actions"]
    obs_file, out_file = tmp_path / "obs.npz", tmp_path / "out.npz"
    np.savez(
        obs_file,
        left=obs[layout.IMAGE_KEYS[0]],
        right=obs[layout.IMAGE_KEYS[1]],
        state=obs[layout.STATE_KEY],
    )
    with (
        WebsocketPolicyServer(policy, "127.0.0.1", 0) as ws,
        ZmqPolicyServer(policy, "127.0.0.1", 0) as zs,
    ):
        proc = subprocess.run(
            [
                str(client_python),
                "-c",
                SCRIPT,
                str(ws.port),
                str(zs.port),
                str(obs_file),
                str(out_file),
            ],
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
            cwd=tmp_path,  # not the repository root: its dexroam_train/ must not be importable
            env={k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")},
        )
    assert proc.returncode == 0, proc.stderr[-3000:]
    modules = next(ln for ln in proc.stdout.splitlines() if ln.startswith("MODULES="))
    assert "torch" not in modules and "dexroam_train" not in modules
    client_file = next(ln for ln in proc.stdout.splitlines() if ln.startswith("CLIENT="))
    assert str(client_python.parents[1]) in client_file  # the installed copy, not the repo's
    got = np.load(out_file)
    np.testing.assert_array_equal(got["openpi"], direct)
    np.testing.assert_array_equal(got["gr00t"], direct)


def test_the_servers_use_the_client_packages_codec(repo_root):
    """One codec: the servers import the very module the light client ships."""
    import dexroam_train.deploy.websocket_server as wss
    import dexroam_train.deploy.zmq_server as zms
    from dexroam_train.client import codec

    assert (
        Path(codec.__file__).resolve()
        == (repo_root / "client" / "dexroam_client" / "codec.py").resolve()
    )
    assert wss.packb is codec.packb and zms.unpackb is codec.unpackb
