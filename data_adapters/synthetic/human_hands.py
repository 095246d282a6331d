"""A human hand skeleton for simulated captures: grasp closure 0..1 -> the 25 WebXR hand joint
poses a Quest 3 reports (thumb opposition, finger splay and flexion), in the wrist joint frame."""

from __future__ import annotations

import numpy as np

from dexroam_train.core import geometry as geo


_FINGERS = ("index", "middle", "ring", "pinky")
# base offsets across the palm (toward the thumb side first), bone lengths (metacarpal, proximal,
# intermediate, distal) in m, and splay (rad) of each finger at an open hand
_FINGER_X = (0.025, 0.005, -0.014, -0.032)
_FINGER_BONES = (
    (0.068, 0.040, 0.024, 0.022),
    (0.066, 0.045, 0.028, 0.024),
    (0.062, 0.042, 0.026, 0.023),
    (0.056, 0.034, 0.019, 0.021),
)
_FINGER_SPLAY = (0.10, 0.0, -0.08, -0.18)
_FINGER_FLEX = (0.05, 1.35, 1.5, 1.0)  # at closure 1: metacarpal, MCP, PIP, DIP
_THUMB_BONES = (0.045, 0.036, 0.030)  # metacarpal, proximal, distal
_THUMB_FLEX = (0.35, 0.55, 0.7)


def _chain(R0: np.ndarray, p0: np.ndarray, lengths, flex: np.ndarray) -> list[np.ndarray]:
    """Poses (T, 4, 4) of a finger chain: one joint per bone start plus the tip. Each joint's -Z
    runs along its bone; flexion rotates about -X (curls toward the palm, -Y)."""
    out, R, p = [], R0, p0
    for i, length in enumerate(lengths):
        R = R @ geo.rot_x(-flex[:, i])
        out.append(geo.make_pose(R, p))
        p = p + R @ np.array([0.0, 0.0, -length])
    out.append(geo.make_pose(R, p))  # tip carries the distal bone's orientation
    return out


def webxr_hand_joints(closure: np.ndarray, side: str, scale: float = 1.0) -> np.ndarray:
    """(T,) grasp closure 0..1 -> (T, 25, 4, 4) WebXR hand joint poses in the wrist joint frame.

    WebXR convention: each joint's -Z points along the bone toward the fingertip, +Y out of the
    back of the hand, X completes a right-handed frame (toward the thumb on the left hand, away
    from it on the right). Joint order: wrist, thumb x4, index/middle/ring/pinky x5 (the WebXR
    hand order).
    """
    c = np.clip(np.asarray(closure, dtype=np.float64), 0.0, 1.0)
    T = len(c)
    thumb_x = 1.0 if side == "left" else -1.0
    eye = np.broadcast_to(np.eye(3), (T, 3, 3))
    joints = [geo.make_pose(eye, np.zeros((T, 3)))]  # wrist
    # thumb: starts beside the palm, points forward and out toward the thumb side, nail sideways
    R_thumb = np.broadcast_to(geo.rot_y(-thumb_x * 0.75) @ geo.rot_z(thumb_x * 0.9), (T, 3, 3))
    R_thumb = R_thumb @ geo.rot_z(-thumb_x * 0.6 * c)  # opposition turns the thumb toward the palm
    flex = np.stack([c * f for f in _THUMB_FLEX], axis=-1)
    p0 = np.broadcast_to(scale * np.array([thumb_x * 0.022, -0.012, -0.025]), (T, 3))
    joints += _chain(R_thumb, p0, [scale * b for b in _THUMB_BONES], flex)
    for i in range(4):
        splay = _FINGER_SPLAY[i] * (1.0 - 0.7 * c)
        R0 = geo.rot_y(thumb_x * splay)
        flex = np.stack([c * f for f in _FINGER_FLEX], axis=-1)
        p0 = np.broadcast_to(scale * np.array([thumb_x * _FINGER_X[i], 0.0, -0.012]), (T, 3))
        joints += _chain(R0, p0, [scale * b for b in _FINGER_BONES[i]], flex)
    return np.stack(joints, axis=1)
