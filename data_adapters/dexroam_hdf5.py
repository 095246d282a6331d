"""Reader for the public DexRoam HDF5 episodes, one episode per file -> `Episode`.

Schema (T frames):
  /time                                              (T,)      seconds, strictly increasing
  /fk_poses_dict_from_state/{astribot_arm_left, astribot_arm_right, astribot_torso}
                                                     (T, 7)    xyz + quaternion xyzw, base frame
  /fk_poses_relative_action/{same three}             (T, 7)    recorded T_t^-1 T_{t+1}, xyz + xyzw
  /dex_hand_dict/{left,right}/state                  (T, 12)   XHand joints, DEGREES
  /joints_dict/joints_position_command               (T, >=2)  last two columns: head yaw, pitch
  /mobile_dict/relative_position                     (T, 3)    base dx, dy, dtheta
  /images_dict/{stereo_left,stereo_right}/rgb        (T, H, W, 3) uint8, stored BGR

The public DexRoam alignment's OUTPUT (`*_astribot_retargeted.hdf5`, "aligned" schema) is read
too: absolute poses only (no /fk_poses_relative_action), /mobile_dict/absolute_position (T, 3)
chassis x, y, accumulated yaw instead of /mobile_dict/relative_position, head (T, 2), hands in
degrees, BGR images. Its relative arm/torso actions and planar base deltas are derived from the
absolute trajectories by the shared action-semantic stage (on the sequence as stored, i.e. after
any resampling), and its episodes are human demonstrations (`source_tag: auto` detects the schema).

Conversions: zero-norm quaternions mean identity (geometry.quat_xyzw_to_matrix), degrees ->
radians, BGR -> RGB (lazily, per frame), head = last two command columns. The recorded relative
poses become `Episode.recorded_relative` and the base motion `Episode.base_delta`, so the
action-semantic stage uses them as the actions instead of recomputing them.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from scipy.spatial.transform import Rotation

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters.episode import (
    JOINT_UNIT_MARGIN,
    LEFT_VIEW,
    RIGHT_VIEW,
    Episode,
    JointUnitError,
)
from dexroam_train.data_adapters.frames import StoredFrames
from dexroam_train.data_adapters.pool import ReadAhead, ReadsAhead
from dexroam_train.data_adapters.reader import EpisodeReadError, discover_files
from dexroam_train.core.layout import ACTION, SOURCES, STATE, XHAND_LIMITS

HAND_DIM = STATE["hand_left"].dim  # 12 XHand joints
HEAD_DIM = STATE["head"].dim  # yaw, pitch: the last HEAD_DIM joint-command columns
BASE_DIM = ACTION["base"].dim  # dx, dy, dtheta

TIME_KEY = "/time"
POSE_GROUP = "/fk_poses_dict_from_state"
RELATIVE_GROUP = "/fk_poses_relative_action"
POSE_NAMES = {  # Episode field -> HDF5 dataset name inside the two pose groups
    "arm_left": "astribot_arm_left",
    "arm_right": "astribot_arm_right",
    "torso": "astribot_torso",
}
HAND_KEYS = {"hand_left": "/dex_hand_dict/left/state", "hand_right": "/dex_hand_dict/right/state"}
JOINT_COMMAND_KEY = "/joints_dict/joints_position_command"
BASE_KEY = "/mobile_dict/relative_position"
ABSOLUTE_BASE_KEY = "/mobile_dict/absolute_position"
ALIGNED_IMAGE_KEY = "/images_dict/head_stereo/rgb"
RESAMPLE_ATTRS = (
    "resample_source_episode_length",
    "resample_target_episode_length",
    "resample_speed_factor",
    "resampled_to_robot_avg_episode_length",
)
IMAGE_KEYS = {
    LEFT_VIEW: "/images_dict/stereo_left/rgb",
    RIGHT_VIEW: "/images_dict/stereo_right/rgb",
}
SUFFIXES = (".hdf5", ".h5")

# Optional file attributes the reader picks up when present (not part of the public schema).
TASK_ATTRS = ("task", "language_instruction", "instruction")
DEMONSTRATOR_ATTRS = ("demonstrator_id", "operator", "demonstrator")


HDF5Frames = StoredFrames  # frames stored in an HDF5 dataset (data_adapters.frames)


def detect_schema(f: h5py.File) -> str:
    """ "release" (robot release: recorded relative poses and base deltas) or "aligned" (the public
    alignment's output: absolute poses and chassis only)."""
    if RELATIVE_GROUP.lstrip("/") in f or BASE_KEY.lstrip("/") in f:
        return "release"
    if ABSOLUTE_BASE_KEY.lstrip("/") in f:
        return "aligned"
    return "release"  # neither: report the release schema's missing keys


def _scalar(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def _attr(f: h5py.File, names: tuple[str, ...]) -> str | None:
    for name in names:
        if name in f.attrs:
            value = f.attrs[name]
            if isinstance(value, bytes):
                value = value.decode()
            return str(value)
    return None


class DexRoamHDF5Reader(ReadsAhead):
    """`EpisodeReader` for DexRoam HDF5 files.

    source_tag: "auto" (default) tags files of the robot release schema `robot` and the public
        alignment's output schema `human`; "robot" or "human" sets it for every file.
    task: task text for these files (else the file attribute `task`, else the converter's task).
    demonstrator_id: recorded in the per-episode metadata (else the file attribute, else "").
    joint_range_check: refuse recorded hand/head values beyond the joint limits by more than
        joint_range_margin (rad).
    workers: > 1 reads and encodes that many episodes in parallel processes, start_method: how
        they start (data_adapters.pool).
    """

    worker_preload = ["dexroam_train.data_adapters.dexroam_hdf5", "lerobot.datasets.compute_stats"]
    """Modules the fork server imports before forking the workers."""

    def __init__(
        self,
        source_tag: str = "auto",
        task: str | None = None,
        demonstrator_id: str | None = None,
        bgr: bool = True,
        joint_range_check: bool = True,
        joint_range_margin: float = JOINT_UNIT_MARGIN,
        workers: int = 1,
        start_method: str = "forkserver",
    ):
        # a worker's copy reads in-process: everything but the worker settings
        settings = {
            k: v for k, v in locals().items() if k not in ("self", "workers", "start_method")
        }
        if source_tag not in (*SOURCES, "auto"):
            raise ValueError(f"source_tag must be one of {(*SOURCES, 'auto')}, got {source_tag!r}")
        self.source_tag = source_tag
        self.joint_range_check = bool(joint_range_check)
        self.joint_range_margin = float(joint_range_margin)
        self.task = task
        self.demonstrator_id = demonstrator_id
        self.bgr = bgr
        # the views are written at their stored size unless the converter resizes
        self.ahead = ReadAhead(
            functools.partial(DexRoamHDF5Reader, **settings),
            workers,
            start_method,
            self.worker_preload,
        )

    def discover(self, inputs: list[Path]) -> list[Path]:
        found = discover_files(inputs, SUFFIXES)
        self.ahead.expect(found)
        return found

    def read(self, path: Path) -> list[Episode]:
        """One episode per file; with `workers > 1` read and encoded ahead in workers."""
        path = Path(path)
        if self.ahead.active:
            return self.ahead.read(path)
        name = str(path)
        try:
            # A roomy chunk cache: recorders often chunk several frames together, and reading
            # frame by frame must not decompress the same chunk again for every frame.
            f = h5py.File(path, "r", rdcc_nbytes=64 * 1024 * 1024, rdcc_nslots=10007)
        except Exception as exc:  # OSError for truncated/non-HDF5 files, FileNotFoundError, ...
            raise EpisodeReadError(name, f"unreadable file ({type(exc).__name__}: {exc})") from exc
        try:
            episode = self._read_open(f, name)
        except BaseException:
            f.close()
            raise
        return [episode]

    # ------------------------------------------------------------------ internals
    def _read_open(self, f: h5py.File, name: str) -> Episode:
        """The episode of an open file; the datasets are checked in the schema's order, so the
        first problem reported is the same whatever else is wrong."""
        time = self._time(f, name)
        T = len(time)
        schema = detect_schema(f)
        source = self._source(schema)
        poses, relative = self._poses(f, name, schema, T)
        hands = {  # XHand joints are recorded in degrees; only they are converted
            field_name: np.deg2rad(self._numeric(f, name, key, width=HAND_DIM, length=T))
            for field_name, key in HAND_KEYS.items()
        }
        commands = self._numeric(f, name, JOINT_COMMAND_KEY, min_width=HEAD_DIM, length=T)
        base_delta, base_pose = self._base(f, name, schema, T)
        images = self._images(f, name, T)
        task = self.task if self.task is not None else (_attr(f, TASK_ATTRS) or "")
        episode = Episode(
            timestamps=time - time[0],
            arm_left=poses["arm_left"],
            arm_right=poses["arm_right"],
            torso=poses["torso"],
            hand_left=hands["hand_left"],
            hand_right=hands["hand_right"],
            head=commands[:, -HEAD_DIM:].copy(),  # already rad
            images=images,
            task=task,
            source=source,
            base_delta=base_delta,
            base_pose=base_pose,
            recorded_relative=relative or None,
            metadata=self._metadata(f, name, time, schema, source, task, poses, relative),
            name=name,
        )
        self._check_joint_units(episode, schema, name)
        return episode

    def _time(self, f: h5py.File, name: str) -> np.ndarray:
        """/time: at least one frame, strictly increasing."""
        time = self._numeric(f, name, TIME_KEY, ndim=1)
        if len(time) < 1:
            raise EpisodeReadError(name, "episode has no frames", TIME_KEY)
        dt = np.diff(time)
        if (dt <= 0).any():
            i = int(np.argmax(dt <= 0)) + 1
            raise EpisodeReadError(
                name,
                f"time is not strictly increasing ({time[i - 1]:.6f} -> {time[i]:.6f})",
                TIME_KEY,
                i,
            )
        return time

    def _source(self, schema: str) -> str:
        if self.source_tag != "auto":
            return self.source_tag
        return "human" if schema == "aligned" else "robot"

    def _poses(
        self, f: h5py.File, name: str, schema: str, T: int
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """State poses and (release schema) recorded relative poses, (T, 4, 4) per component."""
        poses, relative = {}, {}
        for field_name, ds_name in POSE_NAMES.items():
            poses[field_name] = geo.pose7_to_matrix(
                self._numeric(f, name, f"{POSE_GROUP}/{ds_name}", width=7, length=T)
            )
            if schema == "release":
                relative[field_name] = geo.pose7_to_matrix(
                    self._numeric(f, name, f"{RELATIVE_GROUP}/{ds_name}", width=7, length=T)
                )
        return poses, relative

    def _base(
        self, f: h5py.File, name: str, schema: str, T: int
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(recorded base motion, chassis pose): the release records the motion, the public
        alignment's output the pose."""
        if schema == "release":
            return self._numeric(f, name, BASE_KEY, width=BASE_DIM, length=T), None
        return None, self._numeric(f, name, ABSOLUTE_BASE_KEY, width=BASE_DIM, length=T)

    def _metadata(
        self,
        f: h5py.File,
        name: str,
        time: np.ndarray,
        schema: str,
        source: str,
        task: str,
        poses: dict[str, np.ndarray],
        relative: dict[str, np.ndarray],
    ) -> dict[str, Any]:
        """The per-episode metadata (reader.EPISODE_METADATA_KEYS and the file's time span)."""
        T = len(time)
        demonstrator = (
            self.demonstrator_id
            if self.demonstrator_id is not None
            else (_attr(f, DEMONSTRATOR_ATTRS) or "")
        )
        resample = {k: _scalar(f.attrs[k]) for k in RESAMPLE_ATTRS if k in f.attrs}
        original = int(resample.get("resample_source_episode_length", T))
        return {
            "source": source,
            "task": task,
            "source_file": name,
            "demonstrator_id": demonstrator,
            "original_length": original,
            "resample_factor": T / original if original else 1.0,
            "alignment": self._alignment(schema, source, resample, poses, relative),
            "time_start": float(time[0]),
            "time_end": float(time[-1]),
        }

    def _alignment(
        self,
        schema: str,
        source: str,
        resample: dict[str, Any],
        poses: dict[str, np.ndarray],
        relative: dict[str, np.ndarray],
    ) -> dict[str, Any]:
        """What was done to the episode before and in this reader (metadata `alignment`)."""
        alignment: dict[str, Any] = {
            "input_format": "dexroam_hdf5",
            "schema": schema,
            "source_tag": "detected from the schema" if self.source_tag == "auto" else "config",
            # The files are already in robot space (human ones aligned upstream); nothing is
            # resampled here.
            "embodiment": "none" if source == "robot" else "pre-aligned",
            "temporal_resampling": bool(resample),
        }
        if schema == "release":
            alignment.update(
                relative_actions="recorded",
                base_actions="recorded",
                recorded_relative_vs_state=relative_consistency(poses, relative),
            )
        else:
            alignment.update(
                relative_actions="derived from the absolute poses",
                base_actions="derived from mobile_dict/absolute_position",
                upstream_resampling=resample,
            )
        return alignment

    def _check_joint_units(self, episode: Episode, schema: str, name: str) -> None:
        """Refuse recorded joints beyond the limits (e.g. head commands logged in degrees),
        naming the dataset and frame."""
        if not self.joint_range_check:
            return
        # a human head command (public alignment output) is not clipped to the robot's head
        # limits: only its hands are recorded joint values there
        fields = (
            ("hand_left", "hand_right")
            if schema == "aligned"
            else ("hand_left", "hand_right", "head")
        )
        try:
            episode.check_joint_units(margin=self.joint_range_margin, fields=fields)
        except JointUnitError as exc:
            key = JOINT_COMMAND_KEY if exc.field == "head" else HAND_KEYS[exc.field]
            raise EpisodeReadError(name, str(exc), key, exc.frame) from exc

    def _dataset(self, f: h5py.File, name: str, key: str) -> h5py.Dataset:
        try:
            obj = f[key]
        except KeyError:
            raise EpisodeReadError(name, "missing key", key) from None
        except Exception as exc:
            raise EpisodeReadError(name, f"cannot open ({exc})", key) from exc
        if not isinstance(obj, h5py.Dataset):
            raise EpisodeReadError(name, "is a group, expected a dataset", key)
        return obj

    def _numeric(
        self,
        f: h5py.File,
        name: str,
        key: str,
        *,
        ndim: int = 2,
        width: int | None = None,
        min_width: int | None = None,
        length: int | None = None,
    ) -> np.ndarray:
        ds = self._dataset(f, name, key)
        shape = tuple(ds.shape)
        if len(shape) != ndim:
            want = "(T,)" if ndim == 1 else f"(T, {width if width else f'>={min_width}'})"
            raise EpisodeReadError(name, f"wrong shape {shape}, expected {want}", key)
        if width is not None and shape[1] != width:
            raise EpisodeReadError(name, f"wrong shape {shape}, expected (T, {width})", key)
        if min_width is not None and shape[1] < min_width:
            raise EpisodeReadError(name, f"wrong shape {shape}, expected (T, >={min_width})", key)
        if length is not None and shape[0] != length:
            raise EpisodeReadError(
                name, f"has {shape[0]} frames but {TIME_KEY} has {length} (lengths differ)", key
            )
        if not np.issubdtype(ds.dtype, np.number):
            raise EpisodeReadError(name, f"dtype {ds.dtype} is not numeric", key)
        try:
            values = np.asarray(ds[()], dtype=np.float64)
        except Exception as exc:
            raise EpisodeReadError(name, f"cannot read ({exc})", key) from exc
        bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise EpisodeReadError(name, "NaN or inf value", key, i)
        return values

    def _images(self, f: h5py.File, name: str, T: int) -> dict[str, StoredFrames]:
        images, hw = {}, None
        for view, key in IMAGE_KEYS.items():
            ds = self._dataset(f, name, key)
            shape = tuple(ds.shape)
            if len(shape) != 4 or shape[3] != 3:
                raise EpisodeReadError(name, f"wrong shape {shape}, expected (T, H, W, 3)", key)
            if ds.dtype != np.uint8:
                raise EpisodeReadError(name, f"dtype {ds.dtype}, expected uint8", key)
            if shape[0] != T:
                raise EpisodeReadError(
                    name, f"has {shape[0]} frames but {TIME_KEY} has {T} (lengths differ)", key
                )
            if hw is not None and shape[1:3] != hw:
                raise EpisodeReadError(
                    name, f"wrong shape {shape}: the two stereo views differ in size ({hw})", key
                )
            hw = shape[1:3]
            images[view] = StoredFrames(ds, name, key, bgr=self.bgr)
        return images


def relative_consistency(
    poses: dict[str, np.ndarray], recorded: dict[str, np.ndarray]
) -> dict[str, dict[str, float]]:
    """How far the recorded relative pose at frame t is from T_t^-1 T_{t+1} of the recorded
    state poses, per component (max over t < T-1): translation (m) and rotation angle (rad).

    The recorded value at frame t is used as the action at frame t (as the public DexRoam
    converter does), including the last frame, which has no successor to check it against.
    Large numbers here mean the recording's relative poses follow another convention (e.g. a
    command lagging the state) and are worth a look before training."""
    out = {}
    for name, T in poses.items():
        if len(T) < 2:
            out[name] = {"max_translation_m": 0.0, "max_rotation_rad": 0.0}
            continue
        diff = geo.relative(geo.consecutive_relative(T), recorded[name][:-1])
        out[name] = {
            "max_translation_m": round(float(np.linalg.norm(diff[:, :3, 3], axis=-1).max()), 6),
            "max_rotation_rad": round(float(geo.rotation_angle(diff[:, :3, :3]).max()), 6),
        }
    return out


def write_dexroam_hdf5(
    path: str | Path,
    arrays: dict[str, np.ndarray],
    attrs: dict[str, str] | None = None,
    image_chunks: bool = True,
) -> Path:
    """Write an episode in the DexRoam HDF5 schema from {key: array} (keys as above); used by
    tests, the benchmark and the synthetic demo. Images are chunked one frame per chunk, as
    recorders write them, so that lazy per-frame reads are cheap."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            value = np.asarray(value)
            chunks = (1,) + value.shape[1:] if (image_chunks and value.ndim == 4) else None
            f.create_dataset(key, data=value, chunks=chunks)
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
    return path


def synthetic_dexroam_arrays(
    T: int = 40, height: int = 48, width: int = 64, seed: int = 0
) -> dict[str, np.ndarray]:
    """Plausible random arrays in the DexRoam HDF5 schema (smooth trajectories, BGR images with a
    moving pattern, one zero-norm quaternion), for tests and the benchmark."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    out: dict[str, np.ndarray] = {TIME_KEY: 1000.0 + t + rng.uniform(0, 1e-3, T)}
    for i, ds_name in enumerate(POSE_NAMES.values()):
        xyz = np.stack([0.3 + 0.05 * np.sin(t + i), 0.2 * (i - 1) + 0.02 * t, 0.9 + 0.01 * t], -1)
        rotvec = np.stack([0.2 * np.sin(t + i), 0.1 * np.cos(t), 0.3 * t], -1)
        quat = Rotation.from_rotvec(rotvec).as_quat()
        pose7 = np.concatenate([xyz, quat], -1)
        pose7[0, 3:] = 0.0  # the public release has zero-norm quaternions meaning identity
        out[f"{POSE_GROUP}/{ds_name}"] = pose7
        mats = geo.pose7_to_matrix(pose7)
        rel = np.broadcast_to(np.eye(4), mats.shape).copy()
        rel[:-1] = geo.consecutive_relative(mats)
        out[f"{RELATIVE_GROUP}/{ds_name}"] = geo.matrix_to_pose7(rel)
    for key in HAND_KEYS.values():
        lo, hi = XHAND_LIMITS[:, 0], XHAND_LIMITS[:, 1]  # each joint within its range
        out[key] = np.rad2deg(lo + (hi - lo) * rng.uniform(0.0, 1.0, (T, HAND_DIM)))
    commands = rng.normal(0.0, 0.3, (T, 16))
    commands[:, -2] = 0.5 * np.sin(t)
    commands[:, -1] = 0.2 * np.cos(t)
    out[JOINT_COMMAND_KEY] = commands
    out[BASE_KEY] = np.stack([0.01 * np.ones(T), 0.002 * np.sin(t), 0.005 * np.cos(t)], -1)
    yy, xx = np.mgrid[0:height, 0:width]
    for v, key in enumerate(IMAGE_KEYS.values()):
        frames = np.empty((T, height, width, 3), dtype=np.uint8)
        for k in range(T):
            frames[k, ..., 0] = (xx * 4 + 3 * k + 40 * v) % 256  # B
            frames[k, ..., 1] = (yy * 4 + 2 * k) % 256  # G
            frames[k, ..., 2] = (((xx // 16 + yy // 16 + k // 8) % 2) * 200).astype(np.uint8)  # R
        out[key] = frames
    return out


def aligned_arrays(episode: Episode, time_start: float = 0.0) -> dict[str, np.ndarray]:
    """An aligned human `Episode` in the public alignment's output schema (no images): pose7
    with sign-continuous quaternions, hands in degrees, head (T, 2), chassis
    /mobile_dict/absolute_position, /time = time_start + timestamps. For exporting human
    episodes the way the public alignment writes them, and for tests."""
    if episode.base_pose is None:
        raise ValueError(f"{episode.name or '<episode>'}: no base pose (x, y, yaw) to write")
    out: dict[str, np.ndarray] = {TIME_KEY: float(time_start) + np.asarray(episode.timestamps)}
    for field_name, ds_name in POSE_NAMES.items():
        pose7 = geo.matrix_to_pose7(getattr(episode, field_name))
        pose7[:, 3:] = geo.continuous_quaternions(pose7[:, 3:])
        out[f"{POSE_GROUP}/{ds_name}"] = pose7
    for field_name, key in HAND_KEYS.items():
        out[key] = np.rad2deg(np.asarray(getattr(episode, field_name), dtype=np.float64))
    out[JOINT_COMMAND_KEY] = np.asarray(episode.head, dtype=np.float64)
    out[ABSOLUTE_BASE_KEY] = np.asarray(episode.base_pose, dtype=np.float64)
    return out
