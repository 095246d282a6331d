"""Episodes -> LeRobot v3.0 dataset (lerobot 0.4.4). The only module touching LeRobot's write API.

What is written (indistinguishable to stock `LeRobotDataset`):
- `observation.state` (53, float32) and `action` (56, float32) from
  `alignment.action_semantic.episode_to_arrays`, feature names from `layout`;
- video features `observation.images.head_stereo_left|right` (mp4, yuv420p), the task;
- LeRobot's own episodes table, info.json and stats.json (mean/std/min/max/count and the
  quantiles q01/q10/q50/q90/q99 that lerobot 0.4.4 computes), extended with `dexroam/*` columns;
- `meta/modality.json` (GR00T-style component map), `meta/dexroam.json` (layout, action mode,
  converter version) and `meta/dexroam_episodes.jsonl` (per-episode source, task, source file,
  demonstrator, original length, resample factor, alignment settings).

Why not `add_frame` + `save_episode`: that path writes every frame as a PNG and then re-reads and
encodes them. Here frames stream straight from the episode's (lazy) frame source into one PyAV
encoder per view, the two views in parallel threads (PyAV releases the GIL while encoding), with
a fast codec preset and short GOP. Everything else goes through LeRobot's own code: dataset and
metadata creation, `compute_episode_stats`, the parquet writer, the video file chunking and
per-episode from/to timestamps, tasks, info and stats (pinned to lerobot==0.4.4, whose
`_save_episode_data` / `_save_episode_video` we call with the already-encoded episode video).

Atomicity: the dataset is built in a temporary sibling directory `<output>.tmp-<pid>` and renamed
into place only when complete; on failure the temporary directory is removed and an existing
output is left untouched.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import av
import numpy as np

from dexroam_train import __version__
from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core.dataset_meta import SOURCE_FEATURE
from dexroam_train.data_adapters.alignment.action_semantic import episode_to_arrays
from dexroam_train.data_adapters.episode import Episode
from dexroam_train.data_adapters.frames import EncodedView, encode_view, quiet_ffmpeg
from dexroam_train.data_adapters.reader import EpisodeReader, EpisodeReadError
from dexroam_train.core.jsonable import to_jsonable
from dexroam_train.core.stats import dataset_frame_stats, write_dataset_stats

logger = logging.getLogger(__name__)

OnError = Literal["raise", "skip"]
EPISODES_SIDECAR = "meta/dexroam_episodes.jsonl"
DEXROAM_INFO = "meta/dexroam.json"
MODALITY = "meta/modality.json"
METADATA_PREFIX = "dexroam/"  # extra columns in LeRobot's meta/episodes parquet
DEFAULT_ROBOT_TYPE = "astribot_s1_xhand"


class ConversionError(RuntimeError):
    """The conversion as a whole cannot proceed (bad output dir, no episodes, bad settings)."""


class OutputExistsError(ConversionError, FileExistsError):
    pass


@dataclass
class VideoSettings:
    """Encoder settings. `vcodec` uses LeRobot's names (h264, hevc, libsvtav1). The defaults
    favour conversion speed (x264 `ultrafast`) and random access (GOP 2, like LeRobot's g=2);
    no B-frames, so decode order = presentation order and pts are exactly k / fps."""

    vcodec: str = "h264"
    crf: int = 23
    preset: str | int | None = "ultrafast"
    gop: int = 2
    pix_fmt: str = "yuv420p"
    # Threads per encoder. None: half the cores each, since the two views encode in parallel
    # (on 2 cores, 1 thread per encoder: x264's own threading only adds overhead there).
    threads: int | None = None

    def lerobot_encoder(self):
        """The same settings as LeRobot's `RGBEncoderConfig`, so that `info.json` records the
        encoder that really wrote the videos."""
        from lerobot.configs.video import RGBEncoderConfig

        return RGBEncoderConfig(
            vcodec=self.vcodec,
            pix_fmt=self.pix_fmt,
            g=self.gop,
            crf=self.crf,
            preset=self.preset
            if self.vcodec != "libsvtav1" or isinstance(self.preset, int)
            else None,
        )

    def encoder_threads(self) -> int:
        return self.threads if self.threads is not None else max(1, (os.cpu_count() or 2) // 2)

    def codec_options(self) -> dict[str, str]:
        opts = {"g": str(self.gop), "crf": str(self.crf)}
        if self.vcodec in ("h264", "hevc"):
            opts["bf"] = "0"
            if self.preset is not None:
                opts["preset"] = str(self.preset)
            opts["threads"] = str(self.encoder_threads())
        elif self.vcodec == "libsvtav1":
            opts["preset"] = str(self.preset if isinstance(self.preset, int) else 12)
            opts["svtav1-params"] = f"lp={self.encoder_threads()}"
        else:
            raise ConversionError(f"unsupported vcodec {self.vcodec!r} (h264, hevc, libsvtav1)")
        return opts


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
        lines = [
            f"wrote {self.episodes} episodes, {self.frames} frames "
            f"({', '.join(f'{k}: {v}' for k, v in sorted(self.sources.items())) or 'no episodes'}) "
            f"in {self.seconds:.1f} s ({self.stereo_frames_per_s:.1f} stereo frames/s) -> {self.output_dir}"
        ]
        if self.skipped:
            lines.append(f"skipped {len(self.skipped)} file(s):")
            lines += [f"  {f}: {reason}" for f, reason in self.skipped]
        return "\n".join(lines)


# ---------------------------------------------------------------------------------- features
def dataset_features(image_hw: tuple[int, int]) -> dict[str, dict]:
    """LeRobot feature spec: two stereo video views, 53-D state, 56-D action (names: layout)."""
    h, w = int(image_hw[0]), int(image_hw[1])
    feats: dict[str, dict] = {
        key: {"dtype": "video", "shape": (h, w, 3), "names": ["height", "width", "channels"]}
        for key in layout.IMAGE_KEYS
    }
    feats[layout.STATE_KEY] = {
        "dtype": "float32",
        "shape": (layout.STATE_DIM,),
        "names": layout.state_names(),
    }
    feats[layout.ACTION_KEY] = {
        "dtype": "float32",
        "shape": (layout.ACTION_DIM,),
        "names": layout.action_names(),
    }
    # the episode's source on every frame: unlike per-episode columns, data columns survive all
    # of LeRobot's dataset tools (delete and split rebuild meta/episodes); dataset_meta reads it
    feats[SOURCE_FEATURE] = {"dtype": "int64", "shape": (1,), "names": None}
    return feats


# ---------------------------------------------------------------------------------- video
# Frame fitting and the per-view encoder live in data_adapters.frames (the one owner of frame
# handling and video I/O); the builder below calls them.
_quiet_ffmpeg = quiet_ffmpeg


# ---------------------------------------------------------------------------------- metadata
def episode_record(episode: Episode, episode_index: int, task: str) -> dict:
    """One line of meta/dexroam_episodes.jsonl."""
    md = episode.metadata
    record = {
        "episode_index": episode_index,
        "source": episode.source,
        "task": task,
        "source_file": str(md.get("source_file", episode.name)),
        "demonstrator_id": str(md.get("demonstrator_id", "") or ""),
        "original_length": int(md.get("original_length", len(episode))),
        "resample_factor": float(md.get("resample_factor", 1.0)),
        "length": len(episode),
        "alignment": to_jsonable(md.get("alignment", {})),
    }
    extra = {k: to_jsonable(v) for k, v in md.items() if k not in record and k != "task"}
    if extra:
        record["extra"] = extra
    return record


def _lerobot_columns(record: dict) -> dict:
    """The sidecar record as flat, fixed-type columns for LeRobot's episodes parquet."""
    return {
        METADATA_PREFIX + "source": record["source"],
        METADATA_PREFIX + "source_file": record["source_file"],
        METADATA_PREFIX + "demonstrator_id": record["demonstrator_id"],
        METADATA_PREFIX + "original_length": int(record["original_length"]),
        METADATA_PREFIX + "resample_factor": float(record["resample_factor"]),
        METADATA_PREFIX + "alignment": json.dumps(record["alignment"], sort_keys=True),
    }


def read_episode_metadata(root: str | Path) -> list[dict]:
    """The converter's record of each episode (meta/dexroam_episodes.jsonl: source file,
    demonstrator, alignment details), ordered by episode_index. A human-readable record of the
    conversion; what training and evaluation read is `dexroam_train.core.dataset_meta` (LeRobot's own
    columns, which survive LeRobot's dataset tools, unlike this file)."""
    path = Path(root) / EPISODES_SIDECAR
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: no DexRoam episode metadata (not converted by dexroam-train?)"
        )
    rows = []
    with path.open() as f:
        for line_no, line in enumerate(f, 1):
            if line.strip():
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError as exc:
                    raise ValueError(f"{path}: line {line_no}: {exc}") from exc
    return sorted(rows, key=lambda r: r["episode_index"])


