"""Serve an export bundle over websocket or ZMQ: `python -m dexroam_train.serve <bundle>`.

Transports (pick with ``--transport``):

- ``websocket`` (the `websockets` library, like openpi's policy server): binary frames. On
  connect the server first sends the metadata message; then every request frame gets one reply.
- ``zmq`` (pyzmq REQ/REP, like GR00T's inference server): one request, one reply. REQ/REP has
  no connect event, so the client's handshake is an explicit ``{"endpoint": "metadata"}``.

Wire format: msgpack, with numpy arrays in msgpack-numpy's map layout
``{b"nd": True, b"type": dtype.str, b"kind": b"", b"shape": [...], b"data": raw bytes}``
(numpy scalars: ``{b"nd": False, b"type", b"data"}``), so a client may use `msgpack_numpy`
directly. Object and structured dtypes are refused in both directions (msgpack-numpy would
pickle them; a server must not unpickle what a network sends).

Requests are maps ``{"endpoint": "infer"|"metadata"|"ping"|"reset", "data": ..., "seed": int?}``;
a map without "endpoint" is an observation to infer on (openpi style). An observation is
``{"observation.images.head_stereo_left": (H, W, 3) uint8, "observation.images.head_stereo_right":
..., "observation.state": (53,) float32, "task": str}``. Replies are
``{"status": "ok", "endpoint": ..., "data": ...}`` or
``{"status": "error", "endpoint": ..., "error": {"type": ..., "message": ...}}``: a bad request gets
an error reply and the server keeps serving.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import threading
import time
import traceback
from typing import Any, Protocol

import msgpack
import numpy as np

log = logging.getLogger("dexroam_train.serve")

TRANSPORTS = ("websocket", "zmq")
ENDPOINTS = ("infer", "metadata", "ping", "reset")


# ---------------------------------------------------------------------------- wire codec
def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in ("O", "V"):
            raise TypeError(f"cannot send a numpy array of dtype {obj.dtype} (object/structured)")
        arr = np.ascontiguousarray(obj)
        return {
            b"nd": True,
            b"type": arr.dtype.str,
            b"kind": b"",
            b"shape": list(arr.shape),
            b"data": arr.tobytes(),
        }
    if isinstance(obj, (np.bool_, np.number)):
        return {b"nd": False, b"type": obj.dtype.str, b"data": obj.tobytes()}
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot serialize object of type {type(obj).__name__}")


def _decode(obj: dict) -> Any:
    if b"nd" not in obj:
        return obj
    kind = obj.get(b"kind", b"")
    if kind not in (b"", ""):
        raise ValueError(f"refusing numpy payload of kind {kind!r} (object/structured dtypes)")
    dtype = np.dtype(obj[b"type"] if isinstance(obj[b"type"], str) else obj[b"type"].decode())
    if dtype.kind in ("O", "V"):
        raise ValueError(f"refusing numpy payload of dtype {dtype}")
    if obj[b"nd"] is True:
        shape = tuple(int(s) for s in obj[b"shape"])
        return np.frombuffer(obj[b"data"], dtype=dtype).reshape(shape).copy()
    return np.frombuffer(obj[b"data"], dtype=dtype)[0]


def packb(obj: Any) -> bytes:
    """msgpack bytes with numpy arrays in msgpack-numpy's layout."""
    return msgpack.packb(obj, default=_encode, use_bin_type=True)


def unpackb(data: bytes) -> Any:
    """Inverse of `packb`; str keys stay str, arrays come back writable."""
    return msgpack.unpackb(data, object_hook=_decode, raw=False)


# ---------------------------------------------------------------------------- request handling
class ServablePolicy(Protocol):
    """What the server needs: `export.BundlePolicy` is one."""

    @property
    def metadata(self) -> dict: ...

    def infer(self, observation: dict, seed: int | None = None) -> dict: ...


class RequestError(ValueError):
    """A request the server cannot act on (reported to the client, not raised)."""


