"""Simulated DexRoam recorder captures (docs/human_capture_format.md) from a task motion.

`write_recorder_capture` writes what the DexRoam recorder stores (z-up world, each joint in its
stored axes, side-by-side JPEGs with the recorder's colour quirk), inverting the default
embodiment constants, so that alignment recovers `TaskMotion.in_root(...)` for torso and arms,
the head yaw/pitch, and the base pose relative to the first frame (the chassis).
`generate_human_captures` writes a folder of them, varying the demonstrator.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexroam_train.data_adapters.synthetic.human_hands import webxr_hand_joints
from dexroam_train.data_adapters.synthetic.keyframes import SIDE_SIGN, SIDES
from dexroam_train.data_adapters.synthetic.motion import TaskMotion, simulate_task_motion
from dexroam_train.data_adapters.synthetic.performer import DemonstratorParams
from dexroam_train.data_adapters.synthetic.tasks import TASK_TEXT

_LEG_NAMES = (
    "upper-leg",
    "lower-leg",
    "foot-ankle-twist",
    "foot-ankle",
    "foot-subtalar",
    "foot-transverse",
    "foot-ball",
)


# Ground truth -> what the DexRoam recorder stores (z-up world, x forward, y left; see
# alignment.embodiment for the inverse): the root frame R_H = R_gt A, so a body joint whose robot
# link has world rotation R_link is stored as R_link (C K)^T, the hips so that their local z is
# the forward axis, the headset in the link convention (x view, y left, z up).
_HIPS_FROM_LINK = np.array(
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
)  # A: local z = x_link
# hand link (x palmar, y pinky-left/thumb-right, z along the fingers) in the EE link's axes
_HAND_LINK_IN_EE = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# native WebXR wrist axes (X thumb-left/away-right, Y back of the hand, -Z along the fingers)
# -> hand link axes: x = -Y, y = -X, z = -Z
_HAND_LINK_FROM_WEBXR = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
BODY_JOINT_NAMES = (
    "hips",
    "spine-lower",
    "spine-middle",
    "spine-upper",
    "chest",
    "neck",
    "head",
    "left-shoulder",
    "left-scapula",
    "left-arm-upper",
    "left-arm-lower",
    "left-hand-wrist-twist",
    "right-shoulder",
    "right-scapula",
    "right-arm-upper",
    "right-arm-lower",
    "right-hand-wrist-twist",
    "left-hand-palm",
    "right-hand-palm",
    "left-upper-leg",
    "left-lower-leg",
    "left-foot-ankle-twist",
    "left-foot-ankle",
    "left-foot-subtalar",
    "left-foot-transverse",
    "left-foot-ball",
    "right-upper-leg",
    "right-lower-leg",
    "right-foot-ankle-twist",
    "right-foot-ankle",
    "right-foot-subtalar",
    "right-foot-transverse",
    "right-foot-ball",
)
"""The recorder's body joint order (`body/joint_names`)."""


def _noisy(T: np.ndarray, rng: np.random.Generator, pos: float, rot: float) -> np.ndarray:
    if pos <= 0 and rot <= 0:
        return T
    out = np.array(T, copy=True)
    lead = T.shape[:-2]
    out[..., :3, 3] += rng.normal(0.0, pos, size=lead + (3,))
    dR = Rotation.from_rotvec(rng.normal(0.0, rot, size=(int(np.prod(lead)), 3))).as_matrix()
    out[..., :3, :3] = dR.reshape(lead + (3, 3)) @ out[..., :3, :3]
    return out


def _dropouts(
    T: int, fps: float, params: DemonstratorParams, rng: np.random.Generator
) -> np.ndarray:
    """(T,) validity with random short tracking-loss gaps (never the first or last frame)."""
    valid = np.ones(T, bool)
    n = rng.poisson(params.dropout_rate * T / fps) if params.dropout_rate > 0 else 0
    for _ in range(n):
        length = int(rng.integers(1, params.dropout_max_frames + 1))
        start = int(rng.integers(1, max(2, T - length - 1)))
        if valid[max(0, start - 1) : start + length + 1].all():  # gaps never touch
            valid[start : start + length] = False
    return valid


