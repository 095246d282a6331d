"""Episodes -> LeRobot v3.0 dataset: the atomic conversion entry, `write_lerobot_dataset`.

What is written (indistinguishable to stock `LeRobotDataset`):
- `observation.state` (53, float32) and `action` (56, float32) from
  `alignment.action_semantic.episode_to_arrays`, feature names from `layout`;
- video features `observation.images.head_stereo_left|right` (mp4, yuv420p), the task;
- LeRobot's own episodes table, info.json and stats.json, extended with `dexroam/*` columns
  (`lerobot_builder`: the only code touching LeRobot's write API);
- `meta/modality.json` (GR00T-style component map) and `meta/dexroam_episodes.jsonl`
  (per-episode source, task, source file, demonstrator, original length, resample factor,
  alignment settings; `lerobot_records`), `meta/dexroam.json` (the conversion: layout, action
  mode, converter version, settings, skipped files) and exact frame stats (`core.stats`).

Atomicity: the dataset is built in a temporary sibling directory `<output>.tmp-<pid>` and renamed
into place only when complete; on failure the temporary directory is removed and an existing
output is left untouched.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import av
import numpy as np

from dexroam_train import __version__
from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core.dataset_meta import DEXROAM_INFO
from dexroam_train.core.jsonable import to_jsonable
from dexroam_train.core.stats import dataset_frame_stats, write_dataset_stats
from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
from dexroam_train.data_adapters.episode import Episode
from dexroam_train.data_adapters.lerobot_builder import (
    ConversionError,
    DatasetBuilder,
    VideoSettings,
)
from dexroam_train.data_adapters.lerobot_records import write_episode_records, write_modality
from dexroam_train.data_adapters.reader import EpisodeReader, EpisodeReadError

logger = logging.getLogger(__name__)

OnError = Literal["raise", "skip"]
DEFAULT_ROBOT_TYPE = "astribot_s1_xhand"
# errors of one input that on_error=skip may skip (ConversionError never: it is the whole run's)
_SKIPPABLE = (EpisodeReadError, ValueError, OSError, av.error.FFmpegError)


class OutputExistsError(ConversionError, FileExistsError):
    pass


@dataclass
class ConversionSummary:
    output_dir: str
    repo_id: str
    episodes: int
    frames: int
    seconds: float
    skipped: list[tuple[str, str]] = field(default_factory=list)
    sources: dict[str, int] = field(default_factory=dict)

    @property
    def stereo_frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")

    def __str__(self) -> str:
        by_source = ", ".join(f"{k}: {v}" for k, v in sorted(self.sources.items()))
        lines = [
            f"wrote {self.episodes} episodes, {self.frames} frames "
            f"({by_source or 'no episodes'}) in {self.seconds:.1f} s "
            f"({self.stereo_frames_per_s:.1f} stereo frames/s) -> {self.output_dir}"
        ]
        if self.skipped:
            lines.append(f"skipped {len(self.skipped)} file(s):")
            lines += [f"  {f}: {reason}" for f, reason in self.skipped]
        return "\n".join(lines)


# ---------------------------------------------------------------------------------- entry point
def write_lerobot_dataset(
    source: EpisodeReader | Iterable[Episode],
    output_dir: str | Path,
    *,
    inputs: Sequence[str | Path] | None = None,
    repo_id: str = "local/dexroam",
    fps: int = 30,
    task: str = "",
    action_mode: ActionSpace | str = "relative",
    image_size: Sequence[int] | None = None,
    on_error: OnError = "raise",
    overwrite: bool = False,
    video: VideoSettings | None = None,
    robot_type: str = DEFAULT_ROBOT_TYPE,
    encode_workers: int = 2,
    show_progress: bool = True,
) -> ConversionSummary:
    """Convert episodes into a LeRobot v3.0 dataset at `output_dir`.

    source: an `EpisodeReader` (then `inputs` are its files/directories) or an iterable of
        `Episode`s. Each file (or episode) is one unit for `on_error`.
    task: used for episodes whose reader gave no task.
    image_size: (H, W) to resize every view to (e.g. (480, 640)); None keeps the first episode's
        size and rejects episodes of another size.
    on_error: "raise" stops at the first bad input (nothing is written); "skip" converts the good
        episodes and lists the skipped files with reasons in the summary (for a reader that
        splits a file into several episodes, those before the bad one are kept).
    """
    space = _checked_settings(on_error, action_mode, fps)
    video = video or VideoSettings()
    video.codec_options()  # validates the codec name early
    output_dir = Path(output_dir).expanduser().absolute()
    tmp = _prepare_output(output_dir, overwrite)
    run = _Conversion(
        tmp,
        repo_id=repo_id,
        fps=int(fps),
        task=task,
        space=space,
        target_hw=_target_hw(image_size),
        video=video,
        robot_type=robot_type,
        encode_workers=encode_workers,
        on_error=on_error,
    )
    start = time.perf_counter()
    units = list(_episode_units(source, inputs))
    with _ProgressBars(len(units), show_progress) as bars:
        try:
            for name, read in units:
                run.convert_unit(name, read, bars)
            run.finish()
            _move_into_place(tmp, output_dir)
        except BaseException:
            run.abort()
            raise
    return run.summary(output_dir, time.perf_counter() - start)


def _checked_settings(on_error: str, action_mode: ActionSpace | str, fps: Any) -> ActionSpace:
    """The action space of the conversion; bad settings refused before anything is read."""
    if on_error not in ("raise", "skip"):
        raise ConversionError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
    try:
        space = ActionSpace.parse(action_mode, where="convert action_mode")
    except ValueError as exc:
        raise ConversionError(str(exc)) from None
    if int(fps) != fps or fps <= 0:
        raise ConversionError(f"fps must be a positive integer, got {fps!r}")
    return space


def _target_hw(image_size: Sequence[int] | None) -> tuple[int, int] | None:
    if image_size is None:
        return None
    target_hw = tuple(int(x) for x in image_size)
    if len(target_hw) != 2:
        raise ConversionError(f"resize/image_size must be [H, W], got {image_size!r}")
    return target_hw


def _episode_units(
    source: EpisodeReader | Iterable[Episode], inputs: Sequence[str | Path] | None
) -> Iterator[tuple[str, Callable[[], list[Episode]]]]:
    """Yield (name, thunk) units; calling thunk() gives that unit's episodes or raises, so that
    `on_error=skip` can skip a whole file."""
    if isinstance(source, EpisodeReader):
        if inputs is None:
            raise ConversionError("a reader needs `inputs` (files or directories)")
        for path in source.discover([Path(p) for p in inputs]):
            yield str(path), (lambda p=path: source.read(p))
    else:
        for i, ep in enumerate(source):
            yield ep.name or f"<episode {i}>", (lambda e=ep: [e])


# ---------------------------------------------------------------------------------- one run
class _Conversion:
    """One conversion in progress: the builder (made with the first episode), the episodes
    written, the units skipped."""

    def __init__(
        self,
        tmp: Path,
        *,
        repo_id: str,
        fps: int,
        task: str,
        space: ActionSpace,
        target_hw: tuple[int, int] | None,
        video: VideoSettings,
        robot_type: str,
        encode_workers: int,
        on_error: OnError,
    ):
        self.tmp, self.repo_id, self.fps, self.task, self.space = tmp, repo_id, fps, task, space
        self.target_hw, self.video, self.robot_type = target_hw, video, robot_type
        self.encode_workers, self.on_error = encode_workers, on_error
        self.builder: DatasetBuilder | None = None
        self.skipped: list[tuple[str, str]] = []
        self.frames = 0
        self.sources: dict[str, int] = {}

    def convert_unit(self, name: str, read: Callable[[], list[Episode]], bars: Any) -> None:
        """Read one unit (a file) and write its episodes; a bad input raises or, with
        on_error=skip, is listed and skipped."""
        episodes: list[Episode] = []
        try:
            episodes = read()
            for episode in episodes:
                self._write_episode(episode, name, bars.frames)
        except _SKIPPABLE as exc:
            if isinstance(exc, ConversionError) or self.on_error == "raise":
                raise
            self._skip(name, exc)
        finally:
            for episode in episodes:
                _close_frames(episode)
            bars.episodes.update(1)

    def _write_episode(self, episode: Episode, name: str, frame_bar: Any) -> None:
        episode.validate()
        missing = [k for k in layout.IMAGE_KEYS if k not in episode.images]
        if missing:
            raise ValueError(f"{episode.name or name}: image streams {missing} missing")
        task = episode.task or self.task
        if not task:
            raise ConversionError(f'{episode.name or name}: no task text; pass task="..."')
        state, action = episode_to_arrays(episode, self.space)
        _warn_if_rate_differs(episode, self.fps)
        builder = self._builder(episode)
        frame_bar.reset(total=len(episode))
        videos = builder.encode(episode, self.target_hw is not None, frame_bar)
        _commit(builder, episode, state, action, task, videos, name)
        self.frames += len(episode)
        self.sources[episode.source] = self.sources.get(episode.source, 0) + 1

    def _builder(self, first: Episode) -> DatasetBuilder:
        """The dataset builder, made at the first episode's size unless a size was given."""
        if self.builder is None:
            hw = self.target_hw or _first_frame_hw(first)
            self.builder = DatasetBuilder(
                self.tmp,
                self.repo_id,
                self.fps,
                hw,
                self.robot_type,
                self.video,
                self.encode_workers,
            )
        return self.builder

    def _skip(self, name: str, exc: BaseException) -> None:
        reason = getattr(exc, "reason", None) or str(exc)
        self.skipped.append((name, f"{_error_location(exc)}{reason}"))
        logger.warning("skipping %s: %s", name, exc)

    def finish(self) -> None:
        """LeRobot's files, then the project's records of the dataset, in the temporary dir."""
        if self.builder is None or not self.sources:  # also when the first episode failed
            detail = "; ".join(f"{f}: {r}" for f, r in self.skipped)
            raise ConversionError(f"no episode could be converted ({detail or 'no input'})")
        self.builder.finalize()
        write_modality(self.tmp, self.space)
        write_episode_records(self.tmp, self.builder.records)
        self._write_info()
        # LeRobot's stats.json averages per-episode quantiles; replace state/action with stats of
        # the frames themselves (exact quantiles), and record that in dexroam.json.
        write_dataset_stats(self.tmp, dataset_frame_stats(self.tmp))
        for leftover in self.tmp.glob("encode-*"):
            shutil.rmtree(leftover, ignore_errors=True)

    def _write_info(self) -> None:
        """meta/dexroam.json: what converted the dataset, with which settings, what was skipped."""
        assert self.builder is not None
        info = {
            "converter": "dexroam_train.convert",
            "converter_version": __version__,
            "action_mode": self.space.mode,
            "fps": self.fps,
            "image_size": list(self.builder.image_hw),
            "video": asdict(self.video),
            "layout": self.space.describe(),
            "task": self.task,
            "repo_id": self.repo_id,
            "skipped": self.skipped,
            "sources": self.sources,
        }
        (self.tmp / DEXROAM_INFO).write_text(json.dumps(to_jsonable(info), indent=2))

    def abort(self) -> None:
        """After a failure: nothing is left behind."""
        if self.builder is not None:
            self.builder.discard()
        shutil.rmtree(self.tmp, ignore_errors=True)

    def summary(self, output_dir: Path, seconds: float) -> ConversionSummary:
        assert self.builder is not None
        return ConversionSummary(
            output_dir=str(output_dir),
            repo_id=self.repo_id,
            episodes=len(self.builder.records),
            frames=self.frames,
            seconds=seconds,
            skipped=self.skipped,
            sources=self.sources,
        )


