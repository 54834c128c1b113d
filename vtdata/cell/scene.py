"""The peg-insertion work cell as an MJCF model, assembled from parts.

Parts: the iiwa 7 (assets/iiwa7.xml), a wrist F/T sensor and a peg welded at
its flange, a box with a hole standing on the table (the floor plane, z = 0),
one fixed RGB-D camera and a light. Frames, all in metres:

- world: z up, the robot base at the origin, the box in front of it (+x).
- tool frame (body "tool", site "ft_site" at its origin): z points from the peg
  tip back to the flange. The nominal tool orientation is the world's (peg
  pointing straight down), so in the nominal pose F/T axes are world axes.
- site "peg_tip": the centre of the peg's end face, same axes as the tool frame.
  This is the end-effector point the controller moves and proprioception reports.
- hole frame (site "hole_top"): the centre of the hole's mouth, world axes. The
  hole bottom is hole_depth below it.

Contact parameters follow MuJoCo's advice for hard, non-slipping contacts (solimp 0.95/0.99/0.001,
an elliptic cone, impratio 10, zero margin) with a stiffer time constant, solref
0.002/1 (twice the 1 ms timestep, MuJoCo's stable minimum): a peg shoved into a
wall with 40-80 N sinks 0.015-0.05 mm, inside the 0.1 mm radial gap of a 0.2 mm
clearance (0.004 gave 0.04-0.13 mm).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources

import numpy as np

from vtdata.cell.shapes import PegGeometry, hole_wall_strips

# Characteristic width of each peg (m): see PegGeometry.size.
DEFAULT_PEG_SIZE = {
    "round": 0.030,
    "square": 0.030,
    "triangle": 0.040,
    "semicircle": 0.040,
    "hexagon": 0.030,
}

FT_HOUSING_LENGTH = 0.035  # m, flange to the sensor's measuring plane
ADAPTER_LENGTH = 0.010  # m, sensor plane to the peg's root
BOX_BASE_THICKNESS = 0.010  # m, the floor of the hole
# The box stands on the table (z = 0): whatever its placement, the hole's floor is this high (m, world). This
# is the cell's fixture geometry, known to the robot like the hole's depth (vtdata.loader.hole_targets).
HOLE_BOTTOM_Z = BOX_BASE_THICKNESS
BOX_WALL_THICKNESS = 0.035  # m, radial thickness of the wall strips


@dataclass(frozen=True)
class SceneSpec:
    """What fixes the compiled model. Everything that only moves things (box position, arm pose) is set at reset."""

    peg: str
    peg_size: float
    peg_length: float
    clearance: float  # diametral, m
    hole_depth: float  # m
    friction: float
    image_size: int
    camera_pos: tuple[float, float, float]
    camera_target: tuple[float, float, float]
    camera_fovy: float  # degrees
    timestep: float  # s
    peg_mass: float  # kg
    housing_mass: float  # kg
    tactile_size: tuple[int, int] | None = None  # (rows, columns) of taxels per pad; None: no tactile pads
    tactile_fov: tuple[float, float] = (30.0, 30.0)  # degrees, half-angles (across the pad, towards the peg)


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(values))


def camera_xyaxes(pos, target) -> np.ndarray:
    """Camera x and y axes (world) for a camera at `pos` looking at `target`, world z up on screen."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    x = np.cross(forward, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, forward)
    return np.concatenate([x, y])


TACTILE_PADS = ("left", "right")
TACTILE_PAD_GAP = 0.005  # m, from the peg's side to the pad's sensing point
TACTILE_TILT_DEG = 20.0  # the pads look down the peg, tilted this much towards its axis


def tactile_pad_frames(geometry: PegGeometry, peg_top: float) -> dict[str, tuple]:
    """Tool-frame (pos, quat w x y z) of the two pads' sensing frames.

    The pads sit at the grasp, on either side of the peg's root (tool +y: "left", -y: "right"), and look
    down the peg (a touch_grid sensor looks along its site's -z), tilted TACTILE_TILT_DEG towards the
    axis. The right pad is the left one turned 180 degrees about the peg axis, so the two see a contact
    distribution that is symmetric about the tool's xz plane as mirror images (columns reversed).
    """
    outline = geometry.outline()
    c, s = math.cos(math.radians(TACTILE_TILT_DEG) / 2), math.sin(math.radians(TACTILE_TILT_DEG) / 2)
    left = (c, -s, 0.0, 0.0)  # tilted about x: -z leans towards -y, the peg's axis
    right = (0.0, 0.0, -s, c)  # 180 degrees about z, then the same tilt: (0, 0, 0, 1) * left
    return {"left": ((0.0, float(np.max(outline[:, 1])) + TACTILE_PAD_GAP, peg_top), left),
            "right": ((0.0, float(np.min(outline[:, 1])) - TACTILE_PAD_GAP, peg_top), right)}


