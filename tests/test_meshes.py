"""Mesh collision geometry: <mesh> in the URDF, URI resolution (every lookup route and failure, with
their messages pinned), the file formats (STL binary and ASCII, OBJ, DAE with unit, up axis and node
transforms) and the union rule between meshes and primitives on one link."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from collision_sensing.app.config import load_arm, package_paths_from_toml
from collision_sensing.core.kinematics import forward_kinematics
from collision_sensing.core.model import build_arm
from collision_sensing.core.surfaces import arm_surfaces, line_hits, sample_surface
from collision_sensing.core.urdf import load_urdf
from collision_sensing.errors import ModelError
from collision_sensing.io.meshes import PackageLookup, read_mesh_file, resolve_meshes, resolve_uri

from .fixtures import erd_robots

BOX = (0.1, 0.2, 0.3)


def box_mesh() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=BOX)


def urdf_with(collision: str, name: str = "t") -> str:
    return f"""<robot name="{name}"><link name="base"/>
      <joint name="j" type="revolute"><parent link="base"/><child link="body"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <link name="body"><inertial><mass value="1"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
        {collision}</link></robot>"""


def mesh_col(uri: str, scale: str | None = None, origin: str = "") -> str:
    sc = "" if scale is None else f' scale="{scale}"'
    return (
        f'<collision name="m">{origin}<geometry><mesh filename="{uri}"{sc}/></geometry></collision>'
    )


@pytest.fixture
def pkg(tmp_path: Path) -> Path:
    """tmp/ws/src/my_robot/{package.xml, meshes/box.stl}, urdf/robot.urdf inside the package."""
    root = tmp_path / "ws" / "src" / "my_robot"
    (root / "meshes").mkdir(parents=True)
    (root / "urdf").mkdir()
    box_mesh().export(root / "meshes" / "box.stl")
    (root / "package.xml").write_text("<package><name>my_robot</name></package>")
    return root


def load(text: str, lookup: PackageLookup):
    return resolve_meshes(load_urdf(text), lookup)


def bounds(model) -> np.ndarray:
    m = model.links["body"].collisions[0].mesh
    return np.stack([m.vertices.min(axis=0), m.vertices.max(axis=0)])


HALF = np.array(BOX) / 2


# --- URDF ----------------------------------------------------------------------------------------


def test_urdf_mesh_element_and_scale() -> None:
    m = load_urdf(urdf_with(mesh_col("package://p/a.stl", "1 2 3", '<origin xyz="0 0 0.5"/>')))
    (prim,) = m.links["body"].collisions
    assert prim.kind == "mesh" and prim.uri == "package://p/a.stl" and prim.mesh is None
    np.testing.assert_array_equal(prim.scale, [1, 2, 3])
    assert prim.T_link_prim[2, 3] == 0.5
    assert m.unloaded_meshes() == [prim]


@pytest.mark.parametrize("scale", ["0 1 1", "1 -1 1", "-2"])
def test_urdf_zero_or_negative_scale_refused(scale: str) -> None:
    with pytest.raises(ModelError) as e:
        load_urdf(urdf_with(mesh_col("package://p/a.stl", scale)))
    assert str(e.value) == (
        f"URDF: <link 'body'> <collision 'm'> <mesh scale='{scale}'> must be positive in every "
        "axis (a zero or negative scale flattens or mirrors the mesh)."
    )


def test_urdf_mesh_without_filename_and_huge_path() -> None:
    with pytest.raises(ModelError, match=r"<collision 'm'> <mesh> has no filename"):
        load_urdf(urdf_with(mesh_col("")))
    with pytest.raises(ModelError, match=r"<mesh filename> is 5004 characters long, over the 4096"):
        load_urdf(urdf_with(mesh_col("a" * 5000 + ".stl")))


def test_unloaded_mesh_is_never_used() -> None:
    arm = build_arm(load_urdf(urdf_with(mesh_col("package://p/a.stl"))), "base")
    with pytest.raises(ModelError, match=r"mesh 'package://p/a.stl' is not loaded"):
        arm_surfaces(arm)


# --- lookup routes -------------------------------------------------------------------------------


def test_route_flag_holder_and_package_itself(pkg: Path) -> None:
    text = urdf_with(mesh_col("package://my_robot/meshes/box.stl"))
    for d in (pkg.parent, pkg):  # DIR holds the folder NAME / DIR is the package
        m = load(text, PackageLookup(flag_paths=(str(d),)))
        np.testing.assert_allclose(bounds(m), [-HALF, HALF], atol=1e-12)


def test_route_settings(pkg: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "s.toml"
    cfg.write_text(f'[robot]\npackage_path = ["{pkg.parent}"]\n')
    paths = package_paths_from_toml(cfg)
    assert paths == (str(pkg.parent),)
    m = load(
        urdf_with(mesh_col("package://my_robot/meshes/box.stl")),
        PackageLookup(settings_paths=paths),
    )
    assert m.links["body"].collisions[0].mesh.n_triangles == 12


def test_route_environment(pkg: Path, tmp_path: Path) -> None:
    text = urdf_with(mesh_col("package://my_robot/meshes/box.stl"))
    lk = PackageLookup.from_env(environ={"ROS_PACKAGE_PATH": f"/nonexistent:{pkg.parent}"})
    assert load(text, lk).links["body"].collisions[0].mesh.n_triangles == 12
    prefix = tmp_path / "install"
    (prefix / "share").mkdir(parents=True)
    shutil.copytree(pkg, prefix / "share" / "my_robot")
    lk = PackageLookup.from_env(environ={"AMENT_PREFIX_PATH": f"/nonexistent:{prefix}"})
    assert load(text, lk).links["body"].collisions[0].mesh.n_triangles == 12


def test_route_urdf_folder_and_parents(pkg: Path) -> None:
    urdf = pkg / "urdf" / "robot.urdf"
    urdf.write_text(urdf_with(mesh_col("package://my_robot/meshes/box.stl")))
    arm = load_arm(
        urdf_path=str(urdf), robot=None, urdf_text=None, sensor_frame="base", origin="log"
    )
    assert arm_surfaces(arm).meshes[0].n_triangles == 12


def test_route_file_uri_and_relative(pkg: Path) -> None:
    urdf = pkg / "urdf" / "robot.urdf"
    lk = PackageLookup.from_env(urdf_file=urdf, environ={})
    for uri in (
        f"file://{pkg}/meshes/box.stl",
        "../meshes/box.stl",
        f"{pkg}/meshes/box.stl",
        "file://../meshes/box.stl",
    ):
        assert resolve_uri(uri, lk) == (pkg / "meshes" / "box.stl") or resolve_uri(
            uri, lk
        ).resolve() == (pkg / "meshes" / "box.stl")


def test_route_order_flag_first(pkg: Path, tmp_path: Path) -> None:
    other = tmp_path / "other" / "my_robot" / "meshes"
    other.mkdir(parents=True)
    trimesh.creation.box(extents=(1, 1, 1)).export(other / "box.stl")
    text = urdf_with(mesh_col("package://my_robot/meshes/box.stl"))
    lk = PackageLookup(flag_paths=(str(tmp_path / "other"),), ros_package_path=(str(pkg.parent),))
    np.testing.assert_allclose(bounds(load(text, lk))[1], [0.5, 0.5, 0.5])
    lk = PackageLookup(flag_paths=(str(pkg.parent),), ros_package_path=(str(tmp_path / "other"),))
    np.testing.assert_allclose(bounds(load(text, lk))[1], HALF)


# --- failures ------------------------------------------------------------------------------------


def test_missing_package_message(tmp_path: Path) -> None:
    lk = PackageLookup(flag_paths=(str(tmp_path),), ros_package_path=(), urdf_dir=str(tmp_path))
    with pytest.raises(ModelError) as e:
        load(urdf_with(mesh_col("package://nope/m.stl")), lk)
    assert str(e.value) == (
        "URDF: <link 'body'> <collision 'm'>: mesh 'package://nope/m.stl' not found: package "
        f"'nope' is in none of: --package-path ({tmp_path}); settings [robot] package_path (none); "
        "ROS_PACKAGE_PATH (unset); AMENT_PREFIX_PATH (unset); the URDF's folder "
        f"{tmp_path} and its parents. Pass --package-path DIR (DIR holding the folder 'nope')."
    )


def test_missing_file_message(pkg: Path) -> None:
    lk = PackageLookup(flag_paths=(str(pkg.parent),))
    with pytest.raises(ModelError) as e:
        load(urdf_with(mesh_col("package://my_robot/meshes/gone.stl")), lk)
    assert str(e.value) == (
        "URDF: <link 'body'> <collision 'm'>: mesh 'package://my_robot/meshes/gone.stl' not "
        f"found: package 'my_robot' is at {pkg} but has no file meshes/gone.stl (tried "
        f"{pkg}/meshes/gone.stl); pass --package-path DIR for the right copy."
    )
    urdf = pkg / "urdf" / "r.urdf"
    with pytest.raises(ModelError) as e:
        load(urdf_with(mesh_col("gone.stl")), PackageLookup.from_env(urdf_file=urdf, environ={}))
    assert str(e.value) == (
        f"URDF: <link 'body'> <collision 'm'>: mesh 'gone.stl' not found: no file {pkg}/urdf/gone.stl"
        " (relative paths are taken from the URDF's folder); fix the path, or use package:// URIs "
        "with --package-path DIR."
    )


def test_unreadable_and_empty_meshes(pkg: Path) -> None:
    d = pkg / "meshes"
    (d / "empty.stl").write_bytes(b"")
    (d / "junk.stl").write_bytes(b"\x00\x01garbage" * 3)
    (d / "nofaces.obj").write_text("v 0 0 0\nv 1 0 0\n")
    (d / "mesh.ply").write_text("ply\n")
    lk = PackageLookup(flag_paths=(str(pkg.parent),))
    msgs = {}
    for f in ("empty.stl", "junk.stl", "nofaces.obj", "mesh.ply"):
        with pytest.raises(ModelError) as e:
            load(urdf_with(mesh_col(f"package://my_robot/meshes/{f}")), lk)
        msgs[f] = str(e.value)
    pre = "URDF: <link 'body'> <collision 'm'>: mesh 'package://my_robot/meshes/"
    assert msgs["empty.stl"] == f"{pre}empty.stl' ({d}/empty.stl): the file is empty."
    assert msgs["junk.stl"].startswith(f"{pre}junk.stl' ({d}/junk.stl): ")
    assert (
        msgs["nofaces.obj"]
        == f"{pre}nofaces.obj' ({d}/nofaces.obj): the OBJ file holds no triangles."
    )
    assert msgs["mesh.ply"] == (
        f"{pre}mesh.ply' ({d}/mesh.ply): format '.ply' is not supported (STL, OBJ or DAE)."
    )


def test_cli_exits_1_on_unresolved_mesh(tmp_path: Path) -> None:
    from .cli_run import cs

    urdf = tmp_path / "r.urdf"
    urdf.write_text(urdf_with(mesh_col("package://nope/m.stl")))
    log = sorted((Path(__file__).resolve().parents[1] / "sample_logs").glob("*.mcap"))[0]
    code, out, err = cs("localize", str(log), "--urdf", str(urdf), "-o", str(tmp_path / "o.mcap"))
    assert code == 1
    assert "mesh 'package://nope/m.stl' not found" in err and "--package-path DIR" in err
    assert not (tmp_path / "o.mcap").exists()


# --- formats -------------------------------------------------------------------------------------


def test_formats_stl_binary_ascii_obj(tmp_path: Path) -> None:
    m = box_mesh()
    (tmp_path / "b.stl").write_bytes(trimesh.exchange.stl.export_stl(m))
    (tmp_path / "a.stl").write_text(trimesh.exchange.stl.export_stl_ascii(m))
    (tmp_path / "o.obj").write_text(trimesh.exchange.obj.export_obj(m))
    assert (tmp_path / "a.stl").read_bytes()[:5] == b"solid"
    for f in ("b.stl", "a.stl", "o.obj"):
        V, F = read_mesh_file(tmp_path / f)
        assert F.shape == (12, 3) and V.shape == (8, 3), f  # corners merged
        np.testing.assert_allclose([V.min(axis=0), V.max(axis=0)], [-HALF, HALF], atol=1e-6)


DAE = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="millimeter" meter="0.001"/><up_axis>{up}</up_axis></asset>
  <library_geometries><geometry id="g"><mesh>
    <source id="p"><float_array id="pa" count="12">0 0 0 100 0 0 0 200 0 0 0 300</float_array>
      <technique_common><accessor source="#pa" count="4" stride="3">
        <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
      </accessor></technique_common></source>
    <vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
    <triangles count="4"><input semantic="VERTEX" source="#v" offset="0"/>
      <p>0 2 1 0 1 3 0 3 2 1 2 3</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n">
      <matrix>1 0 0 10 0 1 0 0 0 0 1 0 0 0 0 1</matrix>
      <instance_geometry url="#g"/></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>"""