class RequestHandler:
    """Transport-independent: bytes in, bytes out, never raises. One lock serializes inference
    (the policy and torch's global RNG are shared by all connections)."""

    def __init__(self, policy: ServablePolicy):
        self.policy = policy
        self._lock = threading.Lock()
        self._count_lock = threading.Lock()
        self.requests = 0
        self.errors = 0

    def metadata_message(self) -> bytes:
        return packb({"status": "ok", "endpoint": "metadata", "data": self.policy.metadata})

    def handle(self, raw: bytes | str) -> bytes:
        endpoint = "unknown"
        with self._count_lock:  # not the inference lock: a ping must not wait for a chunk
            self.requests += 1
        try:
            if isinstance(raw, str):
                raise RequestError("expected a binary msgpack message, got a text frame")
            try:
                msg = unpackb(raw)
            except Exception as e:
                raise RequestError(f"request is not valid msgpack: {type(e).__name__}: {e}") from e
            if not isinstance(msg, dict):
                raise RequestError(f"request must be a map, got {type(msg).__name__}")
            endpoint = msg.get("endpoint", "infer")
            data = self._dispatch(endpoint, msg)
            return packb({"status": "ok", "endpoint": endpoint, "data": data})
        except Exception as e:
            with self._count_lock:
                self.errors += 1
            if isinstance(e, (RequestError, ValueError, KeyError, TypeError)):  # the client's input
                log.warning("bad %s request: %s: %s", endpoint, type(e).__name__, e)
            else:  # our side: keep the traceback in the server log
                log.error("%s request failed:\n%s", endpoint, traceback.format_exc())
            return packb(
                {
                    "status": "error",
                    "endpoint": str(endpoint),
                    "error": {"type": type(e).__name__, "message": str(e)},
                }
            )

    def _dispatch(self, endpoint: str, msg: dict) -> Any:
        if endpoint == "metadata":
            return self.policy.metadata
        if endpoint == "ping":
            return {"pong": True, "time": time.time()}
        if endpoint == "reset":
            with self._lock:
                reset = getattr(self.policy, "reset", None)
                if callable(reset):
                    reset()
            return {"reset": True}
        if endpoint != "infer":
            raise RequestError(f"unknown endpoint {endpoint!r}; expected one of {ENDPOINTS}")
        obs = (
            msg["data"]
            if "data" in msg
            else {k: v for k, v in msg.items() if k not in ("endpoint", "seed")}
        )
        if not isinstance(obs, dict):
            raise RequestError(f"'data' must be an observation map, got {type(obs).__name__}")
        seed = msg.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise RequestError(f"'seed' must be an integer, got {type(seed).__name__}")
        with self._lock:
            t0 = time.perf_counter()
            result = self.policy.infer(obs, seed=seed)
            result = dict(result)
            result["server_timing"] = {"infer_ms": (time.perf_counter() - t0) * 1e3}
        return result


# ---------------------------------------------------------------------------- servers
DEFAULT_MAX_MESSAGE_BYTES = 64 * 2**20


class PolicyServer:
    """Serves a policy in a background thread (`start`/`stop`) or in the caller (`serve_forever`).

    ``port=0`` picks a free port; read `port` after `start()`.
    """

    def __init__(
        self,
        policy: ServablePolicy,
        host: str = "0.0.0.0",
        port: int = 8000,
        transport: str = "websocket",
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
    ):
        if transport not in TRANSPORTS:
            raise ValueError(f"transport must be one of {TRANSPORTS}, got {transport!r}")
        self.handler = RequestHandler(policy)
        self.host, self.port, self.transport = host, int(port), transport
        self.max_message_bytes = int(max_message_bytes)
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._ws_server = None

    # -- lifecycle
    def start(self, timeout_s: float = 30.0) -> PolicyServer:
        self._thread = threading.Thread(
            target=self._run, name=f"policy-server-{self.transport}", daemon=True
        )
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError(f"{self.transport} server did not start within {timeout_s} s")
        if self._error is not None:
            raise RuntimeError(
                f"{self.transport} server failed to start: {self._error}"
            ) from self._error
        return self

    def serve_forever(self) -> None:
        self._run()

    def stop(self, timeout_s: float = 10.0) -> None:
        self._stop.set()
        if self._ws_server is not None:
            self._ws_server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def __enter__(self) -> PolicyServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def address(self) -> str:
        scheme = "ws" if self.transport == "websocket" else "tcp"
        return f"{scheme}://{self.host}:{self.port}"

    def _run(self) -> None:
        try:
            if self.transport == "websocket":
                self._run_websocket()
            else:
                self._run_zmq()
        except BaseException as e:  # surface bind errors to start()
            self._error = e
            self._ready.set()
            if self._thread is None:
                raise

    # -- websocket
    def _run_websocket(self) -> None:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.server import serve

        handler = self.handler

        def on_connection(ws) -> None:
            try:
                ws.send(handler.metadata_message())
                for message in ws:
                    ws.send(handler.handle(message))
            except ConnectionClosed:
                pass

        # No compression (arrays compress badly and it costs latency); a size limit well above an
        # observation (two 640x480 images are ~1.8 MB) so one oversized frame cannot exhaust memory.
        with serve(on_connection, self.host, self.port, compression=None,
                   max_size=self.max_message_bytes) as server:
            self._ws_server = server
            self.port = server.socket.getsockname()[1]
            log.info("serving websocket on %s", self.address)
            self._ready.set()
            server.serve_forever()

    # -- zmq
    def _run_zmq(self) -> None:
        import zmq

        ctx = zmq.Context.instance()
        sock = ctx.socket(zmq.REP)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.MAXMSGSIZE, self.max_message_bytes)  # larger requests drop the peer
        try:
            if self.port == 0:
                self.port = sock.bind_to_random_port(f"tcp://{self.host}")
            else:
                sock.bind(f"tcp://{self.host}:{self.port}")
            log.info("serving zmq on %s", self.address)
            self._ready.set()
            poller = zmq.Poller()
            poller.register(sock, zmq.POLLIN)
            while not self._stop.is_set():
                if not poller.poll(100):  # ms; wake up to notice stop()
                    continue
                request = sock.recv()
                sock.send(self.handler.handle(request))  # REP must answer every request
        finally:
            sock.close(0)


