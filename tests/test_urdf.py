"""URDF parsing: the model it builds, and every malformed case with its error message pinned."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import ModelWarning, load_urdf
from collision_sensing.errors import ModelError
from collision_sensing.robots import builtin_urdf

LINK = '<link name="{n}"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'


def robot(*parts: str) -> str:
    return '<robot name="r">' + "".join(parts) + "</robot>"


def joint(name: str, parent: str, child: str, jtype: str = "revolute", extra: str = "") -> str:
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f'<axis xyz="0 0 1"/>{extra}</joint>'
    )


def test_paper_arm_model():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the shipped model parses without a warning
        m = load_urdf(builtin_urdf("paper-arm"))
    assert m.root == "world"
    arm = build_arm(m, "ft_sensor")
    assert arm.joint_names == ("joint1", "joint2", "joint3")
    rho, r = 2700.0, 0.04
    expected = rho * np.pi * r**2 * (0.12 + 0.15 + 0.2 + 0.2) + rho * 2 / 3 * np.pi * r**3
    assert arm.total_mass == pytest.approx(expected, rel=1e-8)
    link3 = m.links["link3"]
    kinds = [(p.kind, p.caps, p.hemisphere) for p in link3.collisions]
    assert kinds == [("cylinder", False, False), ("sphere", True, True)]
    # inertial with rpy: the tensor is rotated into the link frame
    text = robot(
        '<link name="a"/>',
        '<link name="b"><inertial><origin xyz="0 0 0" rpy="0 0 1.5707963267948966"/>'
        '<mass value="2"/><inertia ixx="1" ixy="0" ixz="0" iyy="3" iyz="0" izz="3.5"/></inertial></link>',
        joint("j", "a", "b"),
    )
    I = load_urdf(text).links["b"].inertial.inertia
    np.testing.assert_allclose(np.diag(I), [3, 1, 3.5], atol=1e-12)


BAD = [
    (
        robot('<link name="a"/>', LINK.format(n="b"), joint("j", "x", "b")),
        r"<joint 'j'> names parent link 'x', which is not defined",
    ),
    (
        robot('<link name="a"/>', joint("j", "a", "zz")),
        r"<joint 'j'> names child link 'zz', which is not defined",
    ),
    (
        robot(LINK.format(n="a"), LINK.format(n="b"), joint("j1", "a", "b"), joint("j2", "b", "a")),
        r"no root link: its joints form a cycle",
    ),
    (
        robot(
            '<link name="r0"/>',
            LINK.format(n="a"),
            LINK.format(n="b"),
            LINK.format(n="c"),
            joint("j0", "r0", "a"),
            joint("j1", "b", "c"),
            joint("j2", "c", "b"),
        ),
        r"link 'b' already has parent joint|has a cycle",
    ),
    (robot('<link name="a"/>', '<link name="b"/>'), r"has 2 root links \(a, b\)"),
    (
        robot('<link name="a"/>', LINK.format(n="b"), joint("j", "a", "b", "hinge")),
        r"<joint 'j'> has unknown type 'hinge'",
    ),
    (
        robot('<link name="a"/>', LINK.format(n="b"), joint("j", "a", "b", "floating")),
        r"<joint 'j'> has type 'floating', which cs does not support",
    ),
    (
        robot(
            '<link name="a"/>',
            '<link name="b"><inertial><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
            joint("j", "a", "b"),
        ),
        r"<link 'b'> <inertial> has no <mass>",
    ),
    (
        robot(
            '<link name="a"/>',
            '<link name="b"><inertial><mass value="heavy"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
            joint("j", "a", "b"),
        ),
        r"<link 'b'> <mass> attribute 'value' = 'heavy' is not numeric",
    ),
    (
        robot(
            '<link name="a"/>',
            '<link name="b"><inertial><mass value="-1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
            joint("j", "a", "b"),
        ),
        r"<link 'b'> <mass value='-1'> is negative",
    ),
    (
        robot(
            '<link name="a"/>',
            '<link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="-1" iyz="0" izz="1"/></inertial></link>',
            joint("j", "a", "b"),
        ),
        r"<link 'b'> <inertia> is not a physical inertia",
    ),
    (
        robot(
            '<link name="a"/>',
            '<link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="5"/></inertial></link>',
            joint("j", "a", "b"),
        ),
        r"triangle inequality",
    ),
    (
        robot(
            '<link name="a"/>',
            '<link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
            joint("j", "a", "b"),
        ),
        r"<link 'b'> <inertia> attribute 'ixz' is missing",
    ),
    (
        robot(
            '<link name="a"/>',
            LINK.format(n="b"),
            joint("j", "a", "b", extra='<origin xyz="0 0"/>'),
        ),
        r"<joint 'j'> <origin xyz> = '0 0' needs 3 numbers, has 2",
    ),
    (
        robot(
            '<link name="a"/>',
            LINK.format(n="b"),
            joint("j", "a", "b", extra='<origin xyz="0 nan 0"/>'),
        ),
        r"is not finite",
    ),
    (
        robot(
            '<link name="a"/>',
            LINK.format(n="b"),
            '<joint name="j" type="fixed"><child link="b"/></joint>',
        ),
        r"<joint 'j'> has no <parent link>",
    ),
    (robot('<link name="a"/>', LINK.format(n="a")), r"<link 'a'> is defined twice"),
    (
        robot(
            '<link name="a"><collision><geometry><cylinder radius="0.1"/></geometry></collision></link>'
        ),
        r"<collision 'a_collision_0'> <cylinder> attribute 'length' is missing",
    ),
    ("<robot><link name='a'>", r"not well-formed XML"),
    ("<model/>", r"the root element is <model>, not <robot>"),
]


@pytest.mark.parametrize(("text", "match"), BAD)
def test_malformed_urdf_names_the_element(text, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ModelError, match=match):
            load_urdf(text, origin="bad.urdf")


def test_error_names_the_origin():
    with pytest.raises(ModelError, match=r"^robot.urdf: URDF '\w+' has 2 root links"):
        load_urdf(robot('<link name="a"/>', '<link name="b"/>'), origin="robot.urdf")


def test_entity_bomb_is_rejected_at_once():
    bomb = (
        '<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
        + "".join(
            f'<!ENTITY lol{i} "{("&lol" + str(i - 1) + ";") * 10 if i else "&lol;" * 10}">'
            for i in range(1, 10)
        )
        + ']><robot name="r"><link name="&lol9;"/></robot>'
    )
    t0 = time.process_time()  # CPU time: the machine's load does not count, an expansion would
    with pytest.raises(ModelError, match=r"declares XML entities"):
        load_urdf(bomb)
    assert time.process_time() - t0 < 1.0


def test_external_entity_is_rejected():
    xxe = (
        '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
        '<robot name="r"><link name="&x;"/></robot>'
    )
    with pytest.raises(ModelError, match=r"entities or external references"):
        load_urdf(xxe)


def test_moving_link_without_inertial_warns_and_is_massless():
    text = robot('<link name="a"/>', '<link name="b"/>', joint("j", "a", "b"))
    with pytest.warns(ModelWarning, match=r"<link 'b'> has no <inertial>; it is taken as massless"):
        m = load_urdf(text)
    assert build_arm(m, "a").total_mass == 0.0


def test_sensor_link_must_exist_and_be_fixed_to_the_ground():
    m = load_urdf(builtin_urdf("paper-arm"))
    with pytest.raises(
        ModelError, match=r"the sensor frame 'wrist' is not a link of URDF 'paper_arm'"
    ):
        build_arm(m, "wrist")
    with pytest.raises(
        ModelError, match=r"joint 'joint1' \(revolute\) moves the sensor link 'link1'"
    ):
        build_arm(m, "link1")
