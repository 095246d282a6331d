"""Temporal alignment (paper section 3.2, "Temporal Alignment").

Humans finish a task in fewer steps than the robot. Each retargeted human trajectory is resampled
to N_r = mean robot episode length of the same task, evenly spaced in normalized task progress:

    T~_k = Interp(T_{1:N_h}, s_k),   s_k = (k-1)/(N_r-1),   1 <= k <= N_r

Positions linear, rotations SLERP, base yaw unwrapped before interpolation, hand and head joints
linear, images and discrete signals nearest. The absolute trajectories are resampled; relative
actions are built afterwards on the resampled sequence (action_semantic), so one action spans one
policy step. The new timestamps are spaced at the robot fps.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters.episode import Episode, ResampledFrames


@dataclass
class TemporalConfig:
    """`temporal:` block of the human_capture source config."""

    enabled: bool = True
    target_length: int | None = None  # N_r given directly...
    robot_dataset: str | None = None  # ...or the mean length of a robot LeRobot dataset's task
    robot_task: str | None = None  # task text to look up there (default: the episode's task)
    robot_dir: str | None = None  # ...or the mean length of the robot DexRoam HDF5 files there
    speed_factor: float | None = None  # ...or N_r = round(N_h / speed_factor)
    length_ratio: float | None = None  # ...or N_r = round(ratio * N_h) when no robot data exist
    fps: float | None = None  # timestamps of the result (default: robot dataset fps, else 30)

    MODES = ("target_length", "robot_dataset", "robot_dir", "speed_factor", "length_ratio")

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> TemporalConfig:
        d = dict(d or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"temporal: unknown keys {sorted(unknown)}; expected {sorted(names)}")
        return cls(**d)

    @property
    def mode(self) -> str | None:
        """The one N_r option that is set (None when none is)."""
        given = [m for m in self.MODES if getattr(self, m) is not None]
        return given[0] if given else None

    def check(self) -> None:
        given = [m for m in self.MODES if getattr(self, m) is not None]
        if self.enabled and not given:
            key = "source.reader.temporal."  # as the converter's command line names them
            raise ValueError(
                f"{key}enabled=true needs one of {key}target_length=<int>, "
                f"{key}robot_dataset=<LeRobot root>, {key}robot_dir=<robot HDF5 folder>, "
                f"{key}speed_factor=<float> or {key}length_ratio=<float> "
                f"(or {key}enabled=false for the no-resampling ablation)"
            )
        if len(given) > 1:
            raise ValueError(
                f"source.reader.temporal: set only one of {given} (they choose N_r differently)"
            )
        if self.target_length is not None and int(self.target_length) < 2:
            raise ValueError(
                f"source.reader.temporal.target_length must be >= 2, got {self.target_length}"
            )
        for key in ("speed_factor", "length_ratio"):
            value = getattr(self, key)
            if value is not None and not float(value) > 0:
                raise ValueError(f"source.reader.temporal.{key} must be > 0, got {value}")


def progress_query(original_length: int, target_length: int) -> np.ndarray:
    """Fractional source indices s_k * (N_h - 1) of the N_r resampled waypoints."""
    if original_length < 1 or target_length < 1:
        raise ValueError(f"lengths must be >= 1, got N_h={original_length}, N_r={target_length}")
    if target_length == 1:
        return np.zeros(1)
    s = np.arange(target_length, dtype=np.float64) / (target_length - 1)
    return s * (original_length - 1)


def nearest_indices(query: np.ndarray, length: int) -> np.ndarray:
    """Nearest source frame of each fractional index (images and discrete signals)."""
    return np.clip(np.rint(query).astype(np.int64), 0, length - 1)


def _linear(values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Linear interpolation of (N, ...) along axis 0 at fractional indices (vectorized)."""
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    lo = np.clip(np.floor(query).astype(np.int64), 0, max(n - 2, 0))
    hi = np.minimum(lo + 1, n - 1)
    w = (query - lo).reshape((-1,) + (1,) * (values.ndim - 1))
    return values[lo] * (1.0 - w) + values[hi] * w