# ---------------------------------------------------------------------------- client
class PolicyServerError(RuntimeError):
    """The server answered with an error message."""

    def __init__(self, endpoint: str, error: dict):
        self.endpoint, self.type, self.message = (
            endpoint,
            error.get("type", "?"),
            error.get("message", ""),
        )
        super().__init__(f"server error on {endpoint!r}: {self.type}: {self.message}")


class PolicyClient:
    """Client for both transports: `metadata` after construction, `infer(obs) -> dict`.

    ``infer`` returns the server's data map: ``{"actions": (H, 56) float32, "commands": {...},
    "server_timing": {...}}``. Server-side errors raise `PolicyServerError`.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8000,
        transport: str = "websocket",
        timeout_s: float = 60.0,
        connect_timeout_s: float = 30.0,
    ):
        if transport not in TRANSPORTS:
            raise ValueError(f"transport must be one of {TRANSPORTS}, got {transport!r}")
        self.host, self.port, self.transport = host, int(port), transport
        self.timeout_s, self.connect_timeout_s = timeout_s, connect_timeout_s
        self._ws = None
        self._ws_stack = contextlib.ExitStack()
        self._zmq_ctx = None
        self._zmq = None
        if transport == "websocket":
            self.metadata = self._connect_websocket()
        else:
            self._open_zmq()
            self.metadata = self.request("metadata", timeout_s=connect_timeout_s)

    # -- public
    def infer(self, observation: dict, seed: int | None = None) -> dict:
        return self.request("infer", observation, seed=seed)

    def ping(self) -> dict:
        return self.request("ping")

    def reset(self) -> dict:
        return self.request("reset")

    def request(
        self,
        endpoint: str,
        data: Any = None,
        seed: int | None = None,
        timeout_s: float | None = None,
    ) -> Any:
        msg: dict = {"endpoint": endpoint}
        if data is not None:
            msg["data"] = data
        if seed is not None:
            msg["seed"] = int(seed)
        reply = unpackb(self.send_raw(packb(msg), timeout_s))
        if reply.get("status") != "ok":
            raise PolicyServerError(reply.get("endpoint", endpoint), reply.get("error", {}))
        return reply.get("data")

    def send_raw(self, payload: bytes, timeout_s: float | None = None) -> bytes:
        """Send bytes as they are, return the reply's bytes (tests use it for bad requests)."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        if self.transport == "websocket":
            self._ws.send(payload)
            return self._ws.recv(timeout=timeout)
        return self._zmq_roundtrip(payload, timeout)

    def close(self) -> None:
        if self._ws is not None:
            self._ws_stack.close()
            self._ws = None
        if self._zmq is not None:
            self._zmq.close(0)
            self._zmq = None

    def __enter__(self) -> PolicyClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- websocket
    def _connect_websocket(self) -> dict:
        from websockets.sync.client import connect

        uri = f"ws://{self.host}:{self.port}"
        deadline = time.monotonic() + self.connect_timeout_s
        while True:  # the server may still be loading its model
            try:
                # entered as a context manager (websockets >= 17.1 deprecates bare connect())
                self._ws = self._ws_stack.enter_context(
                    connect(
                        uri, compression=None, max_size=None, open_timeout=self.connect_timeout_s
                    )
                )
                break
            except (ConnectionRefusedError, OSError):
                if time.monotonic() > deadline:
                    raise ConnectionError(
                        f"no policy server at {uri} after {self.connect_timeout_s} s"
                    ) from None
                time.sleep(0.2)
        hello = unpackb(self._ws.recv(timeout=self.connect_timeout_s))
        if hello.get("status") != "ok" or hello.get("endpoint") != "metadata":
            raise ConnectionError(f"unexpected handshake from {uri}: {hello!r}")
        return hello["data"]

    # -- zmq
    def _open_zmq(self) -> None:
        import zmq

        self._zmq_ctx = zmq.Context.instance()
        self._zmq = self._zmq_ctx.socket(zmq.REQ)
        self._zmq.setsockopt(zmq.LINGER, 0)
        self._zmq.connect(f"tcp://{self.host}:{self.port}")

    def _zmq_roundtrip(self, payload: bytes, timeout_s: float) -> bytes:
        import zmq

        self._zmq.send(payload)
        if self._zmq.poll(int(timeout_s * 1000), zmq.POLLIN):
            return self._zmq.recv()
        # A REQ socket without its reply is stuck; open a fresh one for the next call.
        self._zmq.close(0)
        self._open_zmq()
        raise TimeoutError(f"no reply from tcp://{self.host}:{self.port} within {timeout_s} s")


