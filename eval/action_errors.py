"""Per-component action errors (open loop): predicted against recorded 56-D actions.

`component_errors` is THE per-component error function of the project (training validation,
`eval/offline.py` and the reports use it). Units follow the paper's tables:
- arms and torso (relative pose9): translation error of the relative xyz in mm, rotation error as
  the geodesic angle between the two rot6d rotations (Gram-Schmidt, see geometry) in degrees;
- hands and head (joint targets): mean absolute joint error in rad;
- base (planar dx, dy, dtheta): translation error of (dx, dy) in mm, |wrapped dtheta error| in deg.
Padded chunk steps (`action_is_pad`) are excluded. Errors can be reduced over everything or kept
per horizon step (eval's per-step plots).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dexroam_train.core import geometry, layout

# metric name -> unit, in report order
METRIC_UNITS: dict[str, str] = {}
for _c in layout.ACTION_COMPONENTS:
    if _c.kind == "pose9" or _c.kind == "planar":
        METRIC_UNITS[f"{_c.name}.pos_mm"] = "mm"
        METRIC_UNITS[f"{_c.name}.rot_deg"] = "deg"
    else:
        METRIC_UNITS[f"{_c.name}.joint_rad"] = "rad"
METRICS: tuple[str, ...] = tuple(METRIC_UNITS)


def _as_numpy(x: Any) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().float().cpu().numpy().astype(np.float64)
    return np.asarray(x, dtype=np.float64)


def _pose_errors(pred_T: np.ndarray, target_T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation error (m) and geodesic rotation error (rad) between (..., 4, 4) poses."""
    rel = geometry.relative(pred_T, target_T)  # pred^-1 target: identity when they agree
    pos = np.linalg.norm(target_T[..., :3, 3] - pred_T[..., :3, 3], axis=-1)
    return pos, geometry.rotation_angle(rel[..., :3, :3])


def per_step_errors(pred: Any, target: Any) -> dict[str, np.ndarray]:
    """Errors of every (..., 56) action: {metric: (...)} without any reduction."""
    p, t = _as_numpy(pred), _as_numpy(target)
    if p.shape != t.shape or p.shape[-1] != layout.ACTION_DIM:
        raise ValueError(
            f"pred {p.shape} and target {t.shape} must match with last dim {layout.ACTION_DIM}"
        )
    parts_p, parts_t = layout.split_action(p), layout.split_action(t)
    out: dict[str, np.ndarray] = {}
    for c in layout.ACTION_COMPONENTS:
        pc, tc = parts_p[c.name], parts_t[c.name]
        if c.kind in ("pose9", "planar"):
            # pose9 = xyz + rot6d (Gram-Schmidt); planar (dx, dy, dtheta) -> a pose on the ground
            # plane, so the dtheta error is the wrapped angle between the two headings
            to_matrix = geometry.pose9_to_matrix if c.kind == "pose9" else geometry.planar_to_matrix
            pos, rot = _pose_errors(to_matrix(pc), to_matrix(tc))
            out[f"{c.name}.pos_mm"] = 1000.0 * pos
            out[f"{c.name}.rot_deg"] = np.degrees(rot)
        else:
            out[f"{c.name}.joint_rad"] = np.abs(pc - tc).mean(axis=-1)
    return out


def _valid_mask(errs: dict[str, np.ndarray], is_pad: Any | None) -> np.ndarray:
    shape = next(iter(errs.values())).shape
    valid = np.ones(shape, dtype=bool) if is_pad is None else ~_as_numpy(is_pad).astype(bool)
    if valid.shape != shape:
        raise ValueError(f"is_pad shape {valid.shape} does not match the chunks {shape}")
    return valid


def _masked_sums(
    errs: dict[str, np.ndarray], valid: np.ndarray, axis: int | None = None
) -> dict[str, Any]:
    return {k: np.where(valid, v, 0.0).sum(axis=axis) for k, v in errs.items()}


def component_errors(
    pred: Any, target: Any, is_pad: Any | None = None, per_horizon_step: bool = False
) -> dict[str, float] | dict[str, np.ndarray]:
    """Mean per-component errors of action chunks (B, H, 56) (or (N, 56)), padded steps excluded.

    per_horizon_step=True returns {metric: (H,)} means over the batch per chunk step."""
    errs = per_step_errors(pred, target)
    valid = _valid_mask(errs, is_pad)
    if per_horizon_step:
        if valid.ndim != 2:
            raise ValueError("per_horizon_step needs (B, H, 56) chunks")
        n = np.maximum(valid.sum(axis=0), 1)
        return {k: v / n for k, v in _masked_sums(errs, valid, axis=0).items()}
    n = max(int(valid.sum()), 1)
    return {k: float(v) / n for k, v in _masked_sums(errs, valid).items()}


class ErrorAccumulator:
    """Sums per-component errors over batches (weighted by the number of unpadded steps)."""

    def __init__(self) -> None:
        self.sums = {k: 0.0 for k in METRICS}
        self.count = 0

    def update(self, pred: Any, target: Any, is_pad: Any | None = None) -> None:
        errs = per_step_errors(pred, target)
        valid = _valid_mask(errs, is_pad)
        for k, v in _masked_sums(errs, valid).items():
            self.sums[k] += float(v)
        self.count += int(valid.sum())

    def result(self) -> dict[str, float]:
        n = max(self.count, 1)
        return {k: s / n for k, s in self.sums.items()}
