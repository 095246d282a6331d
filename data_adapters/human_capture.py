"""Reader for the DexRoam recorder's HDF5 captures (docs/human_capture_format.md) -> `Episode`s.

One file per episode (`episodeNNNN.h5`, schema `wholebody-async-jpeg-v1` or `-raw-v1`): Quest 3
body/hand/head poses (already z-up, row-major float32 4x4) and the ZED Mini side-by-side stereo.

  read_capture: validate the file, find the joints by `body/joint_names`, fill short tracking
    gaps, pair pose samples with stereo frames, open the frames lazily -> `RawCapture`
  alignment pipeline (alignment.pipeline): embodiment -> hands -> temporal -> action semantic,
    the list chosen by `stage=` (or `stages=`)

Files still being recorded (`.pending.h5`), aborted ones (`.error.h5`) and the public alignment's
own outputs (`*_astribot_retargeted.hdf5`) found in a folder are skipped and listed with the
reason; naming one explicitly is an error. Task and demonstrator are not in the file: they come
from `task=` or a mapping file (data_adapters.task_map).
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.data_adapters.alignment.embodiment import EmbodimentConfig
from dexroam_train.data_adapters.alignment.pipeline import STAGE_LISTS, build_pipeline
from dexroam_train.data_adapters.alignment.temporal import TemporalConfig
from dexroam_train.data_adapters.episode import Episode
from dexroam_train.data_adapters.frames import (
    DEFAULT_CROP,
    EncodedView,
    IndexedFrames,
    SideBySideSource,
    ViewGeometry,
    decode_jpeg,
    encode_view,
    jpeg_size,
    stereo_views,
)
from dexroam_train.data_adapters.reader import EpisodeReadError, discover_files
from dexroam_train.data_adapters.task_map import TaskMap

logger = logging.getLogger(__name__)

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


# --------------------------------------------------------------------------- gaps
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
    frames; a longer gap (or no finite frame at all) raises naming the dataset and frame."""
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


# --------------------------------------------------------------------------- raw capture
@dataclass
class RawCapture:
    """One recorder file, validated: gap-filled float64 poses of the joints the alignment reads,
    the stereo frames (lazy) paired with the pose samples, and what the file said."""

    file: str
    meta: dict[str, Any]
    time_ns: np.ndarray  # (T,) body/sample_wall_ns
    joints: dict[str, np.ndarray]  # body joint name -> (T, 4, 4)
    head: np.ndarray  # (T, 4, 4)
    hands: dict[str, np.ndarray]  # side -> (T, 25, 4, 4) world
    frames: SideBySideSource  # zed frames (Z), RGB side-by-side
    frame_index: np.ndarray  # (T,) zed frame paired with each pose sample
    gaps: dict[str, list[list[int]]] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    task: str = ""
    demonstrator_id: str = ""
    task_origin: str = ""

    def __len__(self) -> int:
        return len(self.time_ns)

    @property
    def timestamps(self) -> np.ndarray:
        """Seconds from the first sample."""
        return (self.time_ns - self.time_ns[0]).astype(np.float64) * 1e-9

    def joint(self, name: str) -> np.ndarray:
        try:
            return self.joints[name]
        except KeyError:
            raise EpisodeReadError(
                self.file,
                f"joint {name!r} was not read (joints read: {sorted(self.joints)})",
                NAMES_KEY,
            ) from None

    def head_poses(self) -> np.ndarray:
        return self.head

    def hand_matrices(self, side: str) -> np.ndarray:
        return self.hands[side]

    def images(self) -> dict[str, Any]:
        views = stereo_views(self.frames)
        if np.array_equal(self.frame_index, np.arange(len(self.frames))):
            return views
        return {k: IndexedFrames(v, self.frame_index) for k, v in views.items()}

    def new_episode(self, **trajectories: np.ndarray) -> Episode:
        """An Episode on this capture's time axis with its frames, task and metadata."""
        return Episode(
            timestamps=self.timestamps,
            images=self.images(),
            task=self.task,
            source="human",
            metadata={
                "source": "human",
                "task": self.task,
                "task_origin": self.task_origin,
                "source_file": self.file,
                "demonstrator_id": self.demonstrator_id,
                "original_length": len(self),
                "resample_factor": 1.0,
                "recorder": {
                    k: self.meta.get(k)
                    for k in ("schema", "created_at", "zed_res", "fps", "zed_encoding")
                },
                "time_start_ns": int(self.time_ns[0]),
                "alignment": {
                    "input_format": "dexroam_recorder_hdf5",
                    "gaps_filled": {k: v for k, v in self.gaps.items() if v},
                    "frame_pairing": self.pairing(),
                },
            },
            name=self.file,
            **trajectories,
        )

    def pairing(self) -> dict[str, Any]:
        same = np.array_equal(self.frame_index, np.arange(len(self.frames)))
        return {
            "pose_samples": len(self),
            "zed_frames": len(self.frames),
            "rule": "by index" if same else "nearest zed capture time",
        }


