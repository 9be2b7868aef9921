"""Robot models shipped with cs, selectable by name (``--robot NAME``)."""

from __future__ import annotations

from importlib import resources

#: name -> (URDF file in this package, its F/T sensor link)
BUILTIN: dict[str, tuple[str, str]] = {
    "paper-arm": ("paper_arm.urdf", "ft_sensor"),
    # A UR5-class 6R arm and the Franka Panda, from example-robot-data (LICENSES.md), with
    # primitive collision geometry.
    "ur5e-like": ("ur5e_like.urdf", "ft_sensor"),
    "panda": ("panda.urdf", "ft_sensor"),
}


def builtin_urdf(name: str) -> str:
    """URDF text of a built-in robot; KeyError for an unknown name."""
    fname, _ = BUILTIN[name]
    return resources.files(__package__).joinpath(fname).read_text(encoding="utf-8")


def builtin_sensor_link(name: str) -> str:
    """The sensor link of a built-in robot."""
    return BUILTIN[name][1]
