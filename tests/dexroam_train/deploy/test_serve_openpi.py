"""The websocket server against a client of openpi's policy-server protocol, written here from
openpi's published wire format (not with this repository's codec or client):

- connect (no compression), receive the metadata map first; arrays are maps
  ``{b"__ndarray__": True, b"data", b"dtype", b"shape"}``, numpy scalars
  ``{b"__npgeneric__": True, b"data", b"dtype"}``;
- send a bare observation map, receive a bare map with "actions";
- a failure is a text frame (the traceback), then the close code 1011; ``/healthz`` is HTTP 200.

Also: the observation mapping (openpi keys, float / CHW images, bytes prompts, a mapping file),
several clients at once, a client leaving mid-request, a stalled client, oversize and malformed
frames, shutdown with open connections."""

from __future__ import annotations

import http.client
import json
import os
import socket
import struct
import threading

import msgpack
import msgpack_numpy
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from dexroam_train.core import layout
from dexroam_train.deploy import InputMapping
from dexroam_train.policies.runtime import load_policy
from dexroam_train.deploy.websocket_server import WebsocketPolicyServer


# ---------------------------------------------------------------------------- openpi's wire format
def _openpi_default(obj):
    if isinstance(obj, np.ndarray):
        return {
            b"__ndarray__": True,
            b"data": obj.tobytes(),
            b"dtype": obj.dtype.str,
            b"shape": obj.shape,
        }
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def _openpi_hook(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def openpi_pack(obj) -> bytes:
    return msgpack.packb(obj, default=_openpi_default)


def openpi_unpack(data: bytes):
    return msgpack.unpackb(data, object_hook=_openpi_hook)


class OpenpiWireClient:
    """What openpi's `WebsocketClientPolicy` does on the wire."""

    def __init__(self, port: int):
        self.ws = connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None)
        first = self.ws.recv(timeout=60)
        assert isinstance(first, bytes)  # the metadata comes first, before any request
        self.metadata = openpi_unpack(first)

    def infer(self, obs: dict) -> dict:
        self.ws.send(openpi_pack(obs))
        reply = self.ws.recv(timeout=300)
        if isinstance(reply, str):
            raise RuntimeError(f"Error in inference server:\n{reply}")  # noqa: TRY004  (what openpi raises)
        return openpi_unpack(reply)

    def close(self) -> None:
        self.ws.close()


def _expect_error_then_1011(ws, fragment: str) -> None:
    text = ws.recv(timeout=120)
    assert isinstance(text, str) and "Traceback" in text and fragment in text, text[-500:]
    with pytest.raises(ConnectionClosed) as closed:
        ws.recv(timeout=60)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1011


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def policy(deploy_kit):
    return load_policy(deploy_kit.bundle("dexroam_pi05"), device="cpu")


@pytest.fixture(scope="module")
def server(policy):
    with WebsocketPolicyServer(policy, "127.0.0.1", 0, max_message_bytes=4 * 2**20) as srv:
        yield srv


# ---------------------------------------------------------------------------- tests
def test_openpi_protocol_round_trip_equals_direct_inference(policy, server, deploy_kit):
    obs = deploy_kit.observation(11)
    direct = policy.infer(obs, seed=4)
    client = OpenpiWireClient(server.port)
    meta = client.metadata
    assert meta["policy_type"] == "dexroam_pi05" and meta["horizon"] == deploy_kit.HORIZON
    assert meta["action_mode"] == "absolute" and meta["protocol"] == "openpi"
    assert meta["input_mapping"]["state"][0] == "observation/state"
    reply = client.infer({**deploy_kit.openpi_observation(obs), "seed": 4})
    assert {"actions", "commands", "policy_timing", "server_timing"} <= set(reply)
    assert reply["actions"].dtype == np.float32 and reply["actions"].shape == (
        deploy_kit.HORIZON,
        56,
    )
    np.testing.assert_array_equal(reply["actions"], direct["actions"])
    np.testing.assert_array_equal(reply["commands"]["arm_left"], direct["commands"]["arm_left"])
    assert reply["policy_timing"]["infer_ms"] > 0 and "prev_total_ms" not in reply["server_timing"]
    # the same observation as a float [0, 1] / channels-first / bytes-prompt client sends it
    left, right = layout.IMAGE_KEYS
    variants = [
        {
            **deploy_kit.openpi_observation(obs),
            deploy_kit.OPENPI_KEYS[left]: obs[left].astype(np.float32) / 255,
        },
        {
            **deploy_kit.openpi_observation(obs),
            deploy_kit.OPENPI_KEYS[right]: np.transpose(obs[right], (2, 0, 1)),
        },
        {
            **deploy_kit.openpi_observation(obs),
            "prompt": obs["task"].encode(),
            "observation/state": obs[layout.STATE_KEY].astype(np.float64),
        },
        obs,  # the canonical keys themselves
    ]
    for variant in variants:
        again = client.infer(
            {**variant, "seed": np.int64(4)}
        )  # a numpy scalar seed (__npgeneric__)
        np.testing.assert_array_equal(again["actions"], direct["actions"])
        assert again["server_timing"]["prev_total_ms"] > 0  # openpi reports the previous total
    unseeded = client.infer(deploy_kit.openpi_observation(obs))
    assert np.isfinite(unseeded["actions"]).all()
    client.close()