def _add_tactile_pads(root: ET.Element, tool: ET.Element, spec: SceneSpec, geometry: PegGeometry,
                      peg_top: float) -> None:
    extension = root.find("extension")
    if extension is None:
        extension = ET.Element("extension")
        root.insert(list(root).index(root.find("option")) + 1, extension)
    ET.SubElement(extension, "plugin", plugin="mujoco.sensor.touch_grid")
    for name, (pos, quat) in tactile_pad_frames(geometry, peg_top).items():
        ET.SubElement(tool, "site", name=f"tactile_{name}", pos=_fmt(pos), quat=_fmt(quat), size="0.002")


def _add_tactile_sensors(sensor: ET.Element, spec: SceneSpec) -> None:
    rows, cols = spec.tactile_size
    for name in TACTILE_PADS:
        plugin = ET.SubElement(sensor, "plugin", name=f"tactile_{name}", plugin="mujoco.sensor.touch_grid",
                               objtype="site", objname=f"tactile_{name}")
        for key, value in (("nchannel", "3"), ("size", f"{int(cols)} {int(rows)}"),
                           ("fov", f"{spec.tactile_fov[0]:.6g} {spec.tactile_fov[1]:.6g}"), ("gamma", "0")):
            ET.SubElement(plugin, "config", key=key, value=value)


def _robot_tree() -> ET.Element:
    text = resources.files("vtdata.cell").joinpath("assets/iiwa7.xml").read_text()
    return ET.fromstring(text)


