"""Episodes read, aligned and encoded ahead in worker processes, for any `EpisodeReader`.

A reader that holds a `ReadAhead` (human captures, robot teleop logs, DexRoam HDF5) converts
`workers > 1` files at a time: each worker process builds its own copy of the reader, reads one
file, encodes both views into mp4s itself (`encode_episode`, the writer then commits the files
as they are) and sends the episodes back; the converter receives them in discovery order.

How workers start (`start_method`): "forkserver" forks them from a clean server process that
imported the heavy libraries once (`preload`: torch, dex-retargeting and LeRobot take many
seconds to import); "spawn" imports them in each worker; "fork" inherits this process, which is
only safe before any OpenMP/OpenCV thread pool ran (a fork of a process that did can hang).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import shutil
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.data_adapters.episode import Episode
from dexroam_train.data_adapters.frames import EncodedView, encode_view
from dexroam_train.data_adapters.reader import EpisodeReadError


@dataclass
class OutputSettings:
    """What a worker needs to encode an episode's views itself (set by the converter).
    image_hw None: each episode's own frame size."""

    fps: int
    image_hw: tuple[int, int] | None
    video: Any
    resize: bool = True


def encode_episode(episode: Episode, out: OutputSettings, encode_dir: Path) -> Episode:
    """Encode both views now (in this process) into mp4s under `encode_dir` that the writer
    commits as they are; the episode's frame sources are closed and replaced by `EncodedView`s."""
    hw = out.image_hw or _frame_hw(next(iter(episode.images.values())))
    # one folder per view: LeRobot removes a committed video's temporary folder
    folders = {key: Path(tempfile.mkdtemp(dir=encode_dir)) for key in episode.images}
    try:
        with ThreadPoolExecutor(2) as pool:  # both views share each decoded frame
            futures = {
                key: pool.submit(
                    encode_view,
                    frames,
                    folders[key] / f"{key}.mp4",
                    out.fps,
                    hw,
                    out.video,
                    out.resize,
                    episode.name,
                    key,
                )
                for key, frames in episode.images.items()
            }
            stats = {key: fut.result() for key, fut in futures.items()}
    finally:
        for frames in episode.images.values():
            frames.close()
    episode.images = {
        key: EncodedView(folders[key] / f"{key}.mp4", len(episode), hw, stats[key]) for key in stats
    }
    return episode


def _frame_hw(frames: Any) -> tuple[int, int]:
    shape = getattr(frames, "shape", None)
    if shape is not None and len(shape) == 4:
        return int(shape[1]), int(shape[2])
    first = np.asarray(frames[0])
    return int(first.shape[0]), int(first.shape[1])


def check_start_method(start_method: str) -> str:
    if start_method not in mp.get_all_start_methods():
        raise ValueError(
            f"start_method {start_method!r} is not available here ({mp.get_all_start_methods()})"
        )
    return start_method


