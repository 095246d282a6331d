"""The DexRoam recorder's HDF5 capture format (docs/human_capture_format.md): schema names, the
dataset keys, which files are not captures to convert, and parsing of `/meta`, checked datasets
and the stereo frames (JPEG or raw).

One file per episode (`episodeNNNN.h5`, schema `wholebody-async-jpeg-v1` or `-raw-v1`): Quest 3
body/hand/head poses (already z-up, row-major float32 4x4) and the ZED Mini side-by-side stereo.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dexroam_train.data_adapters.frames import decode_jpeg, jpeg_size
from dexroam_train.data_adapters.reader import EpisodeReadError

SCHEMAS = {"wholebody-async-jpeg-v1": "jpeg", "wholebody-async-raw-v1": "raw"}
"""meta/schema -> image mode."""
SUFFIXES = (".h5", ".hdf5")
SKIPPED_NAMES = {
    ".pending.h5": "still being recorded (.pending.h5)",
    ".error.h5": "aborted recording (.error.h5: backlog overflow or writer error)",
    "_astribot_retargeted.hdf5": "a public alignment output, not a recorder capture "
    "(convert it with source=dexroam_hdf5)",
}
ABORTED_STATUS = ("overflow_error", "writer_error", "discarded")
HEAD_KEY = "head/matrix_f32"
BODY_KEY = "body/matrices_f32"
NAMES_KEY = "body/joint_names"
TIME_KEY = "body/sample_wall_ns"
HAND_KEYS = {"left": "body/left_hand_matrices_f32", "right": "body/right_hand_matrices_f32"}
HAND_JOINTS = 25  # WebXR hand joints per hand
JPEG_KEY = "zed/frame_jpeg_bytes"
RAW_KEY = "zed/frame_rgb_u8"
ZED_TIME_KEY = "zed/capture_wall_ns"


def skip_reason(path: Path) -> str | None:
    """Why a file found in a folder is not converted (None: it is a capture to convert)."""
    name = path.name.lower()
    for suffix, reason in SKIPPED_NAMES.items():
        if name.endswith(suffix):
            return reason
    return None


def frames_key(mode: str) -> str:
    """The dataset holding the stereo frames in image mode `mode`."""
    return JPEG_KEY if mode == "jpeg" else RAW_KEY


# --------------------------------------------------------------------------- datasets
def text(value: Any) -> Any:
    """An attribute or scalar as Python text/number (bytes decoded, numpy scalars unwrapped)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.generic):
        return value.item()
    return value


def dataset(f: h5py.File, file: str, key: str) -> h5py.Dataset:
    """The dataset `key`, refused naming it when missing or a group."""
    obj = f.get(key)
    if obj is None:
        raise EpisodeReadError(file, "missing dataset", key)
    if not isinstance(obj, h5py.Dataset):
        raise EpisodeReadError(file, "is a group, expected a dataset", key)
    return obj


def array(f: h5py.File, file: str, key: str, shape: tuple) -> np.ndarray:
    """Read a dataset whose shape must match `shape` (None = any size)."""
    ds = dataset(f, file, key)
    ok = len(ds.shape) == len(shape) and all(s is None or s == d for s, d in zip(shape, ds.shape))
    if not ok:
        want = "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"
        frame = None
        if ds.shape and shape[0] is not None and ds.shape[0] != shape[0]:
            # a stream shorter or longer than the pose samples: the first unpaired frame
            frame = int(min(ds.shape[0], shape[0]))
        raise EpisodeReadError(file, f"shape {tuple(ds.shape)}, expected {want}", key, frame)
    try:
        return ds[()]
    except Exception as exc:  # corrupt chunks: h5py raises OSError and others
        raise EpisodeReadError(file, f"cannot read ({type(exc).__name__}: {exc})", key) from exc


# --------------------------------------------------------------------------- /meta
def read_meta(f: h5py.File, file: str) -> tuple[dict[str, Any], str]:
    """`/meta` attributes and the image mode; refuses unknown schemas and aborted captures."""
    g = f.get("meta")
    if g is None:
        raise EpisodeReadError(file, "missing group (not a DexRoam recorder file)", "meta")
    meta = {k: text(v) for k, v in g.attrs.items()}
    schema = meta.get("schema")
    if schema not in SCHEMAS:
        raise EpisodeReadError(
            file,
            f"schema {schema!r} is not a recorder schema ({', '.join(SCHEMAS)})",
            "meta/schema",
        )
    _check_status(f, file, meta.get("capture_status"))
    return meta, SCHEMAS[schema]


