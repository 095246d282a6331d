"""Stereo frames and video I/O: the one owner of side-by-side split, crop, resize, JPEG decoding,
per-frame colour order and video encoding/decoding.

Every reader hands the writer lazy `FrameSource`s built from the pieces here:
- `SideBySideSource` + `StereoView`: one side-by-side frame decoded once for both views (small
  thread-safe cache, the writer encodes the two views in parallel threads), split at the
  horizontal midpoint, each view center-cropped and resized (`ViewGeometry`).
- `decode_jpeg`: standard JPEGs (BGR after OpenCV's decoder) or the DexRoam recorder's JPEGs,
  whose encoder was handed RGB data as if it were BGR (red and blue swapped in the file), so
  OpenCV's decoder returns them in true RGB order.
- `StoredFrames`: frames stored in an HDF5 dataset (BGR or RGB), read one per `__getitem__`.
- `encode_view`: stream one view into an mp4 (PyAV) with LeRobot-style image statistics;
  `read_video`: decode an mp4 back to RGB frames.
"""

from __future__ import annotations

import contextlib
import threading
from collections import OrderedDict
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

from dexroam_train.data_adapters.episode import LEFT_VIEW, RIGHT_VIEW, FrameSource
from dexroam_train.data_adapters.reader import EpisodeReadError

REFERENCE_VIEW = (1920, 1080)
"""(W, H) of one ZED Mini HD1080 view: crop sizes are given at this size and scaled otherwise."""
DEFAULT_CROP = (1280, 720)
"""Per-view center crop (W, H) at `REFERENCE_VIEW` (the paper's 1280x720 of the 1920x1080 view)."""


