"""The websocket policy server in openpi's policy-server protocol.

As openpi's ``WebsocketPolicyServer`` (and so its ``WebsocketClientPolicy`` works unchanged):

- one websocket per client, binary frames, no compression; ``GET /healthz`` answers 200 "OK";
- on connect the server first sends its metadata map (msgpack, openpi's array layout);
- every frame from the client is one observation map (keys mapped by `inputs.InputMapping`;
  an optional integer "seed" fixes the sampling noise); the reply is one bare map with
  ``actions`` (H, 56) float32, ``commands`` (the ActionDecoder's absolute targets),
  ``policy_timing`` {"infer_ms"} and ``server_timing`` {"infer_ms", "prev_total_ms"};
- a request that fails (not msgpack, not a map, a bad observation, a failing policy) gets a
  text frame with the traceback and the connection is closed with 1011 (internal error), exactly
  what openpi's server does; other connections are not affected.

Beyond openpi: requests above ``max_message_bytes`` close that connection with 1009 ("message
too big") instead of being buffered, and an optional ``api_key`` refuses upgrades without openpi's
``Authorization: Api-Key <key>`` header (HTTP 401).
"""

from __future__ import annotations

import hmac
import http
import time
import traceback
from typing import Any

from dexroam_train.client.codec import packb, unpackb
from dexroam_train.deploy.inputs import InputMapping
from dexroam_train.deploy.server_base import (
    DEFAULT_MAX_MESSAGE_BYTES,
    BackgroundServer,
    ServablePolicy,
    log,
)

HEALTH_PATH = "/healthz"
INTERNAL_ERROR_REASON = "Internal server error. Traceback included in previous frame."


class RequestError(ValueError):
    """A frame the server cannot take as an observation."""


class WebsocketPolicyServer(BackgroundServer):
    scheme = "ws"

    def __init__(
        self,
        policy: ServablePolicy,
        host: str = "0.0.0.0",
        port: int = 8000,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        input_mapping: InputMapping | None = None,
        api_key: str | None = None,
    ):
        super().__init__(policy, host, port, max_message_bytes)
        self.input_mapping = input_mapping or InputMapping()
        self.api_key = api_key
        self._server: Any = None

    def metadata(self) -> dict:
        return {
            **self.policy.metadata,
            "protocol": "openpi",
            "input_mapping": self.input_mapping.to_dict(),
        }

    # -- one request
    def answer(self, message: bytes | str, prev_total_ms: float | None) -> bytes:
        """The reply frame for one request frame; raises for a failing request."""
        if isinstance(message, str):
            raise RequestError("expected a binary msgpack frame, got a text frame")
        obs = unpackb(message)
        observation, seed = self.input_mapping.apply(obs)
        result, infer_ms = self.gate.infer(observation, seed)
        result["policy_timing"] = {"infer_ms": infer_ms}
        result["server_timing"] = {"infer_ms": infer_ms}
        if prev_total_ms is not None:  # the previous request's total, send included (as openpi)
            result["server_timing"]["prev_total_ms"] = prev_total_ms
        return packb(result, layout="openpi")

    def _on_connection(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        peer = ws.remote_address
        log.info("connection from %s opened", peer)
        prev_total_ms = None
        try:
            ws.send(packb(self.metadata(), layout="openpi"))
            for message in ws:
                t0 = time.monotonic()
                self.gate.count()
                try:
                    reply = self.answer(message, prev_total_ms)
                except Exception:  # noqa: BLE001  (any failure: openpi's error frame + 1011)
                    self.gate.count(error=True)
                    tb = traceback.format_exc()
                    log.warning("request from %s failed, closing it with 1011:\n%s", peer, tb)
                    ws.send(tb)
                    ws.close(code=1011, reason=INTERNAL_ERROR_REASON)
                    return
                ws.send(reply)
                prev_total_ms = (time.monotonic() - t0) * 1e3
        except ConnectionClosed:  # the client went away (also mid-request: its reply is dropped)
            pass
        finally:
            log.info("connection from %s closed", peer)

    def _process_request(self, connection: Any, request: Any) -> Any:
        if request.path == HEALTH_PATH:
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if self.api_key is not None:
            given = request.headers.get("Authorization", "")
            if not hmac.compare_digest(given.encode(), f"Api-Key {self.api_key}".encode()):
                return connection.respond(
                    http.HTTPStatus.UNAUTHORIZED, "missing or wrong Api-Key\n"
                )
        return None

    # -- lifecycle
    def _serve(self) -> None:
        from websockets.sync.server import serve

        # No compression (arrays compress badly and it costs latency); a size cap well above an
        # observation (two 640x480 images are ~1.8 MB) so one oversized frame cannot exhaust memory.
        with serve(
            self._on_connection,
            self.host,
            self.port,
            compression=None,
            max_size=self.max_message_bytes,
            process_request=self._process_request,
        ) as server:
            self._server = server
            self.port = server.socket.getsockname()[1]
            log.info("serving websocket (openpi protocol) on %s", self.address)
            self._ready.set()
            if not self._stop.is_set():
                server.serve_forever()

    def _shutdown(self) -> None:
        if self._server is not None:
            self._server.shutdown()
