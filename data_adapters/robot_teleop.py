"""Reader for raw Astribot-XHand teleop logs (docs/robot_teleop_format.md) -> `Episode`.

Asynchronous multi-rate streams (head stereo JPEG ~30 Hz, robot state ~250 Hz, XHand feedback
and MANUS ~39 Hz) are synchronized onto the head-camera timestamps: linear interpolation for
vectors, SLERP for rotations, nearest neighbour for discrete signals, base yaw unwrapped first.
The result is an absolute-trajectory `Episode` (source "robot", base pose from odometry) that the
shared action-semantic stage turns into 53-D states and 56-D actions.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.data_adapters.episode import JOINT_UNIT_MARGIN, Episode
from dexroam_train.data_adapters.frames import (
    SideBySideSource,
    ViewGeometry,
    decode_jpeg,
    jpeg_size,
    stereo_views,
)
from dexroam_train.data_adapters.pool import ReadAhead, ReadsAhead
from dexroam_train.data_adapters.reader import EpisodeReadError, discover_dirs

FORMAT_NAME = "dexroam_robot_teleop"
FORMAT_VERSION = 1
META_FILE = "meta.json"
CAMERA_DIR = "camera"
CAMERA_INDEX = "camera/timestamps.csv"
ROBOT_STATE = "robot_state.csv"
XHAND = "xhand.csv"
MANUS = "manus.csv"
TIME = "timestamp"

POSE_FIELDS = ("arm_left", "arm_right", "torso")
POSE_SUFFIXES = ("x", "y", "z", "qx", "qy", "qz", "qw")
HEAD_COLUMNS = ("head_yaw", "head_pitch")
BASE_COLUMNS = ("base_x", "base_y", "base_yaw")
DISCRETE_SUFFIXES = ("_mode", "_flag", "_state")


def pose_columns(name: str) -> list[str]:
    return [f"{name}_{s}" for s in POSE_SUFFIXES]


def hand_columns(side: str) -> list[str]:
    return [f"{side}_{j}" for j in layout.XHAND_JOINTS]


ROBOT_STATE_COLUMNS = (
    [TIME]
    + [c for n in POSE_FIELDS for c in pose_columns(n)]
    + list(HEAD_COLUMNS)
    + list(BASE_COLUMNS)
)
XHAND_COLUMNS = [TIME] + hand_columns("left") + hand_columns("right")


# --------------------------------------------------------------------------- CSV tables
@dataclass
class Table:
    """A numeric CSV table: column names, (N, C) float64 values, the file for error messages."""

    path: Path
    columns: list[str]
    values: np.ndarray
    lines: np.ndarray | None = None  # (N,) 1-based file line of each data row

    def col(self, name: str) -> np.ndarray:
        return self.values[:, self.columns.index(name)]

    def cols(self, names: list[str]) -> np.ndarray:
        return self.values[:, [self.columns.index(n) for n in names]]

    @property
    def time(self) -> np.ndarray:
        return self.col(TIME)


def read_table(
    path: Path, required: list[str], string_columns: tuple[str, ...] = ()
) -> tuple[Table, dict[str, list[str]]]:
    """Parse a CSV with a header. Numeric columns -> float64; `string_columns` kept as text.
    Raises EpisodeReadError naming the file, the column and the line."""
    if not path.is_file():
        raise EpisodeReadError(path, "missing file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise EpisodeReadError(path, f"unreadable file ({exc})") from exc
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise EpisodeReadError(path, "empty file (no header line)")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in required if c not in header]
    if missing:
        raise EpisodeReadError(
            path, f"missing column(s) {missing} (line 1 header: {header})", key=missing[0]
        )
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise EpisodeReadError(
            path, f"duplicate column(s) {dup} in the header (line 1)", key=dup[0]
        )
    body = [(i, ln) for i, ln in enumerate(lines[1:]) if ln.strip()]
    if not body:
        raise EpisodeReadError(path, "no data lines")
    numeric = [k for k, h in enumerate(header) if h not in string_columns]
    rows = [ln.split(",") for _, ln in body]
    for r, cells in enumerate(rows):
        if len(cells) != len(header):
            raise EpisodeReadError(
                path, f"line {body[r][0] + 2} has {len(cells)} values, the header has {len(header)}"
            )
    cells_arr = np.array(rows, dtype=object)
    strings = {
        c: [str(v).strip() for v in cells_arr[:, header.index(c)]]
        for c in string_columns
        if c in header
    }
    try:
        values = cells_arr[:, numeric].astype(np.float64)  # fast path
    except ValueError:
        for r, cells in enumerate(rows):  # find and name the offending cell
            for k in numeric:
                try:
                    float(cells[k])
                except ValueError:
                    raise EpisodeReadError(
                        path,
                        f"line {body[r][0] + 2}: value {cells[k].strip()!r} is not a number",
                        key=header[k],
                    ) from None
        raise
    bad = ~np.isfinite(values)
    if bad.any():
        r, k = map(int, np.argwhere(bad)[0])
        raise EpisodeReadError(
            path, f"line {body[r][0] + 2}: NaN or inf value", key=header[numeric[k]]
        )
    # Data row r -> file line (blank lines skipped), for messages about later checks.
    table = Table(path, [header[k] for k in numeric], values, np.array([i + 2 for i, _ in body]))
    return table, strings


def check_time(table: Table) -> np.ndarray:
    """Strictly increasing timestamps, else an error naming the file, column and line."""
    t = table.time
    dt = np.diff(t)
    if (dt <= 0).any():
        r = int(np.argmax(dt <= 0)) + 1
        lines = table.lines if table.lines is not None else np.arange(len(t)) + 2
        what = "duplicate" if dt[r - 1] == 0 else "non-monotonic"
        raise EpisodeReadError(
            table.path,
            f"line {int(lines[r])}: {what} timestamp ({t[r - 1]:.6f} -> {t[r]:.6f}); timestamps "
            "must be strictly increasing",
            key=TIME,
        )
    return t


# --------------------------------------------------------------------------- synchronization
def sync_linear(t_src: np.ndarray, values: np.ndarray, t_ref: np.ndarray) -> np.ndarray:
    """(N, D) samples at t_src -> (M, D) at t_ref, linear, held at the ends."""
    values = np.asarray(values, dtype=np.float64)
    flat = values.reshape(len(values), -1)
    out = np.stack([np.interp(t_ref, t_src, flat[:, k]) for k in range(flat.shape[1])], axis=-1)
    return out.reshape((len(t_ref),) + values.shape[1:])


def sync_yaw(t_src: np.ndarray, yaw: np.ndarray, t_ref: np.ndarray) -> np.ndarray:
    """Yaw unwrapped first, then linear: the result is continuous across +-pi."""
    return np.interp(t_ref, t_src, geo.unwrap_yaw(yaw))


def sync_rotations(t_src: np.ndarray, quat_xyzw: np.ndarray, t_ref: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions xyzw -> (M, 3, 3) rotations by SLERP."""
    return geo.slerp(t_src, geo.quat_xyzw_to_matrix(quat_xyzw), t_ref)


