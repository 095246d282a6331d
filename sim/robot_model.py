"""MJCF of the simulated DexRoam robot, written from primitives (boxes, capsules, spheres).

Kinematics come from the project's own models, so the simulator and the rest of the project agree
on every frame:

- base, torso, head and arms: `dexroam_train/core/assets/s1_like.urdf` (S1-like, from public
  numbers): planar base (x, y, yaw), torso of three pitch joints and a yaw joint, 2-DoF head,
  two 7-DoF arms (upper arm 0.309, forearm 0.277, EE offset 0.15). The joints, their names,
  origins, axes and limits are read from that file; the geometry and masses are this module's.
- hands: `dexroam_train.core.xhand` (XHand1 joint origins, axes, limits, SDK order, names
  `{side}_hand_<joint>`), mounted on each arm's flange `arm_{side}_ee` with the fingers pointing
  along the flange's -z (the direction the forearm points at the zero pose).

Everything is position controlled (one `position` actuator per joint, named as the joint). The
hand actuators are modelled as series-elastic: the actuator's activation is the motor-side
angle, which follows the command with a short time constant, and the finger link is pulled
toward it by a spring (kp) limited to the XHand's 1.1 N m; the simulated hand reports the
motor-side angle (as a hand whose encoders sit before a compliant transmission), so a finger
stopped by an object keeps squeezing at the angle it reports. Gravity on the robot's own links
is compensated (`gravcomp`), as the real robot's controllers do; loads are not.

Collision classes (MuJoCo contype/conaffinity bits): hands (fingers, palm) collide with objects,
tables and the floor, not with each other; the base collides with tables; arms, torso and head
are visual only (the controller does no collision avoidance either).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources

import numpy as np
from scipy.spatial.transform import Rotation

from dexroam_train.core import xhand

SIDES = ("left", "right")
ARMS = ("arm_left", "arm_right")
BASE_JOINTS = ("base_x_joint", "base_y_joint", "base_yaw_joint")
TORSO_JOINTS = ("torso_joint1", "torso_joint2", "torso_joint3", "torso_joint4")
HEAD_JOINTS = ("head_yaw_joint", "head_pitch_joint")
ARM_JOINTS = {arm: tuple(f"{arm}_joint{i}" for i in range(1, 8)) for arm in ARMS}
HAND_JOINTS = {side: tuple(xhand.joint_names(side)) for side in SIDES}  # SDK order
BASE_BODY = "base_link"
TORSO_BODY = "torso_link"
EE_SITES = {arm: f"{arm}_ee" for arm in ARMS}  # the frame the 53-D state reports
CAMERAS = ("head_stereo_left", "head_stereo_right")
ZED_MINI_BASELINE = 0.063  # m between the two views
CAMERA_FOVY = 58.0  # deg, the 4:3 crop of a ZED Mini view
FINGER_RADIUS = 0.0085

# contype / conaffinity bits
_ENV, _BASE, _HAND = 1, 2, 4
COLLISION = {
    "floor": (_ENV, _ENV | _HAND),
    "table": (_ENV | _BASE, _ENV | _BASE | _HAND),
    "object": (_ENV, _ENV | _HAND),
    "hand": (_HAND, _ENV),
    "base": (_BASE, _BASE),
    "visual": (0, 0),
}

# The XHand's joint effort (N m) in the real model; the series spring is limited to it.
XHAND_EFFORT = 1.1


@dataclass(frozen=True)
class Servo:
    """One joint's position servo: armature (reflected motor inertia), force limit, and either a
    bandwidth (rad/s; `controller.tune_servos` sets kp, kv per joint for a critically damped
    response of that natural frequency on the joint's inertia at the home posture) or fixed
    gains kp, kv with a motor-side time constant (the hands' series-elastic model)."""

    armature: float
    force: float  # |force| limit (N or N m)
    bandwidth: float | None = None
    kp: float = 1.0  # a placeholder where bandwidth is set
    kv: float = 0.0
    timeconst: float = 0.0  # > 0: the motor-side angle lags the command by this (s)


SERVOS = {
    "base_x_joint": Servo(armature=5.0, force=5.0e4, bandwidth=100.0),
    "base_y_joint": Servo(armature=5.0, force=5.0e4, bandwidth=100.0),
    "base_yaw_joint": Servo(armature=2.0, force=2.0e4, bandwidth=100.0),
    "torso": Servo(armature=1.0, force=2.0e4, bandwidth=150.0),
    "head": Servo(armature=0.05, force=50.0, bandwidth=60.0),
    "arm": Servo(armature=0.15, force=500.0, bandwidth=250.0),
    "hand": Servo(armature=0.002, force=XHAND_EFFORT, kp=3.0, kv=0.06, timeconst=0.015),
}


def servo_of(joint_name: str) -> Servo:
    """The servo settings of a robot joint, by name."""
    if joint_name in SERVOS:
        return SERVOS[joint_name]
    for key in ("torso", "head", "arm", "hand"):
        if joint_name.startswith(key) or f"_{key}_" in joint_name:
            return SERVOS[key]
    raise KeyError(f"no servo for joint {joint_name!r}")


# The nominal posture: torso slightly flexed (off its joint limits), head looking down at the
# workspace, hands open, palms down in front of the chest. The arms' values are also the IK's
# null-space posture (elbows down and back).
HOME = {
    "torso": (0.1, -0.2, 0.1, 0.0),
    "head": (0.0, 0.95),
    "arm_left": (0.55, 0.08, 0.05, -2.25, 0.09, 0.33, 0.01),
    "arm_right": (0.55, -0.08, -0.05, -2.25, -0.09, 0.33, -0.01),
}

LINK_MASS = {"upper": 1.6, "fore": 1.1, "wrist": 0.5, "joint": 0.25, "palm": 0.35, "finger": 0.02}
FRICTION = "1.2 0.02 0.002"  # sliding, torsional, rolling


# ---------------------------------------------------------------------- URDF (S1-like) reading
@dataclass(frozen=True)
class UrdfJoint:
    name: str
    kind: str  # revolute | prismatic | fixed
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    limit: tuple[float, float] | None


def _floats(text: str | None, default: str = "0 0 0") -> tuple[float, ...]:
    return tuple(float(v) for v in (text or default).split())


def s1_like_joints() -> list[UrdfJoint]:
    """The joints of the project's S1-like URDF, in file order."""
    text = resources.files("dexroam_train.core").joinpath("assets/s1_like.urdf").read_text()
    joints = []
    for j in ET.fromstring(text).iter("joint"):
        origin = j.find("origin")
        axis = j.find("axis")
        limit = j.find("limit")
        joints.append(
            UrdfJoint(
                name=j.get("name"),
                kind=j.get("type"),
                parent=j.find("parent").get("link"),
                child=j.find("child").get("link"),
                xyz=_floats(origin.get("xyz") if origin is not None else None),
                rpy=_floats(origin.get("rpy") if origin is not None else None),
                axis=_floats(axis.get("xyz") if axis is not None else None, "1 0 0"),
                limit=(float(limit.get("lower")), float(limit.get("upper")))
                if limit is not None
                else None,
            )
        )
    return joints


# ---------------------------------------------------------------------- small XML helpers
def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.ravel(values))


def _quat_wxyz(rpy) -> np.ndarray:
    """URDF rpy (fixed-axis x, y, z) -> MuJoCo quaternion (w, x, y, z)."""
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    return np.array([w, x, y, z])


def _body(parent: ET.Element, name: str, xyz=(0, 0, 0), rpy=(0, 0, 0), **attrs) -> ET.Element:
    body = ET.SubElement(parent, "body", name=name, pos=_fmt(xyz), **attrs)
    if any(abs(a) > 0 for a in rpy):
        body.set("quat", _fmt(_quat_wxyz(rpy)))
    return body


def _geom(parent: ET.Element, collision: str, **attrs) -> ET.Element:
    contype, conaffinity = COLLISION[collision]
    geom = ET.SubElement(
        parent, "geom", contype=str(contype), conaffinity=str(conaffinity), **attrs
    )
    if collision == "visual":
        geom.set("group", "1")
    return geom


def _capsule(parent, collision, start, end, radius, mass, rgba, **extra) -> None:
    """A capsule from `start` to `end` (a sphere at `start` when they coincide)."""
    attrs = {"size": _fmt([radius]), "mass": _fmt([mass]), "rgba": rgba, **extra}
    if np.linalg.norm(np.subtract(end, start)) < 1e-6:
        _geom(parent, collision, type="sphere", **attrs)
        return
    _geom(parent, collision, type="capsule", fromto=_fmt(list(start) + list(end)), **attrs)


def _joint(body: ET.Element, name: str, kind: str, axis, limit, servo: Servo) -> None:
    attrs = {
        "name": name,
        "type": "slide" if kind == "prismatic" else "hinge",
        "axis": _fmt(axis),
        "armature": _fmt([servo.armature]),
    }
    if limit is not None and max(abs(limit[0]), abs(limit[1])) < 50:  # the base is unlimited
        attrs["range"] = _fmt(limit)
        attrs["limited"] = "true"
    ET.SubElement(body, "joint", **attrs)


# ---------------------------------------------------------------------- geometry per link
ROBOT_RGBA = "0.75 0.76 0.8 1"
DARK_RGBA = "0.2 0.22 0.25 1"
HAND_RGBA = "0.15 0.15 0.17 1"


def _link_geometry(body: ET.Element, link: str, children: list[UrdfJoint]) -> None:
    """Visual (and for the base, collision) primitives of one S1-like link."""
    child_xyz = children[0].xyz if len(children) == 1 else (0.0, 0.0, 0.0)
    if link in ("base_x_link", "base_y_link"):
        ET.SubElement(body, "inertial", pos="0 0 0", mass="1", diaginertia="0.01 0.01 0.01")
    elif link == BASE_BODY:
        _geom(
            body,
            "base",
            type="box",
            pos="0 0 0.16",
            size="0.26 0.23 0.14",
            mass="40",
            rgba=DARK_RGBA,
        )
        _capsule(body, "visual", (0, 0, 0.3), (0, 0, 0.45), 0.07, 2.0, ROBOT_RGBA)
    elif link.startswith("torso_link") and link != TORSO_BODY:
        _capsule(body, "visual", (0, 0, 0), child_xyz, 0.065, 4.0, ROBOT_RGBA)
    elif link == TORSO_BODY:
        _geom(
            body,
            "visual",
            type="box",
            pos="-0.02 0 0.13",
            size="0.09 0.15 0.13",
            mass="8",
            rgba=ROBOT_RGBA,
        )
        _capsule(body, "visual", (0, 0, 0.26), (0, 0, 0.35), 0.035, 0.5, DARK_RGBA)
    elif link == "head_yaw_link":
        _geom(body, "visual", type="sphere", size="0.04", mass="0.3", rgba=DARK_RGBA)
    elif link == "head_link":
        _geom(
            body,
            "visual",
            type="box",
            pos="0 0 0.04",
            size="0.055 0.09 0.05",
            mass="0.8",
            rgba=ROBOT_RGBA,
        )
    elif link.startswith("arm_") and link.endswith("_ee"):
        _geom(body, "visual", type="cylinder", size="0.035 0.006", mass="0.05", rgba=DARK_RGBA)
    elif link.startswith("arm_"):
        _arm_link_geometry(body, link, child_xyz)


def _arm_link_geometry(body: ET.Element, link: str, child_xyz) -> None:
    index = int(link[-1])
    if index in (3, 5, 7):  # the links that span a segment (upper arm, forearm, wrist)
        radius, mass = {3: (0.045, "upper"), 5: (0.038, "fore"), 7: (0.032, "wrist")}[index]
        _capsule(body, "visual", (0, 0, 0), child_xyz, radius, LINK_MASS[mass], ROBOT_RGBA)
    else:
        radius = {1: 0.055, 2: 0.05, 4: 0.045, 6: 0.038}[index]
        _geom(
            body,
            "visual",
            type="sphere",
            size=_fmt([radius]),
            mass=_fmt([LINK_MASS["joint"]]),
            rgba=DARK_RGBA,
        )


def add_stereo_cameras(head: ET.Element, at=(0.062, 0.0, 0.04)) -> None:
    """The ZED Mini pair on a head body, centred at `at` (the robot's head by default; the
    simulated human's headset uses its own origin)."""
    # MuJoCo cameras look along their -z with +y up: x_cam = -y_head, y_cam = +z_head gives a
    # view along the head's +x (forward). The left view sits at +y.
    half = ZED_MINI_BASELINE / 2.0
    for name, y in zip(CAMERAS, (half, -half)):
        ET.SubElement(
            head,
            "camera",
            name=name,
            pos=_fmt([at[0], at[1] + y, at[2]]),
            xyaxes="0 -1 0 0 0 1",
            fovy=_fmt([CAMERA_FOVY]),
        )


# ---------------------------------------------------------------------- the XHand
HAND_MOUNT_RPY = (0.0, np.pi, 0.0)  # hand z (fingers) = flange -z; palm (+x) = flange -x


def _palm_box(joints: list[xhand.Joint]) -> tuple[np.ndarray, np.ndarray]:
    """Centre and half sizes of the palm box, spanning the four long fingers' knuckles."""
    by_name = {j.name.split("_hand_", 1)[1]: j for j in joints}
    knuckles = np.array(
        [by_name[n].xyz for n in ("index_bend_joint", "mid_joint1", "ring_joint1", "pinky_joint1")]
    )
    y_lo = knuckles[:, 1].min() - FINGER_RADIUS
    y_hi = knuckles[:, 1].max() + FINGER_RADIUS
    z_lo, z_hi = 0.004, knuckles[:, 2].min() + 0.004
    x_lo, x_hi = -0.012, 0.018  # the palm face (+x) stands a little proud of the fingers
    centre = np.array([(x_lo + x_hi) / 2, (y_lo + y_hi) / 2, (z_lo + z_hi) / 2])
    half = np.array([(x_hi - x_lo) / 2, (y_hi - y_lo) / 2, (z_hi - z_lo) / 2])
    return centre, half


def add_hand(flange: ET.Element, side: str, actuators: ET.Element) -> None:
    """One XHand under the arm flange body, from `xhand.hand_joints(side)`."""
    joints = xhand.hand_joints(side)
    root = _body(flange, xhand.base_link(side), rpy=HAND_MOUNT_RPY, gravcomp="1")
    centre, half = _palm_box(joints)
    _geom(
        root,
        "hand",
        name=f"{side}_hand_palm",
        type="box",
        pos=_fmt(centre),
        size=_fmt(half),
        mass=_fmt([LINK_MASS["palm"]]),
        rgba=HAND_RGBA,
        friction=FRICTION,
        condim="4",
    )
    _geom(
        root,
        "visual",
        type="cylinder",
        pos="0 0 0.002",
        size="0.032 0.004",
        mass="0.02",
        rgba=DARK_RGBA,
    )
    palm_face = (centre[0] + half[0], centre[1], centre[2])  # the middle of the palm's surface
    ET.SubElement(
        root,
        "site",
        name=f"{side}_hand_palm_centre",
        pos=_fmt(palm_face),
        size="0.006",
        rgba="1 0 0 0.5",
        group="4",
    )
    bodies = {xhand.base_link(side): root}
    children: dict[str, list[xhand.Joint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    for j in joints:  # parents come before children in hand_joints' order
        if j.axis is None and j.child.endswith(("ee_link", "back_link")):
            continue
        body = _body(bodies[j.parent], j.child, xyz=j.xyz, rpy=j.rpy, gravcomp="1")
        bodies[j.child] = body
        if j.axis is None:  # a fingertip frame
            ET.SubElement(body, "site", name=j.child, size="0.005", rgba="0 1 0 0.5", group="4")
            continue
        servo = SERVOS["hand"]
        _joint(body, j.name, "revolute", j.axis, j.limit, servo)
        kids = children.get(j.child, [])
        end = kids[0].xyz if len(kids) == 1 else (0.0, 0.0, 0.0)
        _capsule(
            body,
            "hand",
            (0, 0, 0),
            end,
            FINGER_RADIUS,
            LINK_MASS["finger"],
            HAND_RGBA,
            friction=FRICTION,
            condim="4",
        )
        _position_actuator(actuators, j.name, j.limit, servo)


def _position_actuator(actuators: ET.Element, joint: str, limit, servo: Servo) -> None:
    attrs = {
        "name": joint,
        "joint": joint,
        "kp": _fmt([servo.kp]),
        "kv": _fmt([servo.kv]),
        "forcerange": _fmt([-servo.force, servo.force]),
    }
    if limit is not None and max(abs(limit[0]), abs(limit[1])) < 50:
        attrs["ctrlrange"] = _fmt(limit)
    if servo.timeconst > 0:
        attrs["timeconst"] = _fmt([servo.timeconst])
    ET.SubElement(actuators, "position", **attrs)


# ---------------------------------------------------------------------- the robot
def add_robot(worldbody: ET.Element, actuators: ET.Element) -> None:
    """The whole robot (base at the world origin, facing +x) under `worldbody`, one position
    actuator per joint under `actuators`."""
    joints = s1_like_joints()
    children: dict[str, list[UrdfJoint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    bodies = {"world": worldbody}
    for j in joints:  # the URDF lists parents before children
        gravcomp = {} if j.child.startswith("base_") else {"gravcomp": "1"}
        body = _body(bodies[j.parent], j.child, xyz=j.xyz, rpy=j.rpy, **gravcomp)
        bodies[j.child] = body
        if j.kind != "fixed":
            servo = servo_of(j.name)
            _joint(body, j.name, j.kind, j.axis, j.limit, servo)
            _position_actuator(actuators, j.name, j.limit, servo)
        _link_geometry(body, j.child, children.get(j.child, []))
    for arm in ARMS:
        ee = bodies[EE_SITES[arm]]
        ET.SubElement(ee, "site", name=EE_SITES[arm], size="0.01", rgba="0 0 1 0.5", group="4")
    add_stereo_cameras(bodies["head_link"])
    for side, arm in zip(SIDES, ARMS):
        add_hand(bodies[EE_SITES[arm]], side, actuators)
