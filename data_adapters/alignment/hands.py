"""Hand retargeting: 25 WebXR hand joints -> 12-DoF XHand joints with dex-retargeting.

Pipeline per frame (paper section 3.2, "dexterous hands"):
1. Express the 25 joint positions in the human wrist frame (joint 0), so that the result does not
   depend on where the hand is in the world.
2. Rotate them into the XHand hand-link convention (fingers -z, palm +y, thumb +x on the right
   hand, -x on the left) with a per-side calibration rotation. WebXR joints have -Z along the bone
   and +Y out of the back of the hand, so the default for both sides is a half turn about z.
3. Reduce to MediaPipe-21 (DESIGN 3.2 index list), the layout dex-retargeting's vector and DexPilot
   optimizers expect, and build the reference vectors (wrist -> fingertips, wrist -> the second
   flexion joint of each finger for `vector`; the DexPilot set for `dexpilot`).
4. Optimize with dex-retargeting (`RetargetingConfig(...).build()` on our XHand URDF), warm-started
   from the previous frame and reset at the start of every sequence.
5. Reorder by joint NAME from the optimizer's (pinocchio) order to the XHand SDK order of
   `layout.XHAND_JOINTS`, and clip to `layout.XHAND_LIMITS`.

Invalid frames (valid flag false, NaN/inf, degenerate keypoints such as all joints coincident)
hold the last good result (leading ones take the first good result), or raise with
`on_invalid="raise"`; a sequence without a single good frame always raises.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from dexroam_train import layout
from dexroam_train.data_adapters.assets import xhand_urdf

Side = Literal["left", "right"]
SIDES: tuple[Side, Side] = ("left", "right")

WEBXR_HAND_JOINTS = (
    "wrist",
    "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip",
    "index-finger-metacarpal", "index-finger-phalanx-proximal",
    "index-finger-phalanx-intermediate", "index-finger-phalanx-distal", "index-finger-tip",
    "middle-finger-metacarpal", "middle-finger-phalanx-proximal",
    "middle-finger-phalanx-intermediate", "middle-finger-phalanx-distal", "middle-finger-tip",
    "ring-finger-metacarpal", "ring-finger-phalanx-proximal",
    "ring-finger-phalanx-intermediate", "ring-finger-phalanx-distal", "ring-finger-tip",
    "pinky-finger-metacarpal", "pinky-finger-phalanx-proximal",
    "pinky-finger-phalanx-intermediate", "pinky-finger-phalanx-distal", "pinky-finger-tip",
)
"""The 25 WebXR Hand Input joints in spec order (DESIGN 3.2)."""

WEBXR_TO_MEDIAPIPE = np.array([0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14, 16, 17, 18, 19, 21, 22, 23, 24])
"""Index into the 25 WebXR joints for each of the 21 MediaPipe landmarks (metacarpals dropped)."""

MP_TIPS = (4, 8, 12, 16, 20)  # thumb, index, middle, ring, pinky fingertips (MediaPipe-21)
MP_MIDDLE = (3, 6, 10, 14, 18)  # thumb IP, finger PIP: match the XHand's second flexion joint

# WebXR wrist frame (fingers -Z, back of hand +Y) -> XHand hand link (fingers -z, palm +y):
# x -> -x, y -> -y, z -> z, for both sides (the thumb lands on +x for a right hand, -x for a left).
DEFAULT_CALIBRATION = np.diag([-1.0, -1.0, 1.0])

DEFAULT_SCALING = 1.15  # XHand fingers are ~1.15x a typical adult hand (wrist-to-tip)
RetargetingType = Literal["vector", "knuckle", "dexpilot"]
RETARGETING_TYPES = ("vector", "knuckle", "dexpilot")
"""Shipped configs (assets/xhand_<side>_<type>.yml): `vector` wrist -> fingertip/PIP (matches
scaled fingertip positions), `knuckle` per-finger knuckle -> tip/PIP plus wrist -> tip (finger
shape, robust to palm-length differences), `dexpilot` DexPilot finger-pair vectors."""
ASSET_DIR = xhand_urdf.ASSET_DIR


def _check_side(side: str) -> Side:
    if side not in SIDES:
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return side  # type: ignore[return-value]


def sdk_joint_names(side: Side) -> list[str]:
    """XHand joint names as they appear in our URDF for `side`, in SDK order."""
    prefix = xhand_urdf.link_prefix(_check_side(side))
    return [prefix + n for n in layout.XHAND_JOINTS]


def reorder_indices(source_names: list[str], target_names: list[str]) -> np.ndarray:
    """idx such that values_in_source_order[idx] is in target order (matched BY NAME)."""
    missing = [n for n in target_names if n not in source_names]
    if missing:
        raise ValueError(f"joints {missing} missing from {source_names}")
    return np.array([source_names.index(n) for n in target_names], dtype=np.int64)


def retargeting_config_path(side: Side, retargeting_type: RetargetingType = "vector") -> Path:
    return ASSET_DIR / f"xhand_{_check_side(side)}_{retargeting_type}.yml"


def load_retargeting_dict(path: str | Path) -> dict[str, Any]:
    """The `retargeting:` block of a dex-retargeting yml, its urdf_path resolved next to the yml
    (dex-retargeting would resolve it against a process-wide default directory)."""
    path = Path(path)
    with path.open() as f:
        cfg = dict(yaml.safe_load(f)["retargeting"])
    urdf = Path(cfg["urdf_path"])
    if not urdf.is_absolute():
        cfg["urdf_path"] = str((path.parent / urdf).resolve())
    return cfg


# --------------------------------------------------------------------------- keypoints
def hand_keypoints(
    joints: np.ndarray, calibration: np.ndarray = DEFAULT_CALIBRATION
) -> np.ndarray:
    """(T, 25, 4, 4) WebXR joint poses (any world frame) -> (T, 21, 3) MediaPipe-21 keypoints in
    the XHand hand-link convention, relative to the wrist. `calibration` (3x3) maps the WebXR
    wrist frame into the hand link."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 4 or joints.shape[1:] != (25, 4, 4):
        raise ValueError(f"hand joints must have shape (T, 25, 4, 4), got {joints.shape}")
    R_w = joints[:, 0, :3, :3]
    p = joints[:, :, :3, 3] - joints[:, :1, :3, 3]
    in_wrist = np.einsum("tji,tkj->tki", R_w, p)  # R_w^T (p - p_wrist)
    in_hand = in_wrist @ np.asarray(calibration, dtype=np.float64).T
    return in_hand[:, WEBXR_TO_MEDIAPIPE]