# --------------------------------------------------------------------------- JPEG
def decode_jpeg(
    data: bytes | np.ndarray,
    swapped_channels: bool = False,
    where: tuple[str, str, int] = ("<jpeg>", "jpeg", 0),
) -> np.ndarray:
    """Decode one JPEG to (H, W, 3) uint8 RGB.

    swapped_channels: the file holds RGB data in the slots a JPEG encoder reserves for BGR (the
        DexRoam recorder hands its RGB frame to OpenCV's BGR encoder), so OpenCV's decoder output
        is already RGB. False for standard JPEGs (converted BGR -> RGB).
    A truncated file (no end-of-image marker) or undecodable data raises `EpisodeReadError`
    naming `where` = (file, key, frame): libjpeg fills a truncated image with grey instead of
    failing, so the marker is checked first."""
    buf = (
        np.frombuffer(data, dtype=np.uint8)
        if isinstance(data, (bytes, bytearray))
        else np.asarray(data, dtype=np.uint8).reshape(-1)
    )
    file, key, frame = where
    if len(buf) < 4 or buf[0] != 0xFF or buf[1] != 0xD8:
        raise EpisodeReadError(
            file, f"not a JPEG ({len(buf)} bytes, no start-of-image marker)", key, frame
        )
    if buf[-2] != 0xFF or buf[-1] != 0xD9:
        raise EpisodeReadError(
            file, f"truncated JPEG ({len(buf)} bytes, no end-of-image marker)", key, frame
        )
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if img is None:
        raise EpisodeReadError(file, f"cannot decode JPEG ({len(buf)} bytes)", key, frame)
    return img if swapped_channels else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def encode_jpeg(rgb: np.ndarray, quality: int = 85, swapped_channels: bool = False) -> bytes:
    """(H, W, 3) RGB -> JPEG bytes; `swapped_channels` reproduces the DexRoam recorder's files."""
    img = rgb if swapped_channels else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", img, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def jpeg_size(path_or_bytes: str | Path | bytes) -> tuple[int, int]:
    """(width, height) from a JPEG's SOF header without decoding; ValueError if not a JPEG."""
    if isinstance(path_or_bytes, (bytes, bytearray)):
        data = bytes(path_or_bytes)
    else:
        with open(path_or_bytes, "rb") as f:
            data = f.read(1 << 20)
    if data[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG (no SOI marker)")
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise ValueError(f"corrupt marker at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:
            i += 1
            continue
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 9 > len(data):
                raise ValueError("truncated SOF segment")
            return int.from_bytes(data[i + 7 : i + 9], "big"), int.from_bytes(
                data[i + 5 : i + 7], "big"
            )
        i += 2 + length
    raise ValueError("no SOF marker found")


# --------------------------------------------------------------------------- geometry
def split_sbs(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Side-by-side (H, 2W, 3) -> left view [0, W), right view [W, 2W)."""
    half = frame.shape[1] // 2
    return frame[:, :half], frame[:, half : 2 * half]


def crop_size(
    view_wh: tuple[int, int],
    crop: tuple[int, int] = DEFAULT_CROP,
    reference: tuple[int, int] = REFERENCE_VIEW,
) -> tuple[int, int]:
    """The center crop (W, H) for a view of `view_wh`: `crop` at `reference`, scaled by the view's
    size for other resolutions (ZED VGA/HD720/HD2K, or small test frames)."""
    w, h = view_wh
    return (
        min(w, max(1, round(crop[0] * w / reference[0]))),
        min(h, max(1, round(crop[1] * h / reference[1]))),
    )


def resize(img: np.ndarray, size_wh: tuple[int, int], shrink: str = "area") -> np.ndarray:
    """Resize to (W, H): when shrinking, area averaging (`shrink="area"`) or bilinear
    (`"linear"`: about twice as fast; for the 2x / 1.5x of a 1280x720 crop to 640x480 it
    averages pixel pairs across, so little is lost); bilinear when enlarging."""
    if (img.shape[1], img.shape[0]) == tuple(size_wh):
        return img
    if shrink not in ("area", "linear"):
        raise ValueError(f"shrink interpolation must be 'area' or 'linear', got {shrink!r}")
    area = img.shape[1] > size_wh[0] and shrink == "area"
    interp = cv2.INTER_AREA if area else cv2.INTER_LINEAR
    return cv2.resize(img, tuple(int(v) for v in size_wh), interpolation=interp)


class ViewGeometry:
    """What happens to each view after the split: optional center crop (given at `reference`,
    scaled to the view's size), then optional resize to `size` (W, H) (`shrink`: see `resize`)."""

    def __init__(
        self,
        crop: tuple[int, int] | None = None,
        size: tuple[int, int] | None = None,
        reference: tuple[int, int] = REFERENCE_VIEW,
        shrink: str = "area",
    ):
        self.crop = None if crop is None else (int(crop[0]), int(crop[1]))
        self.size = None if size is None else (int(size[0]), int(size[1]))
        self.reference = (int(reference[0]), int(reference[1]))
        self.shrink = shrink

    def apply(self, view: np.ndarray) -> np.ndarray:
        if self.crop is not None:
            h, w = view.shape[:2]
            cw, ch = crop_size((w, h), self.crop, self.reference)
            x0, y0 = (w - cw) // 2, (h - ch) // 2
            view = view[y0 : y0 + ch, x0 : x0 + cw]
        if self.size is not None:
            view = resize(view, self.size, self.shrink)
        return np.ascontiguousarray(view)

    def output_size(self, view_wh: tuple[int, int]) -> tuple[int, int]:
        """(W, H) of a processed view of `view_wh`."""
        if self.size is not None:
            return self.size
        return crop_size(view_wh, self.crop, self.reference) if self.crop else tuple(view_wh)


# --------------------------------------------------------------------------- frame sources
class SideBySideSource:
    """Side-by-side frames decoded once for both views: `decode(index)` gives the (H, 2W, 3) RGB
    frame; `view(index, 0|1)` the processed left/right view. A small LRU cache (thread-safe) keeps
    the pair so that the two writer threads do not decode the same frame twice."""

    def __init__(
        self,
        decode: Callable[[int], np.ndarray],
        count: int,
        geometry: ViewGeometry | None = None,
        cache: int = 8,
        on_close: Callable[[], None] | None = None,
    ):
        self.decode, self.count = decode, int(count)
        self.geometry = geometry or ViewGeometry()
        self._cache: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._capacity = max(1, int(cache))
        self._lock = threading.Lock()
        self._decode_lock = threading.Lock()
        self._on_close = on_close

    def __len__(self) -> int:
        return self.count

    def view(self, index: int, which: int) -> np.ndarray:
        index = int(index)
        if not 0 <= index < self.count:
            raise IndexError(f"frame {index} out of range for {self.count} frames")
        with self._lock:
            hit = self._cache.get(index)
            if hit is not None:
                self._cache.move_to_end(index)
                return hit[which]
        with self._decode_lock:  # the other view's thread may be decoding this very frame
            with self._lock:
                hit = self._cache.get(index)
            if hit is None:
                left, right = split_sbs(self.decode(index))
                hit = (self.geometry.apply(left), self.geometry.apply(right))
                with self._lock:
                    self._cache[index] = hit
                    while len(self._cache) > self._capacity:
                        self._cache.popitem(last=False)
        return hit[which]

    def close(self) -> None:
        with self._lock:
            self._cache.clear()
        if self._on_close is not None:
            self._on_close()


class StereoView:
    """One view (0 = left half, 1 = right half) of a `SideBySideSource` as a FrameSource."""

    def __init__(self, source: SideBySideSource, which: int):
        self.source, self.which = source, int(which)

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, index: int) -> np.ndarray:
        return self.source.view(index, self.which)

    def close(self) -> None:
        self.source.close()


def stereo_views(source: SideBySideSource) -> dict[str, StereoView]:
    """{left image key: left view, right image key: right view}."""
    return {LEFT_VIEW: StereoView(source, 0), RIGHT_VIEW: StereoView(source, 1)}


class IndexedFrames:
    """Frames of `source` at `indices` (frame pairing, nearest-neighbour resampling)."""

    def __init__(self, source: FrameSource, indices: np.ndarray):
        self.source, self.indices = source, np.asarray(indices, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> np.ndarray:
        return self.source[int(self.indices[int(index)])]

    def close(self) -> None:
        close = getattr(self.source, "close", None)
        if callable(close):
            close()


class StoredFrames:
    """Lazy (H, W, 3) RGB frames from an HDF5 image dataset (stored BGR or RGB): one frame read
    and converted per `__getitem__`, so converting an episode never holds the whole video.

    `read_raw` gives the frame as stored (`raw_format`: "bgr24" or "rgb24"): the encoder takes it
    as is, so the channel swap happens inside the encoder's colour conversion instead of as an
    extra pass over every pixel."""

    def __init__(self, dataset: Any, file: str, key: str, bgr: bool = True):
        self.dataset, self.file, self.key, self.bgr = dataset, file, key, bgr
        self.raw_format = "bgr24" if bgr else "rgb24"

    def __len__(self) -> int:
        return int(self.dataset.shape[0])

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.dataset.shape)

    def read_raw(self, index: int, out: np.ndarray | None = None) -> np.ndarray:
        """Frame `index` as stored (channel order `raw_format`), optionally into `out`."""
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"{self.file}: {self.key}: frame {index} out of range ({len(self)})")
        try:
            if out is not None and out.shape == self.dataset.shape[1:] and out.dtype == np.uint8:
                self.dataset.read_direct(out, np.s_[index])
                return out
            return self.dataset[index]
        except Exception as exc:  # h5py raises OSError/KeyError/... for corrupt chunks
            raise EpisodeReadError(self.file, f"cannot read image: {exc}", self.key, index) from exc

    def __getitem__(self, index: int) -> np.ndarray:
        frame = self.read_raw(index)
        if self.bgr:
            return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)  # ~5x faster than frame[..., ::-1]
        return np.ascontiguousarray(frame)

    def close(self) -> None:
        with contextlib.suppress(Exception):  # already closed
            self.dataset.file.close()


class EncodedView:
    """A view already encoded into an mp4 (e.g. in a worker process): the writer commits the file
    instead of encoding frames. `stats` are the LeRobot-style image statistics of the view."""

    def __init__(self, path: str | Path, count: int, hw: tuple[int, int], stats: dict):
        self.path, self.count, self.hw, self.stats = Path(path), int(count), tuple(hw), stats

    def __len__(self) -> int:
        return self.count

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return (self.count, int(self.hw[0]), int(self.hw[1]), 3)

    def __getitem__(self, index: int) -> np.ndarray:
        raise TypeError(f"{self.path}: an encoded view is committed as a file, not read per frame")

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- video
def check_frame(frame: np.ndarray, where: tuple[str, str, int]) -> None:
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise EpisodeReadError(
            where[0],
            f"frame {tuple(frame.shape)} {frame.dtype} is not (H, W, 3) uint8",
            where[1],
            where[2],
        )


def fit_frame(
    frame: np.ndarray, hw: tuple[int, int], resize_allowed: bool, where: tuple[str, str, int]
) -> np.ndarray:
    """The frame at the dataset size (H, W) (resized if allowed), contiguous."""
    check_frame(frame, where)
    if frame.shape[:2] != tuple(hw):
        if not resize_allowed:
            raise EpisodeReadError(
                where[0],
                f"frame size {frame.shape[:2]} differs from the dataset's {tuple(hw)} "
                "(set resize=[H,W] to convert mixed sizes)",
                where[1],
                where[2],
            )
        frame = resize(frame, (hw[1], hw[0]))
    return np.ascontiguousarray(frame)


def quiet_ffmpeg() -> None:
    # x264 and the mp4 muxer log every file at INFO; LeRobot's helpers restore FFmpeg's default
    # callback, so set the level again before each encode/concatenation.
    av.logging.set_level(av.logging.ERROR)


def encode_view(
    frames: FrameSource,
    path: Path,
    fps: int,
    hw: tuple[int, int],
    settings: Any,
    resize: bool = False,
    episode_name: str = "",
    view: str = "",
    progress: Any = None,
) -> dict[str, np.ndarray]:
    """Stream all frames of one view into an mp4 at `path` (pts = k, time base 1/fps) and return
    LeRobot-style image stats (per channel in [0, 1], shape (3, 1, 1), quantiles included) over
    the frames LeRobot would sample. `settings`: vcodec, pix_fmt and codec_options()."""
    from lerobot.datasets.compute_stats import (
        auto_downsample_height_width,
        get_feature_stats,
        sample_indices,
    )

    n = len(frames)
    sampled = set(sample_indices(n))
    samples: list[np.ndarray] = []
    quiet_ffmpeg()
    with av.open(str(path), "w") as container:
        stream = container.add_stream(settings.vcodec, rate=fps, options=settings.codec_options())
        stream.pix_fmt = settings.pix_fmt
        stream.width, stream.height = int(hw[1]), int(hw[0])
        stream.time_base = Fraction(1, fps)
        # Frame sources that can hand over frames as stored (BGR for DexRoam HDF5) skip the
        # RGB conversion: the encoder's own rgb/bgr -> yuv420p conversion swaps the channels.
        read_raw = getattr(frames, "read_raw", None)
        raw_format = getattr(frames, "raw_format", "rgb24")
        native_hw = tuple(getattr(frames, "shape", (0, 0, 0))[1:3])
        # Same size as stored: read each frame straight into the encoder frame's buffer (saves
        # an allocation and a copy per frame); otherwise read, fit/resize, then copy in.
        direct = read_raw is not None and native_hw == tuple(hw)
        buf = np.empty((hw[0], hw[1], 3), np.uint8) if read_raw is not None else None
        yuv_direct = settings.pix_fmt == "yuv420p" and hw[0] % 2 == 0 and hw[1] % 2 == 0
        for i in range(n):
            where = (episode_name, view, i)
            vf = None
            if direct:
                vf = av.VideoFrame(int(hw[1]), int(hw[0]), raw_format)
                plane = vf.planes[0]
                if plane.line_size == hw[1] * 3:
                    img = np.frombuffer(plane, np.uint8).reshape(hw[0], hw[1], 3)
                    if read_raw(i, out=img) is not img:
                        vf = None  # the source could not fill the buffer: take the slow path
                else:
                    vf = None  # padded rows: take the slow path
            if vf is not None:
                fmt = raw_format
            elif read_raw is not None:
                img, fmt = fit_frame(read_raw(i, out=buf), hw, resize, where), raw_format
            else:
                img, fmt = fit_frame(np.asarray(frames[i]), hw, resize, where), "rgb24"
            if i in sampled:  # stats over RGB, as LeRobot computes them from its RGB PNGs
                chw = auto_downsample_height_width(img.transpose(2, 0, 1))
                samples.append((chw[::-1] if fmt == "bgr24" else chw).copy())
            if vf is None and yuv_direct:
                # OpenCV's SIMD RGB -> I420 (BT.601, as the encoder's own conversion) is ~2x
                # faster than handing RGB frames to the encoder's converter
                code = cv2.COLOR_BGR2YUV_I420 if fmt == "bgr24" else cv2.COLOR_RGB2YUV_I420
                vf = av.VideoFrame.from_ndarray(cv2.cvtColor(img, code), format="yuv420p")
            if vf is None:
                vf = av.VideoFrame.from_ndarray(img, format=fmt)
            vf.pts = i
            vf.time_base = Fraction(1, fps)
            for packet in stream.encode(vf):
                container.mux(packet)
            if progress is not None:
                progress.update(1)
        for packet in stream.encode():
            container.mux(packet)
    stats = get_feature_stats(np.stack(samples), axis=(0, 2, 3), keepdims=True)
    # exactly what compute_episode_stats does for image/video features
    return {k: v if k == "count" else np.squeeze(v / 255.0, axis=0) for k, v in stats.items()}


def read_video(path: str | Path) -> np.ndarray:
    """All frames of a video file as (T, H, W, 3) uint8 RGB."""
    with av.open(str(path)) as container:
        return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])