def _with_rotation(T: np.ndarray, R: np.ndarray) -> np.ndarray:
    out = np.array(T, dtype=np.float64, copy=True)
    out[..., :3, :3] = out[..., :3, :3] @ R
    return out


HandTracks = dict[str, tuple[np.ndarray, np.ndarray]]
"""Per side: the hand link's world poses (T, 4, 4) and the 25 WebXR hand joints in the hand-link
frame (T, 25, 3), e.g. measured on a simulated hand."""


def recorder_poses(
    motion: TaskMotion,
    params: DemonstratorParams | None = None,
    rng: np.random.Generator | int | None = None,
    embodiment: Any = None,
    hands: HandTracks | None = None,
) -> dict[str, np.ndarray]:
    """The recorder's pose datasets for a task motion: head (T, 4, 4), body (T, 33, 4, 4) in
    `BODY_JOINT_NAMES` order, left/right hand (T, 25, 4, 4), world frame, float64; tracking
    noise per `params`, lost frames (dropouts) as NaN matrices. `hands` gives the hands' tracks
    instead of the parametric hand skeleton at the motion's grasp closure."""
    from dexroam_train.data_adapters.alignment.embodiment import EmbodimentConfig
    from dexroam_train.data_adapters.alignment.hands import hand_matrices_from_keypoints

    params = params or DemonstratorParams()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    comps = EmbodimentConfig.resolve(embodiment).components
    streams = {"head": np.array(motion.head, dtype=np.float64), "body": _body_joints(motion, comps)}
    for side in SIDES:
        if hands is None:
            streams[f"{side}_hand"] = _hand_joints(motion, side, params.hand_scale)
        else:
            hand_link, keypoints = hands[side]
            streams[f"{side}_hand"] = hand_matrices_from_keypoints(keypoints, side, hand_link)
    for name, clean in list(streams.items()):
        m = _noisy(clean, rng, params.position_noise, params.rotation_noise)
        m[~_dropouts(len(motion), motion.fps, params, rng)] = np.nan
        streams[name] = m
    return streams


def _body_joints(motion: TaskMotion, comps: dict[str, Any]) -> np.ndarray:
    """(T, 33, 4, 4) body joints in the recorder's stored axes: hips, spine and chest from the
    pelvis and chest, arm joints along shoulder -> wrist, legs below the pelvis."""
    idx = {n: i for i, n in enumerate(BODY_JOINT_NAMES)}
    pelvis = _with_rotation(motion.pelvis, _HIPS_FROM_LINK)
    chest = _with_rotation(motion.chest, comps["torso"].link_rotation.T)
    body = np.repeat(pelvis[:, None], len(BODY_JOINT_NAMES), axis=1)
    for name, w in {"spine-lower": 0.25, "spine-middle": 0.5, "spine-upper": 0.75}.items():
        body[:, idx[name], :3, 3] = (1 - w) * pelvis[:, :3, 3] + w * chest[:, :3, 3]
    body[:, idx["chest"]] = chest
    body[:, idx["neck"]] = chest
    body[:, idx["neck"], :3, 3] = 0.5 * (chest[:, :3, 3] + motion.head[:, :3, 3])
    body[:, idx["head"]] = motion.head
    for side in SIDES:
        ee = getattr(motion, f"wrist_{side}")
        twist = _with_rotation(ee, comps[f"arm_{side}"].link_rotation.T)
        shoulder = chest[:, :3, 3] + motion.root[:, :3, 1] * SIDE_SIGN[side] * 0.18
        for name, w in (
            ("shoulder", 0.0),
            ("scapula", 0.0),
            ("arm-upper", 0.1),
            ("arm-lower", 0.5),
            ("hand-wrist-twist", 1.0),
            ("hand-palm", 1.0),
        ):
            j = idx[f"{side}-{name}"]
            body[:, j] = twist if w >= 1.0 else chest
            body[:, j, :3, 3] = (1 - w) * shoulder + w * ee[:, :3, 3]
        for k, name in enumerate(_LEG_NAMES):
            j = idx[f"{side}-{name}"]
            foot = pelvis[:, :3, 3] + motion.root[:, :3, 1] * SIDE_SIGN[side] * 0.1
            body[:, j, :3, 3] = foot * np.array([1.0, 1.0, 1.0 - (k + 1) / len(_LEG_NAMES)])
    return body