def invalid_frames(
    keypoints: np.ndarray, valid: np.ndarray | None, min_span: float, max_span: float
) -> tuple[np.ndarray, list[str]]:
    """(T,) bool mask of frames that cannot be retargeted and a reason per frame ('' if fine)."""
    T = len(keypoints)
    span = np.linalg.norm(keypoints, axis=-1).max(axis=-1) if T else np.zeros(0)
    finite = np.isfinite(keypoints.reshape(T, -1)).all(axis=1)
    reasons = [""] * T
    bad = np.zeros(T, dtype=bool)
    flags = np.ones(T, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    if flags.shape != (T,):
        raise ValueError(f"valid must have shape ({T},), got {flags.shape}")
    for t in range(T):
        if not flags[t]:
            reasons[t] = "tracking flagged invalid"
        elif not finite[t]:
            reasons[t] = "NaN/inf keypoints"
        elif span[t] < min_span:
            reasons[t] = f"degenerate keypoints (all within {span[t]:.4f} m of the wrist)"
        elif span[t] > max_span:
            reasons[t] = f"implausible keypoints ({span[t]:.3f} m from the wrist)"
        bad[t] = bool(reasons[t])
    return bad, reasons


# --------------------------------------------------------------------------- fast objective
def _vector_optimizer_class():
    from dex_retargeting.optimizer import VectorOptimizer

    class NumpyVectorOptimizer(VectorOptimizer):
        """dex-retargeting's VectorOptimizer with the same objective evaluated in numpy.

        Loss: mean over vectors of Huber(|robot_vec - scaling * human_vec|, beta=huber_delta),
        gradient through pinocchio's frame Jacobians, plus dex-retargeting's pull toward the
        previous solution (2 * norm_delta * (x - last), gradient only). The solver (nlopt SLSQP),
        robot model, joint limits and warm start stay the library's; only the per-evaluation
        torch autograd (the bulk of the time for 12 joints) is replaced."""

        def get_objective_function(self, target_vector, fixed_qpos, last_qpos):
            qpos = np.zeros(self.num_joints)
            qpos[self.idx_pin2fixed] = fixed_qpos
            target = np.asarray(target_vector, dtype=np.float64) * self.scaling
            origin = np.asarray(self.origin_link_indices)
            task = np.asarray(self.task_link_indices)
            beta = float(self.huber_loss.beta)
            n_vec, n_links = len(target), len(self.computed_link_indices)
            last = np.asarray(last_qpos, dtype=np.float64)

            def objective(x: np.ndarray, grad: np.ndarray) -> float:
                qpos[self.idx_pin2target] = x
                if self.adaptor is not None:
                    qpos[:] = self.adaptor.forward_qpos(qpos)[:]
                self.robot.compute_forward_kinematics(qpos)
                poses = [self.robot.get_link_pose(i) for i in self.computed_link_indices]
                pos = np.array([T[:3, 3] for T in poses])
                diff = pos[task] - pos[origin] - target
                dist = np.linalg.norm(diff, axis=1)
                small = dist < beta
                loss = np.where(small, 0.5 * dist**2 / beta, dist - 0.5 * beta).mean()
                if grad.size > 0:
                    # d loss / d dist, then d dist / d diff = diff / dist (0 at dist = 0)
                    g_dist = np.where(small, dist / beta, 1.0) / n_vec
                    g_diff = diff * (g_dist / np.maximum(dist, 1e-12))[:, None]
                    g_pos = np.zeros((n_links, 3))
                    np.add.at(g_pos, task, g_diff)
                    np.add.at(g_pos, origin, -g_diff)
                    jac = np.stack([
                        poses[k][:3, :3] @ self.robot.compute_single_link_local_jacobian(
                            qpos, self.computed_link_indices[k])[:3]
                        for k in range(n_links)
                    ])
                    if self.adaptor is not None:
                        jac = self.adaptor.backward_jacobian(jac)
                    else:
                        jac = jac[..., self.idx_pin2target]
                    grad[:] = np.einsum("ki,kij->j", g_pos, jac) + 2 * self.norm_delta * (x - last)
                return float(loss)

            return objective

    return NumpyVectorOptimizer


# --------------------------------------------------------------------------- retargeter
@dataclass
class RetargetStats:
    frames: int = 0
    invalid: int = 0
    seconds: float = 0.0

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


class HandRetargeter:
    """WebXR hand joints -> XHand joints (SDK order, rad) with dex-retargeting.

    side: "left" | "right". retargeting_type: "vector" (default; wrist->tip and wrist->PIP
    vectors) or "dexpilot". scaling_factor: robot/human size ratio applied to the human vectors.
    calibration: 3x3 rotation WebXR wrist frame -> XHand hand link (default: half turn about z).
    wrist_offset: (3,) m, where the robot hand-link origin sits relative to the (scaled) human
        wrist joint, in hand-link axes; added to every wrist-origin vector (default zero).
    urdf_path / config_path: override the shipped XHand model / dex-retargeting yml.
    low_pass_alpha: dex-retargeting's low-pass filter (-1 = off; offline data needs no filter).
    objective: "numpy" evaluates the vector objective in numpy (same loss and gradient, several
        times faster); "torch" keeps dex-retargeting's torch objective. DexPilot always uses torch.
    on_invalid: "hold" the last good result or "raise" on an invalid frame.
    cold_start_passes: optimizer passes on the first good frame of a sequence (cold start).
    """

    def __init__(
        self,
        side: Side,
        retargeting_type: RetargetingType = "vector",
        scaling_factor: float = DEFAULT_SCALING,
        calibration: np.ndarray | list | None = None,
        wrist_offset: np.ndarray | list | None = None,
        urdf_path: str | Path | None = None,
        config_path: str | Path | None = None,
        low_pass_alpha: float = -1.0,
        objective: Literal["numpy", "torch"] = "numpy",
        on_invalid: Literal["hold", "raise"] = "hold",
        cold_start_passes: int = 3,
        min_hand_span: float = 0.03,
        max_hand_span: float = 0.5,
        overrides: Mapping[str, Any] | None = None,
    ):
        from dex_retargeting.retargeting_config import RetargetingConfig

        self.side = _check_side(side)
        if retargeting_type not in RETARGETING_TYPES:
            raise ValueError(
                f"retargeting_type must be one of {RETARGETING_TYPES}, got {retargeting_type!r}")
        if on_invalid not in ("hold", "raise"):
            raise ValueError(f"on_invalid must be 'hold' or 'raise', got {on_invalid!r}")
        self.retargeting_type = retargeting_type
        self.scaling_factor = float(scaling_factor)
        self.calibration = (
            DEFAULT_CALIBRATION.copy() if calibration is None else np.asarray(calibration, float)
        )
        if self.calibration.shape != (3, 3) or not np.allclose(
            self.calibration @ self.calibration.T, np.eye(3), atol=1e-6
        ):
            raise ValueError(f"calibration must be a 3x3 rotation, got {self.calibration.tolist()}")
        self.wrist_offset = np.zeros(3) if wrist_offset is None else np.asarray(wrist_offset, float)
        if self.wrist_offset.shape != (3,):
            raise ValueError(f"wrist_offset must be 3 numbers, got {self.wrist_offset.tolist()}")
        self.on_invalid = on_invalid
        self.cold_start_passes = max(1, int(cold_start_passes))
        self.min_hand_span, self.max_hand_span = float(min_hand_span), float(max_hand_span)

        cfg = load_retargeting_dict(config_path or retargeting_config_path(self.side, retargeting_type))
        cfg["scaling_factor"] = self.scaling_factor
        cfg["low_pass_alpha"] = float(low_pass_alpha)
        if urdf_path is not None:
            cfg["urdf_path"] = str(Path(urdf_path).resolve())
        cfg.update(dict(overrides or {}))
        self.urdf_path = cfg["urdf_path"]
        self.config = RetargetingConfig.from_dict(copy.deepcopy(cfg))
        self.retargeting = self.config.build()
        optimizer = self.retargeting.optimizer
        if objective not in ("numpy", "torch"):
            raise ValueError(f"objective must be 'numpy' or 'torch', got {objective!r}")
        self.objective = objective if self.config.type == "vector" else "torch"
        if self.objective == "numpy":
            optimizer.__class__ = _vector_optimizer_class()  # same state, numpy objective
        self.human_indices = np.asarray(optimizer.target_link_human_indices, dtype=np.int64)
        # Vectors from the wrist get the wrist offset (divided by the scale the optimizer applies).
        self._from_wrist = (self.human_indices[0] == 0) & (self.human_indices[1] != 0)
        # dex-retargeting returns joints in the robot's (pinocchio) order: reorder BY NAME.
        self.dex_joint_names: list[str] = list(self.retargeting.joint_names)
        self.joint_names: list[str] = sdk_joint_names(self.side)
        self._to_sdk = reorder_indices(self.dex_joint_names, self.joint_names)
        self.stats = RetargetStats()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Start a new sequence: forget the warm start, the filter and DexPilot's projections."""
        self.retargeting.reset()
        if self.retargeting.filter is not None:
            self.retargeting.filter.reset()
        projected = getattr(self.retargeting.optimizer, "projected", None)
        if projected is not None:
            projected[:] = False

    def reference_vectors(self, keypoints: np.ndarray) -> np.ndarray:
        """(21, 3) hand-link keypoints -> (N, 3) reference vectors (unscaled; the optimizer
        applies `scaling_factor`)."""
        origin, task = self.human_indices
        vectors = keypoints[task] - keypoints[origin]
        vectors[self._from_wrist] -= self.wrist_offset / self.scaling_factor
        return vectors

    def to_sdk_order(self, robot_qpos: np.ndarray) -> np.ndarray:
        """Optimizer (pinocchio) order -> SDK order, clipped to the XHand limits."""
        q = np.asarray(robot_qpos, dtype=np.float64)[..., self._to_sdk]
        return np.clip(q, layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1])

    def retarget_keypoints_frame(self, keypoints: np.ndarray) -> np.ndarray:
        """One frame of (21, 3) hand-link keypoints -> (12,) SDK order, warm-started from the
        previous call (call `reset` between sequences)."""
        qpos = self.retargeting.retarget(self.reference_vectors(np.asarray(keypoints, np.float64)))
        return self.to_sdk_order(qpos)

    # ------------------------------------------------------------------ sequences
    def retarget_keypoints(
        self, keypoints: np.ndarray, valid: np.ndarray | None = None, name: str = ""
    ) -> np.ndarray:
        """(T, 21, 3) hand-link keypoints (+ optional (T,) validity) -> (T, 12) SDK order."""
        keypoints = np.asarray(keypoints, dtype=np.float64)
        T = len(keypoints)
        where = f"{name + ': ' if name else ''}{self.side} hand"
        bad, reasons = invalid_frames(keypoints, valid, self.min_hand_span, self.max_hand_span)
        if T == 0:
            return np.zeros((0, 12))
        if bad.all():
            raise ValueError(f"{where}: no valid frame in 0..{T - 1} (frame 0: {reasons[0]})")
        if self.on_invalid == "raise" and bad.any():
            t = int(np.argmax(bad))
            raise ValueError(f"{where}, frame {t}: {reasons[t]}")
        self.reset()
        tic = time.perf_counter()
        out = np.empty((T, 12))
        last: np.ndarray | None = None
        for t in range(T):
            if not bad[t]:
                # The first frame starts cold (mid-range joints): a few extra passes converge it.
                passes = self.cold_start_passes if last is None else 1
                for _ in range(passes):
                    last = self.retarget_keypoints_frame(keypoints[t])
            if last is not None:
                out[t] = last
        first_good = int(np.argmin(bad))
        out[:first_good] = out[first_good]  # leading invalid frames: the first good result
        self.stats.frames += T
        self.stats.invalid += int(bad.sum())
        self.stats.seconds += time.perf_counter() - tic
        return out

    def retarget_sequence(
        self, joints: np.ndarray, valid: np.ndarray | None = None, name: str = ""
    ) -> np.ndarray:
        """(T, 25, 4, 4) WebXR hand joint poses in a z-up world (+ (T,) validity) -> (T, 12)
        XHand joints in SDK order (rad), within `layout.XHAND_LIMITS`. Warm-started per call."""
        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim != 4 or joints.shape[1:] != (25, 4, 4):
            raise ValueError(
                f"{name + ': ' if name else ''}{self.side} hand joints must have shape "
                f"(T, 25, 4, 4), got {joints.shape}"
            )
        with np.errstate(invalid="ignore"):
            keypoints = hand_keypoints(joints, self.calibration)
        return self.retarget_keypoints(keypoints, valid, name=name)


