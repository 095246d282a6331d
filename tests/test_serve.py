"""Serving a real tiny bundle over loopback: websocket and ZMQ round trips equal direct inference,
malformed requests get error replies while the server keeps serving, the wire codec is
msgpack-numpy compatible and refuses pickled payloads, and the CLI shuts down cleanly."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import _deploy_fixtures as fx
import msgpack
import msgpack_numpy
import numpy as np
import pytest

from dexroam_train import layout
from dexroam_train.export import load_bundle
from dexroam_train.serve import PolicyClient, PolicyServer, PolicyServerError, packb, unpackb

TRANSPORTS = ["websocket", "zmq"]


@pytest.fixture(scope="module")
def bundle_policy():
    return load_bundle(fx.bundle("dexroam_pi05"), device="cpu")


def _assert_same_result(remote: dict, direct: dict) -> None:
    np.testing.assert_array_equal(remote["actions"], direct["actions"])
    assert remote["actions"].dtype == np.float32
    assert set(direct["commands"]) <= set(remote["commands"])
    for key, value in direct["commands"].items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(remote["commands"][key], value)
        else:
            assert remote["commands"][key] == value


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_round_trip_equals_direct_inference(bundle_policy, transport):
    obs = fx.observation(11)
    direct = bundle_policy.infer(obs, seed=4)
    with PolicyServer(bundle_policy, "127.0.0.1", 0, transport) as server:
        assert server.port > 0
        with PolicyClient("127.0.0.1", server.port, transport, timeout_s=120) as client:
            meta = client.metadata
            assert meta["policy_type"] == "dexroam_pi05" and meta["horizon"] == fx.HORIZON
            assert meta["action_mode"] == "absolute"
            assert meta["action_layout"]["action"]["components"]["base"]["start"] == 53
            remote = client.infer(obs, seed=4)
            _assert_same_result(remote, direct)
            assert remote["server_timing"]["infer_ms"] > 0
            unseeded = client.infer(obs)
            assert unseeded["actions"].shape == (fx.HORIZON, layout.ACTION_DIM)
            assert client.ping()["pong"] is True
            assert client.reset() == {"reset": True}
            # openpi-style request: the observation itself, no envelope
            raw = unpackb(client.send_raw(packb({**obs, "seed": 4})))
            assert raw["status"] == "ok"
            np.testing.assert_array_equal(raw["data"]["actions"], direct["actions"])
    assert server.handler.errors == 0


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_malformed_requests_get_error_replies_and_serving_continues(bundle_policy, transport):
    good = fx.observation(12)
    bad_state = {**good, layout.STATE_KEY: np.zeros(52, dtype=np.float32)}
    no_image = {k: v for k, v in good.items() if k != layout.IMAGE_KEYS[1]}
    nan_state = {**good, layout.STATE_KEY: np.full(53, np.nan, dtype=np.float32)}
    no_task = {k: v for k, v in good.items() if k != "task"}
    zero_rot = {**good, layout.STATE_KEY: np.zeros(53, dtype=np.float32)}  # rot6d of zeros is no rotation
    pickled = msgpack.packb(
        {"endpoint": "infer", "data": np.array([object()], dtype=object)},
        default=msgpack_numpy.encode,
    )
    with PolicyServer(bundle_policy, "127.0.0.1", 0, transport) as server:
        with PolicyClient("127.0.0.1", server.port, transport, timeout_s=120) as client:
            cases = [
                (b"\xc1 this is not msgpack", "RequestError", "not valid msgpack"),
                (packb([1, 2, 3]), "RequestError", "must be a map"),
                (packb({"endpoint": "teleport"}), "RequestError", "unknown endpoint 'teleport'"),
                (
                    packb({"endpoint": "infer", "data": bad_state}),
                    "ValueError",
                    "expected shape (53,)",
                ),
                (packb({"endpoint": "infer", "data": no_image}), "KeyError", "head_stereo_right"),
                (packb({"endpoint": "infer", "data": nan_state}), "ValueError", "non-finite"),
                (packb({"endpoint": "infer", "data": good, "seed": "x"}), "RequestError", "'seed'"),
                (packb({"endpoint": "infer", "data": good, "seed": True}), "RequestError", "'seed'"),
                (packb({"endpoint": "infer", "data": no_task}), "ValueError", "task instruction"),
                (packb({"endpoint": "infer", "data": zero_rot}), "ValueError", "[0:9] (arm_left): the rot6d part"),
                (pickled, "RequestError", "refusing numpy payload"),
            ]
            for payload, err_type, fragment in cases:
                reply = unpackb(client.send_raw(payload))
                assert reply["status"] == "error", payload[:40]
                assert reply["error"]["type"] == err_type and fragment in reply["error"]["message"]
                # ...and the very next good request is served
                assert client.infer(good, seed=0)["actions"].shape == (
                    fx.HORIZON,
                    layout.ACTION_DIM,
                )
            with pytest.raises(PolicyServerError, match="expected shape"):
                client.infer(bad_state)
            if transport == "websocket":
                client._ws.send("a text frame")
                reply = unpackb(client._ws.recv(timeout=60))
                assert reply["status"] == "error" and "text frame" in reply["error"]["message"]
            assert client.infer(good, seed=0)["actions"].shape == (fx.HORIZON, layout.ACTION_DIM)
        assert server.handler.errors >= len(cases) + 1


@pytest.mark.parametrize("transport", ["websocket", "zmq"])
def test_oversized_requests_are_refused_and_serving_continues(bundle_policy, transport):
    good = fx.observation(13)
    with PolicyServer(bundle_policy, "127.0.0.1", 0, transport, max_message_bytes=4 * 2**20) as server:
        huge = packb({"endpoint": "infer", "data": {**good, "padding": np.zeros(8 * 2**20, np.uint8)}})
        if transport == "websocket":
            from websockets.exceptions import ConnectionClosed

            with PolicyClient("127.0.0.1", server.port, transport, timeout_s=60) as client:
                with pytest.raises(ConnectionClosed):  # closed with "message too big"
                    client.send_raw(huge)
        else:
            with PolicyClient("127.0.0.1", server.port, transport, timeout_s=5) as client:
                with pytest.raises(TimeoutError):  # zmq drops the oversized peer's message
                    client.send_raw(huge)
        with PolicyClient("127.0.0.1", server.port, transport, timeout_s=120) as client:
            assert client.infer(good, seed=0)["actions"].shape == (fx.HORIZON, layout.ACTION_DIM)


def test_codec_is_msgpack_numpy_compatible_and_safe():
    obj = {
        "f32": np.arange(6, dtype=np.float32).reshape(2, 3),
        "u8": np.zeros((4, 5, 3), dtype=np.uint8),
        "i64": np.array([-1, 2**40]),
        "bool": np.array([True, False]),
        "f32_scalar": np.float32(2.5),  # (np.float64 is a float: packed natively)
        "empty": np.zeros((0, 56), dtype=np.float32),
        "nested": {"list": [1, "a", None], "tuple": (1, 2)},
        "noncontig": np.arange(12.0).reshape(3, 4)[:, ::2],
    }
    back = unpackb(packb(obj))
    for k in ("f32", "u8", "i64", "bool", "empty", "noncontig"):
        np.testing.assert_array_equal(back[k], obj[k])
        assert back[k].dtype == obj[k].dtype and back[k].flags.writeable
    assert back["f32_scalar"] == 2.5 and isinstance(back["f32_scalar"], np.float32)
    assert back["nested"] == {"list": [1, "a", None], "tuple": [1, 2]}
    # interoperable with msgpack-numpy in both directions
    theirs = msgpack.unpackb(packb(obj), object_hook=msgpack_numpy.decode, raw=False)
    np.testing.assert_array_equal(theirs["f32"], obj["f32"])
    ours = unpackb(msgpack.packb({"a": obj["u8"]}, default=msgpack_numpy.encode))
    np.testing.assert_array_equal(ours["a"], obj["u8"])
    with pytest.raises(TypeError, match="object"):
        packb({"x": np.array([{}], dtype=object)})
    with pytest.raises(ValueError, match="refusing"):
        unpackb(msgpack.packb(np.array([object()], dtype=object), default=msgpack_numpy.encode))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_cli_serves_and_stops_cleanly(bundle_policy):
    port = _free_port()
    bundle = fx.bundle("dexroam_pi05")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dexroam_train.serve",
            str(bundle),
            "--transport",
            "zmq",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--device",
            "cpu",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        obs = fx.observation(13)
        client = PolicyClient("127.0.0.1", port, "zmq", timeout_s=120, connect_timeout_s=300)
        assert client.metadata["policy_type"] == "dexroam_pi05"
        _assert_same_result(client.infer(obs, seed=9), bundle_policy.infer(obs, seed=9))
        with pytest.raises(PolicyServerError):
            client.infer({"task": "no images"})
        client.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out[-3000:]
    assert "serving dexroam_pi05" in out and "stopped: " in out and "1 errors" in out


def test_websocket_concurrent_clients_and_shutdown_with_open_connection(bundle_policy):
    from websockets.exceptions import ConnectionClosed

    obs_a, obs_b = fx.observation(21), fx.observation(22)
    direct_a, direct_b = bundle_policy.infer(obs_a, seed=1), bundle_policy.infer(obs_b, seed=2)
    server = PolicyServer(bundle_policy, "127.0.0.1", 0, "websocket").start()
    a = PolicyClient("127.0.0.1", server.port, "websocket", timeout_s=120)
    b = PolicyClient("127.0.0.1", server.port, "websocket", timeout_s=120)
    for _ in range(2):  # interleaved requests on two connections get their own answers
        np.testing.assert_array_equal(a.infer(obs_a, seed=1)["actions"], direct_a["actions"])
        np.testing.assert_array_equal(b.infer(obs_b, seed=2)["actions"], direct_b["actions"])
    # overlapping requests from two threads: each still gets its own seeded chunk (the server
    # serializes reseeding + inference; without its lock the seeds would interleave)
    import threading

    got: dict[str, list] = {"a": [], "b": []}

    def hammer(client, obs, seed, name):
        for _ in range(3):
            got[name].append(client.infer(obs, seed=seed)["actions"])

    threads = [threading.Thread(target=hammer, args=(a, obs_a, 1, "a")),
               threading.Thread(target=hammer, args=(b, obs_b, 2, "b"))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert len(got["a"]) == len(got["b"]) == 3
    for x in got["a"]:
        np.testing.assert_array_equal(x, direct_a["actions"])
    for x in got["b"]:
        np.testing.assert_array_equal(x, direct_b["actions"])
    t0 = time.monotonic()
    server.stop()
    assert time.monotonic() - t0 < 15 and not server._thread.is_alive()
    with pytest.raises(ConnectionClosed):
        a.infer(obs_a)
    a.close()
    b.close()
