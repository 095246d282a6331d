"""Reader for raw tracker-free human captures (docs/human_capture_format.md) -> aligned `Episode`s.

One episode = one directory with `meta.json`, the poses (`capture.npz`, or `poses.jsonl` as Vuer
streams them) and the ZED Mini side-by-side stereo (`stereo.mp4` or a folder of JPEGs), paired by
capture order. Pipeline per episode:

  validate -> tracking-loss gaps (interpolate <= max_gap_frames; reject or split beyond)
  -> WebXR y-up to z-up -> embodiment alignment (root frame, calibrated torso/arms, head yaw/pitch,
  base pose) + hand retargeting (`alignment.hands`) -> [temporal resampling] -> Episode.

`stage=retargeted_absolute` writes the retargeted absolute trajectories without resampling and
with absolute actions (the evaluation's intermediate stage); `stage=aligned` is the full pipeline.
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dexroam_train import geometry as geo
from dexroam_train import layout
from dexroam_train.data_adapters.alignment.embodiment import (
    BodyAlignment,
    EmbodimentConfig,
    align_body,
    webxr_matrices,
    webxr_to_world,
)
from dexroam_train.data_adapters.alignment.temporal import (
    TargetLength,
    TemporalConfig,
    resample_by_progress,
)
from dexroam_train.data_adapters.episode import LEFT_VIEW, RIGHT_VIEW, Episode
from dexroam_train.data_adapters.reader import EpisodeReadError, discover_dirs

FORMAT_NAME = "dexroam-human-capture"
META_FILE = "meta.json"
NPZ_FILE = "capture.npz"
JSONL_FILE = "poses.jsonl"
VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi")
JPEG_SUFFIXES = (".jpg", ".jpeg")

HAND_JOINTS = (
    "wrist",
    "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip",
    *(f"{f}-finger-{b}" for f in ("index", "middle", "ring", "pinky")
      for b in ("metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip")),
)
"""The 25 WebXR Hand Input joints in spec order (DESIGN 3.2)."""

_SIDE_BODY = ("shoulder", "scapula", "arm-upper", "arm-lower", "hand-wrist-twist", "hand-palm")
_LEG = ("upper-leg", "lower-leg", "foot-ankle-twist", "foot-ankle", "foot-subtalar",
        "foot-transverse", "foot-ball")
BODY_JOINTS = (
    "hips", "spine-lower", "spine-middle", "spine-upper", "chest", "neck", "head",
    *(f"left-{j}" for j in _SIDE_BODY), *(f"right-{j}" for j in _SIDE_BODY),
    *(f"left-{j}" for j in _LEG), *(f"right-{j}" for j in _LEG),
)
"""The 33 WebXR body-tracking joints streamed without the 2 x 25 hand joints (pelvis = hips)."""
assert len(BODY_JOINTS) == 33 and len(HAND_JOINTS) == 25

STREAMS = ("head", "body", "left_hand", "right_hand")
"""Pose streams of a capture and their validity flags `<stream>_valid`."""

Stage = Literal["aligned", "retargeted_absolute"]


def canonical_joint_name(name: str) -> str:
    """Normalize joint-name spellings seen in the wild: the middle metacarpal appears as both
    `middle-finger-metacarpal` and `middle-metacarpal`; tips as `*-tip` and `*-phalanx-tip`."""
    n = str(name).strip().lower().replace("_", "-")
    if "middle-metacarpal" in n:
        n = n.replace("middle-metacarpal", "middle-finger-metacarpal")
    return n.replace("-phalanx-tip", "-tip")


def canonical_hand_joint_name(name: str) -> str:
    """A hand joint name in WebXR Hand Input spelling (`HAND_JOINTS`). Also accepts the WebXR
    Body Tracking spellings of the same joints (`left-hand-index-metacarpal`,
    `left-hand-middle-phalanx-metacarpal`, `left-hand-little-tip`, ...): side prefix dropped,
    `little` = `pinky`, `-finger` inserted."""
    n = re.sub(r"^(left|right)-(hand-)?", "", str(name).strip().lower().replace("_", "-"))
    n = n.replace("little", "pinky").replace("middle-phalanx-metacarpal", "middle-metacarpal")
    n = re.sub(r"^(index|middle|ring|pinky)-(?!finger-)", r"\1-finger-", n)
    return canonical_joint_name(n)


# --------------------------------------------------------------------------- stereo frames
class StereoFrames:
    """Lazy (H, W, 3) RGB frames of one view of a side-by-side stereo recording.

    Per frame: split the SBS image at the horizontal midpoint, center-crop each view to
    `crop` (1280x720 for the ZED Mini's 1920x1080 views; scaled proportionally for other sizes),
    resize to `size` (640x480). Video is decoded sequentially (the writer asks for frames in
    order); each view has its own decoder, so two writer threads never share one.
    """

    def __init__(self, source: Path, frames: list[Path] | None, count: int, view: str,
                 sbs_size: tuple[int, int], crop: tuple[int, int], size: tuple[int, int],
                 name: str):
        self.source, self.files, self.count, self.view = source, frames, count, view
        self.sbs_w, self.sbs_h = sbs_size
        self.crop, self.size, self.name = crop, size, name
        self._lock = threading.Lock()
        self._container = None
        self._iter = None
        self._next = 0
        self._last: tuple[int, np.ndarray] | None = None

    def __len__(self) -> int:
        return self.count

    def _process(self, sbs: np.ndarray, index: int) -> np.ndarray:
        import cv2

        h, w = sbs.shape[:2]
        if (w, h) != (self.sbs_w, self.sbs_h):
            raise EpisodeReadError(self.name, f"stereo frame is {w}x{h}, expected "
                                   f"{self.sbs_w}x{self.sbs_h}", "video size", index)
        half = w // 2
        view = sbs[:, :half] if self.view == "left" else sbs[:, half:2 * half]
        cw = min(half, round(self.crop[0] * half / 1920))
        ch = min(h, round(self.crop[1] * h / 1080))
        x0, y0 = (half - cw) // 2, (h - ch) // 2
        view = view[y0:y0 + ch, x0:x0 + cw]
        return cv2.resize(view, self.size, interpolation=cv2.INTER_AREA)

    def _decode_video(self, index: int) -> np.ndarray:
        import av

        if self._container is None or index < self._next:
            self.close()
            self._container = av.open(str(self.source))
            stream = self._container.streams.video[0]
            stream.thread_type = "AUTO"  # frame + slice threads: sequential decoding is the use
            self._iter = self._container.decode(stream)
            self._next = 0
        frame = None
        while self._next <= index:
            try:
                frame = next(self._iter)
            except StopIteration:
                raise EpisodeReadError(self.name, f"video ended after {self._next} frames",
                                       "video", index) from None
            self._next += 1
        return frame.to_ndarray(format="rgb24")

    def _decode_jpeg(self, index: int) -> np.ndarray:
        import cv2

        data = cv2.imread(str(self.files[index]), cv2.IMREAD_COLOR)
        if data is None:
            raise EpisodeReadError(self.files[index], "cannot decode JPEG", "frames", index)
        return cv2.cvtColor(data, cv2.COLOR_BGR2RGB)

    def __getitem__(self, index: int) -> np.ndarray:
        index = int(index)
        if not 0 <= index < self.count:
            raise IndexError(index)
        with self._lock:
            if self._last is not None and self._last[0] == index:
                return self._last[1]
            sbs = self._decode_jpeg(index) if self.files is not None else self._decode_video(index)
            out = self._process(sbs, index)
            self._last = (index, out)
            return out

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
        self._container, self._iter = None, None

    def __getstate__(self):  # picklable for multiprocessing (decoders are reopened)
        state = self.__dict__.copy()
        state.update(_lock=None, _container=None, _iter=None, _next=0, _last=None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._lock = threading.Lock()


def probe_stereo(episode_dir: Path, meta: dict[str, Any], name: str
                 ) -> tuple[Path, list[Path] | None, int, tuple[int, int]]:
    """Find the stereo recording; return (path, jpeg files or None, frame count, (w, h))."""
    stereo = meta.get("stereo") or {}
    rel = stereo.get("file")
    candidates = [episode_dir / rel] if rel else (
        [p for p in sorted(episode_dir.iterdir()) if p.suffix.lower() in VIDEO_SUFFIXES]
        + [episode_dir / "frames"]
    )
    for path in candidates:
        if path.is_dir():
            files = sorted(p for p in path.iterdir() if p.suffix.lower() in JPEG_SUFFIXES)
            if not files:
                raise EpisodeReadError(path, "no JPEG frames in the folder", "stereo")
            import cv2

            first = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
            if first is None:
                raise EpisodeReadError(files[0], "cannot decode JPEG", "frames", 0)
            return path, files, len(files), (first.shape[1], first.shape[0])
        if path.is_file():
            import av

            try:
                with av.open(str(path)) as c:
                    s = c.streams.video[0]
                    w, h = s.codec_context.width, s.codec_context.height
                    # count packets without decoding (pairing is by capture order)
                    count = sum(1 for p in c.demux(s) if p.size > 0)
            except (av.error.FFmpegError, IndexError) as exc:
                raise EpisodeReadError(path, f"cannot read video: {exc}", "stereo") from exc
            return path, None, count, (w, h)
    raise EpisodeReadError(name, f"no stereo recording found (looked for {[str(c) for c in candidates]})",
                           "stereo")


# --------------------------------------------------------------------------- raw capture
@dataclass
class RawCapture:
    """The recorded streams, matrices still WebXR (T, J, 4, 4), y-up."""

    timestamps: np.ndarray  # (T,)
    head: np.ndarray  # (T, 4, 4)
    body: np.ndarray  # (T, 33, 4, 4) in BODY_JOINTS order
    left_hand: np.ndarray  # (T, 25, 4, 4) in HAND_JOINTS order
    right_hand: np.ndarray
    valid: dict[str, np.ndarray]  # stream -> (T,) bool (flag and finite)
    file: str = "<arrays>"  # the pose file (capture.npz / poses.jsonl), for error messages


def _reorder(names: list[str] | None, canonical: tuple[str, ...], field: str, file: str,
             normalize: Callable[[str], str] = canonical_joint_name) -> np.ndarray:
    """Index array mapping the file's joint order to the canonical order."""
    if names is None:
        return np.arange(len(canonical))
    given = [normalize(n) for n in names]
    missing = [c for c in canonical if c not in given]
    if missing:
        raise EpisodeReadError(file, f"joint names lack {missing}", field)
    return np.array([given.index(c) for c in canonical])


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile/ValueError/OSError for corrupt files
        raise EpisodeReadError(path, f"cannot read npz: {exc}") from exc


def _load_jsonl(path: Path) -> dict[str, np.ndarray]:
    """One JSON object per frame: {"t", "head": [16], "body": [[16]*33], "leftHand": [[16]*25],
    "rightHand": [...], "valid": {"head": bool, ...}} (Vuer BODY_MOVE payload plus t and head)."""
    cols: dict[str, list] = {k: [] for k in ("timestamps", "head", "body", "left_hand", "right_hand")}
    flags: dict[str, list] = {s: [] for s in STREAMS}
    keys = {"head": "head", "body": "body", "left_hand": "leftHand", "right_hand": "rightHand"}
    with open(path) as f:
        for line_no, line in enumerate(f):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                cols["timestamps"].append(float(rec["t"]))
                valid = rec.get("valid") or {}
                for stream, key in keys.items():
                    value = rec.get(key)
                    shape = {"head": (16,), "body": (33, 16)}.get(stream, (25, 16))
                    arr = np.full(shape, np.nan) if value is None else np.asarray(value, float)
                    if arr.shape != shape:
                        raise ValueError(f"{key!r} has shape {arr.shape}, expected {shape}")
                    cols[stream].append(arr)
                    flags[stream].append(bool(valid.get(stream, value is not None)))
            except (ValueError, KeyError, TypeError) as exc:
                raise EpisodeReadError(path, f"bad record: {exc}", "line", line_no) from exc
    out = {k: np.asarray(v, dtype=np.float64) for k, v in cols.items()}
    out.update({f"{s}_valid": np.asarray(v, dtype=bool) for s, v in flags.items()})
    return out


def load_raw_capture(episode_dir: Path, meta: dict[str, Any]) -> RawCapture:
    """Read and shape-check the pose streams of one capture (no alignment yet)."""
    npz, jsonl = episode_dir / NPZ_FILE, episode_dir / JSONL_FILE
    src = npz if npz.is_file() else jsonl
    if not src.is_file():
        raise EpisodeReadError(episode_dir, f"neither {NPZ_FILE} nor {JSONL_FILE} found", "poses")
    data = _load_npz(src) if src == npz else _load_jsonl(src)
    return raw_capture_from_arrays(data, meta, str(src), str(episode_dir / META_FILE))


def raw_capture_from_arrays(data: dict[str, np.ndarray], meta: dict[str, Any], file: str = "<arrays>",
                            meta_file: str = "<meta>") -> RawCapture:
    """Shape-check in-memory capture arrays (the npz keys) and parse the column-major matrices."""
    for key in ("timestamps", *STREAMS):
        if key not in data:
            raise EpisodeReadError(file, "missing array", key)
    t = np.asarray(data["timestamps"], dtype=np.float64)
    if t.ndim != 1 or len(t) < 2:
        raise EpisodeReadError(file, f"expected shape (T,) with T >= 2, got {t.shape}", "timestamps")
    T = len(t)
    body_names = meta.get("body_joint_names")
    hand_names = meta.get("hand_joint_names")
    n_body = len(body_names) if body_names else 33
    shapes = {"head": (T, 16), "body": (T, n_body, 16), "left_hand": (T, 25 if not hand_names
              else len(hand_names), 16), "right_hand": (T, 25 if not hand_names else len(hand_names), 16)}
    for key, shape in shapes.items():
        shp = np.shape(data[key])
        if shp[:1] != (T,):
            raise EpisodeReadError(file, f"has {shp[0] if shp else 0} frames but timestamps has {T}",
                                   key)
        if shp != shape:
            raise EpisodeReadError(file, f"shape {shp}, expected {shape} (16-float column-major "
                                   "matrices)", key)
    bad = ~np.isfinite(t)
    if bad.any():
        raise EpisodeReadError(file, "NaN/inf timestamp", "timestamps", int(np.argmax(bad)))
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0)) + 1
        raise EpisodeReadError(file, f"timestamps not strictly increasing ({t[i - 1]:.6f} -> "
                               f"{t[i]:.6f})", "timestamps", i)

    body_idx = _reorder(body_names, BODY_JOINTS, "body_joint_names", meta_file)
    hand_idx = _reorder(hand_names, HAND_JOINTS, "hand_joint_names", meta_file,
                        canonical_hand_joint_name)

    def take(key: str, idx: np.ndarray) -> np.ndarray:
        a = np.asarray(data[key])
        # a view when the file is already in canonical order (no copy of a long capture)
        return a if np.array_equal(idx, np.arange(a.shape[1])) else a[:, idx]

    mats = {
        "head": webxr_matrices(data["head"]),
        "body": webxr_matrices(take("body", body_idx)),
        "left_hand": webxr_matrices(take("left_hand", hand_idx)),
        "right_hand": webxr_matrices(take("right_hand", hand_idx)),
    }
    used = {"head": slice(None), "body": [BODY_JOINTS.index("hips"), BODY_JOINTS.index("chest")],
            "left_hand": slice(None), "right_hand": slice(None)}
    valid = {}
    for s in STREAMS:
        flag = np.asarray(data.get(f"{s}_valid", np.ones(T, bool))).astype(bool).reshape(-1)
        if flag.shape != (T,):
            raise EpisodeReadError(file, f"shape {flag.shape}, expected ({T},)", f"{s}_valid")
        m = mats[s] if s != "head" else mats[s][:, None]
        m = m[:, used[s]] if s == "body" else m
        valid[s] = flag & np.isfinite(m).all(axis=(1, 2, 3))
        if s.endswith("_hand"):
            # a lost hand often arrives as zeros/coincident joints with the flag still set
            with np.errstate(invalid="ignore"):
                valid[s] &= ~degenerate_hand_frames(m)
    return RawCapture(t, mats["head"], mats["body"], mats["left_hand"], mats["right_hand"], valid,
                      file)


