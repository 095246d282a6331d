"""Hand retargeting as the public DexRoam alignment does it: 25 WebXR hand joints -> 12 XHand joints.

Per side:
1. `wrist_local_keypoints`: each joint relative to the hand-tracking wrist (joint 0),
   L_k = inv(M_0) M_k, then re-expressed in the XHand hand-link axes by the fixed per-side
   rotation V (`VR_TO_HAND_LINK`): p -> V p. The stored joint axes are x = native -Z,
   y = native -X, z = native +Y, so V_left maps (local z, local x, local y) and V_right
   (-local z, local x, -local y) onto the hand link's (x palmar, y, z along the fingers).
2. `HandRetargeter`: dex-retargeting vector retargeting on this project's XHand model
   (`assets/xhand_{side}.urdf`, `assets/xhand_{side}.yml`): 5 wrist -> fingertip vectors (WebXR
   joints 4, 9, 14, 19, 24), scaling 1.2, Huber 0.02, pull toward the previous solution 0.008,
   NLopt SLSQP (ftol_abs 1e-6) inside the joint limits, the library's own `SeqRetargeting`
   warm start (q_prev, starting at the limit midpoints) and its first-order low-pass 0.5 on the
   output. Results are reordered BY NAME from pinocchio's order to the SDK order of
   `layout.XHAND_JOINTS`, radians.

Episodes are independent: `retarget_sequence` resets the warm start and the filter first (unless
told not to), so a file's result does not depend on which files were converted before it. (The
public command line carries both across the files of a run; `reset=False` reproduces that.)

Invalid frames (valid flag false, NaN/inf keypoints, all joints within `min_hand_span` of the
wrist or any farther than `max_hand_span`) are not retargeted: they hold the previous output, and
the warm start and the filter do not advance; leading invalid frames take the first good result.
`on_invalid="raise"` raises instead; a sequence without a single good frame always raises.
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

from dexroam_train.core import layout
from dexroam_train.core import xhand

Side = Literal["left", "right"]
SIDES: tuple[Side, Side] = ("left", "right")

WRIST = 0
TIP_INDICES = (4, 9, 14, 19, 24)
"""WebXR hand joints of the thumb, index, middle, ring and pinky tips (0 = wrist)."""

VR_TO_HAND_LINK: dict[str, np.ndarray] = {
    "left": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "right": np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
}
"""Stored wrist-local axes -> XHand hand-link axes, per side (the public VR-to-MANUS rotations)."""

DEFAULTS: dict[str, Any] = {
    "scaling_factor": 1.2,
    "huber_delta": 0.02,
    "normal_delta": 0.008,
    "low_pass_alpha": 0.5,
}
"""The public alignment's retargeting settings (also in assets/xhand_{side}.yml)."""

ASSET_DIR = xhand.ASSET_DIR


def _check_side(side: str) -> Side:
    return xhand.check_side(side)  # type: ignore[return-value]


def sdk_joint_names(side: Side) -> list[str]:
    """`{side}_hand_<joint>` names in SDK order (layout.XHAND_JOINTS)."""
    return xhand.joint_names(side)


def reorder_indices(source_names: list[str], target_names: list[str]) -> np.ndarray:
    """idx such that values_in_source_order[idx] is in target order (matched BY NAME)."""
    missing = [n for n in target_names if n not in source_names]
    if missing:
        raise ValueError(f"joints {missing} missing from {source_names}")
    return np.array([source_names.index(n) for n in target_names], dtype=np.int64)


def retargeting_config_path(side: Side) -> Path:
    return xhand.retargeting_config_path(side)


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


# --------------------------------------------------------------------------- key points
def wrist_local_keypoints(hand_matrices: np.ndarray, side: Side) -> np.ndarray:
    """(T, 25, 4, 4) hand joint poses in the world -> (T, 25, 3) float64 positions of
    inv(M_0) M_k in the XHand hand-link axes of `side` (joint 0 at the origin). Frames with
    non-finite matrices give non-finite key points (the retargeter treats them as invalid)."""
    m = np.asarray(hand_matrices, dtype=np.float64)
    if m.ndim != 4 or m.shape[1:] != (25, 4, 4):
        raise ValueError(f"hand matrices must have shape (T, 25, 4, 4), got {m.shape}")
    V = VR_TO_HAND_LINK[_check_side(side)]
    with np.errstate(invalid="ignore"):
        rel = m[:, :, :3, 3] - m[:, :1, :3, 3]
        local = np.einsum("tji,tkj->tki", m[:, 0, :3, :3], rel)  # R_0^T (p_k - p_0)
        return local @ V.T