def _text(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.generic):
        return value.item()
    return value


def _dataset(f: h5py.File, file: str, key: str) -> h5py.Dataset:
    obj = f.get(key)
    if obj is None:
        raise EpisodeReadError(file, "missing dataset", key)
    if not isinstance(obj, h5py.Dataset):
        raise EpisodeReadError(file, "is a group, expected a dataset", key)
    return obj


def _array(f: h5py.File, file: str, key: str, shape: tuple) -> np.ndarray:
    """Read a dataset whose shape must match `shape` (None = any size)."""
    ds = _dataset(f, file, key)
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


@dataclass
class CaptureSettings:
    required_joints: tuple[str, ...]
    max_gap_frames: int = 5
    max_missing_frames: int = 3
    geometry: ViewGeometry = field(default_factory=ViewGeometry)


def read_meta(f: h5py.File, file: str) -> tuple[dict[str, Any], str]:
    """`/meta` attributes and the image mode; refuses unknown schemas and aborted captures."""
    g = f.get("meta")
    if g is None:
        raise EpisodeReadError(file, "missing group (not a DexRoam recorder file)", "meta")
    meta = {k: _text(v) for k, v in g.attrs.items()}
    schema = meta.get("schema")
    if schema not in SCHEMAS:
        raise EpisodeReadError(
            file,
            f"schema {schema!r} is not a recorder schema ({', '.join(SCHEMAS)})",
            "meta/schema",
        )
    status = meta.get("capture_status")
    name = Path(file).name.lower()
    if status in ABORTED_STATUS or name.endswith(".error.h5"):
        reason = _text(f["stats/overflow_reason"][()]) if "stats/overflow_reason" in f else ""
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
    return meta, SCHEMAS[schema]


def pair_frames(
    f: h5py.File, file: str, key: str, time_ns: np.ndarray, zed_count: int, max_missing: int
) -> np.ndarray:
    """Index of the stereo frame of each pose sample. The recorder grabs one frame per pose
    sample, so the counts are equal unless grabs failed; up to `max_missing` missing frames are
    tolerated, each sample then taking the frame captured nearest in time."""
    T = len(time_ns)
    if zed_count == T:
        return np.arange(T)
    if zed_count > T or T - zed_count > max_missing:
        raise EpisodeReadError(
            file,
            f"{T} pose samples but {zed_count} stereo frames; at most "
            f"max_missing_frames={max_missing} missing frames are paired by "
            "capture time",
            key,
            min(T, zed_count),
        )
    t_zed = np.asarray(_array(f, file, ZED_TIME_KEY, (zed_count,)), dtype=np.int64)
    if len(t_zed) == 0:
        raise EpisodeReadError(file, "no stereo frame", key, 0)
    j = (
        np.clip(np.searchsorted(t_zed, time_ns), 1, len(t_zed) - 1)
        if len(t_zed) > 1
        else np.zeros(T, np.int64)
    )
    if len(t_zed) > 1:
        j = np.where(np.abs(t_zed[j - 1] - time_ns) <= np.abs(t_zed[j] - time_ns), j - 1, j)
    return j.astype(np.int64)


