"""The simulated tasks, registered by name: scene objects, seeded initial conditions, ordered
progress milestones and a success predicate.

- `box_lift` (bimanual, the easier task): a box with a U-shaped vertical bar handle on each side
  stands on a table in front of the robot; grasp both handles and lift the box by 8 cm, level.
  Milestones: reached (both palms at their handles), grasped (both hands touch the box), lifted
  (box 3 cm up, both hands on it), held (8 cm up, tilted < 20 deg, both hands on it, both palms
  at their handles).
- `pick_place` (mobile): a block lies on a counter 0.7-0.9 m ahead of the robot, a bin beside
  it; drive to the counter, grasp the block with the right hand, lift it, place it in the bin.
  Milestones: reached (right palm at the block), grasped (right fingers and thumb touch it),
  lifted (5 cm above the counter, held), placed (inside the bin, released).

A task's initial conditions are uniform draws from its ranges; `scene_spread` (0..1, a setting of
the env, the teleoperator, the simulated human and the closed-loop evaluation) shrinks every range
about its middle: 1 is the task as documented, smaller is an easier scene to generalize over.

Each milestone counts once reached in order (progress = the number reached / 4); `is_success`
is the task's predicate evaluated on the current step once every milestone has been reached in
order (a block knocked into the bin without a grasp holds `placed` now and is no success).
Grasps are contact physics: friction and finger closure, nothing is attached.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import mujoco
import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.sim import robot_model as rm
from dexroam_train.sim.errors import SimSettingError


@dataclass(frozen=True)
class InitialConditions:
    """What a seed decides: the base's start (x, y, yaw in the world) and the objects' poses."""

    base: np.ndarray  # (3,)
    objects: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (x, y, z, yaw)


# ---------------------------------------------------------------------- scene helpers
def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.ravel(values))


def _collision(element: ET.Element, kind: str) -> ET.Element:
    contype, conaffinity = rm.COLLISION[kind]
    element.set("contype", str(contype))
    element.set("conaffinity", str(conaffinity))
    return element


def add_table(worldbody: ET.Element, name: str, centre_xy, size_xy, height: float) -> None:
    """A static table: a top slab whose upper face is at `height`, four legs."""
    top = 0.03
    hx, hy = size_xy[0] / 2, size_xy[1] / 2
    body = ET.SubElement(worldbody, "body", name=name, pos=_fmt([*centre_xy, 0.0]))
    _collision(
        ET.SubElement(
            body,
            "geom",
            name=f"{name}_top",
            type="box",
            material="table",
            pos=_fmt([0, 0, height - top / 2]),
            size=_fmt([hx, hy, top / 2]),
        ),
        "table",
    )
    for sx in (-1, 1):
        for sy in (-1, 1):
            leg = ET.SubElement(
                body,
                "geom",
                type="box",
                rgba="0.35 0.27 0.2 1",
                pos=_fmt([sx * (hx - 0.04), sy * (hy - 0.04), (height - top) / 2]),
                size=_fmt([0.025, 0.025, (height - top) / 2]),
            )
            _collision(leg, "visual")


def set_free_pose(model: mujoco.MjModel, data: mujoco.MjData, joint: str, xyz_yaw) -> None:
    """Place a free-jointed body at (x, y, z) with a yaw, at rest."""
    j = model.joint(joint)
    x, y, z, yaw = xyz_yaw
    adr = j.qposadr[0]
    data.qpos[adr : adr + 3] = (x, y, z)
    data.qpos[adr + 3 : adr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    data.qvel[j.dofadr[0] : j.dofadr[0] + 6] = 0.0


def body_pose(data: mujoco.MjData, body: int) -> np.ndarray:
    return geo.make_pose(data.xmat[body].reshape(3, 3), data.xpos[body])


def subtree_geoms(model: mujoco.MjModel, root_body: int) -> set[int]:
    """Ids of the geoms of a body and all its descendants."""
    bodies = {root_body}
    for b in range(model.nbody):  # parents have smaller ids than their children
        if model.body_parentid[b] in bodies and b != 0:
            bodies.add(b)
    return {g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies}


def touching(data: mujoco.MjData, geoms_a: set[int], geoms_b: set[int]) -> set[int]:
    """The geoms of `geoms_a` in contact with any geom of `geoms_b`."""
    out = set()
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        if g1 in geoms_a and g2 in geoms_b:
            out.add(g1)
        elif g2 in geoms_a and g1 in geoms_b:
            out.add(g2)
    return out


def tilt(R: np.ndarray) -> float:
    """Angle (rad) between a body's z axis and the world's."""
    return float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))


# ---------------------------------------------------------------------- base class
XHAND_THUMB_LINKS = ("thumb_rota_link1", "thumb_rota_link2")  # the XHand's thumb beyond its bend


class Task(ABC):
    """One task: its objects, seeded initial conditions, milestones and success."""

    name: str
    language: str
    milestones: tuple[str, ...]
    max_duration_s: float
    table: str  # the body of the table the objects stand on
    overview: dict  # the third-person camera of rollout videos (MjvCamera fields)

    def __init__(self, scene_spread: float = 1.0) -> None:
        self.model: mujoco.MjModel | None = None
        self.scene_spread = check_scene_spread(scene_spread)

    def uniform(self, rng: np.random.Generator, low: float, high: float) -> float:
        """A draw from [low, high] shrunk about its middle by `scene_spread` (1: the task's full
        range, 0: always the middle); one rng draw either way, so a seed's scene only narrows."""
        draw = float(rng.uniform(low, high))
        if self.scene_spread == 1.0:
            return draw  # bit for bit the task's own draw
        mid = 0.5 * (low + high)
        return mid + self.scene_spread * (draw - mid)

    @abstractmethod
    def add_objects(self, worldbody: ET.Element) -> None:
        """Add the task's tables and objects to the scene."""

    def bind(self, model: mujoco.MjModel, thumb: tuple[str, ...] = XHAND_THUMB_LINKS) -> None:
        """Look up the ids the task needs in the compiled model. `thumb`: the name endings of the
        hand's thumb bodies that count as the thumb in a grasp (the simulated human's differ)."""
        self.model = model
        self.hand_geoms = {
            side: subtree_geoms(model, model.body(f"{side}_hand_link").id) for side in rm.SIDES
        }
        self.thumb_geoms = {
            side: {
                g
                for g in self.hand_geoms[side]
                if any(model.body(model.geom_bodyid[g]).name.endswith(t) for t in thumb)
            }
            for side in rm.SIDES
        }
        self.palm_sites = {side: model.site(f"{side}_hand_palm_centre").id for side in rm.SIDES}

    @abstractmethod
    def sample(self, rng: np.random.Generator) -> InitialConditions:
        """Initial conditions drawn from `rng`."""

    @abstractmethod
    def place(self, data: mujoco.MjData, init: InitialConditions) -> None:
        """Put the objects where `init` says (the robot is placed by the env)."""

    @abstractmethod
    def conditions(self, data: mujoco.MjData) -> dict[str, bool]:
        """Whether each milestone's condition holds now."""

    @abstractmethod
    def success(self, data: mujoco.MjData) -> bool:
        """The task's success predicate on the current state."""

    def succeeded(self, data: mujoco.MjData, milestones: dict[str, bool]) -> bool:
        """Success as reported: the predicate now, once every milestone (latched, in order) has
        been reached; a block knocked into the bin without a grasp holds `placed` and is none."""
        return all(milestones.values()) and bool(self.success(data))

    def palm(self, data: mujoco.MjData, side: str) -> np.ndarray:
        return data.site_xpos[self.palm_sites[side]].copy()