def build_hand_retargeters(cfg: Mapping[str, Any] | None = None) -> dict[str, HandRetargeter]:
    """{side: HandRetargeter} from a `conf/hands/*.yaml`-shaped mapping: shared keys plus
    optional per-side `calibration: {left: 3x3|null, right: 3x3|null}` and
    `wrist_offset: {left: [x,y,z]|null, right: ...}`."""
    cfg = dict(cfg or {})
    calibration = dict(cfg.pop("calibration", None) or {})
    offsets = dict(cfg.pop("wrist_offset", None) or {})
    cfg.pop("_target_", None)
    return {
        side: HandRetargeter(side, calibration=calibration.get(side),
                             wrist_offset=offsets.get(side), **cfg)
        for side in SIDES
    }


def time_retargeting(
    side: Side = "right", frames: int = 300, seed: int = 0, **kwargs: Any
) -> dict[str, float]:
    """Benchmark helper (for bench/align.py): retarget `frames` synthetic WebXR hand frames and
    return {"frames": n, "seconds": s, "frames_per_second": n/s, "tip_error_mm": mean}."""
    retargeter = HandRetargeter(side, **kwargs)
    q = random_xhand_trajectory(frames, seed=seed)
    joints = webxr_joints_from_xhand(side, q, scale=1.0 / retargeter.scaling_factor)
    tic = time.perf_counter()
    q_hat = retargeter.retarget_sequence(joints)
    seconds = time.perf_counter() - tic
    err = np.linalg.norm(xhand_fk(side, q_hat) - xhand_fk(side, q), axis=-1)
    return {
        "frames": float(frames),
        "seconds": seconds,
        "frames_per_second": frames / seconds,
        "tip_error_mm": float(err.mean() * 1000.0),
    }