# ---------------------------------------------------------------------------------- builder
@contextlib.contextmanager
def _fast_embed_images():
    """LeRobot's `DatasetWriter._save_episode_data` runs `embed_images` (a per-row
    `datasets.map`, ~6 ms a frame) to inline image bytes. Our datasets have no `image` features
    (views are videos), so that pass changes nothing; skip it while we save (the original runs
    when images exist)."""
    import datasets
    import lerobot.datasets.dataset_writer as lrd

    original = lrd.embed_images

    def embed_if_images(dataset):
        if any(isinstance(f, datasets.Image) for f in dataset.features.values()):
            return original(dataset)
        return dataset

    lrd.embed_images = embed_if_images
    try:
        yield
    finally:
        lrd.embed_images = original


class _DatasetBuilder:
    """Owns the LeRobotDataset under construction in the temporary directory."""

    def __init__(
        self,
        root: Path,
        repo_id: str,
        fps: int,
        image_hw: tuple[int, int],
        robot_type: str,
        video: VideoSettings,
        encode_workers: int = 2,
    ):
        import datasets
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        datasets.disable_progress_bars()  # the per-episode "Map" bars drown our own progress

        self.root = root
        self.fps = int(fps)
        self.image_hw = (int(image_hw[0]), int(image_hw[1]))
        self.video = video
        if video.pix_fmt == "yuv420p" and (self.image_hw[0] % 2 or self.image_hw[1] % 2):
            raise ConversionError(
                f"image size {self.image_hw} must be even for yuv420p video; set resize=[H,W]"
            )
        self.features = dataset_features(self.image_hw)
        self.ds = LeRobotDataset.create(
            repo_id=repo_id,
            fps=self.fps,
            features=self.features,
            root=root,
            robot_type=robot_type,
            use_videos=True,
            rgb_encoder=video.lerobot_encoder(),
        )
        self.records: list[dict] = []
        self.pool = ThreadPoolExecutor(max_workers=max(1, encode_workers))

    def close(self) -> None:
        self.pool.shutdown(wait=True)

    def encode(self, episode: Episode, resize: bool, progress: Any) -> dict[str, tuple[Path, dict]]:
        """Encode both views into temporary mp4s in parallel; nothing is committed yet. Views a
        reader already encoded (`frames.EncodedView`, e.g. in a worker process) are taken as
        they are."""
        views = [episode.images[k] for k in layout.IMAGE_KEYS]
        if all(isinstance(v, EncodedView) for v in views):
            for key, v in zip(layout.IMAGE_KEYS, views):
                if tuple(v.hw) != self.image_hw:
                    raise EpisodeReadError(
                        episode.name,
                        f"encoded view is {tuple(v.hw)}, the dataset's frames are {self.image_hw}",
                        key,
                    )
            if progress is not None:
                progress.update(len(episode))
            return {k: (v.path, v.stats) for k, v in zip(layout.IMAGE_KEYS, views)}
        tmp_dirs = {
            k: Path(tempfile.mkdtemp(dir=self.root, prefix="encode-")) for k in layout.IMAGE_KEYS
        }
        futures = {}
        try:
            for i, key in enumerate(layout.IMAGE_KEYS):
                path = tmp_dirs[key] / f"{key}.mp4"
                futures[key] = (
                    path,
                    self.pool.submit(
                        encode_view,
                        episode.images[key],
                        path,
                        self.fps,
                        self.image_hw,
                        self.video,
                        resize,
                        episode.name,
                        key,
                        progress if i == 0 else None,
                    ),
                )
            return {key: (path, fut.result()) for key, (path, fut) in futures.items()}
        except BaseException:
            for _, fut in futures.values():
                fut.cancel()
            for _, fut in futures.values():
                try:
                    fut.result()
                except BaseException:  # the first error is re-raised below
                    pass
            for d in tmp_dirs.values():
                shutil.rmtree(d, ignore_errors=True)
            raise

    def commit(
        self,
        episode: Episode,
        state: np.ndarray,
        action: np.ndarray,
        task: str,
        videos: dict[str, tuple[Path, dict]],
    ) -> None:
        """Write the episode through LeRobot: frame parquet, video files + from/to timestamps,
        episodes table (with dexroam/* columns), tasks, info and stats."""
        from lerobot.datasets.compute_stats import compute_episode_stats

        ds, meta = self.ds, self.ds.meta
        T = len(episode)
        ep_index = meta.total_episodes
        meta.save_episode_tasks([task])
        task_index = meta.get_task_index(task)
        buffer = {
            layout.STATE_KEY: state.astype(np.float32),
            layout.ACTION_KEY: action.astype(np.float32),
            # LeRobot resolves frames by timestamp = frame_index / fps (the nominal rate)
            "timestamp": (np.arange(T) / self.fps).astype(np.float32),
            "frame_index": np.arange(T, dtype=np.int64),
            "episode_index": np.full(T, ep_index, dtype=np.int64),
            "index": np.arange(meta.total_frames, meta.total_frames + T, dtype=np.int64),
            "task_index": np.full(T, task_index, dtype=np.int64),
            SOURCE_FEATURE: np.full(T, layout.source_id(episode.source), dtype=np.int64),
        }
        ep_stats = compute_episode_stats(buffer, ds.features)
        for key, (_, image_stats) in videos.items():
            ep_stats[key] = image_stats
        with _fast_embed_images():
            ep_metadata = ds.writer._save_episode_data(buffer)
        for key, (path, _) in videos.items():
            _quiet_ffmpeg()
            ep_metadata.update(ds.writer._save_episode_video(key, ep_index, temp_path=path))
        record = episode_record(episode, ep_index, task)
        ep_metadata.update(_lerobot_columns(record))
        meta.save_episode(ep_index, T, [task], ep_stats, ep_metadata)
        self.records.append(record)

    def finish(self, space: ActionSpace, extra_info: dict) -> None:
        self.close()
        self.ds.finalize()
        meta_dir = self.root / "meta"
        (meta_dir / "modality.json").write_text(json.dumps(space.modality_json(), indent=2))
        with (self.root / EPISODES_SIDECAR).open("w") as f:
            for record in self.records:
                f.write(json.dumps(record, sort_keys=True) + "\n")
        info = {
            "converter": "dexroam_train.convert",
            "converter_version": __version__,
            "action_mode": space.mode,
            "fps": self.fps,
            "image_size": list(self.image_hw),
            "video": asdict(self.video),
            "layout": space.describe(),
            **extra_info,
        }
        (self.root / DEXROAM_INFO).write_text(json.dumps(to_jsonable(info), indent=2))
        # LeRobot's stats.json averages per-episode quantiles; replace state/action with stats of
        # the frames themselves (exact quantiles), and record that in dexroam.json.
        write_dataset_stats(self.root, dataset_frame_stats(self.root))
        for leftover in self.root.glob("encode-*"):
            shutil.rmtree(leftover, ignore_errors=True)