def hand_matrices_from_keypoints(
    keypoints: np.ndarray, side: Side, hand_link_pose: np.ndarray | None = None
) -> np.ndarray:
    """Inverse of `wrist_local_keypoints` for test data: (T, 25, 3) hand-link key points and the
    hand link's pose X in the world ((4, 4) or (T, 4, 4), default identity) -> (T, 25, 4, 4)
    world joint poses, each with the wrist rotation X V (so V inv(R_0) = inv(X))."""
    kp = np.asarray(keypoints, dtype=np.float64)
    T = len(kp)
    X = np.broadcast_to(np.eye(4) if hand_link_pose is None else hand_link_pose, (T, 4, 4))
    out = np.broadcast_to(np.eye(4), (T, 25, 4, 4)).copy()
    out[:, :, :3, :3] = (X[:, :3, :3] @ VR_TO_HAND_LINK[_check_side(side)])[:, None]
    out[:, :, :3, 3] = np.einsum("tij,tkj->tki", X[:, :3, :3], kp) + X[:, None, :3, 3]
    return out


def invalid_frames(
    keypoints: np.ndarray, valid: np.ndarray | None, min_span: float, max_span: float
) -> tuple[np.ndarray, list[str]]:
    """(T,) bool mask of frames that cannot be retargeted and a reason per frame ('' if fine)."""
    T = len(keypoints)
    flat = keypoints.reshape(T, -1)
    finite = np.isfinite(flat).all(axis=1)
    with np.errstate(invalid="ignore"):
        span = np.where(finite, np.nan_to_num(np.linalg.norm(keypoints, axis=-1)).max(axis=-1), 0)
    flags = np.ones(T, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    if flags.shape != (T,):
        raise ValueError(f"valid must have shape ({T},), got {flags.shape}")
    reasons = [""] * T
    for t in np.flatnonzero(~flags | ~finite | (span < min_span) | (span > max_span)):
        if not flags[t]:
            reasons[t] = "tracking flagged invalid"
        elif not finite[t]:
            reasons[t] = "NaN/inf key points"
        elif span[t] < min_span:
            reasons[t] = f"degenerate key points (all within {span[t]:.4f} m of the wrist)"
        else:
            reasons[t] = f"implausible key points ({span[t]:.3f} m from the wrist)"
    return np.array([bool(r) for r in reasons], dtype=bool), reasons


# --------------------------------------------------------------------------- fast objective
def _numpy_vector_optimizer_class():
    import pinocchio as pin
    from dex_retargeting.optimizer import VectorOptimizer

    class NumpyVectorOptimizer(VectorOptimizer):
        """dex-retargeting's VectorOptimizer with the same objective evaluated in numpy.

        Loss: mean over vectors of Huber(|robot_vec - scaling * human_vec|, beta=huber_delta),
        the gradient through pinocchio's frame Jacobians (one joint-Jacobian pass per evaluation
        instead of one kinematics pass per link), plus the library's pull toward the previous
        solution (2 * norm_delta * (x - last), gradient only). The solver (NLopt SLSQP, ftol_abs
        1e-6), robot model, bounds and warm start stay the library's; the target keeps the
        library's float32 arithmetic (float32 reference times the scaling, in float32)."""

        def get_objective_function(self, target_vector, fixed_qpos, last_qpos):
            model, data = self.robot.model, self.robot.data
            qpos = np.zeros(self.num_joints)
            qpos[self.idx_pin2fixed] = fixed_qpos
            target = (np.asarray(target_vector, dtype=np.float32) * self.scaling).astype(np.float64)
            origin = np.asarray(self.origin_link_indices)
            task = np.asarray(self.task_link_indices)
            frames = list(self.computed_link_indices)
            beta = float(self.huber_loss.beta)
            n_vec, n_links = len(target), len(frames)
            last = np.asarray(last_qpos)
            world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

            def objective(x: np.ndarray, grad: np.ndarray) -> float:
                qpos[self.idx_pin2target] = x
                if self.adaptor is not None:
                    qpos[:] = self.adaptor.forward_qpos(qpos)[:]
                if grad.size > 0:
                    pin.computeJointJacobians(model, data, qpos)  # includes forward kinematics
                else:
                    pin.forwardKinematics(model, data, qpos)
                pin.updateFramePlacements(model, data)
                pos = np.array([data.oMf[f].translation for f in frames])
                diff = pos[task] - pos[origin] - target
                dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
                small = dist < beta
                loss = float(np.where(small, 0.5 * dist**2 / beta, dist - 0.5 * beta).mean())
                if grad.size > 0:
                    g_dist = np.where(small, dist / beta, 1.0) / n_vec  # d loss / d dist
                    g_diff = diff * (g_dist / np.where(dist > 0, dist, np.inf))[:, None]
                    g_pos = np.zeros((n_links, 3))
                    np.add.at(g_pos, task, g_diff)
                    np.add.at(g_pos, origin, -g_diff)
                    jac = np.stack(
                        [pin.getFrameJacobian(model, data, f, world)[:3] for f in frames]
                    )
                    if self.adaptor is not None:
                        jac = self.adaptor.backward_jacobian(jac)
                    else:
                        jac = jac[..., self.idx_pin2target]
                    grad[:] = np.einsum("ki,kij->j", g_pos, jac) + 2 * self.norm_delta * (x - last)
                return loss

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
    """Wrist-local hand key points -> XHand joints (SDK order, rad) with dex-retargeting.

    side: "left" | "right". retargeting_type: "vector" only. scaling_factor, huber_delta, normal_delta, low_pass_alpha: the
    vector optimizer's settings (public defaults 1.2, 0.02, 0.008, 0.5; alpha outside [0, 1]
    turns the filter off). objective: "numpy" evaluates the library's vector objective in numpy
    (same loss and gradient, faster); "torch" keeps dex-retargeting's own. on_invalid: "hold"
    the previous output or "raise" on an invalid frame. clip_to_limits: clip the output to
    `layout.XHAND_LIMITS` (the optimizer's bounds are 1e-3 rad wider; the public output is not
    clipped). urdf_path / config_path / overrides: another model or dex-retargeting config.
    """

    retargeting_type = "vector"

    def __init__(
        self,
        side: Side,
        retargeting_type: Literal["vector"] = "vector",
        scaling_factor: float = DEFAULTS["scaling_factor"],
        huber_delta: float = DEFAULTS["huber_delta"],
        normal_delta: float = DEFAULTS["normal_delta"],
        low_pass_alpha: float = DEFAULTS["low_pass_alpha"],
        objective: Literal["numpy", "torch"] = "numpy",
        on_invalid: Literal["hold", "raise"] = "hold",
        clip_to_limits: bool = False,
        min_hand_span: float = 0.03,
        max_hand_span: float = 0.5,
        urdf_path: str | Path | None = None,
        config_path: str | Path | None = None,
        overrides: Mapping[str, Any] | None = None,
    ):
        from dex_retargeting.retargeting_config import RetargetingConfig

        self.side = _check_side(side)
        if retargeting_type != "vector":
            raise ValueError(
                f"retargeting_type must be 'vector' (the public alignment's), got "
                f"{retargeting_type!r}"
            )
        if on_invalid not in ("hold", "raise"):
            raise ValueError(f"on_invalid must be 'hold' or 'raise', got {on_invalid!r}")
        if objective not in ("numpy", "torch"):
            raise ValueError(f"objective must be 'numpy' or 'torch', got {objective!r}")
        self.on_invalid, self.objective = on_invalid, objective
        self.clip_to_limits = bool(clip_to_limits)
        self.min_hand_span, self.max_hand_span = float(min_hand_span), float(max_hand_span)

        cfg = load_retargeting_dict(config_path or retargeting_config_path(self.side))
        if cfg.get("type", "vector").lower() != "vector":
            raise ValueError(
                f"{config_path}: only vector retargeting is supported, got type {cfg.get('type')!r}"
            )
        cfg.update(
            scaling_factor=float(scaling_factor),
            huber_delta=float(huber_delta),
            normal_delta=float(normal_delta),
            low_pass_alpha=float(low_pass_alpha),
        )
        if urdf_path is not None:
            cfg["urdf_path"] = str(Path(urdf_path).resolve())
        cfg.update(dict(overrides or {}))
        self.urdf_path = cfg["urdf_path"]
        self.config = RetargetingConfig.from_dict(copy.deepcopy(cfg))
        self.retargeting = self.config.build()  # dex-retargeting's SeqRetargeting
        optimizer = self.retargeting.optimizer
        if objective == "numpy":
            optimizer.__class__ = _numpy_vector_optimizer_class()  # same state, numpy objective
        self.scaling_factor = float(optimizer.scaling)
        self.human_indices = np.asarray(optimizer.target_link_human_indices, dtype=np.int64)
        # dex-retargeting returns joints in the robot's (pinocchio) order: reorder BY NAME.
        self.dex_joint_names: list[str] = list(self.retargeting.joint_names)
        self.joint_names: list[str] = sdk_joint_names(self.side)
        self._to_sdk = reorder_indices(self.dex_joint_names, self.joint_names)
        self.stats = RetargetStats()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Start a new episode: warm start back to the joint-limit midpoints, filter emptied."""
        self.retargeting.reset()
        if self.retargeting.filter is not None:
            self.retargeting.filter.reset()

    def reference_vectors(self, keypoints: np.ndarray) -> np.ndarray:
        """(25, 3) wrist-local key points -> (5, 3) float32 wrist -> tip vectors (unscaled; the
        optimizer applies `scaling_factor`)."""
        origin, task = self.human_indices
        kp = np.asarray(keypoints)
        return (kp[task] - kp[origin]).astype(np.float32)

    def to_sdk_order(self, robot_qpos: np.ndarray) -> np.ndarray:
        """Optimizer (pinocchio) order -> SDK order (float64), clipped if `clip_to_limits`."""
        q = np.asarray(robot_qpos, dtype=np.float64)[..., self._to_sdk]
        if self.clip_to_limits:
            q = np.clip(q, layout.XHAND_LIMITS[:, 0], layout.XHAND_LIMITS[:, 1])
        return q

    def retarget_frame(self, keypoints: np.ndarray) -> np.ndarray:
        """One frame of (25, 3) wrist-local key points -> (12,) SDK order, rad: one optimizer
        solve from the previous solution, then the low-pass filter (call `reset` per episode)."""
        return self.to_sdk_order(self.retargeting.retarget(self.reference_vectors(keypoints)))

    # ------------------------------------------------------------------ sequences
    def retarget_sequence(
        self,
        keypoints: np.ndarray,
        valid: np.ndarray | None = None,
        name: str = "",
        reset: bool = True,
    ) -> np.ndarray:
        """(T, 25, 3) wrist-local key points (`wrist_local_keypoints`) -> (T, 12) XHand joints in
        SDK order, rad. (T, 25, 4, 4) world hand matrices are accepted too and converted with
        `wrist_local_keypoints(..., self.side)`. `valid` (T,) marks frames to skip (they hold the
        previous output, see the module docstring). `reset=False` continues from the previous
        call's warm start and filter (the public run's cross-file behaviour)."""
        where = f"{name + ': ' if name else ''}{self.side} hand"
        arr = np.asarray(keypoints)
        if arr.ndim == 4 and arr.shape[1:] == (25, 4, 4):
            arr = wrist_local_keypoints(arr, self.side)
        if arr.ndim != 3 or arr.shape[1:] != (25, 3):
            raise ValueError(
                f"{where}: key points must have shape (T, 25, 3) (or world hand "
                f"matrices (T, 25, 4, 4)), got {arr.shape}"
            )
        kp = arr.astype(np.float64, copy=False)
        T = len(kp)
        if T == 0:
            return np.zeros((0, 12))
        bad, reasons = invalid_frames(kp, valid, self.min_hand_span, self.max_hand_span)
        if bad.all():
            raise ValueError(f"{where}: no valid frame in 0..{T - 1} (frame 0: {reasons[0]})")
        if self.on_invalid == "raise" and bad.any():
            t = int(np.argmax(bad))
            raise ValueError(f"{where}, frame {t}: {reasons[t]}")
        if reset:
            self.reset()
        tic = time.perf_counter()
        out = np.empty((T, 12))
        last: np.ndarray | None = None
        for t in range(T):
            if not bad[t]:
                last = self.retarget_frame(kp[t])
            if last is not None:
                out[t] = last
        first_good = int(np.argmin(bad))
        out[:first_good] = out[first_good]  # leading invalid frames: the first good result
        self.stats.frames += T
        self.stats.invalid += int(bad.sum())
        self.stats.seconds += time.perf_counter() - tic
        return out


_HAND_KEYS = (
    "retargeting_type",
    "scaling_factor",
    "huber_delta",
    "normal_delta",
    "low_pass_alpha",
    "objective",
    "on_invalid",
    "clip_to_limits",
    "min_hand_span",
    "max_hand_span",
    "urdf_path",
    "config_path",
    "overrides",
)


def build_hand_retargeters(cfg: Mapping[str, Any] | None = None) -> dict[str, HandRetargeter]:
    """{"left": HandRetargeter, "right": HandRetargeter} from a `conf/hands/xhand.yaml`-shaped
    mapping (None = its defaults, the public settings). `urdf_path` / `config_path` may be
    per-side mappings {left: ..., right: ...}."""
    cfg = {k: v for k, v in dict(cfg or {}).items() if k != "_target_"}
    unknown = sorted(set(cfg) - set(_HAND_KEYS))
    if unknown:
        raise ValueError(f"hands config: unknown keys {unknown}; known: {list(_HAND_KEYS)}")

    def for_side(side: str) -> dict[str, Any]:
        return {
            k: (v.get(side) if isinstance(v, Mapping) and k != "overrides" else v)
            for k, v in cfg.items()
        }

    return {side: HandRetargeter(side, **for_side(side)) for side in SIDES}


# --------------------------------------------------------------------------- kinematics helpers
@lru_cache(maxsize=8)
def _pin_model(urdf: str):
    import pinocchio as pin

    model = pin.buildModelFromUrdf(urdf)
    return model, model.createData()


def xhand_link_positions(
    side: Side, q: np.ndarray, links: tuple[str, ...], urdf_path: str | Path | None = None
) -> np.ndarray:
    """Positions of `links` (names without the `{side}_hand_` prefix) in the hand link for
    SDK-order joints q (..., 12) -> (..., len(links), 3). Forward kinematics with pinocchio."""
    import pinocchio as pin

    side = _check_side(side)
    model, data = _pin_model(str(urdf_path or xhand.urdf_path(side)))
    prefix = xhand.link_prefix(side)
    pin_names = [n for i, n in enumerate(model.names) if model.nqs[i] > 0]
    to_pin = reorder_indices(sdk_joint_names(side), pin_names)  # SDK -> pinocchio order
    names = [xhand.base_link(side) if name == "link" else prefix + name for name in links]
    frame_ids = [model.getFrameId(n) for n in names]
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
    return xhand_link_positions(side, q, xhand.TIP_LINKS, urdf_path)


# Robot links standing in for each of the 25 WebXR joints (None = interpolated).
_XHAND_FOR_WEBXR = (
    "link",
    "thumb_bend_link",
    "thumb_rota_link1",
    "thumb_rota_link2",
    "thumb_rota_tip",
    None,
    "index_rota_link1",
    "index_rota_link2",
    None,
    "index_rota_tip",
    None,
    "mid_link1",
    "mid_link2",
    None,
    "mid_tip",
    None,
    "ring_link1",
    "ring_link2",
    None,
    "ring_tip",
    None,
    "pinky_link1",
    "pinky_link2",
    None,
    "pinky_tip",
)


def keypoints_from_xhand(
    side: Side, q: np.ndarray, scale: float = 1.0 / DEFAULTS["scaling_factor"]
) -> np.ndarray:
    """(T, 25, 3) hand-link key points made of the XHand's own link positions for SDK-order
    joints q (T, 12), shrunk by `scale` about the wrist (a hand 1/scaling the robot's size).
    Metacarpals sit 60% of the way to the knuckle, distal joints halfway along the last link.
    A known answer for tests: retargeting these reaches the robot's fingertips for q."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    names = tuple(n for n in _XHAND_FOR_WEBXR if n is not None)
    pos = xhand_link_positions(side, q, names)
    kp = np.zeros((len(q), 25, 3))
    for j, n in enumerate(_XHAND_FOR_WEBXR):
        if n is not None:
            kp[:, j] = pos[:, names.index(n)]
    for base in (5, 10, 15, 20):
        kp[:, base] = 0.6 * kp[:, base + 1]
        kp[:, base + 3] = 0.5 * (kp[:, base + 2] + kp[:, base + 4])
    return kp * float(scale)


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


def time_retargeting(
    side: Side = "right", frames: int = 300, seed: int = 0, **kwargs: Any
) -> dict[str, float]:
    """Benchmark helper: retarget `frames` known-answer frames (`keypoints_from_xhand`) and
    return {"frames", "seconds", "frames_per_second", "tip_error_mm" (mean)}."""
    retargeter = HandRetargeter(side, **kwargs)
    q = random_xhand_trajectory(frames, seed=seed)
    kp = keypoints_from_xhand(side, q, scale=1.0 / retargeter.scaling_factor)
    tic = time.perf_counter()
    q_hat = retargeter.retarget_sequence(kp)
    seconds = time.perf_counter() - tic
    err = np.linalg.norm(xhand_fk(side, q_hat) - xhand_fk(side, q), axis=-1)
    return {
        "frames": float(frames),
        "seconds": seconds,
        "frames_per_second": frames / seconds,
        "tip_error_mm": float(err.mean() * 1000.0),
    }