def test_healthz_answers_200(server):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.request("GET", "/healthz")
    resp = conn.getresponse()
    assert resp.status == 200 and resp.read() == b"OK\n"
    conn.close()


@pytest.mark.parametrize(
    "frame, fragment",
    [
        (b"\xc1 not msgpack", "CodecError"),
        ("a text frame", "expected a binary msgpack frame"),
        (msgpack.packb([1, 2, 3]), "an observation must be a map"),
        ("missing_state", "none of ['observation/state', 'observation.state']"),
        ("bad_state", "expected shape (53,)"),
        ("zero_rot", "[0:9] (arm_left): the rot6d part"),
        ("bad_image", "a float image must lie in [0, 1]"),
        ("no_prompt", "the task instruction"),
        ("bool_seed", "'seed' must be an integer"),
        ("pickled", "refusing numpy payload"),
    ],
)
def test_bad_requests_get_openpi_error_frame_then_1011_and_serving_continues(
    server, frame, fragment, deploy_kit
):
    good = deploy_kit.openpi_observation(deploy_kit.observation(12))
    bystander = OpenpiWireClient(server.port)  # connected all along: never affected
    payloads = {
        "missing_state": {k: v for k, v in good.items() if k != "observation/state"},
        "bad_state": {**good, "observation/state": np.zeros(52, np.float32)},
        "zero_rot": {**good, "observation/state": np.zeros(53, np.float32)},
        "bad_image": {**good, "observation/images/head_stereo_left": np.full((48, 64, 3), 2.0)},
        "no_prompt": {k: v for k, v in good.items() if k != "prompt"},
        "bool_seed": {**good, "seed": True},
    }
    ws = connect(f"ws://127.0.0.1:{server.port}", compression=None, max_size=None)
    ws.recv(timeout=60)  # metadata
    if frame == "pickled":  # msgpack-numpy pickles object arrays: must never be unpickled
        ws.send(
            msgpack.packb({"x": np.array([object()], dtype=object)}, default=msgpack_numpy.encode)
        )
    elif isinstance(frame, str) and frame in payloads:
        ws.send(openpi_pack(payloads[frame]))
    else:
        ws.send(frame)
    _expect_error_then_1011(ws, fragment)
    assert bystander.infer(good)["actions"].shape == (deploy_kit.HORIZON, 56)
    bystander.close()


