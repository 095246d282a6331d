"""The ZMQ server against a client of Isaac-GR00T's inference-service protocol, written here from
GR00T's published format (not with this repository's codec or client): a REQ socket, requests
``{"endpoint", "data", "api_token"?}`` packed by msgpack with msgpack-numpy's encoder, replies
decoded with msgpack-numpy plus GR00T's ``__ModalityConfig__`` hook, errors as ``{"error": ...}``.

Also: nested and flat observations, batches, ``kill``, the API token, several clients at once, a
client leaving mid-request, a stalled TCP peer, oversize and malformed messages."""

from __future__ import annotations

import functools
import io
import json
import socket
import threading
from dataclasses import dataclass
from enum import Enum

import msgpack
import msgpack_numpy
import numpy as np
import pytest
import zmq

from dexroam_train.policies.runtime import load_policy
from dexroam_train.deploy.zmq_server import ZmqPolicyServer


# ---------------------------------------------------------------------------- GR00T's wire format
class ActionRepresentation(Enum):
    RELATIVE = "relative"
    DELTA = "delta"
    ABSOLUTE = "absolute"


@dataclass
class ModalityConfig:  # the fields of GR00T's gr00t.data.types.ModalityConfig
    delta_indices: list[int]
    modality_keys: list[str]
    sin_cos_embedding_keys: list[str] | None = None
    mean_std_embedding_keys: list[str] | None = None
    action_configs: list | None = None


def _decode_custom(obj):
    if "__ModalityConfig__" in obj:
        return ModalityConfig(**obj["as_json"])
    return msgpack_numpy.decode(obj)


class Gr00tWireClient:
    """What Isaac-GR00T's `PolicyClient` does on the wire."""

    def __init__(self, port: int, timeout_ms: int = 120_000, api_token: str | None = None):
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.REQ)
        self.sock.setsockopt(zmq.RCVTIMEO, timeout_ms)
        self.sock.setsockopt(zmq.SNDTIMEO, timeout_ms)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(f"tcp://127.0.0.1:{port}")
        self.api_token = api_token

    def raw(self, payload: bytes):
        self.sock.send(payload)
        return msgpack.unpackb(self.sock.recv(), object_hook=_decode_custom, raw=False)

    def call(self, endpoint: str, data: dict | None = None, requires_input: bool = True):
        request: dict = {"endpoint": endpoint}
        if requires_input:
            request["data"] = data
        if self.api_token:
            request["api_token"] = self.api_token
        response = self.raw(msgpack.packb(request, default=msgpack_numpy.encode))
        if isinstance(response, dict) and "error" in response:
            raise RuntimeError(f"Server error: {response['error']}")
        return response

    def get_action(self, observation: dict, options: dict | None = None):
        return tuple(self.call("get_action", {"observation": observation, "options": options}))

    def close(self) -> None:
        self.sock.close(0)
        self.ctx.term()


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def policy(deploy_kit):
    return load_policy(deploy_kit.bundle("dexroam_pi05"), device="cpu")


@pytest.fixture(scope="module")
def server(policy):
    with ZmqPolicyServer(policy, "127.0.0.1", 0, max_message_bytes=4 * 2**20) as srv:
        yield srv


