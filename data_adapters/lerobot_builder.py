"""The LeRobotDataset under construction: the only code touching LeRobot's write API.

Why not `add_frame` + `save_episode`: that path writes every frame as a PNG and then re-reads and
encodes them. Here frames stream straight from the episode's (lazy) frame source into one PyAV
encoder per view (`frames.encode_view`), the two views in parallel threads (PyAV releases the
GIL while encoding), with a fast codec preset and short GOP. Everything else goes through
LeRobot's own code: dataset and metadata creation, `compute_episode_stats`, the parquet writer,
the video file chunking and per-episode from/to timestamps, tasks, info and stats (LeRobot's
`DatasetWriter._save_episode_data` / `_save_episode_video`, called with the already-encoded
episode video).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import layout
from dexroam_train.core.dataset_meta import SOURCE_FEATURE
from dexroam_train.data_adapters.episode import Episode
from dexroam_train.data_adapters.frames import EncodedView, encode_view, quiet_ffmpeg
from dexroam_train.data_adapters.lerobot_records import (
    dataset_features,
    episode_record,
    lerobot_columns,
)
from dexroam_train.data_adapters.reader import EpisodeReadError


class ConversionError(RuntimeError):
    """The conversion as a whole cannot proceed (bad output dir, no episodes, bad settings)."""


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
        encoder that really wrote the videos (it logs "Using video codec: <vcodec>")."""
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


def unused_depth_encoder():
    """The depth encoder LeRobot's writer insists on holding. Given none, it builds its default
    (HEVC) and logs "Using video codec: hevc", although a DexRoam dataset has no depth stream and
    its views are written with `VideoSettings.vcodec`; built here without that line, so that the
    codec logged is the one the files are written with."""
    from lerobot.configs.video import depth_encoder_defaults

    log = logging.getLogger("lerobot.configs.video")
    level = log.level
    log.setLevel(logging.WARNING)
    try:
        return depth_encoder_defaults()
    finally:
        log.setLevel(level)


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


class DatasetBuilder:
    """Owns the LeRobotDataset under construction in the temporary directory: creates it,
    encodes and commits episodes, finalizes it. `records` are the committed episodes' records."""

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
            depth_encoder=unused_depth_encoder(),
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
            return self._encoded(episode, views, progress)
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

    def _encoded(
        self, episode: Episode, views: list[EncodedView], progress: Any
    ) -> dict[str, tuple[Path, dict]]:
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
            quiet_ffmpeg()
            ep_metadata.update(ds.writer._save_episode_video(key, ep_index, temp_path=path))
        record = episode_record(episode, ep_index, task)
        ep_metadata.update(lerobot_columns(record))
        meta.save_episode(ep_index, T, [task], ep_stats, ep_metadata)
        self.records.append(record)

    def finalize(self) -> None:
        """Stop the encoder threads and let LeRobot write what it buffers (episodes, info)."""
        self.close()
        self.ds.finalize()

    def discard(self) -> None:
        """After a failure: stop the encoders and drop what LeRobot still buffers, since it
        flushes buffered episode metadata when the dataset is garbage-collected, which would
        re-create the removed temporary directory (meta/episodes/...)."""
        self.close()
        self.ds.meta._metadata_buffer.clear()