def _check_status(f: h5py.File, file: str, status: Any) -> None:
    """Refuse aborted recordings and files still being recorded (by status or file name)."""
    name = Path(file).name.lower()
    if status in ABORTED_STATUS or name.endswith(".error.h5"):
        reason = text(f["stats/overflow_reason"][()]) if "stats/overflow_reason" in f else ""
        # the frame where the recording stopped: the number of samples it holds
        written = f[TIME_KEY].shape[0] if TIME_KEY in f else None
        raise EpisodeReadError(
            file,
            f"aborted recording (capture_status {status!r}"
            f"{f', {reason}' if reason else ''}"
            f"{f', stopped after {written} samples' if written is not None else ''}); "
            "not converted",
            "meta/capture_status",
            written,
        )
    if status == "recording" or name.endswith(".pending.h5"):
        raise EpisodeReadError(
            file,
            "still being recorded (capture_status 'recording'); not converted",
            "meta/capture_status",
        )


def read_stats(f: h5py.File) -> dict[str, Any]:
    """The recorder's `/stats` counters (empty when absent)."""
    return {k: text(f["stats"][k][()]) for k in f["stats"]} if "stats" in f else {}


# --------------------------------------------------------------------------- stereo frames
def frame_size(f: h5py.File, file: str, meta: dict[str, Any], mode: str) -> tuple[int, int]:
    """(H, W) of the side-by-side frames: meta's frame size, checked against the first JPEG
    (or taken from it, or from the raw dataset, when meta does not say)."""
    H, W = int(meta.get("frame_height") or 0), int(meta.get("frame_width") or 0)
    zed = dataset(f, file, frames_key(mode))
    if mode == "jpeg" and len(zed):
        try:
            size = jpeg_size(bytes(zed[0]))
        except ValueError as exc:
            raise EpisodeReadError(file, f"not a JPEG ({exc})", JPEG_KEY, 0) from exc
        if not (H and W):  # meta without the frame size: the first frame's
            W, H = size
        if size != (W, H):
            raise EpisodeReadError(
                file, f"frame is {size[0]}x{size[1]}, meta says {W}x{H}", JPEG_KEY, 0
            )
    elif mode == "raw" and not (H and W) and len(zed.shape) == 4:
        H, W = int(zed.shape[1]), int(zed.shape[2])
    return H, W


def frame_decoder(
    f: h5py.File, file: str, mode: str, frame_hw: tuple[int, int]
) -> tuple[Callable[[int], np.ndarray], int]:
    """(decode(index) -> (H, W, 3) RGB side-by-side frame, number of frames)."""
    if mode == "jpeg":
        return _jpeg_decoder(dataset(f, file, JPEG_KEY), file, frame_hw)
    return _raw_reader(dataset(f, file, RAW_KEY), file, frame_hw)


def _jpeg_decoder(ds: h5py.Dataset, file: str, frame_hw: tuple[int, int]):
    H, W = frame_hw

    def decode(index: int) -> np.ndarray:
        try:
            data = ds[index]
        except Exception as exc:
            raise EpisodeReadError(
                file, f"cannot read frame bytes ({exc})", JPEG_KEY, index
            ) from exc
        # the recorder's JPEGs hold RGB in the BGR slots: OpenCV decodes them to true RGB
        img = decode_jpeg(data, swapped_channels=True, where=(file, JPEG_KEY, index))
        if img.shape[:2] != (H, W):
            raise EpisodeReadError(
                file,
                f"frame is {img.shape[1]}x{img.shape[0]}, meta says {W}x{H}",
                JPEG_KEY,
                index,
            )
        return img

    return decode, len(ds)


def _raw_reader(ds: h5py.Dataset, file: str, frame_hw: tuple[int, int]):
    H, W = frame_hw
    if len(ds.shape) != 4 or tuple(ds.shape[1:]) != (H, W, 3) or ds.dtype != np.uint8:
        raise EpisodeReadError(
            file, f"shape {tuple(ds.shape)} {ds.dtype}, expected (Z, {H}, {W}, 3) uint8", RAW_KEY
        )

    def read(index: int) -> np.ndarray:
        try:
            return ds[index]  # raw mode stores true RGB
        except Exception as exc:
            raise EpisodeReadError(file, f"cannot read frame ({exc})", RAW_KEY, index) from exc

    return read, len(ds)
