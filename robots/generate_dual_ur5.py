"""Generate ``robots/dual_ur5/dual_ur5.urdf`` and ``.srdf`` from example-robot-data's UR5.

The dual-arm robot stands in for the thesis' Comau dual-arm robot: a
pedestal, a torso turning about the vertical axis (``torso_joint``) and a
crossbar carrying two UR5 arms, ``left_`` (+y) and ``right_`` (-y), each
mounted on the crossbar's end tilted 45 degrees outwards. The UR5's links and
joints are copied with the prefix; meshes keep their ``package://`` URIs
(resolved in the installed example-robot-data). The SRDF repeats the UR5's
ignored pairs for each arm and adds the torso's neighbours.

Run ``python -m cstr.robots.generate_dual_ur5`` after changing it; a test
checks that the committed files are what it writes.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

__all__ = ["ARMS", "OUTPUT_DIR", "dual_ur5_srdf", "dual_ur5_urdf", "main"]

OUTPUT_DIR = Path(__file__).resolve().parent / "dual_ur5"

ARMS = {"left": (0.3, -math.pi / 4), "right": (-0.3, math.pi / 4)}
"""Prefix -> (y of the mount on the crossbar in m, roll of the arm base in rad)."""

_PEDESTAL_HEIGHT = 0.8
_CROSSBAR_Z = 0.55  # mount height above the torso joint (m)

_HEADER = """
  Dual-arm robot for cstr, written by robots/generate_dual_ur5.py from the UR5 of
  example-robot-data (do not edit by hand). A pedestal (0.8 m), a torso turning about z,
  and two UR5 arms on its crossbar: left_ at y = +0.3 m, right_ at y = -0.3 m, each base
  tilted 45 degrees outwards about x.
"""

_TORSO_LINKS = """
<robot name="dual_ur5">
  <link name="torso_base">
    <visual><origin xyz="0 0 0.4"/><geometry><cylinder radius="0.15" length="0.8"/></geometry>
    </visual>
    <collision><origin xyz="0 0 0.4"/><geometry><cylinder radius="0.15" length="0.8"/></geometry>
    </collision>
  </link>
  <link name="torso">
    <inertial><origin xyz="0 0 0.3"/><mass value="20"/>
      <inertia ixx="0.8" ixy="0" ixz="0" iyy="0.8" iyz="0" izz="0.3"/></inertial>
    <visual><origin xyz="0 0 0.25"/><geometry><box size="0.2 0.2 0.5"/></geometry></visual>
    <visual><origin xyz="0 0 0.55"/><geometry><box size="0.14 0.6 0.1"/></geometry></visual>
    <collision><origin xyz="0 0 0.25"/><geometry><box size="0.2 0.2 0.5"/></geometry></collision>
    <collision><origin xyz="0 0 0.55"/><geometry><box size="0.14 0.6 0.1"/></geometry></collision>
  </link>
  <joint name="torso_joint" type="revolute">
    <parent link="torso_base"/><child link="torso"/>
    <origin xyz="0 0 0.8" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="1.5" effort="300"/>
  </joint>
</robot>
"""


def _ur5_tree(ur5_urdf: Path) -> ET.Element:
    return ET.parse(ur5_urdf).getroot()


def dual_ur5_urdf(ur5_urdf: Path) -> str:
    """The dual-arm URDF text built from the UR5 URDF file ``ur5_urdf``."""
    ur5 = _ur5_tree(ur5_urdf)
    robot = ET.fromstring(_TORSO_LINKS)
    robot.insert(0, ET.Comment(_HEADER))
    for prefix, (y, roll) in ARMS.items():
        mount = ET.SubElement(robot, "joint", name=f"{prefix}_mount", type="fixed")
        ET.SubElement(mount, "parent", link="torso")
        ET.SubElement(mount, "child", link=f"{prefix}_base_link")
        ET.SubElement(mount, "origin", xyz=f"0 {y:g} {_CROSSBAR_Z:g}", rpy=f"{roll!r} 0 0")
        for link in ur5.findall("link"):
            if link.get("name") == "world":
                continue
            copy = ET.fromstring(ET.tostring(link))
            copy.set("name", f"{prefix}_{link.get('name')}")
            robot.append(copy)
        for joint in ur5.findall("joint"):
            if joint.get("name") == "world_joint":
                continue
            copy = ET.fromstring(ET.tostring(joint))
            copy.set("name", f"{prefix}_{joint.get('name')}")
            for tag in ("parent", "child"):
                element = copy.find(tag)
                if element is None:
                    raise ValueError(f"{ur5_urdf}: joint {joint.get('name')} has no <{tag}>")
                element.set("link", f"{prefix}_{element.get('link')}")
            robot.append(copy)
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def dual_ur5_srdf(ur5_srdf: Path) -> str:
    """The dual-arm SRDF: the UR5's ignored pairs per arm, and the torso's neighbours."""
    ur5 = ET.parse(ur5_srdf).getroot()
    robot = ET.Element("robot", name="dual_ur5")
    robot.append(ET.Comment(" written by robots/generate_dual_ur5.py (do not edit by hand) "))

    def disable(a: str, b: str, reason: str) -> None:
        ET.SubElement(robot, "disable_collisions", link1=a, link2=b, reason=reason)

    disable("torso_base", "torso", "Adjacent")
    for prefix in ARMS:
        disable("torso", f"{prefix}_base_link", "Adjacent")
        disable("torso", f"{prefix}_shoulder_link", "Adjacent")
        disable("torso_base", f"{prefix}_base_link", "Never")
        for pair in ur5.findall("disable_collisions"):
            disable(f"{prefix}_{pair.get('link1')}", f"{prefix}_{pair.get('link2')}", "Adjacent")
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def main() -> None:
    """Write ``dual_ur5.urdf`` and ``dual_ur5.srdf`` into :data:`OUTPUT_DIR`."""
    from cstr.solver.robot.model import example_robot_data_dir

    ur = example_robot_data_dir() / "example-robot-data" / "robots" / "ur_description"
    OUTPUT_DIR.mkdir(exist_ok=True)
    (OUTPUT_DIR / "dual_ur5.urdf").write_text(dual_ur5_urdf(ur / "urdf" / "ur5_robot.urdf"))
    (OUTPUT_DIR / "dual_ur5.srdf").write_text(dual_ur5_srdf(ur / "srdf" / "ur5.srdf"))


if __name__ == "__main__":
    main()