# ---------------------------------------------------------------------------- tests
def test_gr00t_protocol_endpoints_and_actions_equal_direct_inference(policy, server, deploy_kit):
    obs_a, obs_b = deploy_kit.observation(31), deploy_kit.observation(32)
    direct_a, direct_b = policy.infer(obs_a, seed=5), policy.infer(obs_b, seed=6)
    client = Gr00tWireClient(server.port)
    assert client.call("ping", requires_input=False) == {
        "status": "ok",
        "message": "Server is running",
    }
    config = client.call("get_modality_config", requires_input=False)
    assert set(config) == {"video", "state", "action", "language"}
    assert all(isinstance(c, ModalityConfig) for c in config.values())
    assert config["video"].modality_keys == list(deploy_kit.GR00T_VIDEO)
    assert config["state"].modality_keys == [k for k, _ in deploy_kit.GR00T_STATE]
    assert config["action"].modality_keys == [k for k, _ in deploy_kit.GR00T_ACTION]
    assert config["action"].delta_indices == list(range(deploy_kit.HORIZON))
    assert config["language"].modality_keys == [deploy_kit.GR00T_LANGUAGE]
    reps = [ActionRepresentation[c["rep"]] for c in config["action"].action_configs]
    # the bundle trained absolute arm/torso actions: only the base stays a delta
    assert reps == [ActionRepresentation.ABSOLUTE] * 6 + [ActionRepresentation.DELTA]

    action, info = client.get_action(deploy_kit.gr00t_observation([obs_a]), {"seed": 5})
    for key, dim in deploy_kit.GR00T_ACTION:
        assert action[key].shape == (1, deploy_kit.HORIZON, dim) and action[key].dtype == np.float32
    np.testing.assert_array_equal(deploy_kit.gr00t_action_to_chunks(action)[0], direct_a["actions"])
    np.testing.assert_array_equal(info["actions"][0], direct_a["actions"])
    np.testing.assert_array_equal(info["commands"][0]["arm_left"], direct_a["commands"]["arm_left"])
    assert info["action_mode"] == "absolute"
    # flat keys ("video.<key>", "state.<key>", [str] per item) get "action.<key>" back; a batch
    # of two is two chunks (seed, seed + 1)
    action, info = client.get_action(
        deploy_kit.gr00t_observation([obs_a, obs_b], flat=True), {"seed": 5}
    )
    assert set(action) == {f"action.{k}" for k, _ in deploy_kit.GR00T_ACTION}
    chunks = deploy_kit.gr00t_action_to_chunks(action, flat=True)
    np.testing.assert_array_equal(chunks[0], direct_a["actions"])
    np.testing.assert_array_equal(chunks[1], direct_b["actions"])
    assert client.call("reset", {"options": None}) == {}
    # no endpoint means get_action (GR00T's default)
    default = client.raw(
        msgpack.packb(
            {
                "data": {
                    "observation": deploy_kit.gr00t_observation([obs_b]),
                    "options": {"seed": 6},
                }
            },
            default=msgpack_numpy.encode,
        )
    )
    np.testing.assert_array_equal(
        deploy_kit.gr00t_action_to_chunks(default[0])[0], direct_b["actions"]
    )
    client.close()


def test_a_groot_bundle_over_its_own_protocol(deploy_kit):
    """The GR00T-style policy (what Isaac-GR00T's server serves) through the same endpoint."""
    groot = load_policy(deploy_kit.bundle("dexroam_groot"), device="cpu")
    obs = deploy_kit.observation(34)
    with ZmqPolicyServer(groot, "127.0.0.1", 0) as srv:
        client = Gr00tWireClient(srv.port)
        action, info = client.get_action(deploy_kit.gr00t_observation([obs]), {"seed": 8})
        client.close()
    np.testing.assert_array_equal(
        deploy_kit.gr00t_action_to_chunks(action)[0], groot.infer(obs, seed=8)["actions"]
    )
    assert info["action_mode"] == "absolute"


def _bad(obs: dict, kit) -> dict[str, tuple[bytes, str]]:
    good = kit.gr00t_observation([obs])
    pack = functools.partial(msgpack.packb, default=msgpack_numpy.encode)
    no_state = {**good, "state": {k: v for k, v in good["state"].items() if k != "torso"}}
    short = {**good, "state": {**good["state"], "head_joint": np.zeros((1, 1, 3), np.float32)}}
    no_lang = {k: v for k, v in good.items() if k != "language"}
    two_tasks = {**good, "language": {kit.GR00T_LANGUAGE: [["a"], ["b"]]}}
    video_4d = {
        **good,
        "video": {**good["video"], "head_stereo_left": good["video"]["head_stereo_left"][0]},
    }
    return {
        "not msgpack": (b"\xc1\xc1", "not a valid msgpack message"),
        "not a map": (pack([1, 2]), "a request must be a map"),
        "unknown endpoint": (pack({"endpoint": "teleport"}), "Unknown endpoint: 'teleport'"),
        "missing state": (
            pack({"endpoint": "get_action", "data": {"observation": no_state}}),
            "'state/torso'",
        ),
        "wrong dim": (
            pack({"endpoint": "get_action", "data": {"observation": short}}),
            "expected 2 values per step",
        ),
        "no language": (
            pack({"endpoint": "get_action", "data": {"observation": no_lang}}),
            "['language'] must hold",
        ),
        "batch mismatch": (
            pack({"endpoint": "get_action", "data": {"observation": two_tasks}}),
            "expected 1 instruction",
        ),
        "4-D video": (
            pack({"endpoint": "get_action", "data": {"observation": video_4d}}),
            "expected (B, T, H, W, 3)",
        ),
        "bad seed": (
            pack(
                {"endpoint": "get_action", "data": {"observation": good, "options": {"seed": "x"}}}
            ),
            "'options.seed' must be an integer",
        ),
        "extra argument": (
            pack({"endpoint": "get_action", "data": {"observation": good, "frame": 1}}),
            "unexpected argument(s) ['frame']",
        ),
        "pickled": (
            pack(
                {
                    "endpoint": "get_action",
                    "data": {"observation": np.array([object()], dtype=object)},
                }
            ),
            "refusing numpy payload",
        ),
    }


