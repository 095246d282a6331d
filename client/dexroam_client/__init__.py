"""Robot-side client for dexroam-train policy servers: numpy, msgpack, websockets, pyzmq only.

- `OpenpiClient`: the websocket server, openpi's policy-server protocol.
- `Gr00tClient`: the ZMQ server, Isaac-GR00T's inference-service protocol.
- `codec`: the wire codec the servers use too.
"""

from .codec import ARRAY_LAYOUTS, CodecError, packb, unpackb
from .gr00t import Gr00tClient
from .openpi import OpenpiClient, ServerError

__all__ = [
    "ARRAY_LAYOUTS",
    "CodecError",
    "Gr00tClient",
    "OpenpiClient",
    "ServerError",
    "packb",
    "unpackb",
]
__version__ = "0.1.0"