def sync_nearest(t_src: np.ndarray, values: np.ndarray, t_ref: np.ndarray) -> np.ndarray:
    """Nearest sample in time (discrete signals); ties go to the earlier sample."""
    idx = np.clip(np.searchsorted(t_src, t_ref), 1, len(t_src) - 1)
    earlier = (t_ref - t_src[idx - 1]) <= (t_src[idx] - t_ref)
    idx = np.where(earlier, idx - 1, idx)
    if len(t_src) == 1:
        idx = np.zeros_like(idx)
    return np.asarray(values)[idx]


def sync_poses(table: Table, name: str, t_ref: np.ndarray) -> np.ndarray:
    """(M, 4, 4): position linear, rotation SLERP."""
    cols = table.cols(pose_columns(name))
    norms = np.linalg.norm(cols[:, 3:7], axis=1)
    if (norms < 1e-6).any():
        r = int(np.argmax(norms < 1e-6))
        lines = table.lines if table.lines is not None else np.arange(len(cols)) + 2
        raise EpisodeReadError(
            table.path, f"line {int(lines[r])}: zero-norm quaternion", key=f"{name}_q*"
        )
    t = table.time
    return geo.make_pose(
        sync_rotations(t, cols[:, 3:7] / norms[:, None], t_ref), sync_linear(t, cols[:, :3], t_ref)
    )


# --------------------------------------------------------------------------- JPEG frames
def jpeg_decoder(files: list[Path]):
    """decode(index) -> (H, W, 3) RGB of the side-by-side JPEG `files[index]` (standard JPEGs),
    errors naming the image file and frame."""

    def decode(index: int) -> np.ndarray:
        path = files[index]
        try:
            buf = np.fromfile(path, dtype=np.uint8)
        except OSError as exc:
            raise EpisodeReadError(
                path, f"cannot read image ({exc})", key="file", frame=index
            ) from exc
        return decode_jpeg(buf, swapped_channels=False, where=(str(path), "file", index))

    return decode