# --------------------------------------------------------------------------- tracking loss
def invalid_runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (first, last) frame ranges where `valid` is False."""
    v = np.concatenate([[True], np.asarray(valid, bool), [True]])
    d = np.diff(v.astype(np.int8))
    starts, stops = np.flatnonzero(d == -1), np.flatnonzero(d == 1)
    return [(int(a), int(b) - 1) for a, b in zip(starts, stops)]


def fill_gaps(poses: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill invalid frames of (T, [J,] 4, 4) poses: positions linear, rotations SLERP between the
    neighbouring valid frames, the nearest valid frame held before the first/after the last.
    Only the lost frames and their two neighbours are touched (cheap for long captures)."""
    poses = np.array(poses, dtype=np.float64, copy=True)
    valid = np.asarray(valid, bool)
    if valid.all():
        return poses
    good = np.flatnonzero(valid)
    if len(good) == 0:
        raise ValueError("no valid frame to interpolate from")
    bad = np.flatnonzero(~valid)
    pos = np.searchsorted(good, bad)
    a = good[np.clip(pos - 1, 0, len(good) - 1)]  # previous valid frame (or the first valid)
    b = good[np.clip(pos, 0, len(good) - 1)]  # next valid frame (or the last valid)
    w = np.where(b > a, (bad - a) / np.maximum(b - a, 1), 0.0)
    Pa, Pb = poses[a], poses[b]  # (N, [J,] 4, 4)
    wj = w.reshape((-1,) + (1,) * (poses.ndim - 3))
    out = np.empty_like(Pa)
    out[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
    out[..., :3, 3] = (1.0 - wj[..., None]) * Pa[..., :3, 3] + wj[..., None] * Pb[..., :3, 3]
    out[..., :3, :3] = geo.slerp_between(Pa[..., :3, :3], Pb[..., :3, :3],
                                         np.broadcast_to(wj, Pa.shape[:-2]))
    poses[bad] = out
    return poses


def _check_rotations(m: np.ndarray, valid: np.ndarray, file: str, field: str, offset: int = 0) -> None:
    """Rotation blocks of tracked frames must be orthonormal (a zeroed matrix is not a pose).
    `offset`: the file frame of m[0] (a split piece), so errors name frames of the file."""
    R = m[..., :3, :3]
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3))
    err = err.max(axis=tuple(range(1, err.ndim)))
    bad = (err > 1e-2) & valid
    if bad.any():
        frames = np.flatnonzero(bad) + offset
        raise EpisodeReadError(file, f"rotation is not orthonormal on {len(frames)} frame(s), "
                               f"first {frames[0]}, last {frames[-1]}", field, int(frames[0]))