def test_malformed_requests_get_gr00t_error_replies_and_serving_continues(
    policy, server, deploy_kit
):
    obs = deploy_kit.observation(33)
    client = Gr00tWireClient(server.port)
    errors_before = server.errors
    cases = _bad(obs, deploy_kit)
    for name, (payload, fragment) in cases.items():
        reply = client.raw(payload)
        assert isinstance(reply, dict) and fragment in reply["error"], (name, reply)
        action, _ = client.get_action(deploy_kit.gr00t_observation([obs]))  # the next one is served
        assert action["torso"].shape == (1, deploy_kit.HORIZON, 9)
    assert server.errors - errors_before == len(cases)
    client.close()


def test_api_token_and_kill(policy):
    with ZmqPolicyServer(policy, "127.0.0.1", 0, api_token="s3cret") as srv:
        wrong = Gr00tWireClient(srv.port, api_token="guess")
        with pytest.raises(RuntimeError, match="Unauthorized: Invalid API token"):
            wrong.call("ping", requires_input=False)
        wrong.close()
        right = Gr00tWireClient(srv.port, api_token="s3cret")
        assert right.call("ping", requires_input=False)["status"] == "ok"
        assert right.call("kill", requires_input=False) is None  # GR00T: reply, then stop
        right.close()
        assert srv.stopped.wait(120)  # the event, with the clients' long default bound
    with ZmqPolicyServer(policy, "127.0.0.1", 0, allow_kill=False) as srv:
        client = Gr00tWireClient(srv.port)
        with pytest.raises(RuntimeError, match="refuses 'kill'"):
            client.call("kill", requires_input=False)
        assert client.call("ping", requires_input=False)["status"] == "ok"
        client.close()