# --------------------------------------------------------------------------- the reader
@dataclass
class SyncedStreams:
    """Every stream of one episode on the camera timeline (absolute times `t`)."""

    t: np.ndarray  # (T,) camera timestamps, s (absolute)
    poses: dict[str, np.ndarray]  # arm_left/arm_right/torso: (T, 4, 4) base frame
    head: np.ndarray  # (T, 2)
    base_pose: np.ndarray  # (T, 3) x, y, yaw (unwrapped)
    hand_left: np.ndarray  # (T, 12) SDK order
    hand_right: np.ndarray
    discrete: dict[str, np.ndarray] = field(default_factory=dict)  # column -> (T,)
    manus: dict[str, np.ndarray] = field(default_factory=dict)  # column -> (T,)
    frames: list[Path] = field(default_factory=list)
    trimmed: tuple[int, int] = (0, 0)  # camera frames dropped at (start, end)
    rates_hz: dict[str, float] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)


class RobotTeleopReader(ReadsAhead):
    """`EpisodeReader` for raw robot teleop log directories (docs/robot_teleop_format.md).

    sbs_width/sbs_height: expected side-by-side JPEG size (1280x480); view_width/view_height: the
    size of each written view (640x480; null keeps the half frame). max_extrapolation_s: how far
    a camera frame may lie outside a stream's samples (values held). max_gap_s: the longest stream
    gap tolerated inside the camera interval. trim_to_coverage: drop uncovered camera frames at
    the ends instead of raising. task/demonstrator_id override meta.json. joint_range_check:
    refuse XHand/head values beyond the joint limits by more than joint_range_margin (rad).
    workers: > 1 reads and encodes that many episodes in parallel processes, start_method: how
    they start (data_adapters.pool).
    """

    worker_preload = ["dexroam_train.data_adapters.robot_teleop", "lerobot.datasets.compute_stats"]
    """Modules the fork server imports before forking the workers."""

    def __init__(
        self,
        sbs_width: int = 1280,
        sbs_height: int = 480,
        view_width: int | None = layout.IMAGE_WIDTH,
        view_height: int | None = layout.IMAGE_HEIGHT,
        max_extrapolation_s: float = 0.05,
        max_gap_s: float = 0.25,
        trim_to_coverage: bool = False,
        check_image_sizes: bool = True,
        task: str | None = None,
        demonstrator_id: str | None = None,
        joint_range_check: bool = True,
        joint_range_margin: float = JOINT_UNIT_MARGIN,
        workers: int = 1,
        start_method: str = "forkserver",
    ):
        # a worker's copy reads in-process: everything but the worker settings
        settings = {
            k: v for k, v in locals().items() if k not in ("self", "workers", "start_method")
        }
        self.joint_range_check = bool(joint_range_check)
        self.joint_range_margin = float(joint_range_margin)
        self.sbs_size = (int(sbs_width), int(sbs_height))
        if self.sbs_size[0] % 2:
            raise ValueError(f"sbs_width must be even (two views), got {sbs_width}")
        if (view_width is None) != (view_height is None):
            raise ValueError("set both view_width and view_height, or neither")
        self.view_size = None if view_width is None else (int(view_width), int(view_height))
        self.max_extrapolation_s = float(max_extrapolation_s)
        self.max_gap_s = float(max_gap_s)
        self.trim_to_coverage = bool(trim_to_coverage)
        self.check_image_sizes = bool(check_image_sizes)
        self.task = task
        self.demonstrator_id = demonstrator_id
        self.default_image_hw = None if self.view_size is None else self.view_size[::-1]
        self.ahead = ReadAhead(
            functools.partial(RobotTeleopReader, **settings),
            workers,
            start_method,
            self.worker_preload,
        )

    # ------------------------------------------------------------------ protocol
    def discover(self, inputs: list[Path]) -> list[Path]:
        """Episode directories (meta.json + camera/) among `inputs` (folders searched
        recursively; an episode directory or its meta.json may be named directly)."""
        found = discover_dirs(
            inputs,
            META_FILE,
            accept=lambda d: (d / CAMERA_DIR).is_dir(),
            what=f"teleop episode directories ({META_FILE} + {CAMERA_DIR}/)",
        )
        self.ahead.expect(found)
        return found

    def read(self, path: Path) -> list[Episode]:
        """One episode per directory; with `workers > 1` read and encoded ahead in workers."""
        path = Path(path)
        if self.ahead.active:
            return self.ahead.read(path)
        streams = self.read_streams(path)
        return [self._episode(path, streams)]

    # ------------------------------------------------------------------ steps
    def read_meta(self, path: Path) -> dict[str, Any]:
        if not path.is_dir():
            raise EpisodeReadError(path, "not an episode directory")
        meta_path = path / META_FILE
        if not meta_path.is_file():
            raise EpisodeReadError(meta_path, "missing file")
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as exc:
            raise EpisodeReadError(meta_path, f"invalid JSON ({exc})") from exc
        if not isinstance(meta, dict):
            raise EpisodeReadError(meta_path, "must hold a JSON object")
        fmt = meta.get("format", FORMAT_NAME)
        if fmt != FORMAT_NAME:
            raise EpisodeReadError(
                meta_path, f"format {fmt!r}, expected {FORMAT_NAME!r}", key="format"
            )
        version = meta.get("version", FORMAT_VERSION)
        if version != FORMAT_VERSION:
            raise EpisodeReadError(meta_path, f"unsupported version {version!r}", key="version")
        return meta

    def read_camera(self, path: Path) -> tuple[np.ndarray, list[Path]]:
        index_path = path / CAMERA_INDEX
        table, strings = read_table(index_path, [TIME, "file"], string_columns=("file",))
        t = check_time(table)
        files = [path / CAMERA_DIR / f for f in strings["file"]]
        lines = table.lines
        for i, f in enumerate(files):
            if not f.is_file():
                raise EpisodeReadError(
                    index_path,
                    f"line {int(lines[i])}: image file {f.name!r} is missing",
                    key="file",
                    frame=i,
                )
            if self.check_image_sizes:
                try:
                    size = jpeg_size(f)
                except (OSError, ValueError) as exc:
                    raise EpisodeReadError(
                        f, f"unreadable JPEG ({exc})", key="file", frame=i
                    ) from exc
                if size != self.sbs_size:
                    raise EpisodeReadError(
                        f,
                        f"image is {size[0]}x{size[1]}, expected side-by-side "
                        f"{self.sbs_size[0]}x{self.sbs_size[1]}",
                        key="file",
                        frame=i,
                    )
        return t, files

    def _coverage(self, table: Table, t_ref: np.ndarray) -> tuple[int, int]:
        """Camera frames to drop at (start, end) for this stream; raises if not allowed."""
        t = table.time
        tol = self.max_extrapolation_s
        early = int(np.sum(t_ref < t[0] - tol))
        late = int(np.sum(t_ref > t[-1] + tol))
        if (early or late) and not self.trim_to_coverage:
            raise EpisodeReadError(
                table.path,
                f"stream covers [{t[0]:.6f}, {t[-1]:.6f}] s but the camera frames span "
                f"[{t_ref[0]:.6f}, {t_ref[-1]:.6f}] s ({early} frame(s) before, {late} after, "
                f"beyond max_extrapolation_s={tol}); set trim_to_coverage=true to drop them",
                key=TIME,
                frame=0 if early else len(t_ref) - 1,
            )
        return early, late

    def _check_gaps(self, table: Table, t_ref: np.ndarray) -> None:
        t = table.time
        dt = np.diff(t)
        inside = (t[1:] > t_ref[0]) & (t[:-1] < t_ref[-1])
        bad = (dt > self.max_gap_s) & inside
        if bad.any():
            r = int(np.argmax(bad))
            lines = table.lines
            raise EpisodeReadError(
                table.path,
                f"lines {int(lines[r])}-{int(lines[r + 1])}: {dt[r]:.3f} s gap "
                f"between samples (max_gap_s={self.max_gap_s})",
                key=TIME,
            )

    def read_streams(self, path: Path) -> SyncedStreams:
        """Read and validate every stream of one episode and put them on the camera timeline."""
        path = Path(path)
        meta = self.read_meta(path)
        t_cam, files = self.read_camera(path)
        state, _ = read_table(path / ROBOT_STATE, ROBOT_STATE_COLUMNS)
        hands, _ = read_table(path / XHAND, XHAND_COLUMNS)
        tables = {"robot_state": state, "xhand": hands}
        if (path / MANUS).exists():
            tables["manus"], _ = read_table(path / MANUS, [TIME])
        for table in tables.values():
            check_time(table)

        first, last = 0, len(t_cam)
        for table in tables.values():
            early, late = self._coverage(table, t_cam)
            first, last = max(first, early), min(last, len(t_cam) - late)
        if last - first < 1:
            raise EpisodeReadError(path, "no camera frame is covered by every stream", key=TIME)
        trimmed = (first, len(t_cam) - last)
        t_cam, files = t_cam[first:last], files[first:last]
        for table in tables.values():
            self._check_gaps(table, t_cam)

        t_s = state.time
        poses = {name: sync_poses(state, name, t_cam) for name in POSE_FIELDS}
        head = sync_linear(t_s, state.cols(list(HEAD_COLUMNS)), t_cam)
        base = np.stack(
            [
                np.interp(t_cam, t_s, state.col("base_x")),
                np.interp(t_cam, t_s, state.col("base_y")),
                sync_yaw(t_s, state.col("base_yaw"), t_cam),
            ],
            axis=-1,
        )
        discrete = {}
        for name, table in tables.items():
            for c in table.columns:
                if c.endswith(DISCRETE_SUFFIXES):
                    discrete[f"{name}.{c}"] = sync_nearest(table.time, table.col(c), t_cam)
        t_h = hands.time
        hand_l = sync_linear(t_h, hands.cols(hand_columns("left")), t_cam)
        hand_r = sync_linear(t_h, hands.cols(hand_columns("right")), t_cam)
        manus = {}
        if "manus" in tables:
            m = tables["manus"]
            manus = {
                c: np.interp(t_cam, m.time, m.col(c))
                for c in m.columns
                if c != TIME and not c.endswith(DISCRETE_SUFFIXES)
            }
        rates = {name: _rate(table.time) for name, table in tables.items()}
        rates["camera"] = _rate(t_cam)
        return SyncedStreams(
            t=t_cam,
            poses=poses,
            head=head,
            base_pose=base,
            hand_left=hand_l,
            hand_right=hand_r,
            discrete=discrete,
            manus=manus,
            frames=files,
            trimmed=trimmed,
            rates_hz=rates,
            meta=meta,
        )

    def _episode(self, path: Path, s: SyncedStreams) -> Episode:
        name = str(path)
        # no crop: each half is resized to the view size when it differs
        frames = SideBySideSource(
            jpeg_decoder(s.frames),
            len(s.frames),
            ViewGeometry(crop=None, size=self.view_size),
            cache=16,
        )
        task = self.task if self.task is not None else str(s.meta.get("task", "") or "")
        operator = (
            self.demonstrator_id
            if self.demonstrator_id is not None
            else str(s.meta.get("operator", s.meta.get("demonstrator_id", "")) or "")
        )
        T = len(s.t)
        metadata: dict[str, Any] = {
            "source": "robot",
            "task": task,
            "source_file": name,
            "demonstrator_id": operator,
            "original_length": T,
            "resample_factor": 1.0,
            "alignment": {
                "input_format": "robot_teleop",
                "embodiment": "none",
                "stream_sync": "camera timestamps; vectors linear, rotations SLERP, "
                "discrete nearest, base yaw unwrapped",
                "temporal_resampling": False,
                "relative_actions": "computed",
                "base_actions": "odometry",
                "trimmed_frames": list(s.trimmed),
                "stream_rates_hz": {k: round(v, 3) for k, v in s.rates_hz.items()},
            },
            "time_start": float(s.t[0]),
            "time_end": float(s.t[-1]),
            "teleop_meta": {k: v for k, v in s.meta.items() if k not in ("task", "operator")},
        }
        episode = Episode(
            timestamps=s.t - s.t[0],
            arm_left=s.poses["arm_left"],
            arm_right=s.poses["arm_right"],
            torso=s.poses["torso"],
            hand_left=s.hand_left,
            hand_right=s.hand_right,
            head=s.head,
            images=stereo_views(frames),
            task=task,
            source="robot",
            base_pose=s.base_pose,
            metadata=metadata,
            name=name,
        )
        try:
            episode.validate()
            if self.joint_range_check:  # xhand.csv / head columns logged in degrees
                episode.check_joint_units(margin=self.joint_range_margin)
        except ValueError as exc:
            raise EpisodeReadError(name, str(exc)) from exc
        return episode


def _rate(t: np.ndarray) -> float:
    return float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else float("nan")