MIN_HAND_SPREAD = 5e-3  # m: all 25 joints closer than this to their centroid = degenerate


def degenerate_hand_frames(joints: np.ndarray, min_spread: float = MIN_HAND_SPREAD) -> np.ndarray:
    """(T,) True where the hand keypoints collapse (all joints (nearly) coincident, e.g. zeros)."""
    p = joints[..., :3, 3]
    spread = np.linalg.norm(p - p.mean(axis=1, keepdims=True), axis=-1).max(axis=1)
    return spread < min_spread


def check_hand_keypoints(joints: np.ndarray, file: str, field: str,
                         min_spread: float = MIN_HAND_SPREAD, offset: int = 0) -> None:
    """Degenerate hand keypoints cannot be retargeted: raise naming the frames. (The reader
    treats such frames as tracking loss first; this guards what reaches the retargeter.)"""
    bad = degenerate_hand_frames(joints, min_spread)
    if bad.any():
        frames = np.flatnonzero(bad) + offset
        raise EpisodeReadError(file, f"degenerate hand keypoints (all 25 joints within "
                               f"{min_spread * 1000:.0f} mm) on {len(frames)} frame(s), frames "
                               f"{frames[0]}-{frames[-1]}", field, int(frames[0]))


# --------------------------------------------------------------------------- alignment steps
_HIPS_CHEST = [BODY_JOINTS.index("hips"), BODY_JOINTS.index("chest")]