def _poses(poses: np.ndarray, query: np.ndarray) -> np.ndarray:
    src = np.arange(len(poses), dtype=np.float64)
    return geo.interpolate_poses(src, poses, query)


def resample_by_progress(episode: Episode, target_length: int, fps: float | None = None) -> Episode:
    """Resample an episode's absolute trajectories to `target_length` frames evenly in progress.

    Records `original_length` and `resample_factor` (N_r / N_h) in the metadata and under
    metadata["alignment"]["temporal"]. fps: spacing of the new timestamps (default: the
    episode's own fps).
    """
    n_h = len(episode)
    n_r = int(target_length)
    if n_r < 2:
        raise ValueError(f"{episode.name or '<episode>'}: target_length must be >= 2, got {n_r}")
    if n_h < 2:
        raise ValueError(f"{episode.name or '<episode>'}: cannot resample a {n_h}-frame episode")
    q = progress_query(n_h, n_r)
    near = nearest_indices(q, n_h)
    fps = float(fps) if fps else episode.fps

    base_pose = episode.base_pose
    if base_pose is None and episode.base_delta is not None:
        # Recorded per-step motion (t -> t+1): integrate to poses so that resampling keeps the path.
        base_pose = geo.integrate_planar(np.asarray(episode.base_delta)[:-1])
    if base_pose is not None:
        bp = np.array(base_pose, dtype=np.float64, copy=True)
        bp[:, 2] = geo.unwrap_yaw(bp[:, 2])  # unwrap before interpolation (+-pi)
        base_pose = _linear(bp, q)

    metadata = dict(episode.metadata)
    alignment = dict(metadata.get("alignment") or {})
    factor = n_r / n_h
    alignment["temporal"] = {
        "enabled": True,
        "method": "progress",
        "original_length": n_h,
        "target_length": n_r,
        "resample_factor": factor,
        "fps": fps,
    }
    metadata.update(alignment=alignment, original_length=n_h, resample_factor=factor)
    return Episode(
        timestamps=float(episode.timestamps[0]) + np.arange(n_r) / fps,
        arm_left=_poses(episode.arm_left, q),
        arm_right=_poses(episode.arm_right, q),
        torso=_poses(episode.torso, q),
        hand_left=_linear(episode.hand_left, q),
        hand_right=_linear(episode.hand_right, q),
        head=_linear(episode.head, q),
        images={k: ResampledFrames(v, near) for k, v in episode.images.items()},
        task=episode.task,
        source=episode.source,
        base_pose=base_pose,
        base_delta=None,
        # recorded relative poses describe the original step size: rebuilt after resampling
        recorded_relative=None,
        metadata=metadata,
        name=episode.name,
    )


# --------------------------------------------------------------------------- robot lengths
def round_half_up(x: float) -> int:
    """floor(x + 0.5): the public alignment's rounding of lengths (Python's round() would round
    59.5 to 60 but 58.5 to 58)."""
    return int(np.floor(float(x) + 0.5))


# Where the public alignment looks for a robot episode's length, in order (first non-empty).
ROBOT_LENGTH_DATASETS = (
    "time",
    "joints_dict/joints_position_state",
    "joints_dict/joints_position_command",
    "mobile_dict/relative_position",
    "mobile_dict/absolute_position",
    "dex_hand_dict/left/state",
    "dex_hand_dict/right/state",
    "fk_poses_dict_from_state/astribot_torso",
)
ROBOT_IMAGE_GROUPS = (
    "images_dict/head_rgbd/color",
    "images_dict/head_stereo/color",
    "images_dict/head/color",
)