class ReadAhead:
    """The worker processes of one reader (see module docstring).

    make_reader: builds the reader in a worker (picklable, e.g. `functools.partial(Reader,
        **settings)` with workers=1, so that the worker reads in-process).
    preload: modules the fork server imports before forking the workers.
    """

    def __init__(
        self,
        make_reader: Callable[[], Any],
        workers: int = 1,
        start_method: str = "forkserver",
        preload: Sequence[str] = (),
    ):
        self.make_reader = make_reader
        self.workers = max(1, int(workers))
        self.start_method = check_start_method(start_method)
        self.preload = list(preload)
        self.output: OutputSettings | None = None
        self._pending: list[Path] = []
        self._futures: dict[Path, Any] = {}
        self._pool: cf.ProcessPoolExecutor | None = None
        self._encode_dir: Path | None = None

    @property
    def active(self) -> bool:
        """Whether reads go to the workers: more than one, and the output settings known."""
        return self.workers > 1 and self.output is not None

    def configure(
        self, fps: int, image_hw: tuple[int, int] | None, video: Any, resize: bool = True
    ) -> None:
        """The output settings the workers encode with (the converter's, through the reader)."""
        hw = None if image_hw is None else (int(image_hw[0]), int(image_hw[1]))
        self.output = OutputSettings(int(fps), hw, video, resize)

    def expect(self, files: Sequence[Path]) -> None:
        """The files that will be read, in order: the workers read ahead along this list."""
        self._pending = [Path(p).resolve() for p in files]

    def read(self, path: Path) -> list[Episode]:
        """The episodes of `path`, read and encoded by a worker; the next files are submitted
        so that `workers` of them are in flight."""
        assert self.output is not None
        if self._pool is None:
            self._start()
        key = Path(path).resolve()
        order = [key] + [p for p in self._pending if p != key]
        for p in order[: self.workers + 1]:
            if p not in self._futures:
                self._futures[p] = self._pool.submit(_worker_read, str(p))
        self._pending = [p for p in self._pending if p != key]
        result = self._futures.pop(key).result()
        if not self._pending and not self._futures:
            self.close(keep_files=True)  # the writer still commits the last encoded files
        if isinstance(result, tuple):  # an EpisodeReadError from the worker, re-raised here
            file, reason, where, frame = result
            raise EpisodeReadError(file, reason, where, frame)
        return result

    def _start(self) -> None:
        context = mp.get_context(self.start_method)
        if self.start_method == "forkserver":
            # the fork server imports the heavy libraries once (a clean process, no threads
            # yet) and forks every worker from there; it lives on for later conversions
            context.set_forkserver_preload(self.preload)
        self._encode_dir = Path(tempfile.mkdtemp(prefix="dexroam-encode-"))
        self._pool = cf.ProcessPoolExecutor(
            self.workers,
            mp_context=context,
            initializer=_worker_init,
            initargs=(self.make_reader, self.output, str(self._encode_dir)),
        )

    def close(self, keep_files: bool = False) -> None:
        """Stop the worker processes; remove leftover encoded files unless `keep_files`."""
        if self._pool is not None:
            for fut in self._futures.values():
                fut.cancel()
            self._futures.clear()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if not keep_files and self._encode_dir is not None:
            shutil.rmtree(self._encode_dir, ignore_errors=True)
            self._encode_dir = None

    def __getstate__(self) -> dict[str, Any]:
        # a copy of the reader (e.g. pickled for a worker) has no processes and nothing pending
        state = self.__dict__.copy()
        state.update(_pool=None, _futures={}, _pending=[])
        return state


# --------------------------------------------------------------------------- in the workers
_WORKER: tuple[Any, OutputSettings, Path] | None = None


def _worker_init(make_reader: Callable[[], Any], output: OutputSettings, encode_dir: str) -> None:
    import cv2

    global _WORKER
    cv2.setNumThreads(1)  # one process per core: no nested thread pools
    _WORKER = (make_reader(), output, Path(encode_dir))


def _worker_read(path: str) -> list[Episode] | tuple:
    assert _WORKER is not None
    reader, output, encode_dir = _WORKER
    try:
        return [encode_episode(e, output, encode_dir) for e in reader.read(Path(path))]
    except EpisodeReadError as exc:  # its constructor signature does not survive pickling
        return (exc.file, exc.reason, exc.key, exc.frame)


class ReadsAhead:
    """The converter's hooks of a reader that holds a `ReadAhead` as `self.ahead`: it calls
    `configure_output` before reading and `close` at the end."""

    ahead: ReadAhead
    default_image_hw: tuple[int, int] | None = None  # (H, W) the views are written at

    def configure_output(
        self, fps: int, image_hw: tuple[int, int] | None, video: Any, resize: bool = True
    ) -> None:
        """Let worker processes encode the views (workers > 1): the converter's output settings,
        the reader's own view size when the converter does not resize."""
        self.ahead.configure(fps, image_hw or self.default_image_hw, video, resize)

    def close(self, keep_files: bool = False) -> None:
        """Stop the worker processes; remove leftover encoded files unless `keep_files`."""
        self.ahead.close(keep_files)
