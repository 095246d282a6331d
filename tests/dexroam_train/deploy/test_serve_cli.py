"""`python -m dexroam_train.serve`: serves a bundle over both protocols and stops cleanly on
SIGTERM with a client still connected; bad command lines are one line on stderr and exit 2."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys

import numpy as np
import pytest

from dexroam_train.client import Gr00tClient, OpenpiClient
from dexroam_train.policies.runtime import load_policy


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dexroam_train.serve", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_serve_cli_serves_and_stops_on_sigterm(deploy_kit):
    """One real process (websocket: openpi's protocol; the ZMQ server's stop() is the same call,
    covered in-process by test_serve_gr00t), stopped by SIGTERM while a client is connected."""
    transport = "websocket"
    port = _free_port()
    bundle = deploy_kit.bundle("dexroam_pi05")
    proc = _serve(
        str(bundle),
        "--transport",
        transport,
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        "--device",
        "cpu",
    )
    obs = deploy_kit.observation(13)
    direct = load_policy(bundle, device="cpu").infer(obs, seed=9)
    try:
        if transport == "websocket":
            client = OpenpiClient("127.0.0.1", port, connect_timeout_s=300, timeout_s=120)
            assert client.metadata["policy_type"] == "dexroam_pi05"
            reply = client.infer({**deploy_kit.openpi_observation(obs), "seed": 9})
            np.testing.assert_array_equal(reply["actions"], direct["actions"])
        else:
            client = Gr00tClient("127.0.0.1", port, timeout_ms=300_000)
            assert client.ping()
            action, _ = client.get_action(deploy_kit.gr00t_observation([obs]), {"seed": 9})
            np.testing.assert_array_equal(
                deploy_kit.gr00t_action_to_chunks(action)[0], direct["actions"]
            )
        proc.send_signal(signal.SIGTERM)  # the client is still connected
        out, _ = proc.communicate(timeout=300)  # a bound against a hang, not a speed limit
        client.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out[-3000:]
    protocol = "openpi" if transport == "websocket" else "Isaac-GR00T"
    assert "serving dexroam_pi05" in out and f"({protocol} protocol)" in out
    assert "stopped: " in out and "0 errors" in out and "Traceback" not in out


def test_sigterm_while_loading_exits_cleanly(deploy_kit):
    proc = _serve(
        str(deploy_kit.bundle("dexroam_pi05")), "--host", "127.0.0.1", "--port", str(_free_port())
    )
    try:
        assert proc.stdout.readline().startswith("loading ")  # torch and the policy come next
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=300)  # a bound against a hang, not a speed limit
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out[-3000:]
    assert "stopped by SIGTERM before serving" in out and "Traceback" not in out


@pytest.mark.parametrize(
    "make_args, fragment",
    [
        (lambda tmp, kit: [str(tmp)], "no bundle.json; not an export bundle"),
        (lambda tmp, kit: [str(tmp / "missing")], "not a directory"),
        (
            lambda tmp, kit: [str(kit.bundle("dexroam_pi05")), "--port", "99999"],
            "port 99999 is outside",
        ),
        (
            lambda tmp, kit: [str(kit.bundle("dexroam_pi05")), "--transport", "grpc"],
            "invalid choice: 'grpc'",
        ),
        (
            lambda tmp, kit: [str(kit.bundle("dexroam_pi05")), "--frobnicate"],
            "unrecognized arguments",
        ),
        (
            lambda tmp, kit: [str(kit.bundle("dexroam_pi05")), "--max-message-mb", "0"],
            "must be > 0",
        ),
        (
            lambda tmp, kit: [str(kit.bundle("dexroam_pi05")), "--input-map", str(tmp / "no.json")],
            "cannot read the input mapping",
        ),
        (
            lambda tmp, kit: [
                str(kit.bundle("dexroam_pi05")),
                "--transport",
                "zmq",
                "--input-map",
                "m.json",
            ],
            "applies to --transport websocket",
        ),
        (lambda tmp, kit: [], "the following arguments are required: bundle"),
    ],
)
def test_bad_command_lines_are_one_line_and_exit_2(make_args, fragment, tmp_path, deploy_kit):
    proc = subprocess.run(
        [sys.executable, "-m", "dexroam_train.serve", *make_args(tmp_path, deploy_kit)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert fragment in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_a_port_in_use_is_one_line_and_exit_2(deploy_kit):
    """Checked before the model is loaded: no minutes of loading to learn the port is taken."""
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "dexroam_train.serve",
                str(deploy_kit.bundle("dexroam_pi05")),
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--transport",
                "zmq",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.startswith(f"error: cannot serve on 127.0.0.1:{port}: ")
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
