"""A simulated HUMAN demonstrator doing the robot's tasks (`box_lift`, `pick_place`) in the
robot's MuJoCo scenes, with a dialable embodiment gap to the simulated robot (`HumanGap`).

The human (`human_model`) is kinematic where it only has to be seen (pelvis, chest, head, arms,
legs: mocap bodies placed every frame; the arms by two-bone IK from the shoulder to the measured
wrist, elbow down and out) and physical where it touches the world: two five-finger hands on
free joints, each pulled to a scripted wrist target by a weld, fingers on position actuators;
objects are lifted by contact and friction, as the robot does it.

The scripted human (`HumanDemonstrator.run(seed)`, `run_human_episode`): the seed draws the
task's initial conditions exactly as `DexRoamSimEnv.reset(seed)` does
(`gymnasium.utils.seeding.np_random(seed)`, then `task.sample(rng)`); the human starts at the
robot's base start pose moved back by `walk_in` along its heading, walks to a stand point chosen
from its own reach (the shoulders at 0.9 of the arm's reach from the grasp, the knees bent if the
arms are too short for the table), then does the robot script's phases in its own way:

- box_lift (centred on the box; at `walk_in` 0 it stays where it starts, as the robot does,
  unless its arms do not reach the bars from there): hands up and out with the palms inward,
  above and behind the bars, down, onto them, a power grasp (the fingers wrap the bars), lift
  11 cm, hold 1 s;
- pick_place (the right shoulder behind the block; it walks to the counter whatever `walk_in`
  is, as the robot drives there): the right hand above the block, down onto it, a top grasp
  where the robot's XHand pinches it (palm on its top, the four fingers curled over its far
  face, the thumb down its near face), lift 12 cm, a side step left carrying it over the bin
  (the robot's base slides), lower, open, hand up, hold; the left hand hangs.

Its phases take 1/speed of the teleoperator's nominal durations, minimum-jerk, no tremor, no
aim-miss. Physics at 1/600 s; poses, keypoints and the head cameras' images are sampled at `fps`.

Measured (box_lift, the human in its own scene, seeds 1000-1019, 2026-12-21, the project's loaded
2-core machine, llvmpipe; success = held by the handles, both palms within 6 cm of them):

- success: default gap **20/20**, `HumanGap.robot_like()` **20/20**, hand_scale 0.8 **20/20**,
  1.2 and 1.25 **20/20** (default gap otherwise); the hands turn 0.7 of the box's yaw (`YAW_FOLLOW`):
  keeping the heading's yaw lost the bar on the side the box's face turns toward from ~0.2 rad of
  yaw (13/20), turning all the way tilted the box past 20 deg when lifted (7/20);
- pick_place, seeds from 1000: 19-20 of 20 at every single-field gap change and 10/10 at the
  small and large corners (docs/sim_study.md has the table for both tasks); the block's near face
  sits `PICK_NEAR_FACE` x hand_scale along the hand (a fixed far face left a 0.8 hand's thumb on
  the block's top: 0/20);
- time: ~2.3 s per episode without rendering, ~5 s with both views at 96 x 128 or 24 x 32
  (224 frames at 30 fps, 7.5 s of physics at 1/600 s);
- viewpoint: standing at the box, the box is 65-70 deg below the horizon and the views reach
  head_pitch + 0.51 rad down: box pixels in the last left view, seed 1000: 0 % at 0.5, 5 % at
  0.7, 24 % at 0.9; the default 0.85 keeps it in view, as a person looks at what they lift.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from functools import cache

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium.utils import seeding  # noqa: E402

from dexroam_train.core import geometry as geo  # noqa: E402
from dexroam_train.core import xhand  # noqa: E402
from dexroam_train.sim import human_model as hm  # noqa: E402
from dexroam_train.sim import robot_model as rm  # noqa: E402
from dexroam_train.sim.errors import SimSettingError  # noqa: E402
from dexroam_train.sim.operator import min_jerk  # noqa: E402
from dexroam_train.sim.scene import scene_xml  # noqa: E402
from dexroam_train.sim.tasks import InitialConditions, MilestoneTracker, Task, make_task  # noqa: E402

PHYSICS_DT = 1.0 / 600.0
SETTLE_S = 0.3  # physics before frame 0 (objects come to rest), as the robot env does

# The gap's settings, their ranges (inclusive) and units: quoted by the docs.
HUMAN_GAP_RANGES: dict[str, tuple[float, float]] = {
    "height": (1.5, 2.0),  # m; body landmarks scale with it
    "arm_scale": (0.8, 1.25),  # upper arm 0.172 h, forearm 0.157 h, times this
    "shoulder_width": (0.30, 0.50),  # m between the shoulder joints
    "hand_scale": (0.8, 1.25),  # a hand 0.19 m long (wrist to middle fingertip) at 1.0
    "speed": (0.5, 3.0),  # phases take 1/speed of the teleoperator's nominal durations
    "walk_in": (0.0, 1.0),  # m the human starts behind the robot's base start pose
    "head_pitch": (0.0, 0.9),  # rad the head looks down at the box (nose down)
}
HUMAN_GAP_UNITS = {
    "height": "m",
    "arm_scale": "",
    "shoulder_width": "m",
    "hand_scale": "",
    "speed": "",
    "walk_in": "m",
    "head_pitch": "rad",
}


@dataclass(frozen=True)
class HumanGap:
    """How the human differs from the simulated robot; ranges in `HUMAN_GAP_RANGES`.
    `robot_like()` is the zero gap."""

    height: float = 1.75
    arm_scale: float = 1.0
    shoulder_width: float = 0.40
    hand_scale: float = 1.0
    speed: float = 1.6
    walk_in: float = 0.4
    head_pitch: float = 0.85  # the box in view while working at it (0.5 looks over it)

    def check(self) -> HumanGap:
        """This gap, or one `SimSettingError` naming `human.<field>`, its value and range."""
        for f in fields(self):
            value = getattr(self, f.name)
            lo, hi = HUMAN_GAP_RANGES[f.name]
            unit = HUMAN_GAP_UNITS[f.name]
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not ok or not math.isfinite(value) or not lo <= value <= hi:
                raise SimSettingError(
                    f"human.{f.name}",
                    value,
                    f"a number in [{lo}, {hi}]{' ' + unit if unit else ''}",
                )
        return self

    @property
    def dims(self) -> hm.BodyDims:
        return hm.BodyDims(self.height, self.arm_scale, self.shoulder_width, self.hand_scale)

    @classmethod
    def robot_like(cls) -> HumanGap:
        """The zero gap: the simulated robot's proportions, speed and viewpoint as closely as the
        model allows. The eye height in the working posture equals the robot's head-camera height
        at its home posture, the shoulder-to-wrist reach the robot's shoulder-to-flange length
        (the XHand's wrist is at the flange), the shoulder width the robot's, a nominal human hand
        (1.0), speed 1 (the teleoperator's nominal durations), no walk-in, the head pitched as
        far down as the range allows (the robot's home pitch is 0.95 rad). What the proportions
        cannot match: the human's shoulders are ~0.82 h high (1.56 m at the robot-like height of
        1.91 m; the robot's are at 1.42 m, `robot_reference()["shoulder_height"]`)."""
        ref = robot_reference()
        head_pitch = float(np.clip(ref["head_pitch"], *HUMAN_GAP_RANGES["head_pitch"]))
        # the working eye height is linear in the height (fixed posture angles)
        per_metre = _eye_height(hm.BodyDims(height=1.0), head_pitch, WORK_LEAN, 0.0)
        height = float(np.clip(ref["eye_height"] / per_metre, *HUMAN_GAP_RANGES["height"]))
        arm = ref["reach"] / ((hm.UPPER_ARM + hm.FOREARM) * height)
        return cls(
            height=height,
            arm_scale=float(np.clip(arm, *HUMAN_GAP_RANGES["arm_scale"])),
            shoulder_width=float(
                np.clip(ref["shoulder_width"], *HUMAN_GAP_RANGES["shoulder_width"])
            ),
            # a human hand of the nominal size: the XHand (0.206 m, hand_scale 1.08) is not
            # human-proportioned
            hand_scale=1.0,
            speed=1.0,
            walk_in=0.0,
            head_pitch=head_pitch,
        )


@cache
def robot_reference() -> dict[str, float]:
    """The simulated robot's numbers the zero gap matches, read from the robot's model at its
    home posture: head-camera height (the two views' midpoint), shoulder height and width,
    shoulder-to-flange reach (arm straight), head pitch, the XHand's wrist-to-middle-tip length."""
    xml = scene_xml(lambda worldbody: None, 0.002, 64, 64)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    for group, joints in (
        ("torso", rm.TORSO_JOINTS),
        ("head", rm.HEAD_JOINTS),
        ("arm_left", rm.ARM_JOINTS["arm_left"]),
        ("arm_right", rm.ARM_JOINTS["arm_right"]),
    ):
        for name, q in zip(joints, rm.HOME[group]):
            d.qpos[m.joint(name).qposadr[0]] = q
    mujoco.mj_forward(m, d)
    cams = [d.cam_xpos[m.camera(c).id] for c in rm.CAMERAS]
    shoulders = [d.xpos[m.body(f"{arm}_link1").id] for arm in rm.ARMS]
    chain = [
        j for j in rm.s1_like_joints() if j.name.startswith("arm_left") or j.child == "arm_left_ee"
    ]
    reach = sum(float(np.linalg.norm(j.xyz)) for j in chain[1:])  # after the shoulder's origin
    joints = {j.name.split("_hand_", 1)[1]: j for j in xhand.hand_joints("left")}
    hand_length = (
        joints["mid_joint1"].xyz[2] + joints["mid_joint2"].xyz[2] + joints["mid_tip_joint"].xyz[2]
    )
    return {
        "eye_height": float((cams[0][2] + cams[1][2]) / 2),
        "shoulder_height": float((shoulders[0][2] + shoulders[1][2]) / 2),
        "shoulder_width": float(abs(shoulders[0][1] - shoulders[1][1])),
        "reach": reach,
        "head_pitch": float(rm.HOME["head"][1]),
        "hand_length": float(hand_length),
    }


# ---------------------------------------------------------------------- posture
HEAD_YAW_LIMIT = 0.6  # rad the head turns from the heading
WORK_LEAN = 0.15  # rad the trunk leans forward over the table while working
WALK_LEAN = 0.04
STAND_REACH = 0.9  # shoulder to wrist at the grasp, as a fraction of the arm's reach
REACH_LIMIT = 1.0  # shoulder to wrist target at most this x the reach, or it steps closer
MIN_FORWARD = 0.12  # m the wrist is at least ahead of the shoulder at the grasp
MAX_CROUCH = 0.3
STEP_HZ = 1.8
STEP_LENGTH = 0.3  # m at most
BOB = 0.02  # m peak to peak, once per step
SWAY = 0.02  # m peak to peak, once per stride
ARM_SWING = 0.04  # m forward and back while walking
FOOT_LIFT = 0.05
TOE_IN = 0.1  # rad the fingers point toward the midline when holding the box (as the robot's)
# The hands turn with the box, this fraction of its yaw to the heading. Keeping the heading's yaw
# (as the robot's wrists do) fails from ~0.2 rad of box yaw: on the side whose face turns toward
# the palm (the right hand for a negative yaw, the left for a positive one) the long fingertips
# hit the face, push the box round and the bar out of the hand (seeds 1000-1019: 13/20). Turning
# all the way (1.0) seats the bars so that the box pitches out of level when lifted (7/20).
YAW_FOLLOW = 0.7
BAR_MARGIN = 0.003  # m between the bar and the middle finger's proximal phalanx at the grasp


def _eye_height(dims: hm.BodyDims, pitch: float, lean: float, crouch: float) -> float:
    chest_z = hm.LUMBAR_HEIGHT * dims.height - crouch
    neck_z = chest_z + math.cos(lean) * hm.NECK_PIVOT * dims.height
    fx, fz = hm.EYE_FROM_NECK
    return neck_z + dims.height * (-math.sin(pitch) * fx + math.cos(pitch) * fz)


@dataclass
class Pose:
    """The human's intent at one instant (world frame): pelvis (x, y, heading), its height offset
    (bob, crouch), trunk lean, head yaw/pitch relative to the heading, lateral sway, wrist target
    poses and finger joint targets."""

    pelvis: np.ndarray  # (3,) x, y, heading
    drop: float  # m the pelvis is below standing (crouch, gait bob)
    sway: float  # m to the left (pelvis frame)
    lean: float
    head: np.ndarray  # (2,) yaw, pitch
    wrists: dict[str, np.ndarray]  # side -> (4, 4)
    fingers: dict[str, np.ndarray]  # side -> (16,)


def _slerp(qa: np.ndarray, qb: np.ndarray, s: float) -> np.ndarray:
    """Quaternion (w, x, y, z) SLERP at fraction s, the short way."""
    dot = float(qa @ qb)
    if dot < 0.0:
        qb, dot = -qb, -dot
    if dot > 0.9995:
        q = qa + s * (qb - qa)
        return q / np.linalg.norm(q)
    theta = math.acos(dot)
    return (math.sin((1 - s) * theta) * qa + math.sin(s * theta) * qb) / math.sin(theta)


def interpolate_pose(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Translation linear, rotation SLERP, at fraction s (`operator.interpolate_pose`, fast)."""
    q = _slerp(_quat_wxyz(a[:3, :3]), _quat_wxyz(b[:3, :3]), s)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q)
    return geo.make_pose(R.reshape(3, 3), (1.0 - s) * a[:3, 3] + s * b[:3, 3])


def _lerp_pose(a: Pose, b: Pose, s: float) -> Pose:
    return Pose(
        pelvis=a.pelvis
        + s * np.array([*(b.pelvis[:2] - a.pelvis[:2]), geo.wrap_angle(b.pelvis[2] - a.pelvis[2])]),
        drop=(1 - s) * a.drop + s * b.drop,
        sway=(1 - s) * a.sway + s * b.sway,
        lean=(1 - s) * a.lean + s * b.lean,
        head=(1 - s) * a.head + s * b.head,
        wrists={k: interpolate_pose(a.wrists[k], b.wrists[k], s) for k in a.wrists},
        fingers={k: (1 - s) * a.fingers[k] + s * b.fingers[k] for k in a.fingers},
    )


def _frame_from_z(origin, z_dir, x_hint) -> np.ndarray:
    z = np.asarray(z_dir, dtype=np.float64)
    z = z / max(np.linalg.norm(z), 1e-12)
    x = np.asarray(x_hint, dtype=np.float64) - (np.asarray(x_hint) @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    return geo.make_pose(
        np.column_stack([x, np.cross(z, x), z]), np.asarray(origin, dtype=np.float64)
    )


def two_bone(root, end, l1: float, l2: float, pole) -> np.ndarray:
    """The middle joint (elbow, knee) of a two-bone chain from `root` toward `end`, bent toward
    `pole` (a direction); the chain is straight toward `end` where it cannot reach it."""
    root, end = np.asarray(root, dtype=np.float64), np.asarray(end, dtype=np.float64)
    axis = end - root
    dist = float(np.linalg.norm(axis))
    u = axis / max(dist, 1e-9)
    d = float(np.clip(dist, abs(l1 - l2) + 1e-6, l1 + l2 - 1e-9))
    a = (l1 * l1 - l2 * l2 + d * d) / (2 * d)  # along the axis
    r = math.sqrt(max(l1 * l1 - a * a, 0.0))
    p = np.asarray(pole, dtype=np.float64) - (np.asarray(pole) @ u) * u
    if np.linalg.norm(p) < 1e-9:
        p = np.cross(u, [0.0, 0.0, 1.0])
    p = p / np.linalg.norm(p)
    return root + a * u + r * p


# hand shapes, HAND_JOINTS order: thumb cmc_flex, cmc_abd, mcp, ip; then index, middle, ring,
# little (mcp, pip, dip). The grasp asks for more than the bar allows: the servos then squeeze.
RELAXED = np.array([0.1, 0.0, 0.1, 0.1] + [0.25, 0.3, 0.15] * 4)
PRESHAPE = np.array([-0.35, 0.1, 0.0, 0.0] + [0.15, 0.1, 0.05] * 4)
POWER_GRASP = np.array([0.9, 0.3, 0.7, 0.7] + [1.6, 1.9, 1.3] * 4)
# Palm facing the midline, fingers forward, thumb up (hand-link frame columns in the heading
# frame): the robot script's PALM_INWARD hand orientation.
PALM_INWARD = {
    "left": np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),
    "right": np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}
HANGING = {  # palm toward the thigh, fingers down, thumb forward
    "left": np.column_stack([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    "right": np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
}
_OUT = {"left": 1.0, "right": -1.0}
# pick_place: the right hand's top grasp of the block (palm down, fingers forward; the thumb on
# the hand's +y, the body's midline side)
PALM_DOWN_RIGHT = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
PICK_PRESHAPE = np.array([-0.35, 0.7, 0.0, 0.0] + [0.1, 0.05, 0.0] * 4)  # thumb up and out
# fingers curl over the far face; the thumb, flexed and abducted, points down the near face and
# presses it forward: the grasp asks for more than the block allows, the servos then squeeze
PICK_GRASP = np.array([1.3, 0.7, 0.6, 0.8] + [1.6, 1.5, 1.0] * 4)
PICK_RELEASE = np.array([-0.2, 0.7, 0.0, 0.0] + [0.3, 0.2, 0.1] * 4)
# m along the hand (x hand_scale) where the block's near face is held: the flexed thumb comes
# down behind it (its far face is then at 0.086 m, short of the knuckles, at hand_scale 1)
PICK_NEAR_FACE = 0.036
PICK_PALM_GAP = 0.002  # m between the palm and the block's top at the grasp
PICK_PREGRASP_UP = 0.08
PICK_LIFT = 0.12
PICK_OVER_BIN = 0.07  # m the block's bottom is above the bin's floor when carried there
PICK_LOWER = 0.05
PICK_RETRACT = 0.08
# s at speed 1: box_lift's for the reach and grasp, the teleoperator's pick_place ones after it
PICK_DURATIONS = {
    "raise": 0.8,
    "pregrasp": 1.2,
    "descend": 1.2,
    "close": 1.0,
    "lift": 2.0,
    "lower": 1.2,
    "release": 0.8,
    "retract": 1.2,
    "open": 0.6,
}
HUMAN_TASKS = ("box_lift", "pick_place")
HUMAN_THUMB_LINKS = ("thumb_proximal", "thumb_distal")  # the thumb's bodies that make a grasp

# durations (s at speed 1): the teleoperator's nominal ones (its pregrasp split in two)
DURATIONS = {"raise": 0.8, "pregrasp": 1.2, "lower": 1.2, "reach": 1.2, "close": 1.0, "lift": 2.0}
SQUEEZE_S = 0.15
HOLD_S = 1.0
LIFT = 0.11

_r, _p, _y = rm.HAND_MOUNT_RPY
HAND_MOUNT = geo.rot_z(np.array(_y)) @ geo.rot_y(np.array(_p)) @ geo.rot_x(np.array(_r))
FLANGE_FROM_HAND = geo.make_pose(HAND_MOUNT.T, np.zeros(3))
"""hand_link @ this = the flange pose that would carry the robot's hand there."""

KEYPOINT_NAMES = (
    "wrist",
    "thumb-metacarpal",
    "thumb-phalanx-proximal",
    "thumb-phalanx-distal",
    "thumb-tip",
) + tuple(
    f"{f}-finger-{j}" if f != "little" else f"pinky-finger-{j}"
    for f in ("index", "middle", "ring", "little")
    for j in ("metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip")
)
"""The 25 WebXR hand joints, in WebXR order."""


@dataclass
class HumanEpisode:
    """One human demonstration, T frames at `fps` (frame 0 before anything moves); float64 poses
    in the world frame (x forward, y left, z up)."""

    timestamps: np.ndarray  # (T,) s from 0
    fps: float
    seed: int
    task: str
    gap: HumanGap
    success: bool
    milestones: dict[str, bool]
    initial_conditions: InitialConditions
    pelvis: np.ndarray  # (T, 4, 4) x = heading, z up
    chest: np.ndarray  # (T, 4, 4)
    head: np.ndarray  # (T, 4, 4) headset: x = view, y left, z up, origin between the cameras
    head_yaw_pitch: np.ndarray  # (T, 2) relative to the pelvis heading; + = left, + = nose down
    hand_link: dict[str, np.ndarray]  # side -> (T, 4, 4), the XHand hand-link convention
    flange: dict[str, np.ndarray]  # side -> (T, 4, 4) = hand_link @ FLANGE_FROM_HAND
    hand_keypoints: dict[str, np.ndarray]  # side -> (T, 25, 3) WebXR joints, hand-link frame
    images_left: np.ndarray  # (T, H, W, 3) uint8 RGB, (T, 0, 0, 3) without rendering
    images_right: np.ndarray
    start_point: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (x, y, heading)
    stand_point: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phases: list[tuple[str, float]] = field(default_factory=list)  # (name, start time s)
    max_arm_stretch: float = 0.0  # max shoulder-wrist distance / reach over the episode

    def __len__(self) -> int:
        return len(self.timestamps)


# ---------------------------------------------------------------------- the demonstrator
class HumanDemonstrator:
    """The scripted human in one task's scene; the compiled model is reused across seeds."""

    def __init__(
        self,
        task: str = "box_lift",
        gap: HumanGap | None = None,
        image_size: tuple[int, int] = (96, 128),
        fps: float = 30.0,
        scene_spread: float = 1.0,
    ):
        self.gap = (gap or HumanGap()).check()
        self.dims = self.gap.dims
        if (
            not isinstance(image_size, (tuple, list))
            or len(image_size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in image_size)
        ):
            raise SimSettingError("image_size", image_size, "(height, width), both > 0")
        self.image_size = (int(image_size[0]), int(image_size[1]))
        if not isinstance(fps, (int, float)) or not fps > 0:
            raise SimSettingError("fps", fps, "a positive rate that divides 600 Hz")
        steps = 1.0 / (fps * PHYSICS_DT)
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise SimSettingError(
                "fps", fps, "a positive rate that divides 600 Hz (30, 60, 10, ...)"
            )
        self.fps = float(fps)
        self.steps_per_frame = int(round(steps))
        if task not in HUMAN_TASKS:
            raise SimSettingError("task", task, f"one of {', '.join(HUMAN_TASKS)}")
        self.task: Task = make_task(task, scene_spread)
        h, w = self.image_size
        xml = scene_xml(self.task.add_objects, PHYSICS_DT, h, w, add_agent=hm.add_human(self.dims))
        self.model = mujoco.MjModel.from_xml_string(hm.with_hand_welds(xml))
        self.data = mujoco.MjData(self.model)
        self.task.bind(self.model, thumb=HUMAN_THUMB_LINKS)
        # per task: where it stands, what it does there, what it looks at while working
        self._stand_point, self._script, self._focus = {
            "box_lift": (self._box_lift_stand, self._box_lift, self._box_centre),
            "pick_place": (self._pick_place_stand, self._pick_place, self._block_centre),
        }[task]
        m = self.model
        self._mocap = {name: int(m.body(name).mocapid[0]) for name in hm.HUMAN_BODIES}
        self._wrist_mocap = {s: int(m.body(hm.WRIST_TARGETS[s]).mocapid[0]) for s in hm.SIDES}
        self._hand_body = {s: m.body(hm.HAND_LINKS[s]).id for s in hm.SIDES}
        self._hand_qpos = {s: int(m.joint(f"{s}_hand_free").qposadr[0]) for s in hm.SIDES}
        self._hand_dof = {s: int(m.joint(f"{s}_hand_free").dofadr[0]) for s in hm.SIDES}
        self._actuators = {
            s: np.array([m.actuator(j).id for j in hm.HAND_JOINTS[s]]) for s in hm.SIDES
        }
        self._finger_qpos = {
            s: np.array([m.joint(j).qposadr[0] for j in hm.HAND_JOINTS[s]]) for s in hm.SIDES
        }
        self._keypoint_ids = {s: self._keypoint_sources(s) for s in hm.SIDES}
        self.tracker = MilestoneTracker(self.task.milestones)
        self._renderers = None
        table = m.geom(f"{self.task.table}_top")
        self._table_edge_x = float(m.body(self.task.table).pos[0] - table.size[0])
        self._palm_centre = {
            s: m.site_pos[m.site(f"{s}_hand_palm_centre").id].copy() for s in hm.SIDES
        }

    def _keypoint_sources(self, side: str) -> list[tuple[str, int]]:
        m = self.model
        out = [("wrist", -1)]
        for link in hm.THUMB_LINKS:
            out.append(("body", m.body(f"{side}_hand_thumb_{link}").id))
        out.append(("site", m.site(f"{side}_hand_thumb_tip").id))
        for f in hm.LONG_FINGERS:
            out.append(("site", m.site(f"{side}_hand_{f}_metacarpal").id))
            for link in hm.LONG_LINKS:
                out.append(("body", m.body(f"{side}_hand_{f}_{link}").id))
            out.append(("site", m.site(f"{side}_hand_{f}_tip").id))
        return out

    def close(self) -> None:
        for r in self._renderers or []:
            r.close()
        self._renderers = None

    # ------------------------------------------------------------------ kinematics
    def _shoulders(self, pose: Pose) -> dict[str, np.ndarray]:
        chest = self._chest(pose)
        z = (hm.SHOULDER_HEIGHT - hm.LUMBAR_HEIGHT) * self.dims.height
        half = self.dims.shoulder_width / 2
        return {
            s: chest[:3, :3] @ np.array([0.0, _OUT[s] * half, z]) + chest[:3, 3] for s in hm.SIDES
        }

    def _pelvis(self, pose: Pose) -> np.ndarray:
        x, y, heading = pose.pelvis
        R = geo.rot_z(np.array(heading))
        p = np.array([x, y, hm.PELVIS_HEIGHT * self.dims.height - pose.drop])
        p = p + R @ np.array([0.0, pose.sway, 0.0])
        return geo.make_pose(R, p)

    def _chest(self, pose: Pose) -> np.ndarray:
        pelvis = self._pelvis(pose)
        R = pelvis[:3, :3] @ geo.rot_y(np.array(pose.lean))
        up = (hm.LUMBAR_HEIGHT - hm.PELVIS_HEIGHT) * self.dims.height
        return geo.make_pose(R, pelvis[:3, 3] + np.array([0.0, 0.0, up]))

    def _head(self, pose: Pose) -> np.ndarray:
        chest = self._chest(pose)
        neck = chest[:3, 3] + chest[:3, :3] @ np.array([0.0, 0.0, hm.NECK_PIVOT * self.dims.height])
        yaw, pitch = pose.head
        R = geo.rot_z(np.array(pose.pelvis[2] + yaw)) @ geo.rot_y(np.array(pitch))
        fx, fz = hm.EYE_FROM_NECK
        return geo.make_pose(R, neck + R @ (self.dims.height * np.array([fx, 0.0, fz])))

    def _look_yaw(self, pose: Pose, point: np.ndarray) -> float:
        """The head's yaw (relative to the heading, within +-`HEAD_YAW_LIMIT`) toward `point`."""
        head = self._head(pose)[:3, 3]
        local = geo.rot_z(np.array(-pose.pelvis[2])) @ (point - head)
        yaw = float(np.arctan2(local[1], local[0]))
        return float(np.clip(yaw, -HEAD_YAW_LIMIT, HEAD_YAW_LIMIT))

    # ------------------------------------------------------------------ planning
    def _box_yaw(self) -> float:
        """The box's yaw in the world (the heading its side faces run along)."""
        R = self.task.box_pose(self.data)[:3, :3]
        return float(math.atan2(R[1, 0], R[0, 0]))

    def _hand_yaw(self, heading: float) -> float:
        """The grasp frames' yaw (before the toe-in): `YAW_FOLLOW` of the way from `heading` to
        the box's."""
        return heading + YAW_FOLLOW * float(geo.wrap_angle(self._box_yaw() - heading))

    def _grasp_wrist(self, side: str, heading: float, up: float = 0.0) -> np.ndarray:
        """The wrist pose that puts the bar across the palm just short of the knuckles, the
        hand turned toward the box's yaw (`YAW_FOLLOW`), toed in."""
        task, d, s = self.task, self.data, self.dims.hand_scale
        toe = -TOE_IN if side == "left" else TOE_IN
        R = geo.rot_z(np.array(self._hand_yaw(heading) + toe)) @ PALM_INWARD[side]
        geo_mid = hm.LONG_FINGER_GEOMETRY["middle"]
        z_bar = (
            geo_mid[1][2] * s - task.handle_radius - geo_mid[3] * hm.finger_girth(s) - BAR_MARGIN
        )
        # the hand's middle 1 cm below the handle's grip point (room for the thumb under the
        # upper stub); thumb up: the left hand's -y, the right's +y point up
        y_up = -1.0 if side == "left" else 1.0
        in_hand = np.array(
            [hm.PALM_HALF_THICKNESS * s + task.handle_radius + 0.001, 0.01 * y_up, z_bar]
        )
        at = task.handle(d, side)
        return geo.make_pose(R, at - R @ in_hand + np.array([0.0, 0.0, up]))

    def _plan_stand(
        self,
        start: np.ndarray,
        wrists: dict[str, np.ndarray],
        centre: np.ndarray,
        lateral: float = 0.0,
    ) -> tuple[np.ndarray, float]:
        """Stand point (x, y, heading) and crouch (m) from the human's own reach: the working
        hands' wrists (`wrists`, side -> world position at the grasp) at `STAND_REACH` of the arm
        from their shoulders, the pelvis `lateral` m left of `centre` across the heading."""
        heading = float(start[2])
        Rz = geo.rot_z(np.array(heading))
        sides = tuple(wrists)
        # the heading frame at the centre
        local = {s: Rz.T @ (w - np.r_[centre[:2], 0.0]) for s, w in wrists.items()}
        dims = self.dims
        probe = Pose(
            pelvis=np.array([0.0, 0.0, 0.0]),
            drop=0.0,
            sway=0.0,
            lean=WORK_LEAN,
            head=np.zeros(2),
            wrists={},
            fingers={},
        )
        sh = self._shoulders(probe)  # heading frame, pelvis at the origin
        k = STAND_REACH * dims.reach
        dzs = [sh[s][2] - wrists[s][2] for s in sides]
        dys = [abs(sh[s][1] + lateral - local[s][1]) for s in sides]
        dz, dy = max(dzs), max(dys)
        crouch = 0.0
        if k * k - dy * dy - MIN_FORWARD**2 < dz * dz:
            crouch = float(
                np.clip(dz - math.sqrt(max(k * k - dy * dy - MIN_FORWARD**2, 0.0)), 0.0, MAX_CROUCH)
            )
        dz -= crouch
        dx = math.sqrt(max(k * k - dz * dz - dy * dy, MIN_FORWARD**2))
        wrist_x = float(np.mean([local[s][0] for s in sides]))
        shoulder_x = float(np.mean([sh[s][0] for s in sides]))
        pelvis_local_x = wrist_x - dx - shoulder_x
        # keep the body clear of the table (the chest's front and the pelvis')
        edge = Rz.T @ (np.array([self._table_edge_x, centre[1], 0.0]) - np.r_[centre[:2], 0.0])
        g = dims.girth
        limit = min(edge[0] - 0.09 * g - 0.05, edge[0] - shoulder_x - 0.1 * g - 0.03)
        pelvis_local_x = min(pelvis_local_x, limit)
        stand = np.r_[centre[:2], 0.0] + Rz @ np.array([pelvis_local_x, lateral, 0.0])
        return np.array([stand[0], stand[1], heading]), crouch

    # ------------------------------------------------------------------ one episode
    def run(self, seed: int = 0, render: bool = True) -> HumanEpisode:
        m, d, gap = self.model, self.data, self.gap
        rng, _ = seeding.np_random(seed)
        init = self.task.sample(rng)  # exactly the robot env's draw for this seed
        style = np.random.default_rng([int(seed), 7])  # the human's own stream (head motion)
        mujoco.mj_resetData(m, d)
        self.task.place(d, init)
        mujoco.mj_forward(m, d)
        heading = float(init.base[2])
        back = geo.rot_z(np.array(heading)) @ np.array([-gap.walk_in, 0.0, 0.0])
        start = np.array([init.base[0] + back[0], init.base[1] + back[1], heading])
        stand, crouch = self._stand_point(start)
        focus = self._focus()
        # smooth natural head motion: two slow sinusoids per axis
        freqs = style.uniform(0.2, 0.7, (2, 2))
        offsets = style.uniform(0, 2 * np.pi, (2, 2))
        amps = np.array([[0.012, 0.006], [0.01, 0.005]])

        def head_noise(t: float) -> np.ndarray:
            return (amps * np.sin(2 * np.pi * freqs * t + offsets)).sum(axis=1)

        pose = Pose(
            pelvis=start.copy(),
            drop=0.0,
            sway=0.0,
            lean=WALK_LEAN,
            head=np.array([0.0, 0.6 * gap.head_pitch]),
            wrists={},
            fingers={s: RELAXED.copy() for s in hm.SIDES},
        )
        pose.head[0] = self._look_yaw(pose, focus)
        pose.wrists = self._hanging(pose)
        self.state = _RunState(pose=pose, feet=self._stance_feet(pose))
        for side in hm.SIDES:
            self._place_hand(side, pose.wrists[side])
            d.qpos[self._finger_qpos[side]] = RELAXED
            d.ctrl[self._actuators[side]] = RELAXED
        mujoco.mj_forward(m, d)
        for _ in range(int(round(SETTLE_S / PHYSICS_DT))):
            mujoco.mj_step(m, d)
        self.tracker.reset()
        rec = _Recorder(self, render, head_noise)
        rec.frame()
        phases: list[tuple[str, float]] = []

        def go(goal: Pose, seconds: float, name: str, walk: _Walk | None = None) -> None:
            phases.append((name, rec.t))
            a = self.state.pose
            n = max(1, int(round(seconds / PHYSICS_DT)))
            for k in range(1, n + 1):
                s = min_jerk(k / n) if walk is None else walk.progress(k * PHYSICS_DT)
                cur = _lerp_pose(a, goal, s)
                if walk is not None:
                    walk.apply(cur, k * PHYSICS_DT, self.state)
                self.state.pose = cur
                self._command(cur)
                mujoco.mj_step(m, d)
                rec.tick()
            self.state.pose = goal
            if walk is not None:
                self.state.feet = self._stance_feet(goal)

        # walk in
        dist = float(np.linalg.norm(stand[:2] - start[:2]))
        if dist > 0.01:
            goal = Pose(
                pelvis=stand.copy(),
                drop=0.0,
                sway=0.0,
                lean=WALK_LEAN,
                head=pose.head.copy(),
                wrists={},
                fingers={s: RELAXED.copy() for s in hm.SIDES},
            )
            goal.wrists = self._hanging(goal)
            goal.head[0] = self._look_yaw(goal, focus)
            walk = _Walk(self, start, stand, dist)
            go(goal, walk.duration, "walk", walk)
        # the trunk leans, the knees bend if needed, eyes on the task's object
        work = Pose(
            pelvis=stand.copy(),
            drop=crouch,
            sway=0.0,
            lean=WORK_LEAN,
            head=np.zeros(2),
            wrists={},
            fingers={s: PRESHAPE.copy() for s in hm.SIDES},
        )
        work.head = np.array([self._look_yaw(work, focus), gap.head_pitch])
        self._script(go, work)
        return rec.episode(seed, init, start, stand, phases)

    # ------------------------------------------------------------------ the task scripts
    def _box_centre(self) -> np.ndarray:
        return self.task.box_pose(self.data)[:3, 3]

    def _block_centre(self) -> np.ndarray:
        return self.task.block_pose(self.data)[:3, 3]

    def _box_lift_stand(self, start: np.ndarray) -> tuple[np.ndarray, float]:
        heading = float(start[2])
        wrists = {s: self._grasp_wrist(s, heading)[:3, 3] for s in hm.SIDES}
        stand, crouch = self._plan_stand(start, wrists, self._box_centre())
        # no walk-in: it works from where it starts, as the robot does, if its arms reach the
        # bars from there (a short-armed human steps up to its own stand point)
        if self.gap.walk_in == 0.0 and self._reaches(start, crouch, wrists):
            stand = start.copy()
        return stand, crouch

    def _reaches(self, at: np.ndarray, crouch: float, wrists: dict[str, np.ndarray]) -> bool:
        """Whether each shoulder is within the arm's reach of its wrist target, standing at `at`
        (x, y, heading) in the working posture."""
        pose = Pose(at.copy(), crouch, 0.0, WORK_LEAN, np.zeros(2), {}, {})
        shoulders = self._shoulders(pose)
        return all(
            np.linalg.norm(w - shoulders[s]) <= REACH_LIMIT * self.dims.reach
            for s, w in wrists.items()
        )

    def _box_lift(self, go: _Go, work: Pose) -> None:
        """Hands up and out with the palms inward, above and behind the bars, down, onto them, a
        power grasp, lift, hold."""
        heading, sp, pitch = float(work.pelvis[2]), self.gap.speed, self.gap.head_pitch
        behind = {}
        Rz = geo.rot_z(np.array(self._hand_yaw(heading)))  # behind and outside along the hands
        for side in hm.SIDES:
            T = self._grasp_wrist(side, heading)
            behind[side] = geo.make_pose(
                T[:3, :3], T[:3, 3] + Rz @ np.array([-0.08, 0.04 * _OUT[side], 0.0])
            )
        above = {s: _raised(T, 0.14) for s, T in behind.items()}
        raised = {}
        for side, T in above.items():
            Rz = geo.rot_z(np.array(heading))
            raised[side] = geo.make_pose(
                T[:3, :3], T[:3, 3] + Rz @ np.array([-0.15, 0.05 * _OUT[side], -0.1])
            )
        go(_replace(work, wrists=raised), DURATIONS["raise"] / sp, "raise")
        go(_replace(work, wrists=above), DURATIONS["pregrasp"] / sp, "pregrasp")
        go(_replace(work, wrists=behind), DURATIONS["lower"] / sp, "lower")
        grasp = {s: self._grasp_wrist(s, heading) for s in hm.SIDES}
        go(_replace(work, wrists=grasp), DURATIONS["reach"] / sp, "reach")
        closed = _replace(work, wrists=grasp, fingers={s: POWER_GRASP.copy() for s in hm.SIDES})
        go(closed, DURATIONS["close"] / sp, "close")
        go(closed, SQUEEZE_S, "squeeze")
        lifted = {s: _raised(T, LIFT) for s, T in grasp.items()}
        top = _replace(closed, wrists=lifted, head=np.array([work.head[0], max(0.0, pitch - 0.1)]))
        go(top, DURATIONS["lift"] / sp, "lift")
        go(top, HOLD_S, "hold")

    def _pick_wrist(self, up: float = 0.0) -> np.ndarray:
        """The right wrist pose of the top grasp: palm down on the block, turned with it, the
        fingers over its far face, the thumb's root behind its near face."""
        task, s = self.task, self.dims.hand_scale
        block = task.block_pose(self.data)
        R = geo.rot_z(np.array(geo.yaw_of(block[:3, :3]))) @ PALM_DOWN_RIGHT
        hx, _, hz = task.block_half
        palm = self._palm_centre["right"]
        # the block's centre in the hand-link frame: below the palm (+x), its near face just
        # ahead of where the flexed thumb comes down (+z), under the palm's middle (y)
        in_hand = np.array([palm[0] + hz + PICK_PALM_GAP, palm[1], PICK_NEAR_FACE * s + hx])
        return geo.make_pose(R, block[:3, 3] - R @ in_hand + np.array([0.0, 0.0, up]))

    def _pick_place_stand(self, start: np.ndarray) -> tuple[np.ndarray, float]:
        # the right shoulder behind the grasp, the other hand idle; it walks there whatever
        # walk_in is, as the robot drives to the counter
        wrist = self._pick_wrist()[:3, 3]
        return self._plan_stand(start, {"right": wrist}, wrist, self.dims.shoulder_width / 2)

    def _pick_place(self, go: _Go, work: Pose) -> None:
        """The right hand over the block, down onto it, a top grasp (palm on top, fingers over
        the far face, thumb down the near face), lift; a side step left carrying it over the bin,
        lower, open, hand up, hold. The left hand hangs."""
        task, d, sp = self.task, self.data, self.gap.speed
        heading = float(work.pelvis[2])
        Rz = geo.rot_z(np.array(heading))

        def with_right(pose: Pose, wrist: np.ndarray, fingers: np.ndarray) -> Pose:
            idle = self._hanging(pose)["left"]
            return _replace(
                pose,
                wrists={"left": idle, "right": wrist},
                fingers={"left": RELAXED.copy(), "right": fingers.copy()},
            )

        grasp = self._pick_wrist()
        above = self._pick_wrist(PICK_PREGRASP_UP)
        raised = geo.make_pose(above[:3, :3], above[:3, 3] + Rz @ np.array([-0.15, -0.05, 0.0]))
        t = {name: seconds / sp for name, seconds in PICK_DURATIONS.items()}
        go(with_right(work, raised, PRESHAPE), t["raise"], "raise")
        go(with_right(work, above, PICK_PRESHAPE), t["pregrasp"], "pregrasp")
        go(with_right(work, grasp, PICK_PRESHAPE), t["descend"], "descend")
        closed = with_right(work, grasp, PICK_GRASP)
        go(closed, t["close"], "close")
        go(closed, SQUEEZE_S, "squeeze")
        up = _raised(grasp, PICK_LIFT)
        go(with_right(work, up, PICK_GRASP), t["lift"], "lift")
        # carry: a side step left while the hand moves the block over the bin (a little short of
        # its middle: the fingers open toward its far wall)
        bin_centre = task.bin_position(d)
        block = task.block_pose(d)[:3, 3]
        held = block - up[:3, 3]  # the block from the wrist, as held
        over = bin_centre + Rz @ np.array([-0.03, 0.0, 0.0])
        over[2] = bin_centre[2] + task.bin_wall[0] + task.block_half[2] + PICK_OVER_BIN
        across = float((Rz.T @ (bin_centre - block))[1])  # the bin's offset across the heading
        shift = Rz @ np.array([0.0, across, 0.0])
        stand = work.pelvis + np.array([shift[0], shift[1], 0.0])
        carry = _replace(work, pelvis=stand)
        carry.head = np.array([self._look_yaw(carry, bin_centre), self.gap.head_pitch])
        carried = geo.make_pose(up[:3, :3], over - held)
        walk = _Walk(self, work.pelvis, stand, float(np.linalg.norm(stand[:2] - work.pelvis[:2])))
        walk.swing = ("left",)
        go(with_right(carry, carried, PICK_GRASP), walk.duration, "carry", walk)  # walking pace
        down, back = _raised(carried, -PICK_LOWER), _raised(carried, PICK_RETRACT)
        go(with_right(carry, down, PICK_GRASP), t["lower"], "lower")
        go(with_right(carry, down, PICK_RELEASE), t["release"], "release")
        go(with_right(carry, back, PICK_RELEASE), t["retract"], "retract")
        go(with_right(carry, back, PRESHAPE), t["open"], "open")
        go(self.state.pose, HOLD_S, "hold")

    def _hanging(self, pose: Pose) -> dict[str, np.ndarray]:
        sh = self._shoulders(pose)
        Rz = geo.rot_z(np.array(pose.pelvis[2]))
        out = {}
        for side in hm.SIDES:
            offset = Rz @ np.array([0.04, 0.05 * _OUT[side], -0.95 * self.dims.reach])
            out[side] = geo.make_pose(Rz @ HANGING[side], sh[side] + offset)
        return out

    def _stance_feet(self, pose: Pose) -> dict[str, np.ndarray]:
        x, y, heading = pose.pelvis
        Rz = geo.rot_z(np.array(heading))
        return {
            s: np.array([x, y, 0.0])
            + Rz @ np.array([0.0, _OUT[s] * hm.HIP_HALF_WIDTH * self.dims.height, 0.0])
            for s in hm.SIDES
        }

    def _place_hand(self, side: str, T: np.ndarray) -> None:
        d = self.data
        q = _quat_wxyz(T[:3, :3])
        d.mocap_pos[self._wrist_mocap[side]] = T[:3, 3]
        d.mocap_quat[self._wrist_mocap[side]] = q
        a = self._hand_qpos[side]
        d.qpos[a : a + 3] = T[:3, 3]
        d.qpos[a + 3 : a + 7] = q
        v = self._hand_dof[side]
        d.qvel[v : v + 6] = 0.0

    def _command(self, pose: Pose) -> None:
        d = self.data
        for side in hm.SIDES:
            T = pose.wrists[side]
            d.mocap_pos[self._wrist_mocap[side]] = T[:3, 3]
            d.mocap_quat[self._wrist_mocap[side]] = _quat_wxyz(T[:3, :3])
            d.ctrl[self._actuators[side]] = pose.fingers[side]

    def hand_pose(self, side: str) -> np.ndarray:
        b = self._hand_body[side]
        return geo.make_pose(self.data.xmat[b].reshape(3, 3), self.data.xpos[b])

    def keypoints(self, side: str) -> np.ndarray:
        """(25, 3) WebXR joints of one hand in its hand-link frame, from the simulated bodies."""
        d = self.data
        T = self.hand_pose(side)
        pts = []
        for kind, i in self._keypoint_ids[side]:
            if kind == "wrist":
                pts.append(T[:3, 3])
            elif kind == "body":
                pts.append(d.xpos[i])
            else:
                pts.append(d.site_xpos[i])
        return (np.array(pts) - T[:3, 3]) @ T[:3, :3]

    # ------------------------------------------------------------------ the visual body
    def pose_body(self, pose: Pose, feet: dict[str, np.ndarray], head_noise: np.ndarray) -> dict:
        """Place the visual mocap bodies for `pose` (arms to the measured wrists); returns the
        frames recorded per frame."""
        d, dims = self.data, self.dims
        pelvis, chest = self._pelvis(pose), self._chest(pose)
        noisy = _replace(pose, head=pose.head + head_noise)
        head = self._head(noisy)
        frames = {"human_pelvis": pelvis, "human_chest": chest, "human_head": head}
        sh = self._shoulders(pose)
        Rz = pelvis[:3, :3]
        stretch = 0.0
        for side in hm.SIDES:
            wrist = self.hand_pose(side)[:3, 3]
            pole = Rz @ np.array([-0.3, 0.5 * _OUT[side], -1.0])  # elbow down, out, a bit back
            elbow = two_bone(sh[side], wrist, dims.upper_arm, dims.forearm, pole)
            stretch = max(stretch, float(np.linalg.norm(wrist - sh[side])) / dims.reach)
            fwd = Rz[:, 0]
            frames[f"human_{side}_upper_arm"] = _frame_from_z(sh[side], elbow - sh[side], fwd)
            frames[f"human_{side}_forearm"] = _frame_from_z(elbow, wrist - elbow, fwd)
            hip = pelvis[:3, 3] + Rz @ np.array(
                [0.0, _OUT[side] * hm.HIP_HALF_WIDTH * dims.height, 0.0]
            )
            ankle = feet[side] + np.array([0.0, 0.0, hm.ANKLE_HEIGHT * dims.height])
            knee = two_bone(hip, ankle, dims.thigh, dims.shin, Rz @ np.array([1.0, 0.0, 0.0]))
            frames[f"human_{side}_thigh"] = _frame_from_z(hip, knee - hip, fwd)
            frames[f"human_{side}_shin"] = _frame_from_z(knee, ankle - knee, fwd)
            frames[f"human_{side}_foot"] = geo.make_pose(Rz, ankle)
        for name, T in frames.items():
            d.mocap_pos[self._mocap[name]] = T[:3, 3]
            d.mocap_quat[self._mocap[name]] = _quat_wxyz(T[:3, :3])
        return {
            "pelvis": pelvis,
            "chest": chest,
            "head": head,
            "head_yaw_pitch": noisy.head,
            "stretch": stretch,
        }

    def render_views(self) -> tuple[np.ndarray, np.ndarray]:
        if self._renderers is None:
            from dexroam_train.sim.env import load_triton_before_egl

            load_triton_before_egl()
            h, w = self.image_size
            self._renderers = [mujoco.Renderer(self.model, h, w) for _ in rm.CAMERAS]
        views = []
        for renderer, camera in zip(self._renderers, rm.CAMERAS):
            renderer.update_scene(self.data, camera=camera)
            views.append(renderer.render().copy())
        return views[0], views[1]


_Go = Callable[..., None]  # go(goal pose, seconds, phase name, walk=None)


@dataclass
class _RunState:
    pose: Pose
    feet: dict[str, np.ndarray]


def _raised(T: np.ndarray, dz: float) -> np.ndarray:
    """Pose T moved up by dz (world z)."""
    return geo.make_pose(T[:3, :3], T[:3, 3] + [0.0, 0.0, dz])


def _replace(pose: Pose, **changes) -> Pose:
    values = {f.name: getattr(pose, f.name) for f in fields(pose)}
    values.update(changes)
    return Pose(**values)


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


class _Walk:
    """A short walk from `start` to `stand`: steps at STEP_HZ (the right foot first, a closing
    step brings the feet together), pelvis bob (once per step) and sway (once per stride), legs
    swinging, arms swinging opposite."""

    def __init__(self, demo: HumanDemonstrator, start: np.ndarray, stand: np.ndarray, dist: float):
        self.demo, self.start, self.stand = demo, start, stand
        steps = max(2, math.ceil(dist / STEP_LENGTH))
        self.steps = steps + 1
        self.duration = self.steps / STEP_HZ
        self.Rz = geo.rot_z(np.array(float(start[2])))
        self.swing: tuple[str, ...] = hm.SIDES  # the hands that swing (not one that carries)
        lead = 0.5 / steps  # a foot lands half a step ahead of the pelvis
        feet = {side: self._point(0.0, side) for side in hm.SIDES}
        self.swings = []  # (t0, t1, side, from, to)
        for i in range(self.steps):
            side = hm.SIDES[(i + 1) % 2]
            t0, t1 = i / STEP_HZ, (i + 1) / STEP_HZ
            s = 1.0 if i >= self.steps - 2 else min(1.0, min_jerk(t1 / self.duration) + lead)
            target = self._point(s, side)
            self.swings.append((t0, t1, side, feet[side], target))
            feet[side] = target

    def progress(self, t: float) -> float:
        return min_jerk(t / self.duration)

    def _point(self, s: float, side: str) -> np.ndarray:
        p = self.start[:2] + s * (self.stand[:2] - self.start[:2])
        half = hm.HIP_HALF_WIDTH * self.demo.dims.height
        return np.r_[p, 0.0] + self.Rz @ np.array([0.0, _OUT[side] * half, 0.0])

    def feet(self, t: float) -> dict[str, np.ndarray]:
        out = {side: self._point(0.0, side) for side in hm.SIDES}
        for t0, t1, side, a, b in self.swings:
            if t >= t1:
                out[side] = b
            elif t >= t0:
                tau = (t - t0) / (t1 - t0)
                p = a + min_jerk(tau) * (b - a)
                p[2] = FOOT_LIFT * math.sin(math.pi * tau)
                out[side] = p
        return out

    def apply(self, pose: Pose, t: float, state: _RunState) -> None:
        phase = STEP_HZ * t
        pose.drop = pose.drop + 0.5 * BOB * (1 - math.cos(2 * math.pi * phase))
        pose.sway = 0.5 * SWAY * math.sin(math.pi * phase)
        swing = math.sin(math.pi * phase)
        for side in self.swing:
            T = pose.wrists[side].copy()
            T[:3, 3] += self.Rz @ np.array([_OUT[side] * ARM_SWING * swing, 0.0, 0.0])
            pose.wrists[side] = T
        state.feet = self.feet(t)


class _Recorder:
    """Samples the episode at the demonstrator's fps."""

    def __init__(self, demo: HumanDemonstrator, render: bool, head_noise):
        self.demo, self.render, self.head_noise = demo, render, head_noise
        self.steps = 0
        self.rows: dict[str, list] = {
            k: [] for k in ("pelvis", "chest", "head", "yaw_pitch", "left", "right")
        }
        self.hands = {s: [] for s in hm.SIDES}
        self.keypoints = {s: [] for s in hm.SIDES}
        self.milestones: dict[str, bool] = {}
        self.stretch = 0.0

    @property
    def t(self) -> float:
        return self.steps * PHYSICS_DT

    def tick(self) -> None:
        self.steps += 1
        if self.steps % self.demo.steps_per_frame == 0:
            self.frame()

    def frame(self) -> None:
        demo = self.demo
        m, d = demo.model, demo.data
        st = demo.state
        frames = demo.pose_body(st.pose, st.feet, self.head_noise(self.t))
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        self.rows["pelvis"].append(frames["pelvis"])
        self.rows["chest"].append(frames["chest"])
        self.rows["head"].append(frames["head"])
        self.rows["yaw_pitch"].append(frames["head_yaw_pitch"])
        self.stretch = max(self.stretch, frames["stretch"])
        for side in hm.SIDES:
            self.hands[side].append(demo.hand_pose(side))
            self.keypoints[side].append(demo.keypoints(side))
        if self.render:
            left, right = demo.render_views()
            self.rows["left"].append(left)
            self.rows["right"].append(right)
        self.milestones = demo.tracker.update(demo.task.conditions(d))

    def episode(self, seed, init, start, stand, phases) -> HumanEpisode:
        demo = self.demo
        T = len(self.rows["pelvis"])
        empty = np.zeros((T, 0, 0, 3), dtype=np.uint8)
        hands = {s: np.array(v) for s, v in self.hands.items()}
        return HumanEpisode(
            timestamps=np.arange(T, dtype=np.float64) / demo.fps,
            fps=demo.fps,
            seed=int(seed),
            task=demo.task.name,
            gap=demo.gap,
            success=demo.task.succeeded(demo.data, self.milestones),  # as the robot env's
            milestones=dict(self.milestones),
            initial_conditions=init,
            pelvis=np.array(self.rows["pelvis"]),
            chest=np.array(self.rows["chest"]),
            head=np.array(self.rows["head"]),
            head_yaw_pitch=np.array(self.rows["yaw_pitch"], dtype=np.float64),
            hand_link=hands,
            flange={s: v @ FLANGE_FROM_HAND for s, v in hands.items()},
            hand_keypoints={s: np.array(v) for s, v in self.keypoints.items()},
            images_left=np.array(self.rows["left"], dtype=np.uint8) if self.render else empty,
            images_right=np.array(self.rows["right"], dtype=np.uint8)
            if self.render
            else empty.copy(),
            start_point=np.asarray(start, dtype=np.float64),
            stand_point=np.asarray(stand, dtype=np.float64),
            phases=phases,
            max_arm_stretch=self.stretch,
        )


def run_human_episode(
    task: str = "box_lift",
    seed: int = 0,
    gap: HumanGap | None = None,
    image_size: tuple[int, int] = (96, 128),
    fps: float = 30.0,
    render: bool = True,
    scene_spread: float = 1.0,
) -> HumanEpisode:
    """One scripted human demonstration (see the module docstring)."""
    demo = HumanDemonstrator(task, gap or HumanGap(), image_size, fps, scene_spread)
    try:
        return demo.run(seed, render=render)
    finally:
        demo.close()