class MilestoneTracker:
    """Ordered milestones: one counts once it and all before it have held."""

    def __init__(self, names: tuple[str, ...]):
        self.names = names
        self.reset()

    def reset(self) -> None:
        self.reached = dict.fromkeys(self.names, False)

    def update(self, now: dict[str, bool]) -> dict[str, bool]:
        for name in self.names:
            if not self.reached[name]:
                if not now[name]:
                    break
                self.reached[name] = True
        return dict(self.reached)

    @property
    def progress(self) -> float:
        return sum(self.reached.values()) / len(self.names)


# ---------------------------------------------------------------------- box_lift
class BoxLift(Task):
    name = "box_lift"
    language = "lift the box with both hands"
    milestones = ("reached", "grasped", "lifted", "held")
    max_duration_s = 20.0
    table = "table"
    overview = {"lookat": (0.35, 0.0, 0.95), "distance": 2.0, "azimuth": 200.0, "elevation": -25.0}

    table_height = 0.85
    table_centre = (0.59, 0.0)
    box_half = (0.1, 0.19, 0.1)  # x (depth), y (width), z (height)
    # Each handle is a vertical bar standing off the side face, held by two stubs (a U): a hand
    # wrapped around it (palm outside, fingers between bar and box) holds the box level.
    handle_radius = 0.011
    handle_offset = 0.034  # bar axis from the side face (room for the fingers)
    handle_z = (-0.05, 0.085)  # bar ends, from the box centre
    handle_grip_z = 0.02  # where a hand holds it
    box_x = 0.42
    lift_goal = 0.08
    # Initial conditions, uniform in +-these: wide enough that replaying one demonstration's
    # actions misses the handles most of the time (a policy has to look where the box is).
    box_spread = (0.04, 0.07, 0.3)  # box x, y (m), yaw (rad)
    base_spread = (0.03, 0.03, 0.05)  # base x, y (m), yaw (rad)

    def add_objects(self, worldbody: ET.Element) -> None:
        add_table(worldbody, self.table, self.table_centre, (0.6, 1.1), self.table_height)
        body = ET.SubElement(worldbody, "body", name="box", pos="0.5 0 1")
        ET.SubElement(body, "freejoint", name="box_joint")
        box = ET.SubElement(
            body,
            "geom",
            name="box_body",
            type="box",
            size=_fmt(self.box_half),
            mass="0.8",
            rgba="0.75 0.55 0.3 1",
            friction=rm.FRICTION,
            condim="4",
        )
        _collision(box, "object")
        hy = self.box_half[1]
        for side, sign in zip(rm.SIDES, (1, -1)):
            y = sign * (hy + self.handle_offset)
            z0, z1 = self.handle_z
            segments = [
                (f"box_handle_{side}", (0, y, z0, 0, y, z1)),
                (f"box_stub_{side}_low", (0, sign * (hy - 0.005), z0, 0, y, z0)),
                (f"box_stub_{side}_high", (0, sign * (hy - 0.005), z1, 0, y, z1)),
            ]
            for name, fromto in segments:
                geom = ET.SubElement(
                    body,
                    "geom",
                    name=name,
                    type="capsule",
                    fromto=_fmt(fromto),
                    size=_fmt([self.handle_radius]),
                    mass="0.03",
                    rgba="0.25 0.3 0.6 1",
                    friction=rm.FRICTION,
                    condim="4",
                )
                _collision(geom, "object")
            ET.SubElement(
                body,
                "site",
                name=f"box_handle_{side}",
                pos=_fmt([0, y, self.handle_grip_z]),
                size="0.005",
                group="4",
            )

    def bind(self, model: mujoco.MjModel, thumb: tuple[str, ...] = XHAND_THUMB_LINKS) -> None:
        super().bind(model, thumb)
        self.box_body = model.body("box").id
        self.box_geoms = subtree_geoms(model, self.box_body)
        self.handle_sites = {side: model.site(f"box_handle_{side}").id for side in rm.SIDES}

    def sample(self, rng: np.random.Generator) -> InitialConditions:
        dx, dy, dyaw = self.box_spread
        box = (
            self.box_x + self.uniform(rng, -dx, dx),
            self.uniform(rng, -dy, dy),
            self.table_height + self.box_half[2] + 1e-3,
            self.uniform(rng, -dyaw, dyaw),
        )
        base = np.array([self.uniform(rng, -s, s) for s in self.base_spread])
        return InitialConditions(base=base, objects={"box": np.array(box)})

    def place(self, data: mujoco.MjData, init: InitialConditions) -> None:
        set_free_pose(self.model, data, "box_joint", init.objects["box"])
        self.start_height = float(init.objects["box"][2])

    # the teleoperator's view of the scene (privileged, as an operator sees it)
    def box_pose(self, data: mujoco.MjData) -> np.ndarray:
        return body_pose(data, self.box_body)

    def handle(self, data: mujoco.MjData, side: str) -> np.ndarray:
        return data.site_xpos[self.handle_sites[side]].copy()

    def _hands_on_box(self, data: mujoco.MjData) -> bool:
        return all(touching(data, self.hand_geoms[s], self.box_geoms) for s in rm.SIDES)

    def conditions(self, data: mujoco.MjData) -> dict[str, bool]:
        near = all(
            np.linalg.norm(self.palm(data, s) - self.handle(data, s)) < 0.06 for s in rm.SIDES
        )
        on = self._hands_on_box(data)
        rise = float(data.xpos[self.box_body][2]) - self.start_height
        level = tilt(data.xmat[self.box_body].reshape(3, 3)) < np.deg2rad(20)
        return {
            "reached": near,
            "grasped": on,
            "lifted": on and rise > 0.03,
            # by the handles: squeezing the box's sides lifts it too, but is not the task
            "held": near and on and level and rise > self.lift_goal,
        }

    def success(self, data: mujoco.MjData) -> bool:
        return self.conditions(data)["held"]


