"""`python -m dexroam_train.serve <bundle> --transport websocket|zmq`: serve an export bundle.

``websocket`` speaks openpi's policy-server protocol, ``zmq`` Isaac-GR00T's inference-service
protocol (`dexroam_train.deploy`). SIGINT / SIGTERM stop the server cleanly (open connections
closed, the request count printed, exit status 0). A bad command line (unknown option, a
directory that is not a bundle, a port in use, an unreadable input mapping) is one line on stderr
and exit status 2.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from typing import Any

from dexroam_train.cli import OneLineParser, fail
from dexroam_train.deploy.serve import DEFAULT_PORTS, TRANSPORTS, make_server
from dexroam_train.deploy.server_base import DEFAULT_MAX_MESSAGE_BYTES, log


def _port(text: str) -> int:
    import argparse

    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} is outside 0..65535")
    return port


def _positive(text: str) -> float:
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def check_port_free(host: str, port: int) -> None:
    """Fail before minutes of model loading if the address cannot be bound (the server binds it
    again for real once the policy is loaded)."""
    import socket

    if port == 0:
        return
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as e:
        fail(f"error: cannot serve on {host}:{port}: {e}")
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the servers bind
        try:
            probe.bind(address)
        except OSError as e:
            fail(f"error: cannot serve on {host}:{port}: {e.strerror or e}")


def build_parser() -> OneLineParser:
    p = OneLineParser(
        prog="python -m dexroam_train.serve",
        description="Serve an export bundle (openpi websocket or Isaac-GR00T ZMQ protocol).",
    )
    p.add_argument("bundle", help="export bundle directory (python -m dexroam_train.export)")
    p.add_argument(
        "--transport",
        choices=TRANSPORTS,
        default="websocket",
        help="websocket: openpi's protocol; zmq: Isaac-GR00T's protocol",
    )
    p.add_argument("--host", default="0.0.0.0")
    p.add_argument("--port", type=_port, default=None, help="default 8000 (websocket) / 5555 (zmq)")
    p.add_argument(
        "--device", default=None, help="torch device (default: cuda if available, else cpu)"
    )
    p.add_argument("--no-verify", action="store_true", help="skip the manifest sha256 check")
    p.add_argument(
        "--max-message-mb",
        type=_positive,
        default=DEFAULT_MAX_MESSAGE_BYTES / 2**20,
        help="largest request accepted (MiB); a larger one closes that connection",
    )
    p.add_argument(
        "--dtype",
        choices=["float32", "bfloat16"],
        default=None,
        help="cast the weights for inference (default: as trained; bfloat16 on a GPU)",
    )
    p.add_argument(
        "--compile",
        action="store_true",
        help="torch.compile the repeated sampling step (CUDA graphs on GPU; compiled during warm-up)",
    )
    p.add_argument(
        "--no-warmup", action="store_true", help="skip the warm-up inference before serving"
    )
    p.add_argument(
        "--input-map",
        default=None,
        metavar="JSON",
        help="websocket: observation key mapping (see dexroam_train.deploy.inputs)",
    )
    p.add_argument(
        "--api-key",
        default=None,
        help="websocket: require openpi's 'Authorization: Api-Key <key>'; zmq: GR00T's api_token",
    )
    p.add_argument("--no-kill", action="store_true", help="zmq: refuse GR00T's 'kill' endpoint")
    return p


def _stop_while_loading(signum: int, _frame: object) -> None:
    # before the server runs there is nothing to close: leave at once, without a traceback
    print(f"stopped by {signal.Signals(signum).name} before serving", flush=True)
    raise SystemExit(0)


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    from dexroam_train.console import quiet_known_warnings

    quiet_known_warnings()  # before torch / LeRobot are imported (dexroam_train/console.py: which, why)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop_while_loading)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    from dexroam_train.policies.bundle import BundleError, read_bundle_meta

    options: dict[str, Any] = {"max_message_bytes": int(args.max_message_mb * 2**20)}
    if args.transport == "websocket":
        from dexroam_train.deploy.inputs import InputMapping

        try:
            options["input_mapping"] = (
                InputMapping.from_file(args.input_map) if args.input_map else None
            )
        except (ValueError, TypeError) as e:
            fail(f"error: --input-map: {e}")
        options["api_key"] = args.api_key
    else:
        if args.input_map:
            fail(
                "error: --input-map applies to --transport websocket (GR00T clients send its modality layout)"
            )
        options.update(api_token=args.api_key, allow_kill=not args.no_kill)
    try:
        read_bundle_meta(args.bundle)  # cheap and before torch: "not a bundle" fails fast
    except BundleError as e:
        fail(f"error: {e}")
    port = DEFAULT_PORTS[args.transport] if args.port is None else args.port
    check_port_free(args.host, port)

    print(f"loading {args.bundle} ...", flush=True)
    from dexroam_train.policies.runtime import load_policy  # heavy (torch)

    try:
        policy = load_policy(
            args.bundle,
            device=args.device,
            verify=not args.no_verify,
            compile_backend="inductor" if args.compile else None,
            dtype=args.dtype,
        )
    except BundleError as e:
        fail(f"error: {e}")
    except Exception as e:  # noqa: BLE001  (e.g. --device cuda without one: one line, no traceback)
        log.debug("loading failed", exc_info=True)
        fail(
            f"error: cannot load {args.bundle} on device {args.device or 'auto'}: {type(e).__name__}: {e}"
        )
    if (
        not args.no_warmup
    ):  # first call pays for lazy init / CUDA kernels; keep it off the robot's clock
        t0 = time.perf_counter()
        policy.infer(policy.dummy_observation(), seed=0)
        log.info(
            "warm-up inference on %s: %.1f ms", policy.device, (time.perf_counter() - t0) * 1e3
        )
    stop = threading.Event()  # from here on a signal stops the server, which closes connections
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    server = make_server(policy, args.transport, args.host, port, **options)
    try:
        server.start()
    except OSError as e:
        fail(f"error: {e}")
    meta = policy.metadata
    print(
        f"serving {meta.get('policy_type')} (horizon {meta.get('horizon')}, action_mode "
        f"{meta.get('action_mode')}) from {args.bundle} on {server.address} "
        f"({'openpi' if args.transport == 'websocket' else 'Isaac-GR00T'} protocol); Ctrl-C to stop",
        flush=True,
    )
    while not stop.wait(0.2) and not server.stopped.is_set():
        pass
    server.stop()
    print(f"stopped: {server.requests} requests, {server.errors} errors", flush=True)


if __name__ == "__main__":
    main()
