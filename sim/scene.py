"""The MuJoCo scene: physics options, floor, lights, the robot and a task's objects, compiled.

Everything is generated (primitives and MuJoCo's built-in procedural textures); nothing is read
from disk but the project's own kinematic models, nothing is downloaded.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable

import mujoco

from dexroam_train.sim import robot_model

AddObjects = Callable[[ET.Element], None]
AddAgent = Callable[[ET.Element, ET.Element], None]  # (worldbody, actuators)


def scene_xml(
    add_objects: AddObjects,
    physics_dt: float,
    image_height: int,
    image_width: int,
    add_agent: AddAgent = robot_model.add_robot,
) -> str:
    """The MJCF text of an agent (by default the robot, `robot_model.add_robot`) in a room, with
    the objects `add_objects(worldbody)` adds; `add_agent(worldbody, actuators)` adds the agent's
    bodies and actuators (`human_model.add_human(dims)` builds the other agent)."""
    root = ET.Element("mujoco", model="dexroam_sim")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    # implicitfast: the stiff position servos' damping is integrated implicitly (stable at 2 ms);
    # an elliptic cone with a high impratio keeps held objects from creeping out of a grasp.
    ET.SubElement(
        root,
        "option",
        timestep=f"{physics_dt:.6g}",
        integrator="implicitfast",
        cone="elliptic",
        impratio="10",
    )
    visual = ET.SubElement(root, "visual")
    ET.SubElement(
        visual, "global", offwidth=str(max(image_width, 64)), offheight=str(max(image_height, 64))
    )
    # software rendering (llvmpipe): no shadow maps, no multisampling, coarser tessellation
    ET.SubElement(visual, "quality", shadowsize="0", offsamples="0", numslices="16", numstacks="8")
    _assets(root)
    worldbody = ET.SubElement(root, "worldbody")
    ET.SubElement(
        worldbody, "light", pos="0 0 3", dir="0 0 -1", diffuse="0.7 0.7 0.7", castshadow="false"
    )
    ET.SubElement(
        worldbody,
        "light",
        pos="2 -1 2.5",
        dir="-0.6 0.3 -0.7",
        diffuse="0.35 0.35 0.35",
        castshadow="false",
    )
    contype, conaffinity = robot_model.COLLISION["floor"]
    ET.SubElement(
        worldbody,
        "geom",
        name="floor",
        type="plane",
        size="0 0 0.05",
        material="floor",
        contype=str(contype),
        conaffinity=str(conaffinity),
    )
    actuators = ET.Element("actuator")
    add_agent(worldbody, actuators)
    add_objects(worldbody)
    root.append(actuators)
    return ET.tostring(root, encoding="unicode")


def _assets(root: ET.Element) -> None:
    asset = ET.SubElement(root, "asset")
    ET.SubElement(
        asset,
        "texture",
        name="floor",
        type="2d",
        builtin="checker",
        width="256",
        height="256",
        rgb1="0.55 0.52 0.48",
        rgb2="0.45 0.43 0.4",
    )
    ET.SubElement(asset, "material", name="floor", texture="floor", texrepeat="6 6")
    ET.SubElement(
        asset,
        "texture",
        name="wood",
        type="2d",
        builtin="flat",
        width="64",
        height="64",
        rgb1="0.6 0.45 0.3",
        mark="random",
        random="0.2",
        markrgb="0.5 0.38 0.25",
    )
    ET.SubElement(asset, "material", name="table", texture="wood")


def compile_scene(
    add_objects: AddObjects,
    physics_dt: float,
    image_height: int,
    image_width: int,
    add_agent: AddAgent = robot_model.add_robot,
) -> mujoco.MjModel:
    """The compiled model of `scene_xml`."""
    return mujoco.MjModel.from_xml_string(
        scene_xml(add_objects, physics_dt, image_height, image_width, add_agent)
    )