def world_stream(raw: RawCapture, stream: str, config: EmbodimentConfig, frames: slice = slice(None),
                 name: str = "", joints: list[int] | None = None) -> np.ndarray:
    """One pose stream (optionally some joints) checked, gap-filled and in the z-up world."""
    m = getattr(raw, stream)[frames]
    if joints is not None:
        m = m[:, joints]
    valid = raw.valid[stream][frames]
    _check_rotations(m, valid, name, stream, offset=frames.start or 0)
    try:
        return webxr_to_world(fill_gaps(m, valid), config)
    except ValueError as exc:
        raise EpisodeReadError(name, str(exc), stream, frames.start or 0) from exc


def align_capture_body(raw: RawCapture, config: EmbodimentConfig, frames: slice = slice(None),
                       name: str = "") -> BodyAlignment:
    """The body path of one capture (no video, no hands): headset, pelvis and chest, and the hand
    wrist joints -> root frame, base pose, torso, arm EE poses, head yaw/pitch."""
    body = world_stream(raw, "body", config, frames, name, _HIPS_CHEST)
    try:
        return align_body(
            pelvis=body[:, 0],
            chest=body[:, 1],
            head=world_stream(raw, "head", config, frames, name),
            wrist_left=world_stream(raw, "left_hand", config, frames, name, [0])[:, 0],
            wrist_right=world_stream(raw, "right_hand", config, frames, name, [0])[:, 0],
            config=config,
        )
    except ValueError as exc:
        start = frames.start or 0
        where = f" (frames counted from file frame {start}, where this piece starts)" if start else ""
        raise EpisodeReadError(name, f"{exc}{where}", "body") from exc


