"""Pose streams of a capture with tracking gaps, and the pairing of pose samples with camera
frames: what every capture reader does to its streams, whatever the file format.

- `checked_stream`: (T, [J,] 4, 4) poses whose non-finite frames (tracking lost) are filled when
  the gap is short (positions linear, rotations SLERP), refused naming the frame when not;
- `pair_frames`: the camera frame of each pose sample, by index when the counts match, else the
  frame captured nearest in time (a few failed grabs).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters.reader import EpisodeReadError


def invalid_runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (first, last) frame ranges where `valid` is False."""
    v = np.concatenate([[True], np.asarray(valid, bool), [True]])
    d = np.diff(v.astype(np.int8))
    starts, stops = np.flatnonzero(d == -1), np.flatnonzero(d == 1)
    return [(int(a), int(b) - 1) for a, b in zip(starts, stops)]


def fill_gaps(poses: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill invalid frames of (T, [J,] 4, 4) poses: positions linear, rotations SLERP between the
    neighbouring valid frames, the nearest valid frame held before the first/after the last."""
    poses = np.array(poses, dtype=np.float64, copy=True)
    valid = np.asarray(valid, bool)
    if valid.all():
        return poses
    good = np.flatnonzero(valid)
    bad = np.flatnonzero(~valid)
    pos = np.searchsorted(good, bad)
    a = good[np.clip(pos - 1, 0, len(good) - 1)]
    b = good[np.clip(pos, 0, len(good) - 1)]
    w = np.where(b > a, (bad - a) / np.maximum(b - a, 1), 0.0)
    Pa, Pb = poses[a], poses[b]
    wj = w.reshape((-1,) + (1,) * (poses.ndim - 3))
    out = np.zeros_like(Pa)
    out[..., 3, 3] = 1.0
    out[..., :3, 3] = (1.0 - wj[..., None]) * Pa[..., :3, 3] + wj[..., None] * Pb[..., :3, 3]
    out[..., :3, :3] = geo.slerp_between(
        Pa[..., :3, :3], Pb[..., :3, :3], np.broadcast_to(wj, Pa.shape[:-2])
    )
    poses[bad] = out
    return poses


def checked_stream(
    poses: np.ndarray, file: str, key: str, what: str, max_gap: int
) -> tuple[np.ndarray, list[list[int]]]:
    """(T, [J,] 4, 4) poses with non-finite frames filled when the gap is at most `max_gap`
    frames, and the gaps filled; a longer gap (or no finite frame at all) raises naming the
    dataset and frame."""
    m = np.asarray(poses, dtype=np.float64)
    valid = np.isfinite(m.reshape(len(m), -1)).all(axis=1)
    runs = invalid_runs(valid)
    for a, b in runs:
        if b - a + 1 > max_gap:
            raise EpisodeReadError(
                file,
                f"{what}: non-finite matrices for {b - a + 1} frames "
                f"({a}-{b}), more than max_gap_frames={max_gap}",
                key,
                a,
            )
    if not valid.any():
        raise EpisodeReadError(file, f"{what}: no finite matrix", key, 0)
    return (fill_gaps(m, valid) if runs else m), [[a, b] for a, b in runs]


def pair_frames(
    file: str,
    key: str,
    time_ns: np.ndarray,
    frame_count: int,
    max_missing: int,
    frame_times_ns: Callable[[], np.ndarray],
) -> np.ndarray:
    """Index of the camera frame of each pose sample. A recorder grabbing one frame per pose
    sample has equal counts unless grabs failed; up to `max_missing` missing frames are
    tolerated, each sample then taking the frame captured nearest in time
    (`frame_times_ns()`, read only then). Errors name `key` of `file`."""
    T = len(time_ns)
    if frame_count == T:
        return np.arange(T)
    if frame_count > T or T - frame_count > max_missing:
        raise EpisodeReadError(
            file,
            f"{T} pose samples but {frame_count} stereo frames; at most "
            f"max_missing_frames={max_missing} missing frames are paired by "
            "capture time",
            key,
            min(T, frame_count),
        )
    t_frames = np.asarray(frame_times_ns(), dtype=np.int64)
    if len(t_frames) == 0:
        raise EpisodeReadError(file, "no stereo frame", key, 0)
    return nearest_in_time(t_frames, time_ns)


def nearest_in_time(t_frames: np.ndarray, time_ns: np.ndarray) -> np.ndarray:
    """(T,) index of the frame time nearest each sample time (ties: the earlier frame)."""
    if len(t_frames) < 2:
        return np.zeros(len(time_ns), np.int64)
    j = np.clip(np.searchsorted(t_frames, time_ns), 1, len(t_frames) - 1)
    j = np.where(np.abs(t_frames[j - 1] - time_ns) <= np.abs(t_frames[j] - time_ns), j - 1, j)
    return j.astype(np.int64)