class _ProgressBars:
    """The episode bar and the frame bar of the current episode (tqdm, off when not shown)."""

    def __init__(self, units: int, show: bool):
        from tqdm.auto import tqdm

        self.episodes = tqdm(
            total=units, desc="episodes", unit="file", disable=not show, position=0
        )
        self.frames = tqdm(desc="frames", unit="frame", disable=not show, position=1, leave=False)

    def __enter__(self) -> _ProgressBars:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.frames.close()
        self.episodes.close()


# ---------------------------------------------------------------------------------- steps
def _prepare_output(output_dir: Path, overwrite: bool) -> Path:
    if output_dir.exists() and not overwrite:
        raise OutputExistsError(
            f"{output_dir}: output directory already exists (pass overwrite=true to replace it)"
        )
    output_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = output_dir.parent / f"{output_dir.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    return tmp


def _move_into_place(tmp: Path, output_dir: Path) -> None:
    old = None
    if output_dir.exists():  # overwrite=true: swap, then delete the old one
        old = output_dir.parent / f"{output_dir.name}.old-{os.getpid()}"
        os.replace(output_dir, old)
    os.replace(tmp, output_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _commit(
    builder: DatasetBuilder,
    episode: Episode,
    state: np.ndarray,
    action: np.ndarray,
    task: str,
    videos: dict[str, tuple[Path, dict]],
    name: str,
) -> None:
    """Commit one encoded episode. A failure here (disk full, ...) is never skippable: LeRobot
    may have written part of the episode already, so the whole conversion stops (and its
    temporary directory is removed) instead of carrying on with an inconsistent dataset."""
    try:
        builder.commit(episode, state, action, task, videos)
    except Exception as exc:
        raise ConversionError(
            f"{episode.name or name}: writing the episode into the dataset failed "
            f"({type(exc).__name__}: {exc}); nothing was written"
        ) from exc


def _warn_if_rate_differs(episode: Episode, fps: int) -> None:
    """Frames are written at timestamps k / fps: a recording at another rate would play back at
    the wrong speed, so say so (the recorded rate is kept in the episode metadata)."""
    if len(episode) < 3:
        return
    recorded = episode.fps
    episode.metadata.setdefault("recorded_fps", round(recorded, 3))
    if abs(recorded - fps) > 0.05 * fps:
        logger.warning(
            "%s: recorded at %.2f Hz but written at fps=%d; set fps to match",
            episode.name,
            recorded,
            fps,
        )


def _error_location(exc: BaseException) -> str:
    if isinstance(exc, EpisodeReadError):
        parts = [f"key {exc.key!r}"] if exc.key else []
        if exc.frame is not None:
            parts.append(f"frame {exc.frame}")
        return (", ".join(parts) + ": ") if parts else ""
    return ""


def _first_frame_hw(episode: Episode) -> tuple[int, int]:
    frames = episode.images[layout.IMAGE_KEYS[0]]
    shape = getattr(frames, "shape", None)
    if shape is not None and len(shape) == 4:
        return int(shape[1]), int(shape[2])
    first = np.asarray(frames[0])
    return int(first.shape[0]), int(first.shape[1])


def _close_frames(episode: Episode) -> None:
    for frames in episode.images.values():
        close = getattr(frames, "close", None)
        if callable(close):
            try:
                close()
            except Exception:  # closing twice is harmless
                pass