# ---------------------------------------------------------------------------- CLI
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m dexroam_train.serve", description=__doc__.split("\n")[0]
    )
    parser.add_argument("bundle", help="export bundle directory (python -m dexroam_train.export)")
    parser.add_argument("--transport", choices=TRANSPORTS, default="websocket")
    parser.add_argument("--host", default="0.0.0.0")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument(
        "--device", default=None, help="torch device (default: cuda if available, else cpu)"
    )
    parser.add_argument("--no-verify", action="store_true", help="skip the manifest sha256 check")
    parser.add_argument(
        "--max-message-mb", type=float, default=DEFAULT_MAX_MESSAGE_BYTES / 2**20,
        help="largest request accepted (MiB); larger ones close the connection",
    )
    parser.add_argument(
        "--dtype", choices=["float32", "bfloat16"], default=None,
        help="cast the weights for inference (default: as trained; bfloat16 on a GPU)",
    )
    parser.add_argument(
        "--compile", action="store_true",
        help="torch.compile the repeated sampling step (CUDA graphs on GPU; compiled during warm-up)",
    )
    parser.add_argument(
        "--no-warmup", action="store_true", help="skip the warm-up inference before serving"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")

    from dexroam_train.export import load_bundle  # heavy (torch); only the CLI needs it

    policy = load_bundle(args.bundle, device=args.device, verify=not args.no_verify,
                         compile_backend="inductor" if args.compile else None, dtype=args.dtype)
    if (
        not args.no_warmup
    ):  # first call pays for lazy init / CUDA kernels; keep it off the robot's clock
        t0 = time.perf_counter()
        policy.infer(policy.dummy_observation(), seed=0)
        log.info(
            "warm-up inference on %s: %.1f ms", policy.device, (time.perf_counter() - t0) * 1e3
        )
    server = PolicyServer(policy, args.host, args.port, args.transport,
                          max_message_bytes=int(args.max_message_mb * 2**20)).start()
    meta = policy.metadata
    print(
        f"serving {meta.get('policy_type')} (horizon {meta.get('horizon')}, action_mode "
        f"{meta.get('action_mode')}) from {args.bundle} on {server.address}; Ctrl-C to stop",
        flush=True,
    )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    while not stop.wait(0.5):
        pass
    server.stop()
    print(
        f"stopped: {server.handler.requests} requests, {server.handler.errors} errors", flush=True
    )


if __name__ == "__main__":
    main()
