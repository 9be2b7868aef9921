"""The UR5 (STL collision meshes) and the Panda (mesh URDF) of example-robot-data with an F/T
sensor link added under their base, their package:// mesh URIs kept as shipped (test helper).

example-robot-data is BSD-3-Clause (Copyright (c) 2018-2024, CNRS, LAAS); its files are read from
the installed package, never copied into this repository.
"""

from __future__ import annotations

from pathlib import Path

from .fixtures import erd_robots

ROBOTS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link0"),
}
SENSOR = "ft_sensor"


def erd_share() -> Path:
    """The folder holding the package 'example-robot-data' (what --package-path takes)."""
    return erd_robots().parents[1]


def ft_urdf_text(robot: str) -> str:
    """The robot's URDF with a massless F/T link `ft_sensor` 20 mm under the base link, fixed
    (between the base and whatever held it, or as the new root); mesh URIs untouched
    (package://example-robot-data/...)."""
    rel, base = ROBOTS[robot]
    text = (erd_robots() / rel).read_text()
    text = text.replace(f'<child link="{base}"/>', f'<child link="{SENSOR}"/>')
    add = (
        f'<link name="{SENSOR}"/><joint name="ft_mount" type="fixed"><parent link="{SENSOR}"/>'
        f'<child link="{base}"/><origin xyz="0 0 0.02"/></joint>'
    )
    head, sep, tail = text.partition("</robot>")
    assert sep
    return head + add + sep + tail