def build_scene_xml(spec: SceneSpec) -> str:
    """MJCF text of the whole cell for one peg shape, clearance and camera."""
    root = _robot_tree()
    root.set("model", f"vt_peg_insertion_{spec.peg}")
    option = root.find("option")
    option.attrib.update(
        timestep=f"{spec.timestep:.9g}", integrator="implicitfast", cone="elliptic", impratio="10"
    )

    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth=str(max(spec.image_size, 640)), offheight=str(max(spec.image_size, 480)))
    # Shadows and multisampling dominate CPU rendering cost: off.
    ET.SubElement(visual, "quality", shadowsize="0", offsamples="0")
    ET.SubElement(visual, "headlight", ambient="0.35 0.35 0.35", diffuse="0.5 0.5 0.5", specular="0 0 0")
    ET.SubElement(visual, "map", znear="0.01", zfar="20")

    defaults = root.find("default")
    tight = ET.SubElement(defaults, "default", {"class": "tight_contact"})
    ET.SubElement(
        tight,
        "geom",
        contype="1",
        conaffinity="1",
        condim="3",
        friction=f"{spec.friction:.6g} 0.005 0.0001",
        solref="0.002 1",
        solimp="0.95 0.99 0.001",
        margin="0",
    )

    asset = root.find("asset")
    ET.SubElement(asset, "material", name="box_wood", rgba="0.20 0.42 0.75 1")
    ET.SubElement(asset, "material", name="peg_metal", rgba="0.85 0.75 0.25 1")
    ET.SubElement(asset, "material", name="sensor_black", rgba="0.12 0.12 0.12 1")
    ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", width="256", height="256",
                  rgb1="0.72 0.72 0.70", rgb2="0.66 0.66 0.64")
    ET.SubElement(asset, "material", name="table", texture="grid", texrepeat="8 8")

    geometry = PegGeometry(spec.peg, spec.peg_size)
    peg_top = -ADAPTER_LENGTH
    peg_tip = -ADAPTER_LENGTH - spec.peg_length
    if spec.peg not in ("square", "round"):
        outline = geometry.outline()
        verts = np.concatenate(
            [np.c_[outline, np.full(len(outline), peg_top)], np.c_[outline, np.full(len(outline), peg_tip)]]
        )
        ET.SubElement(asset, "mesh", name="peg_mesh", vertex=_fmt(verts))

    world = root.find("worldbody")
    world.insert(0, ET.Element("light", name="sun", directional="true", castshadow="false",
                               pos="0.5 0 3", dir="0 0 -1", diffuse="0.6 0.6 0.6"))
    world.insert(0, ET.Element("geom", name="table", type="plane", size="2 2 0.05", material="table",
                               contype="1", conaffinity="1"))
    cam_axes = camera_xyaxes(spec.camera_pos, spec.camera_target)
    world.insert(0, ET.Element("camera", name="front", pos=_fmt(spec.camera_pos), xyaxes=_fmt(cam_axes),
                               fovy=f"{spec.camera_fovy:.6g}"))

    # --- wrist F/T sensor and peg -------------------------------------------
    flange = root.find(".//body[@name='flange']")
    housing = ET.SubElement(flange, "body", name="ft_housing")
    ET.SubElement(housing, "geom", name="ft_housing", type="cylinder",
                  fromto=f"0 0 0 0 0 {FT_HOUSING_LENGTH}", size="0.035", mass=f"{spec.housing_mass:.6g}",
                  material="sensor_black", contype="2", conaffinity="1")
    # The tool body is turned 180 deg about the flange y axis: its z points back to the
    # flange, and in the posture POSTURE its axes are the world axes.
    tool = ET.SubElement(housing, "body", name="tool", pos=f"0 0 {FT_HOUSING_LENGTH}", quat="0 0 1 0")
    ET.SubElement(tool, "site", name="ft_site", size="0.005")
    peg_attrib = {"name": "peg", "class": "tight_contact", "material": "peg_metal",
                  "mass": f"{spec.peg_mass:.6g}", "contype": "2", "conaffinity": "1"}
    if spec.peg == "square":
        half = spec.peg_size / 2
        ET.SubElement(tool, "geom", type="box", size=_fmt([half, half, spec.peg_length / 2]),
                      pos=_fmt([0, 0, (peg_top + peg_tip) / 2]), **peg_attrib)
    elif spec.peg == "round":
        ET.SubElement(tool, "geom", type="cylinder", size=_fmt([spec.peg_size / 2, spec.peg_length / 2]),
                      pos=_fmt([0, 0, (peg_top + peg_tip) / 2]), **peg_attrib)
    else:
        ET.SubElement(tool, "geom", type="mesh", mesh="peg_mesh", **peg_attrib)
    ET.SubElement(tool, "site", name="peg_tip", pos=_fmt([0, 0, peg_tip]), size="0.003")
    if spec.tactile_size is not None:
        _add_tactile_pads(root, tool, spec, geometry, peg_top)

    # --- the box with the hole ----------------------------------------------
    hole = geometry.outline(spec.clearance / 2)
    strips = hole_wall_strips(hole, BOX_WALL_THICKNESS)
    # The base plate covers the strips' footprint (their corners' farthest x and y).
    corners = np.array([
        [s.centre[0] + sl * s.half_length * math.cos(s.yaw) - st * s.half_thickness * math.sin(s.yaw),
         s.centre[1] + sl * s.half_length * math.sin(s.yaw) + st * s.half_thickness * math.cos(s.yaw)]
        for s in strips for sl in (-1, 1) for st in (-1, 1)
    ])
    half_x, half_y = np.abs(corners).max(axis=0)
    box = ET.SubElement(world, "body", name="box", pos="0.55 0 0")
    ET.SubElement(box, "geom", name="box_base", type="box", size=_fmt([half_x, half_y, BOX_BASE_THICKNESS / 2]),
                  pos=_fmt([0, 0, BOX_BASE_THICKNESS / 2]), material="box_wood", **{"class": "tight_contact"})
    wall_z = BOX_BASE_THICKNESS + spec.hole_depth / 2
    for i, s in enumerate(strips):
        ET.SubElement(box, "geom", name=f"box_wall{i}", type="box",
                      size=_fmt([s.half_length, s.half_thickness, spec.hole_depth / 2]),
                      pos=_fmt([s.centre[0], s.centre[1], wall_z]), euler=_fmt([0, 0, s.yaw]),
                      material="box_wood", **{"class": "tight_contact"})
    ET.SubElement(box, "site", name="hole_top", pos=_fmt([0, 0, BOX_BASE_THICKNESS + spec.hole_depth]), size="0.003")
    ET.SubElement(box, "site", name="hole_bottom", pos=_fmt([0, 0, BOX_BASE_THICKNESS]), size="0.003")

    sensor = ET.SubElement(root, "sensor")
    ET.SubElement(sensor, "force", name="ft_force", site="ft_site")
    ET.SubElement(sensor, "torque", name="ft_torque", site="ft_site")
    # Ground truth: how many contacts the tool (sensor housing, tool, peg) has with the box.
    ET.SubElement(sensor, "contact", name="tool_box_contact", subtree1="ft_housing", body2="box",
                  data="found", num="1")
    if spec.tactile_size is not None:
        _add_tactile_sensors(sensor, spec)

    ET.indent(root)
    return ET.tostring(root, encoding="unicode")