# --------------------------------------------------------------------------- kinematics helpers
@lru_cache(maxsize=8)
def _pin_model(urdf: str):
    import pinocchio as pin

    model = pin.buildModelFromUrdf(urdf)
    return model, model.createData()


def xhand_link_positions(
    side: Side, q: np.ndarray, links: tuple[str, ...], urdf_path: str | Path | None = None
) -> np.ndarray:
    """Positions of `links` (names without side prefix) in the hand link for SDK-order joints
    q (..., 12) -> (..., len(links), 3). Forward kinematics with pinocchio."""
    import pinocchio as pin

    side = _check_side(side)
    model, data = _pin_model(str(urdf_path or xhand_urdf.urdf_path(side)))
    prefix = xhand_urdf.link_prefix(side)
    pin_names = [n for i, n in enumerate(model.names) if model.nqs[i] > 0]
    to_pin = reorder_indices(sdk_joint_names(side), pin_names)  # SDK -> pinocchio order
    frame_ids = [model.getFrameId(prefix + l) for l in links]
    if any(f >= model.nframes for f in frame_ids):
        raise ValueError(f"unknown link among {links} in {urdf_path or side}")
    q = np.asarray(q, dtype=np.float64)
    flat = q.reshape(-1, 12)
    out = np.empty((len(flat), len(links), 3))
    for i, qi in enumerate(flat):
        pin.framesForwardKinematics(model, data, qi[to_pin])
        for k, fid in enumerate(frame_ids):
            out[i, k] = data.oMf[fid].translation
    return out.reshape(q.shape[:-1] + (len(links), 3))