def _frame_decoder(f: h5py.File, file: str, mode: str, frame_hw: tuple[int, int]):
    H, W = frame_hw
    if mode == "jpeg":
        ds = _dataset(f, file, JPEG_KEY)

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
    ds = _dataset(f, file, RAW_KEY)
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


def read_capture(path: str | Path, settings: CaptureSettings) -> RawCapture:
    """Open and validate one recorder file (see module docstring); frames stay lazy (the file
    stays open until the frames are closed)."""
    file = str(path)
    try:
        f = h5py.File(path, "r")
    except Exception as exc:  # OSError for truncated/non-HDF5 files, FileNotFoundError, ...
        raise EpisodeReadError(file, f"unreadable file ({type(exc).__name__}: {exc})") from exc
    try:
        return _read_open(f, file, settings)
    except BaseException:
        f.close()
        raise


def _read_open(f: h5py.File, file: str, s: CaptureSettings) -> RawCapture:
    meta, mode = read_meta(f, file)
    names = [str(_text(n)) for n in _array(f, file, NAMES_KEY, (None,))]
    missing = [j for j in s.required_joints if j not in names]
    if missing:
        raise EpisodeReadError(
            file,
            f"required joint(s) {missing} missing from the {len(names)} joint names",
            NAMES_KEY,
        )
    time_ns = np.asarray(_array(f, file, TIME_KEY, (None,)), dtype=np.int64)
    T = len(time_ns)
    if T < 2:
        raise EpisodeReadError(file, f"{T} pose sample(s); at least 2 are needed", TIME_KEY)
    step = np.diff(time_ns)
    if (step <= 0).any():
        i = int(np.argmax(step <= 0)) + 1
        raise EpisodeReadError(
            file, f"sample times not increasing ({time_ns[i - 1]} -> {time_ns[i]} ns)", TIME_KEY, i
        )
    gaps: dict[str, list[list[int]]] = {}
    body = _array(f, file, BODY_KEY, (T, len(names), 4, 4))
    joints = {}
    for j in s.required_joints:
        joints[j], gaps[f"{BODY_KEY}[{j}]"] = checked_stream(
            body[:, names.index(j)], file, BODY_KEY, f"joint {j!r}", s.max_gap_frames
        )
    head, gaps[HEAD_KEY] = checked_stream(
        _array(f, file, HEAD_KEY, (T, 4, 4)), file, HEAD_KEY, "headset", s.max_gap_frames
    )
    hands = {}
    for side, key in HAND_KEYS.items():
        hands[side], gaps[key] = checked_stream(
            _array(f, file, key, (T, 25, 4, 4)), file, key, f"{side} hand", s.max_gap_frames
        )
    H, W = int(meta.get("frame_height") or 0), int(meta.get("frame_width") or 0)
    zed_key = JPEG_KEY if mode == "jpeg" else RAW_KEY
    zed = _dataset(f, file, zed_key)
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
    decode, zed_count = _frame_decoder(f, file, mode, (H, W))
    zed_key = JPEG_KEY if mode == "jpeg" else RAW_KEY
    frame_index = pair_frames(f, file, zed_key, time_ns, zed_count, s.max_missing_frames)
    stats = {k: _text(f["stats"][k][()]) for k in f["stats"]} if "stats" in f else {}
    frames = SideBySideSource(decode, zed_count, s.geometry, on_close=f.close)
    return RawCapture(
        file=file,
        meta=meta,
        time_ns=time_ns,
        joints=joints,
        head=head,
        hands=hands,
        frames=frames,
        frame_index=frame_index,
        gaps=gaps,
        stats=stats,
    )


# --------------------------------------------------------------------------- the reader
def load_hands_config(hands: str | dict | None) -> dict[str, Any]:
    """conf/hands/<name>.yaml (packaged), a YAML path, or a mapping -> the retargeter config."""
    if hands is None or isinstance(hands, dict):
        return dict(hands or {})
    from importlib.resources import files

    import yaml

    path = Path(hands)
    if not path.suffix:
        path = Path(str(files("dexroam_train.conf"))) / "hands" / f"{hands}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"hands config {hands!r} not found ({path})")
    return dict(yaml.safe_load(path.read_text()) or {})