def _hand_joints(motion: TaskMotion, side: str, hand_scale: float) -> np.ndarray:
    """(T, 25, 4, 4) world hand joints of `side`: the hand skeleton at the motion's grasp
    closure, placed at the wrist."""
    from dexroam_train.data_adapters.alignment.hands import hand_matrices_from_keypoints

    local = webxr_hand_joints(getattr(motion, f"grasp_{side}"), side, hand_scale)
    keypoints = local[:, :, :3, 3] @ _HAND_LINK_FROM_WEBXR.T
    hand_link = _with_rotation(getattr(motion, f"wrist_{side}"), _HAND_LINK_IN_EE)
    return hand_matrices_from_keypoints(keypoints, side, hand_link)


def _stereo_image(i: int, n: int, w: int, h: int, head_yaw: float) -> np.ndarray:
    """A cheap, deterministic side-by-side RGB frame: per-view gradient (red across, green down,
    blue with time) plus a bar that moves with the head yaw (right view shifted by a disparity)."""
    half = w // 2
    x = np.arange(half)
    view = np.empty((h, half, 3), np.uint8)
    view[..., 0] = (x * 255 // max(half - 1, 1))[None, :]
    view[..., 1] = (np.arange(h) * 255 // max(h - 1, 1))[:, None]
    view[..., 2] = int(255 * i / max(n - 1, 1))
    img = np.concatenate([view, view], axis=1)
    for v in range(2):
        bar = int((0.5 - head_yaw / 3.0) * half) - v * max(2, half // 40)
        img[:, v * half + max(0, bar - half // 30) : v * half + max(0, bar + half // 30)] = 255
    return img


ZED_RESOLUTIONS = {
    "VGA": (672, 376),
    "HD720": (1280, 720),
    "HD1080": (1920, 1080),
    "HD2K": (2208, 1242),
}
"""Per-eye (W, H) of the ZED Mini modes (`meta/zed_res`)."""


def write_recorder_capture(
    path: str | Path,
    motion: TaskMotion,
    params: DemonstratorParams | None = None,
    rng: np.random.Generator | int | None = None,
    image_size: tuple[int, int] = (3840, 1080),
    mode: str = "jpeg",
    distinct_frames: int | None = None,
    missing_frames: int = 0,
    capture_status: str = "stopped",
    start_ns: int = 1_760_000_000_000_000_000,
    embodiment: Any = None,
    hands: HandTracks | None = None,
    frames: np.ndarray | None = None,
) -> Path:
    """Write one capture in the recorder's HDF5 schema (docs/human_capture_format.md) from a task
    motion, and its ground truth beside it (`<stem>.gt.npz`, `TaskMotion.save`).

    image_size: side-by-side (W, H) (3840x1080 = HD1080). mode: "jpeg" (SBS JPEGs with the
    recorder's colour quirk) or "raw" (frame_rgb_u8). distinct_frames: render and encode only that
    many different frames and cycle them (fast long captures for the benchmark). missing_frames:
    drop that many stereo frames (failed grabs) from the middle. hands: the hands' tracks
    (`HandTracks`) instead of the parametric skeleton. frames: (T, H, 2W, 3) RGB side-by-side
    views to store (e.g. rendered from a simulated head) instead of the drawn test pattern; they
    set image_size."""
    import h5py

    if mode not in ("jpeg", "raw"):
        raise ValueError(f"mode must be 'jpeg' or 'raw', got {mode!r}")
    if frames is not None:
        if frames.ndim != 4 or frames.shape[0] != len(motion) or frames.shape[-1] != 3:
            raise ValueError(f"frames: expected ({len(motion)}, H, 2W, 3), got {frames.shape}")
        image_size = (int(frames.shape[2]), int(frames.shape[1]))
    params = params or DemonstratorParams()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    T = len(motion)
    poses = recorder_poses(motion, params, rng, embodiment, hands)
    wall, mono = _sample_clocks(motion, rng, start_ns)
    keep = np.ones(T, bool)
    if missing_frames:
        keep[np.linspace(T // 4, 3 * T // 4, missing_frames).astype(int)] = False
    zed_frames = np.flatnonzero(keep)
    with h5py.File(path, "w") as f:
        _write_meta(f, mode, image_size, motion.fps, capture_status)
        _write_pose_streams(f, poses, wall, mono)
        _write_stereo(f, mode, image_size, motion, zed_frames, wall, mono, distinct_frames, frames)
        _write_stats(f, T, len(zed_frames), capture_status)
    motion.save(path.with_name(path.name.split(".")[0] + ".gt.npz"))
    return path


def _sample_clocks(
    motion: TaskMotion, rng: np.random.Generator, start_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    """(wall, monotonic) ns of each pose sample: the motion's times plus +-0.3 ms jitter."""
    T = len(motion)
    step = np.diff(np.round(motion.timestamps * 1e9).astype(np.int64), prepend=0)
    jitter = rng.integers(-300_000, 300_000, size=T) * (np.arange(T) > 0)
    wall = start_ns + np.cumsum(step) + jitter
    return wall, wall - start_ns + 5_000_000_000


def _write_meta(
    f: Any, mode: str, image_size: tuple[int, int], fps: float, capture_status: str
) -> None:
    w, h = image_size
    zed_res = next(
        (k for k, (vw, vh) in ZED_RESOLUTIONS.items() if (2 * vw, vh) == (w, h)), "HD1080"
    )
    meta = f.create_group("meta")
    for k, v in {
        "schema": f"wholebody-async-{mode}-v1",
        "created_at": "2026-01-01T12:00:00",
        "zed_res": zed_res,
        "fps": int(round(fps)),
        "stream_mode": "left",
        "frame_height": h,
        "frame_width": w,
        "zed_encoding": "jpeg" if mode == "jpeg" else "raw_uint8",
        "capture_status": capture_status,
    }.items():
        meta.attrs[k] = v
    if mode == "jpeg":
        meta.attrs["jpeg_quality"] = 85


def _write_pose_streams(
    f: Any, poses: dict[str, np.ndarray], wall: np.ndarray, mono: np.ndarray
) -> None:
    """/head and /body: sample and event clocks, the headset, body joints and hand matrices."""
    import h5py

    for group, stream in (("head", "head"), ("body", "body")):
        g = f.create_group(group)
        g.create_dataset("sample_monotonic_ns", data=mono)
        g.create_dataset("sample_wall_ns", data=wall)
        g.create_dataset("event_monotonic_ns", data=mono - 2_000_000)
        g.create_dataset("event_wall_ns", data=wall - 2_000_000)
        key, chunk = (
            ("matrix_f32", (1, 4, 4)) if group == "head" else ("matrices_f32", (1, 33, 4, 4))
        )
        g.create_dataset(key, data=poses[stream].astype(np.float32), chunks=chunk)
    body = f["body"]
    body.create_dataset(
        "joint_names", data=list(BODY_JOINT_NAMES), dtype=h5py.string_dtype("utf-8")
    )
    for side in SIDES:
        m = poses[f"{side}_hand"].astype(np.float32)
        body.create_dataset(f"{side}_hand_matrices_f32", data=m, chunks=(1, 25, 4, 4))
        body.create_dataset(f"{side}_hand_key_points_world_f32", data=m[:, :, :3, 3])


def _write_stereo(
    f: Any,
    mode: str,
    image_size: tuple[int, int],
    motion: TaskMotion,
    zed_frames: np.ndarray,
    wall: np.ndarray,
    mono: np.ndarray,
    distinct_frames: int | None,
    frames: np.ndarray | None = None,
) -> None:
    """/zed: capture clocks and the side-by-side frames (JPEG bytes or raw RGB): `frames[i]`
    when given, else the drawn test pattern."""
    import h5py

    from dexroam_train.data_adapters.frames import encode_jpeg

    w, h = image_size
    T, Z = len(motion), len(zed_frames)
    yaw = motion.head_yaw_pitch[:, 0]
    n_distinct = min(distinct_frames or Z, Z)
    zed = f.create_group("zed")
    zed.create_dataset("capture_monotonic_ns", data=mono[zed_frames] + 1_000_000)
    zed.create_dataset("capture_wall_ns", data=wall[zed_frames] + 1_000_000)
    zed.create_dataset("image_ts_ns", data=wall[zed_frames] + 500_000)
    if mode == "jpeg":
        ds = zed.create_dataset("frame_jpeg_bytes", (Z,), dtype=h5py.vlen_dtype(np.uint8))
    else:
        ds = zed.create_dataset("frame_rgb_u8", (Z, h, w, 3), dtype=np.uint8, chunks=(1, h, w, 3))
    cache: dict[int, Any] = {}
    for k, i in enumerate(zed_frames):
        slot = k % n_distinct
        if slot not in cache:
            img = frames[i] if frames is not None else _stereo_image(int(i), T, w, h, float(yaw[i]))
            # the recorder hands RGB data to a BGR JPEG encoder: reproduce that
            cache[slot] = (
                np.frombuffer(encode_jpeg(img, 85, swapped_channels=True), np.uint8)
                if mode == "jpeg"
                else img
            )
            if n_distinct == Z:  # nothing to reuse: keep memory flat
                ds[k] = cache.pop(slot)
                continue
        ds[k] = cache[slot]


def _write_stats(f: Any, T: int, Z: int, capture_status: str) -> None:
    import h5py

    stats = f.create_group("stats")
    for k, v in {
        "head_count": T,
        "body_count": T,
        "zed_count": Z,
        "backlog_peak_bytes": 0,
    }.items():
        stats.create_dataset(k, data=np.int64(v))
    stats.create_dataset(
        "overflow_reason",
        data="" if capture_status != "overflow_error" else "backlog_budget_exceeded",
        dtype=h5py.string_dtype("utf-8"),
    )


def generate_human_captures(
    out_dir: str | Path,
    num_episodes: int = 4,
    task: str = "pick_place",
    seed: int = 0,
    image_size: tuple[int, int] = (3840, 1080),
    fps: float = 30.0,
    params: DemonstratorParams | None = None,
    duration_s: float | None = None,
    mode: str = "jpeg",
    num_demonstrators: int = 2,
    distinct_frames: int | None = None,
    task_map: bool = True,
    on_written: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Generate `num_episodes` recorder captures of `task` as out_dir/episode0001.h5, ... (and
    each one's ground truth `episodeNNNN.gt.npz`). Each episode varies the demonstrator (height,
    arm length, speeds within +-10%) and the task script's jitter. The recorder stores no task or
    demonstrator; with `task_map` a mapping file out_dir/tasks.yaml names both per file
    (data_adapters.task_map). `on_written(path)` is called after each capture (progress)."""
    rng = np.random.default_rng(seed)
    base = params or DemonstratorParams()
    out = Path(out_dir)
    paths, mapping = [], {}
    for i in range(num_episodes):
        who = i % max(num_demonstrators, 1)
        p = _demonstrator(base, seed, who)
        motion = simulate_task_motion(task, duration_s, fps, p, rng)
        path = write_recorder_capture(
            out / f"episode{i + 1:04d}.h5",
            motion,
            p,
            rng,
            image_size=image_size,
            mode=mode,
            distinct_frames=distinct_frames,
        )
        paths.append(path)
        mapping[path.name] = {"task": TASK_TEXT.get(task, task), "demonstrator": f"demo_{who:02d}"}
        if on_written is not None:
            on_written(path)
    if task_map:
        _write_task_map(out / "tasks.yaml", mapping)
    return paths


def _demonstrator(base: DemonstratorParams, seed: int, who: int) -> DemonstratorParams:
    """Demonstrator `who` of a generated set: height, arm length and speeds within +-10%."""
    f = np.random.default_rng([seed, who]).uniform(0.9, 1.1, size=4)
    return dataclasses.replace(
        base,
        height=base.height * f[0],
        arm_length=base.arm_length * f[1],
        walk_speed=base.walk_speed * f[2],
        reach_speed=base.reach_speed * f[3],
    )


def _write_task_map(path: Path, mapping: dict[str, dict[str, str]]) -> None:
    import yaml

    path.write_text(
        "# capture file -> task and demonstrator (the recorder stores neither)\n"
        + yaml.safe_dump(mapping, sort_keys=True)
    )
