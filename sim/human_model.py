"""MJCF of a simulated human demonstrator, written from primitives (capsules, boxes, spheres).

The human is kinematic where a person's body only has to be seen, and physical where it touches
the world:

- **Body** (visual only, `robot_model.COLLISION["visual"]`): pelvis, chest, neck, head with a
  headset, upper arms, forearms, thighs, shins and feet are mocap bodies that `human.py` places
  every frame (arms by two-bone IK from shoulder to the measured wrist, legs from hip to ankle).
  Skin and clothing colours.
- **Head**: the mocap body `human_head`, its frame at the midpoint of the two eyes (x = view
  direction, y = left, z = up), carries two cameras named like the robot's
  (`robot_model.CAMERAS`: 63 mm apart, vertical field of view 58 deg, the left one at +y, both
  looking along the head's +x).
- **Hands** (physical): each hand root body `{side}_hand_link` has a free joint and is pulled to
  the mocap wrist target `{side}_wrist_target` by a weld equality (stiff: it follows to a
  fraction of a millimetre when free and lifts the box with the other hand); gravity on the hand
  is compensated (`gravcomp`). The frame follows the XHand hand-link convention: origin at the
  wrist, x = palm normal (out of the palm), z = along the fingers, the thumb on -y for the left
  hand and +y for the right. Five human-proportioned fingers (a hand 0.19 m from wrist to the
  middle fingertip at `hand_scale` 1): index, middle, ring and little with three flexion hinges
  each (MCP, PIP, DIP), the thumb with a 2-DoF CMC (flexion across the palm, abduction), MCP
  and IP. Collision class "hand" (capsules, a palm box), the robot's friction
  (`robot_model.FRICTION`, condim 4), one position actuator per joint (named as the joint). Sites:
  `{side}_hand_palm_centre` (the middle of the palm's surface), `{side}_hand_{finger}_tip`,
  `{side}_hand_{finger}_metacarpal` (the base of a long finger's metacarpal, near the wrist).

`add_human(dims)` is the agent builder that `scene.scene_xml(..., add_agent=...)` takes;
`with_hand_welds(xml, dims)` adds the weld equalities (a top-level MJCF element) to the scene's
text. Names are in `HUMAN_BODIES`, `HAND_JOINTS`, `FINGERS`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from dexroam_train.sim import robot_model as rm

SIDES = rm.SIDES
FINGERS = ("thumb", "index", "middle", "ring", "little")
LONG_FINGERS = FINGERS[1:]
LONG_JOINTS = ("mcp", "pip", "dip")
THUMB_JOINTS = ("cmc_flex", "cmc_abd", "mcp", "ip")
# the bodies of each finger's chain, from the palm out (the thumb's first is its metacarpal)
LONG_LINKS = ("proximal", "intermediate", "distal")
THUMB_LINKS = ("metacarpal", "proximal", "distal")
HAND_JOINTS = {
    side: tuple(f"{side}_hand_thumb_{j}" for j in THUMB_JOINTS)
    + tuple(f"{side}_hand_{f}_{j}" for f in LONG_FINGERS for j in LONG_JOINTS)
    for side in SIDES
}
SEGMENTS = ("upper_arm", "forearm", "thigh", "shin", "foot")
HUMAN_BODIES = ("human_pelvis", "human_chest", "human_head") + tuple(
    f"human_{side}_{seg}" for side in SIDES for seg in SEGMENTS
)
WRIST_TARGETS = {side: f"{side}_wrist_target" for side in SIDES}
HAND_LINKS = {side: f"{side}_hand_link" for side in SIDES}

SKIN = "0.86 0.68 0.56 1"
SHIRT = "0.26 0.42 0.62 1"
TROUSERS = "0.2 0.21 0.26 1"
SHOES = "0.12 0.1 0.09 1"
HEADSET = "0.1 0.1 0.12 1"
HAIR = "0.25 0.17 0.1 1"

# Body landmarks as fractions of the height (anthropometric means; standing upright)
EYE_HEIGHT = 0.94  # level gaze
SHOULDER_HEIGHT = 0.82
PELVIS_HEIGHT = 0.53  # hip joints
LUMBAR_HEIGHT = 0.59  # the chest frame's origin (where the trunk leans)
NECK_PIVOT = 0.30  # above the chest origin, along the chest's z (the head turns about it)
EYE_FROM_NECK = (0.045, 0.05)  # forward, up from the neck pivot (x height), head frame
UPPER_ARM = 0.172  # x height x arm_scale
FOREARM = 0.157
THIGH = 0.245
SHIN = 0.246
ANKLE_HEIGHT = 0.039
HIP_HALF_WIDTH = 0.052  # hip joints either side of the pelvis centre (x height)
NOMINAL_HEIGHT = 1.75  # body radii scale with height / this

# Hand geometry of the left hand at hand_scale 1 (m, hand-link frame); the right hand mirrors y.
# Long fingers: metacarpal base (near the wrist), MCP joint, phalanx lengths (proximal,
# intermediate, distal to the tip), radius.
LONG_FINGER_GEOMETRY = {
    "index": ((0.0, -0.020, 0.025), (0.0, -0.030, 0.094), (0.040, 0.023, 0.020), 0.0085),
    "middle": ((0.0, -0.006, 0.025), (0.0, -0.009, 0.098), (0.045, 0.027, 0.021), 0.0085),
    "ring": ((0.0, 0.007, 0.025), (0.0, 0.012, 0.092), (0.042, 0.026, 0.020), 0.008),
    "little": ((0.0, 0.018, 0.025), (0.0, 0.031, 0.083), (0.033, 0.019, 0.018), 0.0072),
}
THUMB_CMC = (0.012, -0.022, 0.028)
THUMB_DIRECTION = (0.30, -0.58, 0.76)  # metacarpal at rest: toward the fingers, out, a bit palmar
THUMB_FLEX_TOWARD = (0.75, 0.65, 0.0)  # the direction its flexion moves it (palm, across)
THUMB_LENGTHS = (0.046, 0.032, 0.028)  # metacarpal, proximal, distal (to the tip)
THUMB_RADII = (0.011, 0.0095, 0.009)
PALM_HALF_THICKNESS = 0.014  # the palm's surface is at x = this
PALM_Z = (0.004, 0.088)
HAND_LENGTH = 0.191  # wrist to the middle fingertip at hand_scale 1

# joint ranges (rad) and servos: (range, kp N m/rad, kv N m s/rad, force limit N m)
JOINT_RANGES = {
    "mcp": (-0.3, 1.6),
    "pip": (0.0, 1.9),
    "dip": (0.0, 1.4),
    "cmc_flex": (-0.4, 1.3),
    "cmc_abd": (-0.5, 0.7),
    "thumb_mcp": (-0.1, 1.0),
    "thumb_ip": (-0.2, 1.4),
}
FINGER_SERVO = {  # kp, kv, force limit
    "mcp": (4.0, 0.04, 1.5),
    "pip": (2.0, 0.02, 0.8),
    "dip": (1.0, 0.01, 0.5),
    "cmc_flex": (4.0, 0.04, 1.5),
    "cmc_abd": (3.0, 0.03, 1.0),
    "thumb_mcp": (2.0, 0.02, 0.8),
    "thumb_ip": (1.0, 0.01, 0.5),
}
FINGER_ARMATURE = 0.0005
FINGER_DAMPING = 0.005
PALM_MASS = 0.35
PHALANX_MASS = 0.012
# The weld pulling a hand to its wrist target: time constant 5 ms (>= 2 physics steps at 1/600 s),
# critically damped, stiff impedance.
WELD_SOLREF = "0.005 1"
WELD_SOLIMP = "0.95 0.99 0.001 0.5 2"


@dataclass(frozen=True)
class BodyDims:
    """The human's sizes (m), derived from height, arm scale, shoulder width and hand scale."""

    height: float = 1.75
    arm_scale: float = 1.0
    shoulder_width: float = 0.40
    hand_scale: float = 1.0

    @property
    def upper_arm(self) -> float:
        return UPPER_ARM * self.height * self.arm_scale

    @property
    def forearm(self) -> float:
        return FOREARM * self.height * self.arm_scale

    @property
    def reach(self) -> float:
        """Shoulder to wrist, arm straight."""
        return self.upper_arm + self.forearm

    @property
    def thigh(self) -> float:
        return THIGH * self.height

    @property
    def shin(self) -> float:
        return SHIN * self.height

    @property
    def girth(self) -> float:
        """Body radii scale with this."""
        return self.height / NOMINAL_HEIGHT

    @property
    def hand_length(self) -> float:
        return HAND_LENGTH * self.hand_scale


