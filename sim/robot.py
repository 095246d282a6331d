"""The compiled robot's indices and its readout: joint/actuator addresses, the 53-D state.

The state is built with the project's layout and geometry from simulator quantities only:

- arm EE poses: the flange sites `arm_{side}_ee` in the base frame (`base_link`), xyz + rot6d;
- torso pose: `torso_link` in the base frame;
- hands: the motor-side joint angles (the series-elastic actuators' activations), SDK order;
- head: the yaw and pitch joint angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.sim import robot_model as rm

HANDS = {"hand_left": "left", "hand_right": "right"}


@dataclass(frozen=True)
class JointGroup:
    """Addresses of a group of 1-DoF joints and their actuators, in the group's order."""

    names: tuple[str, ...]
    qpos: np.ndarray  # qpos addresses
    dof: np.ndarray  # qvel / Jacobian column addresses
    actuator: np.ndarray  # actuator ids (ctrl indices)
    lower: np.ndarray  # joint range (rad or m); -inf/inf when unlimited
    upper: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, names: tuple[str, ...]) -> JointGroup:
        joints = [model.joint(n) for n in names]
        limited = [bool(model.jnt_limited[j.id]) for j in joints]
        ranges = np.array([model.jnt_range[j.id] for j in joints])
        return cls(
            names=names,
            qpos=np.array([j.qposadr[0] for j in joints]),
            dof=np.array([j.dofadr[0] for j in joints]),
            actuator=np.array([model.actuator(n).id for n in names]),
            lower=np.where(limited, ranges[:, 0], -np.inf),
            upper=np.where(limited, ranges[:, 1], np.inf),
        )


class RobotBinding:
    """Where the robot's joints, actuators, sites and bodies sit in a compiled scene."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.base = JointGroup.of(model, rm.BASE_JOINTS)
        self.torso = JointGroup.of(model, rm.TORSO_JOINTS)
        self.head = JointGroup.of(model, rm.HEAD_JOINTS)
        self.arms = {arm: JointGroup.of(model, rm.ARM_JOINTS[arm]) for arm in rm.ARMS}
        self.hands = {h: JointGroup.of(model, rm.HAND_JOINTS[s]) for h, s in HANDS.items()}
        # the series-elastic hands' motor-side angle is the actuator's activation
        self.hand_act = {
            h: np.array([model.actuator_actadr[a] for a in g.actuator])
            for h, g in self.hands.items()
        }
        self.ee_site = {arm: model.site(rm.EE_SITES[arm]).id for arm in rm.ARMS}
        self.base_body = model.body(rm.BASE_BODY).id
        self.torso_body = model.body(rm.TORSO_BODY).id

    # ------------------------------------------------------------------ frames
    def body_pose(self, data: mujoco.MjData, body: int) -> np.ndarray:
        """(4, 4) world pose of a body."""
        return geo.make_pose(data.xmat[body].reshape(3, 3), data.xpos[body])

    def site_pose(self, data: mujoco.MjData, site: int) -> np.ndarray:
        return geo.make_pose(data.site_xmat[site].reshape(3, 3), data.site_xpos[site])

    def base_pose(self, data: mujoco.MjData) -> np.ndarray:
        """(4, 4) world pose of the base frame."""
        return self.body_pose(data, self.base_body)

    def base_planar(self, data: mujoco.MjData) -> np.ndarray:
        """(x, y, yaw) of the base in the world (yaw as the joint has it, unwrapped)."""
        return data.qpos[self.base.qpos].copy()

    def ee_poses(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """{arm: (4, 4) flange pose in the base frame}."""
        to_base = geo.inverse(self.base_pose(data))
        return {arm: to_base @ self.site_pose(data, s) for arm, s in self.ee_site.items()}

    def torso_pose(self, data: mujoco.MjData) -> np.ndarray:
        """(4, 4) torso pose in the base frame."""
        return geo.relative(self.base_pose(data), self.body_pose(data, self.torso_body))

    # ------------------------------------------------------------------ joints
    def hand_positions(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """{hand: (12,) motor-side joint angles, SDK order}."""
        return {h: data.act[adr].copy() for h, adr in self.hand_act.items()}

    def hand_link_positions(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """{hand: (12,) finger link angles, SDK order} (behind the series springs)."""
        return {h: data.qpos[g.qpos].copy() for h, g in self.hands.items()}

    def head_positions(self, data: mujoco.MjData) -> np.ndarray:
        return data.qpos[self.head.qpos].copy()

    def state(self, data: mujoco.MjData) -> np.ndarray:
        """The 53-D `observation.state` (float64; observations are its float32 copy)."""
        ee = self.ee_poses(data)
        hands = self.hand_positions(data)
        parts = {
            "arm_left": geo.matrix_to_pose9(ee["arm_left"]),
            "arm_right": geo.matrix_to_pose9(ee["arm_right"]),
            "torso": geo.matrix_to_pose9(self.torso_pose(data)),
            "hand_left": hands["hand_left"],
            "hand_right": hands["hand_right"],
            "head": self.head_positions(data),
        }
        return layout.join_state(parts)

    # ------------------------------------------------------------------ commands
    def set_targets(self, data: mujoco.MjData, group: JointGroup, targets: np.ndarray) -> None:
        data.ctrl[group.actuator] = targets

    def hold_current(self, data: mujoco.MjData) -> None:
        """Servo every joint to where it is (and the hands' motors to their links)."""
        groups = [self.base, self.torso, self.head, *self.arms.values(), *self.hands.values()]
        for g in groups:
            data.ctrl[g.actuator] = data.qpos[g.qpos]
        for h, g in self.hands.items():
            data.act[self.hand_act[h]] = data.qpos[g.qpos]