# ---------------------------------------------------------------------------------- entry point
def _episode_units(
    source: EpisodeReader | Iterable[Episode], inputs: Sequence[str | Path] | None
) -> Iterator[tuple[str, Any]]:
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
    from tqdm.auto import tqdm

    if on_error not in ("raise", "skip"):
        raise ConversionError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
    try:
        space = ActionSpace.parse(action_mode, where="convert action_mode")
    except ValueError as exc:
        raise ConversionError(str(exc)) from None
    if int(fps) != fps or fps <= 0:
        raise ConversionError(f"fps must be a positive integer, got {fps!r}")
    video = video or VideoSettings()
    video.codec_options()  # validates the codec name early
    output_dir = Path(output_dir).expanduser().absolute()
    tmp = _prepare_output(output_dir, overwrite)
    resize = image_size is not None
    target_hw = tuple(int(x) for x in image_size) if resize else None
    if target_hw is not None and len(target_hw) != 2:
        raise ConversionError(f"resize/image_size must be [H, W], got {image_size!r}")

    start = time.perf_counter()
    builder: _DatasetBuilder | None = None
    skipped: list[tuple[str, str]] = []
    frames_total, sources = 0, {}
    units = list(_episode_units(source, inputs))
    ep_bar = tqdm(
        total=len(units), desc="episodes", unit="file", disable=not show_progress, position=0
    )
    frame_bar = tqdm(
        desc="frames", unit="frame", disable=not show_progress, position=1, leave=False
    )
    try:
        for name, read in units:
            episodes: list[Episode] = []
            try:
                episodes = read()
                for episode in episodes:
                    episode.validate()
                    missing = [k for k in layout.IMAGE_KEYS if k not in episode.images]
                    if missing:
                        raise ValueError(f"{episode.name or name}: image streams {missing} missing")
                    ep_task = episode.task or task
                    if not ep_task:
                        raise ConversionError(
                            f'{episode.name or name}: no task text; pass task="..."'
                        )
                    state, action = episode_to_arrays(episode, space)
                    _warn_if_rate_differs(episode, int(fps))
                    if builder is None:
                        hw = target_hw or _first_frame_hw(episode)
                        builder = _DatasetBuilder(
                            tmp, repo_id, int(fps), hw, robot_type, video, encode_workers
                        )
                    frame_bar.reset(total=len(episode))
                    videos = builder.encode(episode, resize, frame_bar)
                    _commit(builder, episode, state, action, ep_task, videos, name)
                    frames_total += len(episode)
                    sources[episode.source] = sources.get(episode.source, 0) + 1
            except (EpisodeReadError, ValueError, OSError, av.error.FFmpegError) as exc:
                if isinstance(exc, ConversionError) or on_error == "raise":
                    raise
                reason = getattr(exc, "reason", None) or str(exc)
                where = _error_location(exc)
                skipped.append((name, f"{where}{reason}"))
                logger.warning("skipping %s: %s", name, exc)
            finally:
                for episode in episodes:
                    _close_frames(episode)
                ep_bar.update(1)
        if builder is None or not sources:  # also when the first episode failed mid-encode
            detail = "; ".join(f"{f}: {r}" for f, r in skipped)
            raise ConversionError(f"no episode could be converted ({detail or 'no input'})")
        builder.finish(
            space, {"task": task, "repo_id": repo_id, "skipped": skipped, "sources": sources}
        )
        _move_into_place(tmp, output_dir)
    except BaseException:
        if builder is not None:
            builder.close()
            # LeRobot flushes buffered episode metadata when the dataset is garbage-collected,
            # which would re-create `tmp` (meta/episodes/...) after the rmtree below
            builder.ds.meta._metadata_buffer.clear()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        frame_bar.close()
        ep_bar.close()
    return ConversionSummary(
        output_dir=str(output_dir),
        repo_id=repo_id,
        episodes=len(builder.records),
        frames=frames_total,
        seconds=time.perf_counter() - start,
        skipped=skipped,
        sources=sources,
    )


def _commit(
    builder: _DatasetBuilder,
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
