"""The ZMQ policy server in Isaac-GR00T's inference-service protocol.

As Isaac-GR00T's ``PolicyServer`` (``gr00t/policy/server_client.py``; its ``PolicyClient`` works
unchanged): a client's REQ socket sends ``{"endpoint": name, "data": {...}, "api_token"?}``
in msgpack with msgpack-numpy's array layout and gets one reply, the endpoint's return value or
``{"error": message}`` (a missing "endpoint" means ``get_action``). Endpoints:

- ``ping`` -> ``{"status": "ok", "message": "Server is running"}``;
- ``get_action`` (data ``{"observation": ..., "options": {"seed": int}?}``) -> ``[action, info]``:
  ``action`` {GR00T action key: (B, H, D) float32} ("action.<key>" when the observation used flat
  keys), ``info`` {"actions": (B, H, 56), "commands": [ActionDecoder targets per batch item],
  "action_mode", "server_timing"}; the observation layout is described in `inputs`;
- ``reset`` (data ``{"options": ...}``) -> ``{}``; ``get_modality_config`` -> the DexRoam modality
  config as ``{"__ModalityConfig__": True, "as_json": {...}}`` maps per modality;
- ``kill`` -> ``None``, then the server stops (``allow_kill=False`` refuses it).

Isaac-GR00T N1.5's service (``gr00t/eval/service.py``) is answered too: its requests carry arrays as
``.npy`` maps (`codec` layout "npy"), its ``get_action`` data is the flat observation itself and
its reply the flat ``action.<key>`` map; every reply uses the array layout the peer sent.

Unlike GR00T's REP loop, the socket is a ROUTER (REQ clients cannot tell): requests are handled
on worker threads, so a ping is answered while another client's chunk is being sampled
(inference itself stays serialized), and a message above ``max_message_bytes`` makes ZMQ drop
that peer's connection instead of buffering it (its REQ socket then times out).
"""

from __future__ import annotations

import hmac
import itertools
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from dexroam_train.core import layout
from dexroam_train.client.codec import packb, unpackb
from dexroam_train.deploy.inputs import (
    InputError,
    gr00t_actions,
    gr00t_modality_config,
    gr00t_modality_config_n15,
    gr00t_observations,
    to_seed,
)
from dexroam_train.deploy.server_base import (
    DEFAULT_MAX_MESSAGE_BYTES,
    BackgroundServer,
    ServablePolicy,
    log,
)

ENDPOINTS = ("ping", "kill", "get_action", "reset", "get_modality_config")
MAX_REMEMBERED_PEERS = 1024
_IDS = itertools.count()