# ---------------------------------------------------------------------- XML helpers
def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.ravel(values))


def _quat_of(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> MuJoCo quaternion (w, x, y, z)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _geom(parent: ET.Element, collision: str, **attrs) -> ET.Element:
    contype, conaffinity = rm.COLLISION[collision]
    geom = ET.SubElement(
        parent, "geom", contype=str(contype), conaffinity=str(conaffinity), **attrs
    )
    if collision == "visual":
        geom.set("group", "1")
    return geom


def _capsule(parent, collision, start, end, radius, mass, rgba, **extra) -> ET.Element:
    return _geom(
        parent,
        collision,
        type="capsule",
        fromto=_fmt(list(start) + list(end)),
        size=_fmt([radius]),
        mass=_fmt([mass]),
        rgba=rgba,
        **extra,
    )


def _mocap(worldbody: ET.Element, name: str, pos=(0.0, 0.0, 0.0)) -> ET.Element:
    return ET.SubElement(worldbody, "body", name=name, mocap="true", pos=_fmt(pos))


# ---------------------------------------------------------------------- the body
def _add_body(worldbody: ET.Element, dims: BodyDims) -> None:
    h, g = dims.height, dims.girth
    pelvis = _mocap(worldbody, "human_pelvis", (0.0, 0.0, PELVIS_HEIGHT * h))
    _geom(
        pelvis,
        "visual",
        type="box",
        pos=_fmt([0, 0, 0.03 * g]),
        size=_fmt([0.09 * g, 0.16 * g, 0.08 * g]),
        rgba=TROUSERS,
    )
    chest = _mocap(worldbody, "human_chest", (0.0, 0.0, LUMBAR_HEIGHT * h))
    shoulder_z = (SHOULDER_HEIGHT - LUMBAR_HEIGHT) * h
    half_width = dims.shoulder_width / 2
    _geom(
        chest,
        "visual",
        type="box",
        pos=_fmt([0, 0, 0.5 * shoulder_z - 0.01 * g]),
        size=_fmt([0.1 * g, max(half_width - 0.035 * g, 0.08), 0.5 * shoulder_z + 0.01 * g]),
        rgba=SHIRT,
    )
    _capsule(
        chest,
        "visual",
        (0, half_width, shoulder_z),
        (0, -half_width, shoulder_z),
        0.05 * g,
        0.0,
        SHIRT,
    )
    _capsule(chest, "visual", (0, 0, shoulder_z), (0, 0, NECK_PIVOT * h), 0.05 * g, 0.0, SKIN)
    head = _mocap(worldbody, "human_head", (0.0, 0.0, EYE_HEIGHT * h))
    # the skull behind the eyes, the headset just behind the cameras (nothing in their view)
    _geom(
        head,
        "visual",
        type="sphere",
        pos=_fmt([-0.055 * h, 0, 0.012 * h]),
        size=_fmt([0.052 * h]),
        rgba=SKIN,
    )
    _geom(
        head,
        "visual",
        type="sphere",
        pos=_fmt([-0.065 * h, 0, 0.03 * h]),
        size=_fmt([0.05 * h]),
        rgba=HAIR,
    )
    _geom(
        head,
        "visual",
        type="box",
        pos="-0.03 0 0.005",
        size="0.027 0.085 0.04",
        rgba=HEADSET,
    )
    rm.add_stereo_cameras(head, at=(0.0, 0.0, 0.0))  # the head frame is between the eyes
    segments = {
        "upper_arm": (dims.upper_arm, 0.045 * g, SHIRT),
        "forearm": (dims.forearm, 0.035 * g, SKIN),
        "thigh": (dims.thigh, 0.07 * g, TROUSERS),
        "shin": (dims.shin, 0.05 * g, TROUSERS),
    }
    for side in SIDES:
        for seg, (length, radius, rgba) in segments.items():
            # a segment's frame: origin at its proximal joint, z toward the distal one
            body = _mocap(worldbody, f"human_{side}_{seg}")
            _capsule(body, "visual", (0, 0, 0), (0, 0, length), radius, 0.0, rgba)
        foot = _mocap(worldbody, f"human_{side}_foot")  # origin at the ankle, x forward
        _geom(
            foot,
            "visual",
            type="box",
            pos=_fmt([0.06 * g, 0, -0.5 * ANKLE_HEIGHT * h + 0.003]),
            size=_fmt([0.13 * g, 0.045 * g, 0.5 * ANKLE_HEIGHT * h]),
            rgba=SHOES,
        )


# ---------------------------------------------------------------------- the hands
def _mirror(v, side: str) -> np.ndarray:
    v = np.array(v, dtype=np.float64)
    if side == "right":
        v[1] = -v[1]
    return v


def thumb_frame(side: str) -> np.ndarray:
    """The thumb metacarpal's rest frame in the hand-link frame (columns x, y, z): z along the
    metacarpal, x the direction its flexion moves it, right-handed for either side."""
    z = np.array(THUMB_DIRECTION, dtype=np.float64)
    z /= np.linalg.norm(z)
    v = np.array(THUMB_FLEX_TOWARD, dtype=np.float64)
    x = v - (v @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    if side == "right":
        M = np.diag([1.0, -1.0, 1.0])
        x, y, z = M @ x, -(M @ y), M @ z
    return np.column_stack([x, y, z])


def finger_girth(hand_scale: float) -> float:
    """Finger radii scale with the square root of the hand's scale (lengths scale with it): a
    large hand's fingers still fit between the box's bar and its face."""
    return math.sqrt(hand_scale)


def _hinge(body, name, axis, limit, actuators, servo) -> None:
    ET.SubElement(
        body,
        "joint",
        name=name,
        type="hinge",
        axis=_fmt(axis),
        range=_fmt(limit),
        limited="true",
        armature=_fmt([FINGER_ARMATURE]),
        damping=_fmt([FINGER_DAMPING]),
    )
    kp, kv, force = servo
    ET.SubElement(
        actuators,
        "position",
        name=name,
        joint=name,
        kp=_fmt([kp]),
        kv=_fmt([kv]),
        forcerange=_fmt([-force, force]),
        ctrlrange=_fmt(limit),
    )


def _hand_geom(body, start, end, radius, mass) -> None:
    _capsule(body, "hand", start, end, radius, mass, SKIN, friction=rm.FRICTION, condim="4")


def add_hand(worldbody: ET.Element, side: str, dims: BodyDims, actuators: ET.Element) -> None:
    """One physical five-finger hand `{side}_hand_link` (free joint) and its mocap wrist target."""
    s = dims.hand_scale
    start = _mirror((0.15, 0.3, 0.9), side)
    _mocap(worldbody, WRIST_TARGETS[side], start)
    root = ET.SubElement(worldbody, "body", name=HAND_LINKS[side], pos=_fmt(start), gravcomp="1")
    ET.SubElement(root, "freejoint", name=f"{side}_hand_free")
    ys = [_mirror(geo[1], side)[1] * s for geo in LONG_FINGER_GEOMETRY.values()]
    girth = finger_girth(s)
    radii = [geo[3] * girth for geo in LONG_FINGER_GEOMETRY.values()]
    y_lo, y_hi = min(ys) - max(radii), max(ys) + max(radii)
    z_lo, z_hi = PALM_Z[0] * s, PALM_Z[1] * s
    t = PALM_HALF_THICKNESS * s
    centre = np.array([0.0, (y_lo + y_hi) / 2, (z_lo + z_hi) / 2])
    _geom(
        root,
        "hand",
        name=f"{side}_hand_palm",
        type="box",
        pos=_fmt(centre),
        size=_fmt([t, (y_hi - y_lo) / 2, (z_hi - z_lo) / 2]),
        mass=_fmt([PALM_MASS]),
        rgba=SKIN,
        friction=rm.FRICTION,
        condim="4",
    )
    ET.SubElement(
        root,
        "site",
        name=f"{side}_hand_palm_centre",
        pos=_fmt([t, centre[1], centre[2]]),
        size="0.006",
        rgba="1 0 0 0.5",
        group="4",
    )
    for finger, (base, mcp, lengths, radius) in LONG_FINGER_GEOMETRY.items():
        ET.SubElement(
            root,
            "site",
            name=f"{side}_hand_{finger}_metacarpal",
            pos=_fmt(_mirror(base, side) * s),
            size="0.004",
            group="4",
        )
        parent, pos = root, _mirror(mcp, side) * s
        for link, joint, length in zip(LONG_LINKS, LONG_JOINTS, lengths):
            body = ET.SubElement(
                parent, "body", name=f"{side}_hand_{finger}_{link}", pos=_fmt(pos), gravcomp="1"
            )
            _hinge(
                body,
                f"{side}_hand_{finger}_{joint}",
                (0, 1, 0),  # flexion: the finger (z) turns toward the palm's side (+x)
                JOINT_RANGES[joint],
                actuators,
                FINGER_SERVO[joint],
            )
            r = radius * girth
            end = length * s - (r if link == "distal" else 0.0)
            _hand_geom(body, (0, 0, 0), (0, 0, end), r, PHALANX_MASS)
            parent, pos = body, (0.0, 0.0, length * s)
        ET.SubElement(
            parent, "site", name=f"{side}_hand_{finger}_tip", pos=_fmt(pos), size="0.004", group="4"
        )
    # the thumb: a 2-DoF CMC on its metacarpal, then MCP and IP (flexion about the local y)
    frame = thumb_frame(side)
    abd_axis = (1, 0, 0) if side == "left" else (-1, 0, 0)
    body = ET.SubElement(
        root,
        "body",
        name=f"{side}_hand_thumb_metacarpal",
        pos=_fmt(_mirror(THUMB_CMC, side) * s),
        quat=_fmt(_quat_of(frame)),
        gravcomp="1",
    )
    _hinge(
        body,
        f"{side}_hand_thumb_cmc_flex",
        (0, 1, 0),
        JOINT_RANGES["cmc_flex"],
        actuators,
        FINGER_SERVO["cmc_flex"],
    )
    _hinge(
        body,
        f"{side}_hand_thumb_cmc_abd",
        abd_axis,
        JOINT_RANGES["cmc_abd"],
        actuators,
        FINGER_SERVO["cmc_abd"],
    )
    _hand_geom(body, (0, 0, 0), (0, 0, THUMB_LENGTHS[0] * s), THUMB_RADII[0] * girth, 0.03)
    parent = body
    for link, joint, length, radius, prev in zip(
        THUMB_LINKS[1:], ("mcp", "ip"), THUMB_LENGTHS[1:], THUMB_RADII[1:], THUMB_LENGTHS[:2]
    ):
        body = ET.SubElement(
            parent,
            "body",
            name=f"{side}_hand_thumb_{link}",
            pos=_fmt([0, 0, prev * s]),
            gravcomp="1",
        )
        _hinge(
            body,
            f"{side}_hand_thumb_{joint}",
            (0, 1, 0),
            JOINT_RANGES[f"thumb_{joint}"],
            actuators,
            FINGER_SERVO[f"thumb_{joint}"],
        )
        r = radius * girth
        end = length * s - (r if link == "distal" else 0.0)
        _hand_geom(body, (0, 0, 0), (0, 0, end), r, PHALANX_MASS)
        parent = body
    ET.SubElement(
        parent,
        "site",
        name=f"{side}_hand_thumb_tip",
        pos=_fmt([0, 0, THUMB_LENGTHS[2] * s]),
        size="0.004",
        group="4",
    )


def add_human(dims: BodyDims):
    """The agent builder for `scene.scene_xml(..., add_agent=add_human(dims))`: the visual body,
    the head cameras and two physical hands (actuators under `actuators`)."""

    def add(worldbody: ET.Element, actuators: ET.Element) -> None:
        _add_body(worldbody, dims)
        for side in SIDES:
            add_hand(worldbody, side, dims, actuators)

    return add


def with_hand_welds(xml: str) -> str:
    """The scene's MJCF text with the weld equalities that pull each hand to its wrist target."""
    root = ET.fromstring(xml)
    equality = ET.SubElement(root, "equality")
    for side in SIDES:
        ET.SubElement(
            equality,
            "weld",
            name=f"{side}_hand_weld",
            body1=HAND_LINKS[side],
            body2=WRIST_TARGETS[side],
            relpose="0 0 0 1 0 0 0",
            solref=WELD_SOLREF,
            solimp=WELD_SOLIMP,
        )
    return ET.tostring(root, encoding="unicode")
