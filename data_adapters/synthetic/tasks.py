"""The named parametric tasks (mobile manipulation: walk, turn, reach, grasp, carry, release) as
keyframe scripts, and the instruction each is written with."""

from __future__ import annotations

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.data_adapters.synthetic.keyframes import TaskScript


def _script_pick_place(sc: TaskScript) -> None:
    h = sc.p.height / 1.75
    sc.walk(2.0)
    sc.move_wrists({"right": [0.5 * h, -0.18 * h, 0.80]}, "reach", lean=0.25)
    sc.set_grasp(("right",), 1.0)
    sc.move_wrists({"right": [0.35 * h, -0.2 * h, 1.0]}, "carry", lean=0.05)
    sc.turn(np.pi / 2)
    sc.walk(1.0)
    sc.move_wrists({"right": [0.5 * h, -0.1 * h, 0.82]}, "reach", lean=0.25)
    sc.set_grasp(("right",), 0.0)
    sc.retract(("right",))
    sc.pause()


def _script_carry_box(sc: TaskScript) -> None:
    h = sc.p.height / 1.75
    both = ("left", "right")
    sc.walk(1.5)
    sc.move_wrists(
        {"left": [0.45 * h, 0.2 * h, 0.65], "right": [0.45 * h, -0.2 * h, 0.65]},
        "reach",
        lean=0.4,
        rot={"left": geo.rot_z(-0.3) @ geo.rot_x(-1.2), "right": geo.rot_z(0.3) @ geo.rot_x(1.2)},
    )
    sc.set_grasp(both, 0.8)
    sc.move_wrists(
        {"left": [0.35 * h, 0.2 * h, 1.0], "right": [0.35 * h, -0.2 * h, 1.0]}, "carry", lean=0.0
    )
    sc.turn(np.pi)
    sc.walk(2.0)
    sc.move_wrists(
        {"left": [0.45 * h, 0.2 * h, 0.75], "right": [0.45 * h, -0.2 * h, 0.75]}, "reach", lean=0.3
    )
    sc.set_grasp(both, 0.0)
    sc.retract(both)
    sc.pause()


def _script_throw_trash(sc: TaskScript) -> None:
    h = sc.p.height / 1.75
    sc.walk(1.0)
    sc.move_wrists({"right": [0.45 * h, -0.15 * h, 0.35]}, "reach", lean=0.6)
    sc.set_grasp(("right",), 1.0)
    sc.move_wrists({"right": [0.3 * h, -0.2 * h, 0.95]}, "carry", lean=0.0)
    sc.turn(-np.pi / 2)
    sc.walk(1.5)
    sc.move_wrists({"right": [0.5 * h, -0.1 * h, 0.9]}, "reach", lean=0.1)
    sc.set_grasp(("right",), 0.0)
    sc.retract(("right",))
    sc.pause()


def _script_pour_water(sc: TaskScript) -> None:
    h = sc.p.height / 1.75
    sc.walk(0.8)
    sc.move_wrists(
        {"right": [0.45 * h, -0.22 * h, 0.85]},
        "reach",
        lean=0.2,
        rot={"right": geo.rot_z(0.2) @ geo.rot_x(1.3)},
    )
    sc.set_grasp(("right",), 0.9)
    sc.move_wrists({"right": [0.45 * h, -0.02 * h, 1.0]}, "carry", lean=0.1)
    # pour: roll the hand about its finger axis, then back
    sc.move_wrists(
        {"right": [0.45 * h, -0.02 * h, 1.0]},
        "carry",
        rot={"right": geo.rot_z(0.2) @ geo.rot_x(2.5)},
    )
    sc.move_wrists(
        {"right": [0.45 * h, -0.02 * h, 1.0]},
        "carry",
        rot={"right": geo.rot_z(0.2) @ geo.rot_x(1.3)},
    )
    sc.move_wrists({"right": [0.45 * h, -0.22 * h, 0.85]}, "reach", lean=0.2)
    sc.set_grasp(("right",), 0.0)
    sc.retract(("right",))
    sc.turn(-0.8)
    sc.pause()


TASKS = {
    "pick_place": _script_pick_place,
    "carry_box": _script_carry_box,
    "throw_trash": _script_throw_trash,
    "pour_water": _script_pour_water,
}
"""Named parametric tasks (mobile manipulation: walk, turn, reach, grasp, carry, release)."""

TASK_TEXT = {
    "pick_place": "pick up the object and place it on the other table",
    "carry_box": "carry the box to the other side of the room",
    "throw_trash": "pick up the trash and throw it into the bin",
    "pour_water": "pour water from the bottle into the cup",
}
"""A natural-language instruction per task (written as the dataset task)."""
