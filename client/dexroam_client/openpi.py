"""A client for the websocket server in openpi's policy-server protocol.

The protocol (openpi's ``WebsocketPolicyServer``/``WebsocketClientPolicy``): one websocket per
client, binary frames, no compression. On connect the server sends its metadata map first;
afterwards every observation map the client sends gets exactly one reply map (with "actions").
Arrays use openpi's msgpack layout (`codec`, layout "openpi"). A server-side failure arrives as a
text frame holding the traceback, after which the server closes with code 1011.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, Self

from .codec import packb, unpackb


class ServerError(RuntimeError):
    """The server reported a failure (the text is the server's message / traceback)."""


class OpenpiClient:
    """`infer(obs) -> dict` against an openpi-protocol websocket server (ours or openpi's)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int | None = 8000,
        *,
        api_key: str | None = None,
        connect_timeout_s: float = 30.0,
        timeout_s: float | None = None,
    ) -> None:
        uri = host if host.startswith("ws") else f"ws://{host}"
        self.uri = uri + (f":{port}" if port is not None else "")
        self.timeout_s = timeout_s
        self._stack = contextlib.ExitStack()
        self._ws = self._connect(api_key, connect_timeout_s)
        self.metadata: dict = unpackb(self._ws.recv(timeout=connect_timeout_s))

    def _connect(self, api_key: str | None, timeout_s: float) -> Any:
        from websockets.sync.client import connect

        headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        deadline = time.monotonic() + timeout_s
        while True:  # the server may still be loading its model
            try:
                return self._stack.enter_context(
                    connect(
                        self.uri,
                        compression=None,
                        max_size=None,
                        additional_headers=headers,
                        open_timeout=timeout_s,
                    )
                )
            except OSError:  # connection refused / reset while the server starts
                if time.monotonic() > deadline:
                    raise ConnectionError(f"no policy server at {self.uri} after {timeout_s} s")
                time.sleep(0.2)

    def get_server_metadata(self) -> dict:
        return self.metadata

    def infer(self, obs: dict) -> dict:
        self._ws.send(packb(obs, layout="openpi"))
        reply = self._ws.recv(timeout=self.timeout_s)
        if isinstance(reply, str):  # openpi servers send errors as a text frame
            raise ServerError(f"error in inference server:\n{reply}")
        return unpackb(reply)

    def reset(self) -> None:
        """openpi's client keeps no state; nothing goes over the wire."""

    def close(self) -> None:
        self._stack.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