class ZmqPolicyServer(BackgroundServer):
    scheme = "tcp"

    def __init__(
        self,
        policy: ServablePolicy,
        host: str = "0.0.0.0",
        port: int = 5555,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        api_token: str | None = None,
        allow_kill: bool = True,
        workers: int = 4,
    ):
        super().__init__(policy, host, port, max_message_bytes)
        self.api_token = api_token
        self.allow_kill = allow_kill
        self.workers = int(workers)
        self._wake_address = f"inproc://dexroam-zmq-replies-{next(_IDS)}"
        self._layouts: dict[bytes, str] = {}  # peer id -> array layout it speaks
        self._layouts_lock = threading.Lock()

    # -- one request
    def answer(self, payload: bytes, peer: bytes | None = None) -> tuple[bytes, bool]:
        """(reply bytes, stop after sending it). Never raises: errors are GR00T's error map.

        The reply uses the array layout of the request (msgpack-numpy for the current Isaac-GR00T
        client, .npy maps for N1.5's); a request without arrays gets the layout that peer used
        last (the current release's by default)."""
        self.gate.count()
        seen: set[str] = set()
        array_layout = self._layouts.get(peer, "msgpack_numpy")
        try:
            request = unpackb(payload, seen)
            if seen & {"npy", "msgpack_numpy"}:
                array_layout = "npy" if "npy" in seen else "msgpack_numpy"
                self._remember(peer, array_layout)
            if not isinstance(request, dict):
                raise InputError(f"a request must be a map, got {type(request).__name__}")
            if self.api_token is not None and not hmac.compare_digest(
                str(request.get("api_token", "")).encode(), self.api_token.encode()
            ):
                self.gate.count(error=True)
                return packb({"error": "Unauthorized: Invalid API token"}, array_layout), False
            endpoint = request.get("endpoint", "get_action")
            result = self._dispatch(endpoint, request.get("data") or {}, array_layout == "npy")
            return packb(result, layout=array_layout), endpoint == "kill"
        except Exception as e:  # noqa: BLE001  (GR00T's protocol answers every failure with its error map)
            self.gate.count(error=True)
            log.warning("bad request: %s: %s", type(e).__name__, e)
            return packb({"error": f"{type(e).__name__}: {e}"}, layout=array_layout), False

    def _remember(self, peer: bytes | None, array_layout: str) -> None:
        if peer is None:
            return
        with self._layouts_lock:
            self._layouts[peer] = array_layout
            while len(self._layouts) > MAX_REMEMBERED_PEERS:  # oldest first (dicts keep order)
                self._layouts.pop(next(iter(self._layouts)))

    def _dispatch(self, endpoint: Any, data: Any, n15: bool = False) -> Any:
        if endpoint not in ENDPOINTS:
            raise InputError(f"Unknown endpoint: {endpoint!r} (expected one of {list(ENDPOINTS)})")
        if endpoint == "ping":
            return {"status": "ok", "message": "Server is running"}
        if endpoint == "kill":
            if not self.allow_kill:
                raise InputError("this server refuses 'kill' (started without allowing it)")
            return None
        if endpoint == "get_modality_config":
            horizon = int(self.policy.horizon or 1)
            if n15:
                return gr00t_modality_config_n15(horizon)
            return gr00t_modality_config(horizon, self.policy.space)
        if not isinstance(data, dict):
            raise InputError(f"'data' must be a map, got {type(data).__name__}")
        if endpoint == "get_action" and "observation" not in data:
            # Isaac-GR00T N1.5's service: the data is the observation itself, the reply the actions
            return self._get_action(data, None)[0]
        unknown = sorted(set(data) - {"observation", "options"})
        if unknown:
            raise InputError(f"{endpoint}: unexpected argument(s) {unknown}")
        options = data.get("options") or {}
        if not isinstance(options, dict):
            raise InputError(f"'options' must be a map, got {type(options).__name__}")
        if endpoint == "reset":
            self.gate.reset()
            return {}
        return self._get_action(
            data.get("observation"), to_seed(options.get("seed"), "options.seed")
        )

    def _get_action(self, observation: Any, seed: int | None) -> list:
        observations, flat, batched = gr00t_observations(observation)
        chunks, commands, total_ms = [], [], 0.0
        for i, obs in enumerate(observations):
            result, ms = self.gate.infer(obs, None if seed is None else seed + i)
            chunks.append(result["actions"])
            commands.append(result["commands"])
            total_ms += ms
        actions = np.stack(chunks).astype(np.float32)
        info = {
            "actions": actions if batched else actions[0],
            "commands": commands if batched else commands[0],
            "action_mode": self.policy.action_mode,
            "action_dim": layout.ACTION_DIM,
            "server_timing": {"infer_ms": total_ms},
        }
        return [gr00t_actions(actions, flat, batched), info]

    # -- lifecycle
    def _serve(self) -> None:
        import zmq

        ctx = zmq.Context.instance()
        router = ctx.socket(zmq.ROUTER)
        wake = ctx.socket(zmq.PULL)  # finished replies come back to this (the loop's) thread
        push = ctx.socket(zmq.PUSH)
        push_lock = threading.Lock()  # one PUSH socket shared by workers, one at a time
        for s in (router, wake, push):
            s.setsockopt(zmq.LINGER, 0)
        router.setsockopt(zmq.MAXMSGSIZE, self.max_message_bytes)  # larger: the peer is dropped
        router.setsockopt(zmq.ROUTER_MANDATORY, 0)  # a reply to a peer that left is dropped
        executor = ThreadPoolExecutor(self.workers, thread_name_prefix="zmq-policy-worker")
        closed = False

        def work(envelope: list[bytes], payload: bytes) -> None:
            reply, kill = self.answer(payload, peer=envelope[0])
            with push_lock:
                if not closed:
                    push.send_multipart([b"kill" if kill else b"", *envelope, reply])

        try:
            wake.bind(self._wake_address)
            push.connect(self._wake_address)
            if self.port == 0:
                self.port = router.bind_to_random_port(f"tcp://{self.host}")
            else:
                router.bind(f"tcp://{self.host}:{self.port}")
            log.info("serving zmq (Isaac-GR00T protocol) on %s", self.address)
            self._ready.set()
            poller = zmq.Poller()
            poller.register(router, zmq.POLLIN)
            poller.register(wake, zmq.POLLIN)
            while not self._stop.is_set():
                events = dict(poller.poll(100))  # ms; wake up to notice stop()
                if router in events:
                    frames = router.recv_multipart()
                    # REQ framing: [peer id, b"", payload]; anything else is not a REQ client
                    if len(frames) >= 3 and frames[-2] == b"":
                        executor.submit(work, frames[:-1], frames[-1])
                if wake in events:
                    flag, *reply = wake.recv_multipart()
                    router.send_multipart(reply)
                    if flag == b"kill":
                        log.info("'kill' request: stopping")
                        self._stop.set()
        finally:
            with push_lock:
                closed = True
            executor.shutdown(wait=False, cancel_futures=True)
            router.close(100)  # ms: a last reply (to "kill") still leaves
            wake.close(0)
            push.close(0)