def capture_hand_joints(raw: RawCapture, side: str, config: EmbodimentConfig,
                        frames: slice = slice(None), name: str = "") -> np.ndarray:
    """(T, 25, 4, 4) gap-filled WebXR hand joints of one side in the z-up world (retargeter input)."""
    field = f"{side}_hand"
    joints = world_stream(raw, field, config, frames, name)
    check_hand_keypoints(joints, name, field, offset=frames.start or 0)
    return joints


# --------------------------------------------------------------------------- the reader
RetargeterFactory = Callable[[str], Any]
"""side ("left" | "right") -> object with retarget_sequence(joints (T,25,4,4), valid (T,)) -> (T,12)."""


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


_RETARGETERS: dict[str, dict[str, Any]] = {}  # hands config (JSON) -> {side: HandRetargeter}


def default_retargeter_factory(hands: str | dict | None = "xhand") -> RetargeterFactory:
    """The project's dex-retargeting XHand retargeters (alignment.hands), imported lazily and
    built once per process and config (building loads the URDF and the optimizers, seconds);
    every `retarget_sequence` call warm-starts afresh, so reuse across episodes is safe."""

    def make(side: str):
        cfg = load_hands_config(hands)
        key = json.dumps(cfg, sort_keys=True, default=str)
        if key not in _RETARGETERS:
            from dexroam_train.data_adapters.alignment.hands import build_hand_retargeters

            _RETARGETERS[key] = build_hand_retargeters(cfg)
        return _RETARGETERS[key][side]

    return make