def test_concurrent_leaving_stalled_and_oversize_clients(policy, server, deploy_kit):
    obs_a, obs_b = deploy_kit.observation(41), deploy_kit.observation(42)
    direct_a, direct_b = policy.infer(obs_a, seed=1), policy.infer(obs_b, seed=2)
    # a TCP peer that sends half a ZMTP greeting and stalls
    stalled = socket.create_connection(("127.0.0.1", server.port))
    stalled.sendall(b"\xff\x00\x00\x00")
    # a client that sends a request and leaves before the reply
    leaver = Gr00tWireClient(server.port)
    leaver.sock.send(
        msgpack.packb(
            {
                "endpoint": "get_action",
                "data": {
                    "observation": deploy_kit.gr00t_observation([obs_a]),
                    "options": {"seed": 1},
                },
            },
            default=msgpack_numpy.encode,
        )
    )
    leaver.close()
    # an oversized message (cap 4 MiB): ZMQ drops that peer, its REQ socket gets no reply
    big = Gr00tWireClient(server.port, timeout_ms=3000)
    with pytest.raises(zmq.error.Again):
        big.raw(
            msgpack.packb(
                {"endpoint": "ping", "data": np.zeros(8 * 2**20, np.uint8)},
                default=msgpack_numpy.encode,
            )
        )
    big.close()
    got: dict[str, list] = {"a": [], "b": [], "ping": []}

    def hammer(obs, seed, name):
        client = Gr00tWireClient(server.port)
        for _ in range(3):
            action, _ = client.get_action(deploy_kit.gr00t_observation([obs]), {"seed": seed})
            got[name].append(deploy_kit.gr00t_action_to_chunks(action)[0])
        client.close()

    def pinger():
        client = Gr00tWireClient(server.port)
        for _ in range(5):
            got["ping"].append(client.call("ping", requires_input=False)["status"])
        client.close()

    threads = [
        threading.Thread(target=hammer, args=(obs_a, 1, "a")),
        threading.Thread(target=hammer, args=(obs_b, 2, "b")),
        threading.Thread(target=pinger),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert len(got["a"]) == len(got["b"]) == 3 and got["ping"] == ["ok"] * 5
    for x in got["a"]:
        np.testing.assert_array_equal(x, direct_a["actions"])
    for x in got["b"]:
        np.testing.assert_array_equal(x, direct_b["actions"])
    stalled.close()
    after = Gr00tWireClient(server.port)
    assert after.call("ping", requires_input=False)["status"] == "ok"
    after.close()


def test_stop_ends_the_server(policy):
    srv = ZmqPolicyServer(policy, "127.0.0.1", 0).start()
    client = Gr00tWireClient(srv.port)  # a reply is expected: the long default timeout
    assert client.call("ping", requires_input=False)["status"] == "ok"
    client.close()
    srv.stop()
    assert not srv._thread.is_alive() and srv.stopped.is_set()
    # no reply can come any more (the short timeout only bounds the wait for nothing)
    after = Gr00tWireClient(srv.port, timeout_ms=2000)
    with pytest.raises(zmq.error.Again):
        after.call("ping", requires_input=False)
    after.close()


# ---------------------------------------------------------------------------- Isaac-GR00T N1.5
@dataclass
class N15ModalityConfig:  # the fields of N1.5's gr00t.data.dataset.ModalityConfig
    delta_indices: list[int]
    modality_keys: list[str]


def _n15_default(obj):
    if isinstance(obj, np.ndarray):
        buffer = io.BytesIO()
        np.save(buffer, obj, allow_pickle=False)
        return {"__ndarray_class__": True, "as_npy": buffer.getvalue()}
    return obj


def _n15_hook(obj):
    if "__ModalityConfig_class__" in obj:
        return N15ModalityConfig(**json.loads(obj["as_json"]))
    if "__ndarray_class__" in obj:
        obj = np.load(io.BytesIO(obj["as_npy"]), allow_pickle=False)
    return obj


def test_gr00t_n15_service_protocol(policy, server, deploy_kit):
    """N1.5's `ExternalRobotInferenceClient` (gr00t/eval/service.py): arrays as .npy bytes, the
    data of get_action is the flat observation itself (unbatched, (T, ...)), the reply the flat
    action map ((H, D)); the server answers in that layout."""
    import torch

    obs = deploy_kit.observation(35)
    flat = deploy_kit.gr00t_observation([obs], flat=True)
    unbatched = {k: (v[0] if isinstance(v, np.ndarray) else v) for k, v in flat.items()}
    assert unbatched["video.head_stereo_left"].shape == (
        1,
        deploy_kit.IMAGE_H,
        deploy_kit.IMAGE_W,
        3,
    )
    sock = zmq.Context.instance().socket(zmq.REQ)
    sock.setsockopt(zmq.RCVTIMEO, 120_000)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(f"tcp://127.0.0.1:{server.port}")

    def call(endpoint, data=None, requires_input=True):
        request = {"endpoint": endpoint, **({"data": data} if requires_input else {})}
        sock.send(msgpack.packb(request, default=_n15_default))
        return msgpack.unpackb(sock.recv(), object_hook=_n15_hook)

    assert call("ping", requires_input=False)["status"] == "ok"
    torch.manual_seed(8)  # N1.5 has no options: the server samples from torch's global RNG
    action = call("get_action", unbatched)
    assert set(action) == {f"action.{k}" for k, _ in deploy_kit.GR00T_ACTION}
    assert action["action.left_arm"].shape == (deploy_kit.HORIZON, 9)
    chunk = np.concatenate([action[f"action.{k}"] for k, _ in deploy_kit.GR00T_ACTION], axis=-1)
    np.testing.assert_array_equal(chunk, policy.infer(obs, seed=8)["actions"])
    config = call("get_modality_config", requires_input=False)  # this peer speaks N1.5
    assert isinstance(config["action"], N15ModalityConfig)
    assert config["state"].modality_keys == [f"state.{k}" for k, _ in deploy_kit.GR00T_STATE]
    bad = call("get_action", {k: v for k, v in unbatched.items() if k != "state.torso"})
    assert "'state.torso'" in bad["error"]
    sock.close(0)
