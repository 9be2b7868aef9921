"""xacro files: expanded with the PyPI xacro package, $(find) through cs's package lookup, and
confined: no code, no files outside the URDF's folder and the package path, bounded includes."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import trimesh

from collision_sensing.errors import ModelError
from collision_sensing.io.meshes import PackageLookup
from collision_sensing.io.xacro import MAX_DEPTH, expand_xacro

ROBOT = """<?xml version="1.0"?>
<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="len" default="0.1"/>
  <xacro:property name="L" value="$(arg len)"/>
  <link name="base"/>
  <joint name="j" type="revolute"><parent link="base"/><child link="body"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="body"><inertial><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 ${L}"/>
      <geometry><mesh filename="file://$(find my_robot)/meshes/box.stl"/></geometry></collision>
    {extra}
  </link>
</robot>
"""


@pytest.fixture
def ws(tmp_path: Path) -> tuple[Path, PackageLookup]:
    pkg = tmp_path / "src" / "my_robot"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(pkg / "meshes" / "box.stl")
    return pkg, PackageLookup(flag_paths=(str(tmp_path / "src"),), urdf_dir=str(pkg / "urdf"))


def write(pkg: Path, extra: str = "", name: str = "r.urdf.xacro") -> Path:
    f = pkg / "urdf" / name
    f.write_text(ROBOT.replace("{extra}", extra))
    return f


def test_expands_with_args_and_find(ws) -> None:
    pkg, lk = ws
    text = expand_xacro(write(pkg), ("len:=0.25",), lk)
    assert f'filename="file://{pkg}/meshes/box.stl"' in text
    assert 'xyz="0 0 0.25"' in text


def test_cli_localize_takes_a_xacro(ws, tmp_path) -> None:
    from collision_sensing.app.config import load_arm
    from collision_sensing.core.surfaces import arm_surfaces

    pkg, _ = ws
    arm = load_arm(
        urdf_path=str(write(pkg)),
        robot=None,
        urdf_text=None,
        sensor_frame="base",
        origin="t",
        package_paths=(str(tmp_path / "src"),),
        xacro_args=("len:=0.3",),
    )
    assert arm_surfaces(arm).meshes[0].n_triangles == 12


def test_find_unknown_package(ws) -> None:
    pkg, lk = ws
    f = write(pkg, '<xacro:include filename="$(find nope)/x.xacro"/>')
    with pytest.raises(
        ModelError, match=r"\$\(find nope\): package 'nope' is in none of: --package-path"
    ):
        expand_xacro(f, (), lk)


@pytest.mark.parametrize(
    "expr",
    ["${__import__('os').system('touch MARKER')}", "${open('/etc/passwd').read()}"],
)
def test_evaluator_refuses_code(ws, tmp_path: Path, expr: str) -> None:
    pkg, lk = ws
    marker = tmp_path / "cs_pwned"  # what the payload would create if it ran
    expr = expr.replace("MARKER", str(marker))
    f = write(pkg, f'<xacro:property name="evil" value="{expr}"/><visual name="${{evil}}"/>')
    with pytest.raises(ModelError) as e:
        expand_xacro(f, (), lk)
    msg = str(e.value)
    assert msg.startswith(str(f)) and "\n" not in msg
    assert ("__import__" in msg or "open" in msg) and (
        "invalid name" in msg or "not defined" in msg
    )
    assert not marker.exists()


def test_reading_outside_is_refused(ws) -> None:
    pkg, lk = ws
    for extra in (
        '<xacro:include filename="/etc/passwd"/>',
        '<xacro:property name="y" value="${load_yaml(\'/etc/passwd\')}"/><visual name="${y}"/>',
    ):
        f = write(pkg, extra)
        with pytest.raises(
            ModelError, match=r"refused to read /etc/passwd: outside the URDF's folder"
        ):
            expand_xacro(f, (), lk)


def test_self_include_is_bounded(ws) -> None:
    pkg, lk = ws
    f = write(pkg, '<xacro:include filename="r.urdf.xacro"/>')
    t0 = time.perf_counter()
    with pytest.raises(ModelError, match=rf"includes nest more than {MAX_DEPTH} deep"):
        expand_xacro(f, (), lk)
    assert time.perf_counter() - t0 < 10


def test_bad_xml_names_file_and_line(ws) -> None:
    pkg, lk = ws
    f = pkg / "urdf" / "bad.urdf.xacro"
    f.write_text('<robot name="x">\n  <link name="a">\n</robot>\n')
    with pytest.raises(ModelError) as e:
        expand_xacro(f, (), lk)
    assert str(e.value).startswith(f"{f}: line 3: xacro: not well-formed XML")


def test_entity_bomb_refused(ws) -> None:
    pkg, lk = ws
    f = pkg / "urdf" / "bomb.urdf.xacro"
    f.write_text(
        '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">'
        '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><robot name="x">&b;</robot>'
    )
    with pytest.raises(ModelError, match="XML entity declarations are refused"):
        expand_xacro(f, (), lk)
