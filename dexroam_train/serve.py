"""`python -m dexroam_train.serve <bundle> --transport websocket|zmq`: kept as the entry point; the
servers live in `dexroam_train.deploy` (openpi protocol: `deploy.websocket_server`, Isaac-GR00T
protocol: `deploy.zmq_server`), the robot-side clients in the light `dexroam_client` package
(`client/`, importable here as `dexroam_train.client`)."""

from dexroam_train.deploy.serve import TRANSPORTS, main, make_server  # noqa: F401
from dexroam_train.deploy.server_base import DEFAULT_MAX_MESSAGE_BYTES  # noqa: F401

if __name__ == "__main__":
    main()