def test_dae_unit_up_axis_and_node_transform(tmp_path: Path) -> None:
    """A tetrahedron in millimetres, moved 10 mm along x by its node: in metres, z up."""
    (tmp_path / "z.dae").write_text(DAE.format(up="Z_UP"))
    (tmp_path / "y.dae").write_text(DAE.format(up="Y_UP"))
    Vz, Fz = read_mesh_file(tmp_path / "z.dae")
    assert Fz.shape == (4, 3)
    np.testing.assert_allclose(Vz.min(axis=0), [0.01, 0, 0], atol=1e-12)
    np.testing.assert_allclose(Vz.max(axis=0), [0.11, 0.2, 0.3], atol=1e-12)
    Vy, _ = read_mesh_file(tmp_path / "y.dae")  # Y up: the file's y is our z, its z our -y
    np.testing.assert_allclose(Vy.min(axis=0), [0.01, -0.3, 0], atol=1e-12)
    np.testing.assert_allclose(Vy.max(axis=0), [0.11, 0, 0.2], atol=1e-12)


def test_erd_dae_loads() -> None:
    V, F = read_mesh_file(erd_robots() / "panda_description" / "meshes" / "visual" / "link1.dae")
    assert F.shape[0] > 1000 and np.ptp(V, axis=0).max() < 0.5  # metres, a real link


