"""A client for the ZMQ server in Isaac-GR00T's inference-service protocol.

The protocol (Isaac-GR00T's ``gr00t.policy.server_client``): a ZMQ REQ socket; each request is
the map ``{"endpoint": name, "data": {...}, "api_token": str (optional)}`` in msgpack with
msgpack-numpy's array layout; the reply is the endpoint's return value, or ``{"error": message}``.
Endpoints: ``ping``, ``kill``, ``get_action`` (data ``{"observation": ..., "options": ...}``,
reply ``[action, info]``), ``reset`` (data ``{"options": ...}``), ``get_modality_config``.
"""

from __future__ import annotations

from typing import Any, Self

from .codec import packb, unpackb
from .openpi import ServerError


class Gr00tClient:
    """Talks to an Isaac-GR00T-protocol ZMQ policy server (ours or GR00T's own)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 5555,
        *,
        timeout_ms: int = 15000,
        api_token: str | None = None,
    ) -> None:
        import zmq

        self.host, self.port, self.timeout_ms, self.api_token = (
            host,
            int(port),
            timeout_ms,
            api_token,
        )
        self._context = zmq.Context()
        self._socket = None
        self._open()

    def _open(self) -> None:
        import zmq

        if self._socket is not None:
            self._socket.close(0)
        self._socket = self._context.socket(zmq.REQ)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.RCVTIMEO, self.timeout_ms)
        self._socket.setsockopt(zmq.SNDTIMEO, self.timeout_ms)
        self._socket.connect(f"tcp://{self.host}:{self.port}")

    def call_endpoint(
        self, endpoint: str, data: dict | None = None, requires_input: bool = True
    ) -> Any:
        import zmq

        request: dict[str, Any] = {"endpoint": endpoint}
        if requires_input:
            request["data"] = data
        if self.api_token:
            request["api_token"] = self.api_token
        try:
            self._socket.send(packb(request, layout="msgpack_numpy"))
            reply = unpackb(self._socket.recv())
        except zmq.error.Again:
            self._open()  # a REQ socket without its reply cannot send again
            raise TimeoutError(
                f"no reply from tcp://{self.host}:{self.port} within {self.timeout_ms} ms"
            ) from None
        if isinstance(reply, dict) and "error" in reply:
            raise ServerError(f"server error: {reply['error']}")
        return reply

    def ping(self) -> bool:
        try:
            self.call_endpoint("ping", requires_input=False)
            return True
        except TimeoutError:
            return False

    def kill_server(self) -> None:
        self.call_endpoint("kill", requires_input=False)

    def get_action(
        self, observation: dict[str, Any], options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        reply = self.call_endpoint("get_action", {"observation": observation, "options": options})
        return tuple(reply)  # msgpack sends the (action, info) pair as a list

    def reset(self, options: dict[str, Any] | None = None) -> Any:
        return self.call_endpoint("reset", {"options": options})

    def get_modality_config(self) -> dict[str, Any]:
        return self.call_endpoint("get_modality_config", requires_input=False)

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close(0)
            self._socket = None
        self._context.term()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