def test_input_mapping_file_maps_other_client_keys(policy, tmp_path, deploy_kit):
    obs = deploy_kit.observation(14)
    spec = {
        "images": {layout.IMAGE_KEYS[0]: ["cam/left"], layout.IMAGE_KEYS[1]: "cam/right"},
        "state": ["robot/joints"],
        "task": ["instruction"],
    }
    path = tmp_path / "mapping.json"
    path.write_text(json.dumps(spec))
    mapping = InputMapping.from_file(path)
    assert mapping.images[layout.IMAGE_KEYS[1]] == ("cam/right",)
    with WebsocketPolicyServer(policy, "127.0.0.1", 0, input_mapping=mapping) as srv:
        client = OpenpiWireClient(srv.port)
        assert client.metadata["input_mapping"]["task"] == ["instruction"]
        reply = client.infer(
            {
                "cam/left": obs[layout.IMAGE_KEYS[0]],
                "cam/right": obs[layout.IMAGE_KEYS[1]],
                "robot/joints": obs[layout.STATE_KEY],
                "instruction": obs["task"],
                "seed": 2,
            }
        )
        np.testing.assert_array_equal(reply["actions"], policy.infer(obs, seed=2)["actions"])
        with pytest.raises(RuntimeError, match="none of \\['cam/left'\\]"):
            client.infer(
                deploy_kit.openpi_observation(obs)
            )  # the default keys are not mapped any more
    (tmp_path / "bad.json").write_text(json.dumps({"images": {}, "camera": ["x"]}))
    with pytest.raises(ValueError, match=r"bad.json: unknown field\(s\) \['camera'\]"):
        InputMapping.from_file(tmp_path / "bad.json")


def _stalled_frame(port: int) -> socket.socket:
    """A client that starts a 1 MiB frame (masked, as clients must) and never finishes it."""
    ws = connect(f"ws://127.0.0.1:{port}", compression=None, max_size=None)
    ws.recv(timeout=60)
    sock = ws.socket
    header = bytes([0x82, 0x80 | 127]) + struct.pack("!Q", 2**20) + os.urandom(4)
    sock.sendall(header + b"\0" * 1000)
    return ws


def test_concurrent_clients_slow_leaving_and_oversize_clients(policy, server, deploy_kit):
    obs_a, obs_b = deploy_kit.observation(21), deploy_kit.observation(22)
    direct_a, direct_b = policy.infer(obs_a, seed=1), policy.infer(obs_b, seed=2)
    stalled = _stalled_frame(server.port)
    # a client that sends a request and leaves before the reply
    leaver = connect(f"ws://127.0.0.1:{server.port}", compression=None, max_size=None)
    leaver.recv(timeout=60)
    leaver.send(openpi_pack({**deploy_kit.openpi_observation(obs_a), "seed": 1}))
    leaver.close()
    # an oversized frame (cap 4 MiB): that connection is closed with 1009, nothing else
    big = connect(f"ws://127.0.0.1:{server.port}", compression=None, max_size=None)
    big.recv(timeout=60)
    with pytest.raises(ConnectionClosed) as closed:
        big.send(
            openpi_pack(
                {**deploy_kit.openpi_observation(obs_a), "pad": np.zeros(8 * 2**20, np.uint8)}
            )
        )
        big.recv(timeout=60)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009  # message too big
    # overlapping seeded requests from several connections: each gets its own chunk (the server
    # serializes reseeding + sampling; without that the seeds would interleave)
    got: dict[str, list] = {"a": [], "b": []}

    def hammer(obs, seed, name):
        client = OpenpiWireClient(server.port)
        for _ in range(3):
            got[name].append(
                client.infer({**deploy_kit.openpi_observation(obs), "seed": seed})["actions"]
            )
        client.close()

    threads = [
        threading.Thread(target=hammer, args=(obs_a, 1, "a")),
        threading.Thread(target=hammer, args=(obs_b, 2, "b")),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert len(got["a"]) == len(got["b"]) == 3
    for x in got["a"]:
        np.testing.assert_array_equal(x, direct_a["actions"])
    for x in got["b"]:
        np.testing.assert_array_equal(x, direct_b["actions"])
    stalled.socket.close()
    stalled.close()


def test_stop_closes_open_connections(policy, deploy_kit):
    srv = WebsocketPolicyServer(policy, "127.0.0.1", 0).start()
    client = OpenpiWireClient(srv.port)
    assert client.infer(deploy_kit.openpi_observation(deploy_kit.observation(3)))[
        "actions"
    ].shape == (
        deploy_kit.HORIZON,
        56,
    )
    srv.stop()
    assert not srv._thread.is_alive() and srv.stopped.is_set()
    with pytest.raises(ConnectionClosed):
        client.infer(deploy_kit.openpi_observation(deploy_kit.observation(3)))
    assert srv.requests == 1 and srv.errors == 0