def robot_hdf5_length(path: str | Path) -> int:
    """Frames of one robot DexRoam HDF5 episode: the first non-empty of `ROBOT_LENGTH_DATASETS`,
    else the summed lengths of the `timestamp_<n>` datasets of the first head image group."""
    import h5py

    with h5py.File(path, "r") as f:
        for key in ROBOT_LENGTH_DATASETS:
            obj = f.get(key)
            if obj is not None and hasattr(obj, "shape") and obj.shape and obj.shape[0] > 0:
                return int(obj.shape[0])
        for group in ROBOT_IMAGE_GROUPS:
            g = f.get(group)
            if g is None or not hasattr(g, "keys"):
                continue
            total = sum(
                int(g[k].shape[0])
                for k in g
                if k.startswith("timestamp_") and hasattr(g[k], "shape") and g[k].shape
            )
            if total > 0:
                return total
    raise ValueError(
        f"{path}: no robot episode length found (looked for {ROBOT_LENGTH_DATASETS} "
        f"and timestamp_<n> under {ROBOT_IMAGE_GROUPS})"
    )


def robot_dir_length(root: str | Path) -> tuple[int, list[int]]:
    """The public `--robot-dir` rule: N_r = max(2, floor(mean + 0.5)) over every .hdf5/.h5 file
    under `root` (one target for the whole run, tasks not separated). Returns (N_r, lengths)."""
    root = Path(root).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"source.reader.temporal.robot_dir {root}: not a directory")
    files = sorted(
        p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in (".hdf5", ".h5")
    )
    if not files:
        raise FileNotFoundError(
            f"source.reader.temporal.robot_dir {root}: no .hdf5/.h5 robot episodes"
        )
    lengths = [robot_hdf5_length(p) for p in files]
    return max(2, round_half_up(float(np.mean(lengths)))), lengths


def robot_task_lengths(root: str | Path) -> tuple[dict[str, float], float]:
    """{task: mean episode length} and fps of a robot LeRobot v3.0 dataset at `root`."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    root = Path(root).expanduser()
    if not (root / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"{root}: not a LeRobot dataset root (no meta/info.json)")
    meta = LeRobotDatasetMetadata(repo_id=f"local/{root.name}", root=root)
    per_task: dict[str, list[int]] = {}
    episodes = meta.episodes
    for tasks, length in zip(episodes["tasks"], episodes["length"]):
        for task in tasks if isinstance(tasks, (list, tuple)) else [tasks]:
            per_task.setdefault(str(task), []).append(int(length))
    return {t: float(np.mean(v)) for t, v in per_task.items()}, float(meta.fps)


class TargetLength:
    """Resolves N_r for an episode from a TemporalConfig (robot dataset read once, cached)."""

    def __init__(self, config: TemporalConfig):
        config.check()
        self.config = config
        self._lengths: dict[str, float] | None = None
        self._fps: float | None = None

    def _load(self) -> None:
        if self._lengths is None and self.config.robot_dataset is not None:
            self._lengths, self._fps = robot_task_lengths(self.config.robot_dataset)
        if self._lengths is None and self.config.robot_dir is not None:
            n_r, lengths = robot_dir_length(self.config.robot_dir)
            self._lengths = {"*": float(n_r)}
            self.robot_lengths = lengths

    @property
    def fps(self) -> float:
        if self.config.fps:
            return float(self.config.fps)
        self._load()
        return float(self._fps or 30.0)

    def __call__(self, task: str, original_length: int) -> int:
        c = self.config
        if c.target_length is not None:
            return int(c.target_length)
        if c.robot_dataset is not None:
            self._load()
            assert self._lengths is not None
            key = c.robot_task or task
            if key not in self._lengths:
                raise ValueError(
                    f"robot dataset {c.robot_dataset} has no episodes of task {key!r}; its tasks: "
                    f"{sorted(self._lengths)} (set source.reader.temporal.robot_task to pick one)"
                )
            return max(2, round_half_up(self._lengths[key]))
        if c.robot_dir is not None:
            self._load()
            assert self._lengths is not None
            return int(self._lengths["*"])
        if c.speed_factor is not None:
            return max(2, round_half_up(original_length / float(c.speed_factor)))
        return max(2, round_half_up(float(c.length_ratio) * original_length))
