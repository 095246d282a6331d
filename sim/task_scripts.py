"""The scripted teleoperator's task scripts: waypoints computed from the scene as an operator sees
it when each phase starts (handle positions, block and bin poses), hand shapes, grasp frames.

- `box_lift`: hands up and out with the palms turned inward, down behind the box's vertical bars,
  forward onto them (aim, correct), close around them, lift 11 cm, hold.
- `pick_place`: drive to the counter (the block in front of the right shoulder), pre-grasp above
  the block, descend (aim, correct), close (fingers on its front, thumb on its back), lift, carry
  it over the bin while the base steps toward it, lower, release, retract, open, hold.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.sim.operator import ScriptedTeleoperator, Target

# Hand shapes (SDK order: thumb_bend, thumb_rota1, thumb_rota2, index_bend, then the four long
# fingers' joint1/joint2). The closed shape asks for more than the object allows: the series
# springs then squeeze.
OPEN_HAND = np.zeros(12)
PRESHAPE = np.array([0.35, 0.2, 0.2, 0.0] + [0.05] * 8)  # thumb partly under, above the counter
PRESHAPE_SIDE = np.array([0.2, 0.0, 0.0, 0.0] + [0.15] * 8)  # thumb kept out of the way
POWER_GRASP = np.array([1.2, 0.7, 0.9, 0.0] + [1.5] * 8)
PICK_PALM_GAP = 0.002  # m between palm and block top at the grasp: the palm caps the cage, without
# pressing the block into the counter
PICK_GRASP = np.array([0.8, 0.9, 1.0, 0.0] + [1.5] * 8)  # fingers on the front, thumb on the back
RELEASE = np.array([0.8, 0.3, 0.3, 0.0] + [0.5] * 8)  # fingers open, thumb still in (walls)

# Palm-down, fingers-forward flange orientation in the base frame (columns: flange x, y, z):
# the palm (flange -x) faces down, the fingers (flange -z) point forward.
PALM_DOWN = np.column_stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# Palm facing the body's midline, fingers forward (a handshake), thumb up: per side.
PALM_INWARD = {
    "left": np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]),
    "right": np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]),
}
BOX_TOE_IN = 0.1  # rad the fingers point toward the body's midline when holding the box
PALM_FACE_X = 0.018  # the palm surface along the hand's +x
PALM_CENTRE_Y = {"left": 0.0045, "right": -0.0045}  # the palm box's centre along the hand's y


# ---------------------------------------------------------------------- task scripts
def _palm_down(yaw: float, pitch: float) -> np.ndarray:
    """Palm down, fingers forward, yawed about the world z and pitched fingers-down."""
    return geo.rot_z(np.array(yaw)) @ geo.rot_y(np.array(pitch)) @ PALM_DOWN


def _shifted(T: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """T moved by (dx, dy) in the frame it is given in."""
    out = T.copy()
    out[:2, 3] += (dx, dy)
    return out


def _raised(T: np.ndarray, dz: float) -> np.ndarray:
    out = T.copy()
    out[2, 3] += dz
    return out


def box_lift_script(op: ScriptedTeleoperator) -> None:
    env, task = op.env, op.env.task
    d = env.data
    sides = {"arm_left": "left", "arm_right": "right"}
    hands = {"arm_left": "hand_left", "arm_right": "hand_right"}

    def grasp(up: float) -> dict[str, np.ndarray]:
        # The bars are vertical cylinders: a hand wraps one at any yaw, so the hands keep a
        # comfortable one (fingers slightly toward each other, in the base frame) whatever the
        # box's yaw; the wrists then stay clear of their limits when lifting.
        base_yaw = env.base_pose()[2]
        out = {}
        for arm, side in sides.items():
            # palm against the outside of the vertical bar, the bar just short of the knuckles
            toe_in = -BOX_TOE_IN if side == "left" else BOX_TOE_IN
            R = geo.rot_z(np.array(base_yaw + toe_in)) @ PALM_INWARD[side]
            in_hand = np.array([PALM_FACE_X + task.handle_radius + 0.001, 0.0, 0.078])
            at = task.handle(d, side)
            out[arm] = _raised(op.to_base(op.flange_for(in_hand, at, R)), up)
        return out

    def with_arms(target: Target, arms: dict[str, np.ndarray], hand: np.ndarray) -> Target:
        for arm, pose in arms.items():
            target = target.with_arm(arm, pose).with_hand(hands[arm], hand)
        return target

    box_centre = task.box_pose(d)[:3, 3]
    op.current = replace(op.current, head=op.look_at(box_centre))
    op.maybe_pause()
    # from behind and outside the bars, above the box, then down, then forward and in onto them
    outward = {"arm_left": 1.0, "arm_right": -1.0}
    behind = {arm: _shifted(T, -0.08, 0.04 * outward[arm]) for arm, T in grasp(0.0).items()}
    above = {arm: _raised(T, 0.14) for arm, T in behind.items()}
    op.go(with_arms(op.current, above, PRESHAPE_SIDE), 2.0, "pregrasp")
    op.go(with_arms(op.current, behind, PRESHAPE_SIDE), 1.2, "lower")
    op.approach(with_arms(op.current, grasp(0.0), PRESHAPE_SIDE), tuple(sides), 1.2, "reach")
    op.go(with_arms(op.current, grasp(0.0), POWER_GRASP), 1.0, "close")
    op.maybe_pause()
    lift = 0.11
    lifted = {arm: _raised(op.current.arms[arm], lift) for arm in sides}
    goal = replace(
        with_arms(op.current, lifted, POWER_GRASP), head=op.look_at(box_centre + [0, 0, lift])
    )
    op.go(goal, 2.0, "lift")
    op.hold(1.5, "hold")


def pick_place_script(op: ScriptedTeleoperator) -> None:
    env, task = op.env, op.env.task
    d = env.data
    pitch = 0.15  # fingers a little down: enough to wrap the block, the tips clear of the counter

    def grasp(up: float) -> np.ndarray:
        block = task.block_pose(d)
        R = _palm_down(geo.wrap_angle(geo.yaw_of(block[:3, :3])), pitch)
        # the palm a few millimetres above the block: the fingers and thumb hold it, the palm
        # does not press it into the counter
        in_hand = np.array(
            [PALM_FACE_X + task.block_half[2] + PICK_PALM_GAP, PALM_CENTRE_Y["right"], 0.07]
        )
        return _raised(op.to_base(op.flange_for(in_hand, block[:3, 3], R)), up)

    # drive: stop where the block is in front of the right shoulder
    block = task.block_pose(d)[:3, 3]
    standoff = np.array([block[0] - 0.47, block[1] + 0.2, 0.0])
    op.maybe_pause()
    distance = float(np.linalg.norm(standoff[:2] - op.current.base[:2]))
    op.go(
        replace(op.current, base=standoff, head=op.look_at(block)), 1.0 + distance / 0.25, "drive"
    )
    op.maybe_pause()
    op.go(
        op.current.with_arm("arm_right", grasp(0.08)).with_hand("hand_right", PRESHAPE),
        2.0,
        "pregrasp",
    )
    op.approach(op.current.with_arm("arm_right", grasp(0.0)), ("arm_right",), 1.2, "descend")
    op.go(op.current.with_hand("hand_right", PICK_GRASP), 1.0, "close")
    op.maybe_pause()
    op.go(
        op.current.with_arm("arm_right", _raised(op.current.arms["arm_right"], 0.12)), 1.5, "lift"
    )
    # carry: the base steps left while the hand moves the block over the bin
    bin_centre = task.bin_position(d)
    held = (
        task.block_pose(d)[:3, 3]
        - env.binding.site_pose(d, env.binding.ee_site["arm_right"])[:3, 3]
    )
    # the base steps most of the way to the bin, so that the right arm stays well within reach
    step_left = bin_centre[1] - task.block_pose(d)[1, 3] - 0.08
    new_base = op.current.base + np.array([0.0, step_left, 0.0])
    # the block a little behind the bin's middle: the fingers open toward its front wall
    above_bin = bin_centre + np.array([-0.03, 0.0, task.bin_wall[0] + task.block_half[2] + 0.07])
    # keep the grasp's orientation in the world, so that the held offset stays what it is
    R_world = (env.binding.base_pose(d) @ op.current.arms["arm_right"])[:3, :3]
    over = op.to_base(geo.make_pose(R_world, above_bin - held), base=new_base)
    op.go(
        replace(op.current.with_arm("arm_right", over), base=new_base, head=op.look_at(bin_centre)),
        3.0,
        "carry",
    )
    op.go(op.current.with_arm("arm_right", _raised(over, -0.05)), 1.2, "lower")
    op.go(op.current.with_hand("hand_right", RELEASE), 0.8, "release")
    op.go(op.current.with_arm("arm_right", _raised(over, 0.06)), 1.2, "retract")
    op.go(op.current.with_hand("hand_right", OPEN_HAND), 0.6, "open")
    op.hold(1.0, "hold")


SCRIPTS: dict[str, Callable[[ScriptedTeleoperator], None]] = {
    "box_lift": box_lift_script,
    "pick_place": pick_place_script,
}
