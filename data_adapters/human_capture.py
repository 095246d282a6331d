"""Reader for the DexRoam recorder's HDF5 captures (docs/human_capture_format.md) -> `Episode`s.

  read_capture: validate the file (`human_capture_format`), find the joints by
    `body/joint_names`, fill short tracking gaps and pair pose samples with stereo frames
    (`capture_streams`), open the frames lazily -> `RawCapture`
  alignment pipeline (alignment.pipeline): embodiment -> hands -> temporal -> action semantic,
    the list chosen by `stage=` (or `stages=`); stage handling, task map, discovery and parallel
    episodes are every capture reader's (`capture_reader.CaptureReader`)

Files still being recorded (`.pending.h5`), aborted ones (`.error.h5`) and the public alignment's
own outputs (`*_astribot_retargeted.hdf5`) found in a folder are skipped and listed with the
reason; naming one explicitly is an error. Task and demonstrator are not in the file: they come
from `task=` or a mapping file (data_adapters.task_map).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dexroam_train.core import layout
from dexroam_train.data_adapters import human_capture_format as fmt
from dexroam_train.data_adapters.alignment.embodiment import EmbodimentConfig
from dexroam_train.data_adapters.alignment.temporal import TemporalConfig
from dexroam_train.data_adapters.capture_reader import CaptureReader
from dexroam_train.data_adapters.capture_streams import checked_stream, pair_frames
from dexroam_train.data_adapters.episode import Episode
from dexroam_train.data_adapters.frames import (
    DEFAULT_CROP,
    IndexedFrames,
    SideBySideSource,
    ViewGeometry,
    stereo_views,
)
from dexroam_train.data_adapters.reader import EpisodeReadError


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
                fmt.NAMES_KEY,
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


@dataclass
class CaptureSettings:
    """How strictly a capture is read, and how its views are cropped and resized."""

    required_joints: tuple[str, ...]
    max_gap_frames: int = 5
    max_missing_frames: int = 3
    geometry: ViewGeometry = field(default_factory=ViewGeometry)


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
    meta, mode = fmt.read_meta(f, file)
    names = _joint_names(f, file, s.required_joints)
    time_ns = _sample_times(f, file)
    joints, head, hands, gaps = _pose_streams(f, file, names, len(time_ns), s)
    frames, frame_index = _stereo_frames(f, file, meta, mode, time_ns, s)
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
        stats=fmt.read_stats(f),
    )


def _joint_names(f: h5py.File, file: str, required: tuple[str, ...]) -> list[str]:
    """`body/joint_names`, refused when a joint the alignment reads is missing."""
    names = [str(fmt.text(n)) for n in fmt.array(f, file, fmt.NAMES_KEY, (None,))]
    missing = [j for j in required if j not in names]
    if missing:
        raise EpisodeReadError(
            file,
            f"required joint(s) {missing} missing from the {len(names)} joint names",
            fmt.NAMES_KEY,
        )
    return names


def _sample_times(f: h5py.File, file: str) -> np.ndarray:
    """(T,) pose sample times (ns), at least two and strictly increasing."""
    time_ns = np.asarray(fmt.array(f, file, fmt.TIME_KEY, (None,)), dtype=np.int64)
    T = len(time_ns)
    if T < 2:
        raise EpisodeReadError(file, f"{T} pose sample(s); at least 2 are needed", fmt.TIME_KEY)
    step = np.diff(time_ns)
    if (step <= 0).any():
        i = int(np.argmax(step <= 0)) + 1
        raise EpisodeReadError(
            file,
            f"sample times not increasing ({time_ns[i - 1]} -> {time_ns[i]} ns)",
            fmt.TIME_KEY,
            i,
        )
    return time_ns


def _pose_streams(
    f: h5py.File, file: str, names: list[str], T: int, s: CaptureSettings
) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, np.ndarray], dict[str, list[list[int]]]]:
    """The required body joints, the headset and both hands, gap-filled, and the gaps filled
    per dataset."""
    gaps: dict[str, list[list[int]]] = {}
    body = fmt.array(f, file, fmt.BODY_KEY, (T, len(names), 4, 4))
    joints = {}
    for j in s.required_joints:
        joints[j], gaps[f"{fmt.BODY_KEY}[{j}]"] = checked_stream(
            body[:, names.index(j)], file, fmt.BODY_KEY, f"joint {j!r}", s.max_gap_frames
        )
    head, gaps[fmt.HEAD_KEY] = checked_stream(
        fmt.array(f, file, fmt.HEAD_KEY, (T, 4, 4)), file, fmt.HEAD_KEY, "headset", s.max_gap_frames
    )
    hands = {}
    for side, key in fmt.HAND_KEYS.items():
        hands[side], gaps[key] = checked_stream(
            fmt.array(f, file, key, (T, fmt.HAND_JOINTS, 4, 4)),
            file,
            key,
            f"{side} hand",
            s.max_gap_frames,
        )
    return joints, head, hands, gaps


def _stereo_frames(
    f: h5py.File,
    file: str,
    meta: dict[str, Any],
    mode: str,
    time_ns: np.ndarray,
    s: CaptureSettings,
) -> tuple[SideBySideSource, np.ndarray]:
    """The lazy side-by-side frames (the file closes with them) and the frame of each sample."""
    decode, zed_count = fmt.frame_decoder(f, file, mode, fmt.frame_size(f, file, meta, mode))
    frame_index = pair_frames(
        file,
        fmt.frames_key(mode),
        time_ns,
        zed_count,
        s.max_missing_frames,
        lambda: fmt.array(f, file, fmt.ZED_TIME_KEY, (zed_count,)),
    )
    return SideBySideSource(decode, zed_count, s.geometry, on_close=f.close), frame_index


# --------------------------------------------------------------------------- the reader
class HumanCaptureReader(CaptureReader):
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

    suffixes = fmt.SUFFIXES
    what = "recorder capture"
    worker_preload = [
        "dexroam_train.data_adapters.human_capture",
        "dexroam_train.data_adapters.alignment.hands",
        "lerobot.datasets.compute_stats",
    ]
    """Modules the fork server imports before forking the workers."""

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
        super().__init__(
            # a worker's copy reads in-process: everything but the worker settings
            settings=dict(
                task=task,
                default_task=default_task,
                task_map=task_map,
                demonstrator_id=demonstrator_id,
                stage=stage,
                stages=stages,
                action_mode=action_mode,
                embodiment=embodiment,
                hands=hands,
                temporal=temporal,
                max_gap_frames=max_gap_frames,
                max_missing_frames=max_missing_frames,
                crop_size=crop_size,
                image_size=image_size,
                resize_interpolation=resize_interpolation,
                hand_factory=hand_factory,
            ),
            task=task,
            default_task=default_task,
            task_map=task_map,
            demonstrator_id=demonstrator_id,
            stage=stage,
            stages=stages,
            action_mode=action_mode,
            embodiment=embodiment,
            hands=hands,
            temporal=temporal,
            hand_factory=hand_factory,
            workers=workers,
            start_method=start_method,
        )
        self.settings = CaptureSettings(
            required_joints=self.embodiment.required_joints,
            max_gap_frames=int(max_gap_frames),
            max_missing_frames=int(max_missing_frames),
            geometry=ViewGeometry(crop=crop_size, size=image_size, shrink=resize_interpolation),
        )
        size = self.settings.geometry.size
        self.default_image_hw = None if size is None else (size[1], size[0])

    def skip_reason(self, path: Path) -> str | None:
        return fmt.skip_reason(path)

    def read_capture(self, path: str | Path) -> RawCapture:
        """The raw capture of one file, with its task and demonstrator."""
        capture = read_capture(path, self.settings)
        capture.task, capture.demonstrator_id, capture.task_origin = self.task_entry(path)
        return capture
