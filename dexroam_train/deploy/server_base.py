"""What both policy servers share: a background-thread lifecycle and the inference gate."""

from __future__ import annotations

import logging
import threading
import time
from typing import Protocol, Self

log = logging.getLogger("dexroam_train.serve")

DEFAULT_MAX_MESSAGE_BYTES = 64 * 2**20


class ServablePolicy(Protocol):
    """What a server needs (`runtime.DeployedPolicy` is one)."""

    @property
    def metadata(self) -> dict: ...

    @property
    def horizon(self) -> int | None: ...

    @property
    def action_mode(self) -> str | None: ...

    def infer(self, observation: dict, seed: int | None = None) -> dict: ...

    def reset(self) -> None: ...


class InferenceGate:
    """Serializes inference (the policy and torch's global RNG are shared by every connection: a
    request's seed reseeds that RNG right before its own sampling) and counts requests."""

    def __init__(self, policy: ServablePolicy):
        self.policy = policy
        self._lock = threading.Lock()
        self._count_lock = threading.Lock()  # not the inference lock: a ping must not wait
        self.requests = 0
        self.errors = 0

    def count(self, error: bool = False) -> None:
        with self._count_lock:
            if error:
                self.errors += 1
            else:
                self.requests += 1

    def infer(self, observation: dict, seed: int | None = None) -> tuple[dict, float]:
        """(policy result, inference ms)."""
        with self._lock:
            t0 = time.perf_counter()
            result = dict(self.policy.infer(observation, seed=seed))
            return result, (time.perf_counter() - t0) * 1e3

    def reset(self) -> None:
        with self._lock:
            self.policy.reset()


class BackgroundServer:
    """`start()` runs `_serve()` in a daemon thread and waits until it is bound (port 0 picks a
    free port: read `port` after `start`); `stop()` ends it; `serve_forever()` runs it here."""

    scheme = "tcp"

    def __init__(self, policy: ServablePolicy, host: str, port: int, max_message_bytes: int):
        self.gate = InferenceGate(policy)
        self.policy = policy
        self.host, self.port = host, int(port)
        self.max_message_bytes = int(max_message_bytes)
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stop = threading.Event()
        self.stopped = threading.Event()  # set when the serving loop has ended (stop() or "kill")
        self._error: BaseException | None = None

    @property
    def requests(self) -> int:
        return self.gate.requests

    @property
    def errors(self) -> int:
        return self.gate.errors

    @property
    def address(self) -> str:
        return f"{self.scheme}://{self.host}:{self.port}"

    def start(self, timeout_s: float = 30.0) -> BackgroundServer:
        self._thread = threading.Thread(
            target=self._run, name=f"policy-server-{self.scheme}", daemon=True
        )
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError(f"{self.address} server did not start within {timeout_s} s")
        if self._error is not None:
            raise OSError(
                f"cannot serve on {self.host}:{self.port}: {self._error}"
            ) from self._error
        return self

    def serve_forever(self) -> None:
        self._run()
        if self._error is not None:
            raise self._error

    def stop(self, timeout_s: float = 10.0) -> None:
        self._stop.set()
        self._shutdown()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            self._serve()
        except BaseException as e:  # noqa: BLE001  (bind errors are re-raised by start())
            self._error = e
        finally:
            self._ready.set()
            self.stopped.set()

    # -- transport
    def _serve(self) -> None:
        raise NotImplementedError

    def _shutdown(self) -> None:
        """Wake the serving loop up (it watches `_stop`)."""