# --- a link mixing meshes and primitives ---------------------------------------------------------


def test_union_of_mesh_and_primitives(tmp_path: Path) -> None:
    """Link: a mesh box (0.1 x 0.2 x 0.3, centred at z = 0.15), a second mesh box above it, and a
    sphere of radius 0.08 at the top: the union's entry points along lines, and sampled points on
    the union surface never strictly inside another element."""
    box_mesh().export(tmp_path / "box.stl")
    cols = (
        '<collision name="a"><origin xyz="0 0 0.15"/><geometry><mesh filename="box.stl"/></geometry></collision>'
        '<collision name="b"><origin xyz="0 0 0.4"/><geometry><mesh filename="box.stl" scale="0.5 0.5 1"/></geometry></collision>'
        '<collision name="s"><origin xyz="0 0 0.55"/><geometry><sphere radius="0.08"/></geometry></collision>'
    )
    (tmp_path / "r.urdf").write_text(urdf_with(cols))
    arm = load_arm(
        urdf_path=str(tmp_path / "r.urdf"),
        robot=None,
        urdf_text=None,
        sensor_frame="base",
        origin="t",
    )
    surf = arm_surfaces(arm)
    assert len(surf.meshes) == 1 and surf.meshes[0].n_triangles == 24
    poses = forward_kinematics(arm, np.zeros((1, 1)))
    li = arm.link_index("body")
    # Down the z axis from above: enters the sphere's top (z = 0.63) first; the top of box b
    # (z = 0.55) is inside the sphere, so not surface; one entry only on the union (b's top
    # inside the sphere, a's top at 0.30 inside b, which spans 0.25..0.55).
    c0 = np.array([[0.0, 0.0, 1.0]])
    d = np.array([[0.0, 0.0, -1.0]])
    h = line_hits(surf, poses, c0, d)
    assert h.lam[0, li] == pytest.approx(1.0 - 0.63, abs=1e-12)
    assert h.count[0, li] == 1
    # Up from below: enters a's bottom at z = 0 only (b and the sphere start inside the union).
    h = line_hits(surf, poses, np.array([[0.0, 0.0, -1.0]]), -d)
    f32 = 1e-7  # STL stores float32 vertices
    assert h.lam[0, li] == pytest.approx(1.0, abs=f32) and h.count[0, li] == 1
    assert surf.patch_mesh[h.patch[0, li]] == 0
    # Sideways at z = 0.28 (inside a and b's overlap, 0.25..0.30): enters at x = -0.05 (a's face),
    # b's face at x = -0.025 is inside a.
    h = line_hits(surf, poses, np.array([[-1.0, 0.0, 0.28]]), np.array([[1.0, 0.0, 0.0]]))
    assert h.lam[0, li] == pytest.approx(0.95, abs=f32) and h.count[0, li] == 1
    # Sampled points on the union surface: none strictly inside another element
    rng = np.random.default_rng(1)
    _, k, x, n = sample_surface(surf, 3000, rng)
    in_sphere = np.linalg.norm(x - [0, 0, 0.55], axis=1) < 0.08 - 1e-6
    in_a = (np.abs(x - [0, 0, 0.15]) < HALF - 1e-6).all(axis=1)
    in_b = (np.abs(x - [0, 0, 0.4]) < np.array([0.025, 0.05, 0.15]) - 1e-6).all(axis=1)
    on_sphere = surf.patch_mesh[k] < 0
    assert on_sphere.any() and (~on_sphere).any()
    assert not (~on_sphere & (in_sphere | in_a | in_b)).any()  # mesh points: inside nothing
    assert not (on_sphere & (in_a | in_b)).any()
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