# ---------------------------------------------------------------------- pick_place
class PickPlace(Task):
    name = "pick_place"
    language = "drive to the counter, pick up the block and put it in the bin"
    milestones = ("reached", "grasped", "lifted", "placed")
    max_duration_s = 40.0
    table = "counter"
    overview = {"lookat": (0.75, 0.1, 0.9), "distance": 2.7, "azimuth": 215.0, "elevation": -28.0}

    table_height = 0.9
    table_centre = (1.35, 0.0)
    table_size = (0.6, 1.4)
    block_half = (0.025, 0.06, 0.045)  # tall enough that wrapped fingers stay off the counter
    block_x = 1.2
    bin_inner_half = (0.12, 0.13)
    bin_wall = (0.008, 0.06)  # thickness, height

    def add_objects(self, worldbody: ET.Element) -> None:
        add_table(worldbody, self.table, self.table_centre, self.table_size, self.table_height)
        block = ET.SubElement(worldbody, "body", name="block", pos="1.2 0 1")
        ET.SubElement(block, "freejoint", name="block_joint")
        _collision(
            ET.SubElement(
                block,
                "geom",
                name="block",
                type="box",
                size=_fmt(self.block_half),
                mass="0.15",
                rgba="0.8 0.15 0.12 1",
                friction=rm.FRICTION,
                condim="4",
            ),
            "object",
        )
        self._add_bin(worldbody)

    def _add_bin(self, worldbody: ET.Element) -> None:
        # a mocap body: static for the physics, placed per seed at reset
        bin_body = ET.SubElement(worldbody, "body", name="bin", mocap="true", pos="1.2 0.3 1")
        (ix, iy), (t, h) = self.bin_inner_half, self.bin_wall
        walls = [
            ((0, 0, t / 2), (ix + t, iy + t, t / 2)),  # floor
            ((ix + t / 2, 0, h / 2), (t / 2, iy + t, h / 2)),
            ((-ix - t / 2, 0, h / 2), (t / 2, iy + t, h / 2)),
            ((0, iy + t / 2, h / 2), (ix, t / 2, h / 2)),
            ((0, -iy - t / 2, h / 2), (ix, t / 2, h / 2)),
        ]
        for i, (pos, size) in enumerate(walls):
            geom = ET.SubElement(
                bin_body,
                "geom",
                name=f"bin_{i}",
                type="box",
                pos=_fmt(pos),
                size=_fmt(size),
                rgba="0.2 0.35 0.75 1",
            )
            _collision(geom, "table")

    def bind(self, model: mujoco.MjModel, thumb: tuple[str, ...] = XHAND_THUMB_LINKS) -> None:
        super().bind(model, thumb)
        self.block_body = model.body("block").id
        self.block_geoms = subtree_geoms(model, self.block_body)
        self.bin_body = model.body("bin").id
        self.bin_mocap = int(model.body("bin").mocapid[0])

    def sample(self, rng: np.random.Generator) -> InitialConditions:
        u = self.uniform
        block_y = u(rng, -0.22, -0.08)
        block = (
            self.block_x + u(rng, -0.03, 0.03),
            block_y,
            self.table_height + self.block_half[2] + 1e-3,
            u(rng, -0.3, 0.3),
        )
        bin_ = (
            self.block_x + u(rng, -0.02, 0.04),
            block_y + u(rng, 0.3, 0.36),
            self.table_height,
            0.0,
        )
        base = np.array([u(rng, -0.1, 0.05), u(rng, -0.1, 0.1), u(rng, -0.2, 0.2)])
        return InitialConditions(
            base=base, objects={"block": np.array(block), "bin": np.array(bin_)}
        )

    def place(self, data: mujoco.MjData, init: InitialConditions) -> None:
        set_free_pose(self.model, data, "block_joint", init.objects["block"])
        data.mocap_pos[self.bin_mocap] = init.objects["bin"][:3]
        data.mocap_quat[self.bin_mocap] = (1.0, 0.0, 0.0, 0.0)

    def block_pose(self, data: mujoco.MjData) -> np.ndarray:
        return body_pose(data, self.block_body)

    def bin_position(self, data: mujoco.MjData) -> np.ndarray:
        return data.mocap_pos[self.bin_mocap].copy()

    def _in_bin(self, data: mujoco.MjData) -> bool:
        p = data.xpos[self.block_body] - self.bin_position(data)
        (ix, iy), (_, h) = self.bin_inner_half, self.bin_wall
        return bool(abs(p[0]) < ix and abs(p[1]) < iy and 0.0 < p[2] < h)

    def conditions(self, data: mujoco.MjData) -> dict[str, bool]:
        hand = self.hand_geoms["right"]
        touch = touching(data, hand, self.block_geoms)
        thumb = bool(touch & self.thumb_geoms["right"])
        gripped = thumb and len(touch) >= 2
        above = float(data.xpos[self.block_body][2]) - (self.table_height + self.block_half[2])
        released = not touching(data, hand | self.hand_geoms["left"], self.block_geoms)
        return {
            "reached": float(np.linalg.norm(self.palm(data, "right") - data.xpos[self.block_body]))
            < 0.07,
            "grasped": gripped,
            "lifted": gripped and above > 0.05,
            "placed": self._in_bin(data) and released,
        }

    def success(self, data: mujoco.MjData) -> bool:
        return self.conditions(data)["placed"]


TASKS: dict[str, type[Task]] = {BoxLift.name: BoxLift, PickPlace.name: PickPlace}


def check_scene_spread(value: object) -> float:
    """`scene_spread` in [0, 1]: the fraction of the task's initial-condition ranges drawn."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and 0 <= value <= 1
    if not ok:
        raise SimSettingError(
            "scene_spread",
            value,
            "a number in [0, 1] (1: the task's full initial-condition ranges)",
        )
    return float(value)


def make_task(name: str, scene_spread: float = 1.0) -> Task:
    """A task by its registered name, its initial conditions drawn from `scene_spread` of its
    ranges; a bad name or spread is an error naming the setting."""
    if name not in TASKS:
        raise SimSettingError("task", name, f"one of {sorted(TASKS)}")
    return TASKS[name](scene_spread)