@dataclass
class OutputSettings:
    """What a worker needs to encode an episode's views itself (set by the converter)."""

    fps: int
    image_hw: tuple[int, int]
    video: Any
    resize: bool = True


class HumanCaptureReader:
    """`EpisodeReader` for recorder captures: `read_capture` + the alignment stages.

    task / default_task / task_map / demonstrator_id: see data_adapters.task_map (a reader `task`
        overrides everything; the mapping file names files or folders; `default_task` is the
        converter's task=...).
    stage: `aligned` | `retargeted_absolute` (`STAGE_LISTS`), or `stages`: a custom list.
    embodiment: conf/embodiment/<name>.yaml, a path, or a mapping of overrides.
    hands: conf/hands/<name>.yaml or a mapping (the dex-retargeting settings).
    temporal: `TemporalConfig` keys (N_r from target_length, robot_dataset, robot_dir,
        speed_factor or length_ratio).
    max_gap_frames: longest run of non-finite matrices that is interpolated.
    max_missing_frames: stereo frames that may be missing (failed grabs) before it is an error.
    crop_size / image_size: per-view center crop (at 1920x1080, scaled) and output (W, H);
        resize_interpolation: "linear" (fast; default) or "area" when shrinking.
    workers: > 1 reads, aligns and encodes that many episodes in parallel processes (the
        converter sets the output settings through `configure_output`); start_method: how they
        start ("forkserver": forked from a server that imports the libraries once; "spawn":
        each imports them; "fork": inherits this process, only safe before any thread pool ran).
    """

    source = "human"

    def __init__(
        self,
        task: str | None = None,
        default_task: str | None = None,
        task_map: str | None = None,
        demonstrator_id: str | None = None,
        stage: str = "aligned",
        stages: list[str] | None = None,
        action_mode: str | None = None,
        embodiment: str | dict | EmbodimentConfig = "s1",
        hands: str | dict | None = "xhand",
        temporal: dict | TemporalConfig | None = None,
        max_gap_frames: int = 5,
        max_missing_frames: int = 3,
        crop_size: tuple[int, int] | None = DEFAULT_CROP,
        image_size: tuple[int, int] | None = (layout.IMAGE_WIDTH, layout.IMAGE_HEIGHT),
        resize_interpolation: str = "linear",
        workers: int = 1,
        start_method: str = "forkserver",
        hand_factory: Any = None,
    ):
        self._init_kwargs = {
            k: v for k, v in locals().items() if k not in ("self", "workers", "start_method")
        }
        if stages is None:
            if stage not in STAGE_LISTS:
                raise ValueError(f"stage must be one of {sorted(STAGE_LISTS)}, got {stage!r}")
            stages = list(STAGE_LISTS[stage])
        # the retargeted-absolute stage has absolute actions by definition
        self.action_mode = ActionSpace.parse(
            "absolute" if stage == "retargeted_absolute" else (action_mode or "relative"),
            where="human_capture reader action_mode",
        ).mode
        self.stage = stage
        self.embodiment = EmbodimentConfig.resolve(embodiment)
        tc = (
            temporal
            if isinstance(temporal, TemporalConfig)
            else TemporalConfig.from_dict(dict(temporal) if temporal is not None else None)
        )
        self.temporal = tc
        self.temporal_note = None
        if "temporal" in stages and not tc.enabled:
            stages = [s for s in stages if s != "temporal"]  # temporal.enabled=false: ablation
            self.temporal_note = "disabled (temporal.enabled=false)"
        elif "temporal" in stages and tc.mode is None:
            # as the public alignment without --robot-dir/--target-length/--speed-factor
            stages = [s for s in stages if s != "temporal"]
            self.temporal_note = "not resampled: no N_r option given"
            logger.warning(
                "human_capture: no temporal N_r option (source.reader.temporal.robot_dir, "
                "robot_dataset, target_length, speed_factor or length_ratio): episodes are not "
                "resampled"
            )
        self.hands_name = hands if isinstance(hands, str) else "custom"
        self.pipeline = build_pipeline(
            stages,
            embodiment=self.embodiment,
            hands=load_hands_config(hands),
            hands_name=self.hands_name,
            temporal=tc,
            action_mode=self.action_mode,
            hand_factory=hand_factory,
        )
        self.settings = CaptureSettings(
            required_joints=self.embodiment.required_joints,
            max_gap_frames=int(max_gap_frames),
            max_missing_frames=int(max_missing_frames),
            geometry=ViewGeometry(crop=crop_size, size=image_size, shrink=resize_interpolation),
        )
        self.tasks = TaskMap(
            task=task,
            default_task=default_task,
            mapping_file=task_map,
            demonstrator_id=demonstrator_id,
        )
        if hand_factory is not None and int(workers) > 1:
            raise ValueError("workers > 1 needs the default (dex-retargeting) retargeters")
        self.workers = max(1, int(workers))
        import multiprocessing as mp

        if start_method not in mp.get_all_start_methods():
            raise ValueError(
                f"start_method {start_method!r} is not available here "
                f"({mp.get_all_start_methods()})"
            )
        # forkserver: workers forked from a clean server that imported the libraries once
        # (torch, dex-retargeting and LeRobot take many seconds to import); plain fork of a
        # process that already ran OpenMP/OpenCV thread pools can hang its children
        self.start_method = start_method
        self.skipped: list[tuple[str, str]] = []
        self.output: OutputSettings | None = None
        self._pending: list[Path] = []
        self._futures: dict[Path, Any] = {}
        self._pool = None
        self._encode_dir: Path | None = None

    # -- protocol
    def discover(self, inputs: list[Path]) -> list[Path]:
        """Recorder files among `inputs` (folders searched recursively). Pending/aborted files and
        public alignment outputs found in folders are skipped and listed in `self.skipped`; a
        file named explicitly is always read (and refused if it is one of those)."""
        explicit = {Path(p).resolve() for p in inputs if Path(p).is_file()}
        self.skipped = []
        found = []
        for p in inputs:
            if not Path(p).expanduser().exists():
                raise EpisodeReadError(p, "input does not exist")
        try:
            candidates = discover_files(inputs, SUFFIXES)
        except EpisodeReadError:  # nothing with a capture suffix: reported below
            candidates = []
        for p in candidates:
            reason = None if p.resolve() in explicit else skip_reason(p)
            if reason:
                self.skipped.append((str(p), reason))
            else:
                found.append(p)
        if not found:
            detail = "; ".join(f"{p}: {r}" for p, r in self.skipped)
            names = ", ".join(str(i) for i in inputs) or "<no input>"
            raise EpisodeReadError(
                names,
                "no recorder capture files (.h5/.hdf5) found"
                + (f" (skipped: {detail})" if detail else ""),
            )
        self._pending = [p.resolve() for p in found]
        return found

    def configure_output(
        self, fps: int, image_hw: tuple[int, int] | None, video: Any, resize: bool = True
    ) -> None:
        """Let worker processes encode the views (workers > 1); the converter calls this."""
        if image_hw is None:
            size = self.settings.geometry.size
            image_hw = None if size is None else (size[1], size[0])
        self.output = (
            None if image_hw is None else OutputSettings(int(fps), tuple(image_hw), video, resize)
        )

    def read_capture(self, path: str | Path) -> RawCapture:
        """The raw capture of one file, with its task and demonstrator."""
        capture = read_capture(path, self.settings)
        entry = self.tasks.lookup(Path(path))
        capture.task, capture.demonstrator_id, capture.task_origin = (
            entry.task,
            entry.demonstrator_id,
            entry.origin,
        )
        return capture

    def align(self, capture: RawCapture) -> Episode:
        episode = self.pipeline(capture)
        episode.metadata["alignment"]["stage"] = self.stage
        if self.temporal_note is not None:
            episode.metadata["alignment"]["temporal"] = {
                "enabled": False,
                "note": self.temporal_note,
            }
        try:
            episode.validate()
        except ValueError as exc:
            raise EpisodeReadError(capture.file, str(exc)) from exc
        return episode

    def read(self, path: Path) -> list[Episode]:
        """One episode per file. With `workers > 1` the discovered files are read, aligned and
        encoded ahead in worker processes; results come back in order."""
        if self.workers > 1 and self.output is not None:
            return self._read_ahead(Path(path))
        capture = self.read_capture(path)
        try:
            return [self.align(capture)]
        except BaseException:
            capture.frames.close()
            raise

    # -- parallel episodes
    def encode_episode(self, episode: Episode) -> Episode:
        """Encode both views now (in this process) into mp4s the writer commits as they are."""
        out = self.output
        assert out is not None
        if self._encode_dir is None:
            self._encode_dir = Path(tempfile.mkdtemp(prefix="dexroam-encode-"))
        # one folder per view: LeRobot removes a committed video's temporary folder
        folders = {key: Path(tempfile.mkdtemp(dir=self._encode_dir)) for key in episode.images}
        try:
            with ThreadPoolExecutor(2) as pool:  # both views share each decoded frame
                futures = {
                    key: pool.submit(
                        encode_view,
                        frames,
                        folders[key] / f"{key}.mp4",
                        out.fps,
                        out.image_hw,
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
            key: EncodedView(folders[key] / f"{key}.mp4", len(episode), out.image_hw, stats[key])
            for key in stats
        }
        return episode

    def _read_ahead(self, path: Path) -> list[Episode]:
        import concurrent.futures as cf
        import multiprocessing as mp

        if self._pool is None:
            context = mp.get_context(self.start_method)
            if self.start_method == "forkserver":
                # the fork server imports the heavy libraries once (a clean process, no threads
                # yet) and forks every worker from there; it lives on for later conversions
                context.set_forkserver_preload(WORKER_PRELOAD)
            self._encode_dir = Path(tempfile.mkdtemp(prefix="dexroam-encode-"))
            self._pool = cf.ProcessPoolExecutor(
                self.workers,
                mp_context=context,
                initializer=_worker_init,
                initargs=(self._init_kwargs, self.output, str(self._encode_dir)),
            )
        key = path.resolve()
        order = [key] + [p for p in self._pending if p != key]
        for p in order[: self.workers + 1]:
            if p not in self._futures:
                self._futures[p] = self._pool.submit(_worker_read, str(p))
        self._pending = [p for p in self._pending if p != key]
        result = self._futures.pop(key).result()
        if not self._pending and not self._futures:
            self.close(keep_files=True)
        if isinstance(result, tuple):  # an EpisodeReadError from the worker, re-raised here
            file, reason, where, frame = result
            raise EpisodeReadError(file, reason, where, frame)
        return result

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

    def __getstate__(self):
        state = self.__dict__.copy()
        state.update(_pool=None, _futures={}, _pending=[])
        return state


_WORKER: HumanCaptureReader | None = None


WORKER_PRELOAD = [
    "dexroam_train.data_adapters.human_capture",
    "dexroam_train.data_adapters.alignment.hands",
    "lerobot.datasets.compute_stats",
]
"""Modules the fork server imports before forking the workers."""


def _worker_init(kwargs: dict[str, Any], output: OutputSettings, encode_dir: str) -> None:
    import cv2

    global _WORKER
    cv2.setNumThreads(1)  # one process per core: no nested thread pools
    _WORKER = HumanCaptureReader(**kwargs)
    _WORKER.output = output
    _WORKER._encode_dir = Path(encode_dir)


def _worker_read(path: str) -> list[Episode] | tuple:
    assert _WORKER is not None
    try:
        return [_WORKER.encode_episode(e) for e in _WORKER.read(Path(path))]
    except EpisodeReadError as exc:  # its constructor signature does not survive pickling
        return (exc.file, exc.reason, exc.key, exc.frame)