def xhand_fk(side: Side, q: np.ndarray, urdf_path: str | Path | None = None) -> np.ndarray:
    """Fingertip positions (thumb, index, middle, ring, pinky) in the hand link:
    (..., 12) SDK-order joints -> (..., 5, 3)."""
    return xhand_link_positions(side, q, xhand_urdf.TIP_LINKS, urdf_path)


# Robot links standing in for each of the 25 WebXR joints (None = interpolated, see below).
_XHAND_FOR_WEBXR = (
    "hand_link",
    "thumb_bend_link", "thumb_rota_link1", "thumb_rota_link2", "thumb_tip",
    None, "index_link1", "index_link2", None, "index_tip",
    None, "mid_link1", "mid_link2", None, "mid_tip",
    None, "ring_link1", "ring_link2", None, "ring_tip",
    None, "pinky_link1", "pinky_link2", None, "pinky_tip",
)


def webxr_joints_from_xhand(
    side: Side,
    q: np.ndarray,
    scale: float = 1.0 / DEFAULT_SCALING,
    wrist_pose: np.ndarray | None = None,
    calibration: np.ndarray = DEFAULT_CALIBRATION,
) -> np.ndarray:
    """WebXR-like (T, 25, 4, 4) hand joints whose keypoints are the XHand's own link positions for
    joints q (T, 12), shrunk by `scale` about the wrist (a human hand 1/scaling the robot's size),
    placed at `wrist_pose` ((4, 4) or (T, 4, 4), WebXR wrist frame in the world; default identity).
    Metacarpal joints sit 60% of the way from the wrist to the knuckle, distal joints halfway
    along the robot's distal link. Joint frames follow WebXR: -Z along the bone, +Y dorsal.
    For tests and synthetic data: retargeting these recovers q (known answer)."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    T = len(q)
    names = tuple(n for n in _XHAND_FOR_WEBXR if n is not None)
    pos = xhand_link_positions(side, q, names)
    by_name = {n: pos[:, i] for i, n in enumerate(names)}
    kp = np.zeros((T, 25, 3))
    for j, n in enumerate(_XHAND_FOR_WEBXR):
        if n is not None:
            kp[:, j] = by_name[n]
    for base in (5, 10, 15, 20):  # metacarpal: between wrist and knuckle; distal: mid distal link
        kp[:, base] = 0.6 * kp[:, base + 1]
        kp[:, base + 3] = 0.5 * (kp[:, base + 2] + kp[:, base + 4])
    kp *= float(scale)
    # Hand link -> WebXR wrist frame (inverse calibration), then joint frames along the bones.
    C = np.asarray(calibration, dtype=np.float64)
    kp_w = kp @ C  # C^T applied to row vectors
    dorsal = np.array([0.0, 1.0, 0.0])
    local = np.broadcast_to(np.eye(4), (T, 25, 4, 4)).copy()
    local[:, :, :3, 3] = kp_w
    chains = [(1, 2, 3, 4)] + [(b, b + 1, b + 2, b + 3, b + 4) for b in (5, 10, 15, 20)]
    for chain in chains:
        for k, j in enumerate(chain):
            nxt, prv = (chain[k + 1], j) if k + 1 < len(chain) else (j, chain[k - 1])
            bone = kp_w[:, nxt] - kp_w[:, prv]
            z = -bone / np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), 1e-9)
            y = dorsal - np.sum(dorsal * z, axis=-1, keepdims=True) * z
            y /= np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-9)
            local[:, j, :3, :3] = np.stack([np.cross(y, z), y, z], axis=-1)
    W = np.eye(4) if wrist_pose is None else np.asarray(wrist_pose, dtype=np.float64)
    W = np.broadcast_to(W, (T, 4, 4))
    return np.einsum("tij,tkjl->tkil", W, local)


def random_xhand_trajectory(frames: int, seed: int = 0, margin: float = 0.1) -> np.ndarray:
    """(frames, 12) smooth random SDK-order joint trajectory inside the limits (with a margin of
    `margin` of each range), for tests and benchmarks."""
    rng = np.random.default_rng(seed)
    lo, hi = layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1]
    span = hi - lo
    keys = max(2, frames // 30 + 2)
    knots = rng.uniform(lo + margin * span, hi - margin * span, size=(keys, 12))
    s = np.linspace(0, keys - 1, frames)
    return np.stack([np.interp(s, np.arange(keys), knots[:, j]) for j in range(12)], axis=-1)
