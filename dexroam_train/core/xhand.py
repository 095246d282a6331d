"""Kinematic XHand1 model (both hands), written as URDF text from the real model's numbers.

The numbers (joint origins, rpy, axes, limits, fingertip offsets) are those of the public XHand
URDF that the public DexRoam alignment retargets onto; the files are written by this module, with
no meshes and placeholder inertias (retargeting uses kinematics only).

Frame of the root link `{side}_hand_link` (the wrist flange): z along the fingers, fingers flex
about +y toward +x (the palm faces +x), thumb on -y for the left hand and +y for the right hand.
Every link and joint is named `{side}_hand_<name>`; the fingertip frames used for retargeting
are `thumb_rota_tip`, `index_rota_tip`, `mid_tip`, `ring_tip`, `pinky_tip`.

The right hand is the left hand mirrored across the hand's y = 0 plane (M = diag(1, -1, 1)):
origins y -> -y, rpy (r, p, y) -> (-r, p, -y), axes a -> -M a (an axis is a pseudo-vector, so
that a positive angle keeps its meaning: flexion still curls toward the palm). That gives the
real file's axis flips (thumb_bend z, thumb_rota x, index_bend x); only the thumb tip length
differs between the real hands (0.0499881 left, 0.0502276 right).

Run this module to rewrite `xhand_left.urdf` / `xhand_right.urdf` next to it (a test checks the
committed files equal the generator's text).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from dexroam_train.core import layout

ASSET_DIR = Path(__file__).resolve().parent / "assets"  # the written URDFs and retargeting configs
SIDES = ("left", "right")
BASE_LINK = "hand_link"  # written `{side}_hand_link`
TIP_LINKS = ("thumb_rota_tip", "index_rota_tip", "mid_tip", "ring_tip", "pinky_tip")
"""Fingertip frames (thumb, index, middle, ring, pinky), without the `{side}_hand_` prefix."""

_PROXIMAL = 0.0558  # joint1 -> joint2 of every long finger
_DISTAL_TO_TIP = 0.0422483  # joint2 -> fingertip, along +z of link2
_THUMB_TIP = {"left": 0.0499881, "right": 0.0502276}  # thumb_rota_link2 -> tip, along -y / +y
_FLANGE = 0.065  # fixed ee/back frames on the hand link's z axis
_THUMB_ROTA1_RPY = (0.0, 0.2618, 0.0407)  # left hand; 15 deg about y plus a small yaw
# Effort/velocity are not used by kinematics; the real file uses two pairs, one is written here.
_EFFORT, _VELOCITY = 1.1, 8.63


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] | None = None  # None = fixed
    limit: tuple[float, float] | None = None


def _limit(name: str) -> tuple[float, float]:
    lo, hi = layout.XHAND_LIMITS[layout.XHAND_JOINTS.index(name)]
    return float(lo), float(hi)


def _revolute(name, parent, child, xyz, axis, rpy=(0.0, 0.0, 0.0)) -> Joint:
    return Joint(name, parent, child, xyz, rpy, axis, _limit(name))


def _left_hand_joints() -> list[Joint]:
    """Left hand, unprefixed names, SDK joint order (the real file's order)."""
    y_axis = (0.0, 1.0, 0.0)
    joints = [
        _revolute(
            "thumb_bend_joint",
            BASE_LINK,
            "thumb_bend_link",
            (0.0095, -0.0228, 0.0305),
            (0.0, 0.0, 1.0),
        ),
        _revolute(
            "thumb_rota_joint1",
            "thumb_bend_link",
            "thumb_rota_link1",
            (0.0083177, -0.028599, -0.00178),
            (-1.0, 0.0, 0.0),
            _THUMB_ROTA1_RPY,
        ),
        _revolute(
            "thumb_rota_joint2",
            "thumb_rota_link1",
            "thumb_rota_link2",
            (0.0, -0.0553, 0.0),
            (-1.0, 0.0, 0.0),
        ),
        _revolute(
            "index_bend_joint",
            BASE_LINK,
            "index_bend_link",
            (0.0065, -0.0265, 0.0899),
            (1.0, 0.0, 0.0),
        ),
        _revolute(
            "index_joint1", "index_bend_link", "index_rota_link1", (0.0, 0.0, 0.0178), y_axis
        ),
        _revolute(
            "index_joint2", "index_rota_link1", "index_rota_link2", (0.0, 0.0, _PROXIMAL), y_axis
        ),
    ]
    for finger, mcp in (
        ("mid", (0.0065, -0.004, 0.1082)),
        ("ring", (0.0065, 0.016, 0.1052)),
        ("pinky", (0.0065, 0.036, 0.1022)),
    ):
        joints += [
            _revolute(f"{finger}_joint1", BASE_LINK, f"{finger}_link1", mcp, y_axis),
            _revolute(
                f"{finger}_joint2",
                f"{finger}_link1",
                f"{finger}_link2",
                (0.0, 0.0, _PROXIMAL),
                y_axis,
            ),
        ]
    joints.append(
        Joint(
            "thumb_rota_tip_joint",
            "thumb_rota_link2",
            "thumb_rota_tip",
            (0.0, -_THUMB_TIP["left"], 0.0),
        )
    )
    for finger, link2 in (
        ("index_rota", "index_rota_link2"),
        ("mid", "mid_link2"),
        ("ring", "ring_link2"),
        ("pinky", "pinky_link2"),
    ):
        joints.append(
            Joint(f"{finger}_tip_joint", link2, f"{finger}_tip", (0.0, 0.0, _DISTAL_TO_TIP))
        )
    joints += [
        Joint("ee_joint", BASE_LINK, "ee_link", (0.0, 0.0, _FLANGE)),
        Joint("back_joint", BASE_LINK, "back_link", (0.0, 0.0, _FLANGE)),
    ]
    return joints


def _mirror_y(joint: Joint) -> Joint:
    x, y, z = joint.xyz
    r, p, w = joint.rpy
    axis = None if joint.axis is None else (-joint.axis[0], joint.axis[1], -joint.axis[2])
    return replace(joint, xyz=(x, -y, z), rpy=(-r, p, -w), axis=axis)


def _prefixed(joint: Joint, side: str) -> Joint:
    p = link_prefix(side)
    parent = base_link(side) if joint.parent == BASE_LINK else p + joint.parent
    return replace(joint, name=p + joint.name, parent=parent, child=p + joint.child)


def check_side(side: str) -> str:
    if side not in SIDES:
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return side


def hand_joints(side: str) -> list[Joint]:
    """All joints of one hand (revolute first, in SDK order, then the fixed ones), prefixed."""
    joints = _left_hand_joints()
    if check_side(side) == "right":
        joints = [_mirror_y(j) for j in joints]
        joints = [
            replace(j, xyz=(0.0, _THUMB_TIP["right"], 0.0))
            if j.name == "thumb_rota_tip_joint"
            else j
            for j in joints
        ]
    return [_prefixed(j, side) for j in joints]


def link_prefix(side: str) -> str:
    return f"{check_side(side)}_hand_"


def joint_names(side: str) -> list[str]:
    """The 12 revolute joint names of `side`, SDK order."""
    return [link_prefix(side) + n for n in layout.XHAND_JOINTS]


def base_link(side: str) -> str:
    return link_prefix(side) + "link"


def tip_links(side: str) -> list[str]:
    return [link_prefix(side) + t for t in TIP_LINKS]


def _fmt(v: tuple[float, ...]) -> str:
    return " ".join(f"{float(a):.9g}" for a in v)


def urdf_text(side: str) -> str:
    joints = hand_joints(side)
    links = [base_link(side)] + [j.child for j in joints]
    lines = [
        '<?xml version="1.0"?>',
        f'<robot name="xhand_{side}">',
        (
            "  <!-- Generated by dexroam_train.core.xhand: XHand1 "
            "kinematics from the real model's numbers, no meshes. -->"
        ),
    ]
    for link in links:
        # Placeholder inertias keep every URDF consumer happy; kinematics ignore them.
        lines += [
            f'  <link name="{link}">',
            "    <inertial>",
            '      <origin xyz="0 0 0" rpy="0 0 0"/>',
            '      <mass value="0.01"/>',
            '      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>',
            "    </inertial>",
            "  </link>",
        ]
    for j in joints:
        kind = "fixed" if j.axis is None else "revolute"
        lines += [
            f'  <joint name="{j.name}" type="{kind}">',
            f'    <origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/>',
            f'    <parent link="{j.parent}"/>',
            f'    <child link="{j.child}"/>',
        ]
        if j.axis is not None:
            lo, hi = j.limit
            lines += [
                f'    <axis xyz="{_fmt(j.axis)}"/>',
                (
                    f'    <limit lower="{lo:.9g}" upper="{hi:.9g}" effort="{_EFFORT}" '
                    f'velocity="{_VELOCITY}"/>'
                ),
            ]
        lines.append("  </joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def urdf_path(side: str) -> Path:
    return ASSET_DIR / f"xhand_{check_side(side)}.urdf"


def retargeting_config_path(side: str) -> Path:
    """dex-retargeting yml with the public vector settings (urdf_path relative to the yml)."""
    return ASSET_DIR / f"xhand_{check_side(side)}.yml"


def write_urdfs(directory: Path = ASSET_DIR) -> list[Path]:
    out = []
    for side in SIDES:
        path = Path(directory) / f"xhand_{side}.urdf"
        path.write_text(urdf_text(side))
        out.append(path)
    return out


if __name__ == "__main__":
    for p in write_urdfs():
        print(f"wrote {p}")