class HumanCaptureReader:
    """`EpisodeReader` for raw human captures (see module docstring and the format doc)."""

    source = "human"

    def __init__(
        self,
        task: str | None = None,
        stage: Stage = "aligned",
        action_mode: str | None = None,
        embodiment: str | dict | EmbodimentConfig = "s1",
        temporal: dict | TemporalConfig | None = None,
        max_gap_frames: int = 5,
        on_long_gap: Literal["reject", "split"] = "reject",
        min_episode_frames: int = 10,
        stereo_size: tuple[int, int] | None = (3840, 1080),
        crop_size: tuple[int, int] = (1280, 720),
        image_size: tuple[int, int] = (layout.IMAGE_WIDTH, layout.IMAGE_HEIGHT),
        hands: str | dict | None = "xhand",
        retargeter: RetargeterFactory | None = None,
        demonstrator_id: str | None = None,
        workers: int = 1,
        default_task: str | None = None,
    ):
        # what a worker process needs to build the same reader (see `workers`)
        self._init_kwargs = {k: v for k, v in locals().items() if k not in ("self", "workers")}
        if stage not in ("aligned", "retargeted_absolute"):
            raise ValueError(f"stage must be 'aligned' or 'retargeted_absolute', got {stage!r}")
        if on_long_gap not in ("reject", "split"):
            raise ValueError(f"on_long_gap must be 'reject' or 'split', got {on_long_gap!r}")
        self.task, self.stage = task or None, stage
        # The converter's `action_mode` reaches the reader through the source config
        # (${action_mode}); the converter writes the reader's `action_mode`. The
        # retargeted-absolute stage has absolute actions by definition, whatever was passed.
        if action_mode not in (None, "relative", "absolute"):
            raise ValueError(f"action_mode must be 'relative' or 'absolute', got {action_mode!r}")
        self.action_mode = "absolute" if stage == "retargeted_absolute" else (action_mode or "relative")
        if isinstance(embodiment, EmbodimentConfig):
            self.embodiment = embodiment
        elif isinstance(embodiment, dict):
            self.embodiment = EmbodimentConfig.from_dict(dict(embodiment))
        else:
            self.embodiment = EmbodimentConfig.load(str(embodiment))
        tc = temporal if isinstance(temporal, TemporalConfig) else TemporalConfig.from_dict(
            dict(temporal) if temporal is not None else None)
        if stage == "retargeted_absolute":
            tc = TemporalConfig(enabled=False)
        self.temporal = tc
        self.target_length = TargetLength(tc) if tc.enabled else None
        self.max_gap_frames = int(max_gap_frames)
        self.on_long_gap = on_long_gap
        self.min_episode_frames = int(min_episode_frames)
        self.stereo_size = tuple(stereo_size) if stereo_size is not None else None
        self.crop_size = tuple(int(v) for v in crop_size)
        self.image_size = tuple(int(v) for v in image_size)
        self.hands = hands
        self.retargeter_factory = retargeter or default_retargeter_factory(hands)
        self.demonstrator_id = demonstrator_id
        self.default_task = default_task or None
        if retargeter is not None and int(workers) > 1:
            raise ValueError("workers > 1 needs the default (dex-retargeting) retargeter")
        self.workers = max(1, int(workers))
        self._pending: list[Path] = []
        self._futures: dict[Path, Any] = {}
        self._pool = None

    # -- protocol
    def discover(self, inputs: list[Path]) -> list[Path]:
        """Episode directories (holding meta.json) among `inputs` (dirs searched recursively;
        an episode dir or its meta.json may be named directly)."""
        found = discover_dirs(inputs, META_FILE, what=f"capture episodes ({META_FILE})")
        self._pending = [p.resolve() for p in found]  # read-ahead order for workers > 1
        return found

    def read(self, path: Path) -> list[Episode]:
        """Read, validate and align one capture (one episode, or several when split).

        With `workers > 1` the episodes named by the last `discover` are read ahead in that many
        worker processes (alignment and hand retargeting are CPU-bound and per-episode), while
        the caller (the converter) encodes the previous one; results come back in order."""
        if self.workers > 1:
            return self._read_ahead(Path(path))
        return self._read_one(Path(path))

    def _read_ahead(self, path: Path) -> list[Episode]:
        import concurrent.futures as cf
        import multiprocessing as mp

        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                self.workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                initargs=(self._init_kwargs,))
        key = path.resolve()
        # keep the pool busy: the requested episode first, then the next ones in discover order
        order = [key] + [p for p in self._pending if p != key]
        for p in order[: self.workers + 1]:
            if p not in self._futures:
                self._futures[p] = self._pool.submit(_worker_read, str(p))
        self._pending = [p for p in self._pending if p != key]
        result = self._futures.pop(key).result()
        if not self._pending and not self._futures:
            self.close()
        if isinstance(result, tuple):  # an EpisodeReadError from the worker, re-raised here
            file, reason, field, frame = result
            raise EpisodeReadError(file, reason, field, frame)
        return result

    def close(self) -> None:
        """Stop the worker processes (also done after the last discovered episode)."""
        if self._pool is not None:
            for f in self._futures.values():
                f.cancel()
            self._futures.clear()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state.update(_pool=None, _futures={}, _pending=[])
        return state

    def _read_one(self, path: Path) -> list[Episode]:
        if path.name == META_FILE:
            path = path.parent
        meta = self._meta(path)
        raw = load_raw_capture(path, meta)
        name = str(path)
        video, files, count, sbs = probe_stereo(path, meta, name)
        T = len(raw.timestamps)
        if count != T:
            raise EpisodeReadError(video, f"pose/frame count mismatch: {T} pose frames, {count} "
                                   "stereo frames (paired by capture order)", "stereo")
        expected = self.stereo_size or tuple(meta.get("stereo", {}).get("size") or sbs)
        if tuple(sbs) != tuple(expected):
            raise EpisodeReadError(video, f"wrong video size {sbs[0]}x{sbs[1]}, expected "
                                   f"{expected[0]}x{expected[1]} side-by-side", "video size")
        segments = self._segments(raw, raw.file)
        episodes = []
        for k, (a, b) in enumerate(segments):
            frames = {
                view: StereoFrames(video, files, count, side, sbs, self.crop_size, self.image_size, name)
                for view, side in ((LEFT_VIEW, "left"), (RIGHT_VIEW, "right"))
            }
            ep = self._episode(raw, a, b, frames, meta, path, k, len(segments))
            episodes.append(ep)
        return episodes

    # -- steps
    def _meta(self, path: Path) -> dict[str, Any]:
        mfile = path / META_FILE
        try:
            meta = json.loads(mfile.read_text())
        except FileNotFoundError:
            raise EpisodeReadError(mfile, "missing") from None
        except json.JSONDecodeError as exc:
            raise EpisodeReadError(mfile, f"invalid JSON: {exc}", "meta", exc.lineno) from exc
        if not isinstance(meta, dict):
            raise EpisodeReadError(mfile, "must be a JSON object", "meta")
        if meta.get("format", FORMAT_NAME) != FORMAT_NAME:
            raise EpisodeReadError(mfile, f"format {meta.get('format')!r} is not {FORMAT_NAME!r}",
                                   "format")
        return meta

    def _segments(self, raw: RawCapture, name: str) -> list[tuple[int, int]]:
        """Frame ranges [a, b) to keep: the whole capture, or the pieces between long gaps."""
        T = len(raw.timestamps)
        long_gaps: list[tuple[int, int, str]] = []
        for s in STREAMS:
            for a, b in invalid_runs(raw.valid[s]):
                if b - a + 1 > self.max_gap_frames:
                    long_gaps.append((a, b, s))
        if not long_gaps:
            return [(0, T)]
        if self.on_long_gap == "reject":
            a, b, s = min(long_gaps)
            raise EpisodeReadError(
                name, f"tracking lost (flag false, NaN/inf"
                f"{' or degenerate keypoints' if s.endswith('_hand') else ''}) for {b - a + 1} "
                f"frames (frames {a}-{b}), more than "
                f"max_gap_frames={self.max_gap_frames}; set on_long_gap=split to keep the rest",
                s, a)
        drop = np.zeros(T, bool)
        for a, b, _ in long_gaps:
            drop[a:b + 1] = True
        keep = [(a, b + 1) for a, b in invalid_runs(drop)]  # runs of "not dropped"
        keep = [(a, b) for a, b in keep if b - a >= self.min_episode_frames]
        if not keep:
            raise EpisodeReadError(name, f"no piece of at least min_episode_frames="
                                   f"{self.min_episode_frames} frames between tracking-loss gaps "
                                   f"{[(a, b) for a, b, _ in long_gaps]}", "valid")
        return keep

    def _episode(self, raw: RawCapture, a: int, b: int, frames: dict, meta: dict, path: Path,
                 piece: int, pieces: int) -> Episode:
        name = str(path)
        cfg = self.embodiment
        sl = slice(a, b)
        valid = {s: raw.valid[s][sl] for s in STREAMS}
        gaps = {s: [[a + x, a + y] for x, y in invalid_runs(v)] for s, v in valid.items()}
        aligned = align_capture_body(raw, cfg, sl, name)
        hands = {}
        for side in ("left", "right"):
            joints = capture_hand_joints(raw, side, cfg, sl, name)
            retargeter = self.retargeter_factory(side)
            # gaps are already filled, so every frame is valid for the retargeter
            q = np.asarray(retargeter.retarget_sequence(joints, np.ones(b - a, dtype=bool)),
                           dtype=np.float64)
            if q.shape != (b - a, 12):
                raise EpisodeReadError(name, f"retargeter returned shape {q.shape}, expected "
                                       f"{(b - a, 12)}", f"{side}_hand")
            hands[side] = np.clip(q, layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1])

        # reader task > meta.json task > the converter's task=... (default_task)
        task = self.task or str(meta.get("task") or "") or (self.default_task or "")
        demonstrator = self.demonstrator_id or meta.get("demonstrator_id")
        ts = raw.timestamps[sl]
        images = frames if (a, b) == (0, len(raw.timestamps)) else {
            k: _Window(v, a, b) for k, v in frames.items()}
        alignment = {
            "stage": self.stage,
            "action_mode": self.action_mode,
            "embodiment": cfg.name,
            "embodiment_config": cfg.to_dict(),
            "hand_retargeter": type(retargeter).__module__ + "." + type(retargeter).__qualname__,
            "hands": self.hands if isinstance(self.hands, str) else "custom",
            "hands_config": load_hands_config(self.hands),
            "max_gap_frames": self.max_gap_frames,
            "on_long_gap": self.on_long_gap,
            "gaps_filled": {s: g for s, g in gaps.items() if g},
            "head_clipped_frames": aligned.head_clipped,
            "frames": [a, b],
            "piece": piece,
            "pieces": pieces,
            "temporal": {"enabled": False},
        }
        episode = Episode(
            timestamps=ts - ts[0] if pieces > 1 else ts,
            arm_left=aligned.arm_left,
            arm_right=aligned.arm_right,
            torso=aligned.torso,
            hand_left=hands["left"],
            hand_right=hands["right"],
            head=aligned.head,
            images=images,
            task=task,
            source=self.source,
            base_pose=aligned.base_pose,
            metadata={
                "source": self.source,
                "task": task,
                "source_file": name,
                "demonstrator_id": demonstrator,
                "original_length": b - a,
                "resample_factor": 1.0,
                "alignment": alignment,
            },
            name=name if pieces == 1 else f"{name}[{a}:{b}]",
        )
        if self.target_length is not None:
            total = len(raw.timestamps)
            n_r = self.target_length(task, total)
            if pieces > 1:
                # a piece covers only part of the demonstration: give it its share of the whole
                # task's N_r (the progress grid assumes a trajectory spans the task), not all of it
                n_r = max(2, int(round(n_r * (b - a) / total)))
            episode = resample_by_progress(episode, n_r, fps=self.target_length.fps)
            # the settings that chose N_r, without clobbering what was done (target_length, fps)
            done = episode.metadata["alignment"]["temporal"]
            done.update({k: v for k, v in vars(self.temporal).items() if k not in done})
        try:
            episode.validate()
        except ValueError as exc:
            raise EpisodeReadError(name, str(exc)) from exc
        return episode


_WORKER_READER: HumanCaptureReader | None = None


def _worker_init(kwargs: dict[str, Any]) -> None:
    global _WORKER_READER
    _WORKER_READER = HumanCaptureReader(**kwargs)


def _worker_read(path: str) -> list[Episode] | tuple:
    assert _WORKER_READER is not None
    try:
        return _WORKER_READER.read(Path(path))
    except EpisodeReadError as exc:  # its constructor signature does not survive pickling
        return (exc.file, exc.reason, exc.key, exc.frame)


class _Window:
    """Frames [a, b) of a frame source (one piece of a split capture)."""

    def __init__(self, frames, a: int, b: int):
        self.frames, self.a, self.b = frames, a, b

    def __len__(self) -> int:
        return self.b - self.a

    def __getitem__(self, index: int) -> np.ndarray:
        if not 0 <= int(index) < len(self):
            raise IndexError(index)
        return self.frames[self.a + int(index)]

    def close(self) -> None:
        self.frames.close()
