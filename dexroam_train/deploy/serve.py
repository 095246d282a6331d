"""Build a policy server for a loaded policy: `make_server(policy, transport, host, port)`.

``websocket`` speaks openpi's policy-server protocol (`websocket_server`), ``zmq`` Isaac-GR00T's
inference-service protocol (`zmq_server`). The command line is `python -m dexroam_train.serve`
(`dexroam_train/serve.py`).
"""

from __future__ import annotations

from typing import Any

from dexroam_train.deploy.server_base import BackgroundServer

TRANSPORTS = ("websocket", "zmq")
DEFAULT_PORTS = {"websocket": 8000, "zmq": 5555}


def make_server(
    policy: Any,
    transport: str = "websocket",
    host: str = "0.0.0.0",
    port: int | None = None,
    **options: Any,
) -> BackgroundServer:
    """The server of `transport` (not started). options: max_message_bytes; websocket:
    input_mapping, api_key; zmq: api_token, allow_kill, workers."""
    if transport == "websocket":
        from dexroam_train.deploy.websocket_server import WebsocketPolicyServer

        return WebsocketPolicyServer(
            policy, host, DEFAULT_PORTS[transport] if port is None else port, **options
        )
    if transport == "zmq":
        from dexroam_train.deploy.zmq_server import ZmqPolicyServer

        return ZmqPolicyServer(
            policy, host, DEFAULT_PORTS[transport] if port is None else port, **options
        )
    raise ValueError(f"transport must be one of {TRANSPORTS}, got {transport!r}")
