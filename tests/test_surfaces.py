"""Unified quadric surfaces: limit forms, normals, line intersections, bounds, the union rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from collision_sensing.core.kinematics import forward_kinematics
from collision_sensing.core.model import Arm, build_arm
from collision_sensing.core.surfaces import (
    arm_surfaces,
    cylinder_quadric,
    line_hits,
    line_quadric_roots,
    nearest_on_link,
    nearest_to_line,
    outward_normal,
    plane_pair_quadric,
    project_to_patch,
    retract,
    sample_surface,
    sphere_quadric,
)
from collision_sensing.core.urdf import load_urdf


def one_link(collisions: str) -> Arm:
    """A single link 'body' on a revolute joint at the sensor origin (q = 0: body frame = S)."""
    text = f"""<robot name="t"><link name="base"/>
      <joint name="j" type="revolute"><parent link="base"/><child link="body"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <link name="body"><inertial><mass value="1"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
        {collisions}</link></robot>"""
    return build_arm(load_urdf(text), "base")


def hits_of(arm: Arm, c0: np.ndarray, d: np.ndarray):
    c0 = np.atleast_2d(np.asarray(c0, float))
    d = np.atleast_2d(np.asarray(d, float))
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    poses = forward_kinematics(arm, np.zeros((c0.shape[0], 1)))
    return line_hits(arm_surfaces(arm), poses, c0, d), poses


def test_limit_forms_of_the_ellipsoid() -> None:
    """Cylinder and plane pair are the γ → ∞ and (α, γ → ∞, β → h) limits of the ellipsoid."""
    c0 = np.array([0.3, 0.01, 0.02])
    d = np.array([-1.0, 0.2, 0.1]) / np.linalg.norm([-1.0, 0.2, 0.1])
    r = 0.05
    cyl = line_quadric_roots(cylinder_quadric(r, 1.0).a, c0, d)
    ell = line_quadric_roots(np.array([1 / r**2, 1 / r**2, 1e-16]), c0, d)
    np.testing.assert_allclose(cyl[:2], ell[:2], rtol=1e-9)
    h = 0.03
    pl = line_quadric_roots(
        plane_pair_quadric(0, h, np.full(3, -np.inf), np.full(3, np.inf)).a, c0, d
    )
    ell = line_quadric_roots(np.array([1 / h**2, 1e-16, 1e-16]), c0, d)
    np.testing.assert_allclose(pl[:2], ell[:2], rtol=1e-9)
    # analytic: the plane pair x = ±h is met where 0.3 + λ d_x = ±h
    expected = sorted(((h - 0.3) / d[0], (-h - 0.3) / d[0]))
    np.testing.assert_allclose([float(pl[0]), float(pl[1])], expected, rtol=1e-12)


def test_outward_normal_eq11() -> None:
    x = np.array([[0.03, 0.04, 0.0]])
    np.testing.assert_allclose(outward_normal(sphere_quadric(0.05).a, x), x / 0.05, atol=1e-15)
    x = np.array([[0.03, -0.04, 0.7]])
    np.testing.assert_allclose(
        outward_normal(cylinder_quadric(0.05, 2.0).a, x), [[0.6, -0.8, 0.0]], atol=1e-15
    )
    q = plane_pair_quadric(1, 0.02, np.full(3, -1.0), np.full(3, 1.0))
    np.testing.assert_allclose(outward_normal(q.a, np.array([[0.5, -0.02, 0.1]])), [[0, -1, 0]])


def test_roots_keep_precision_far_away() -> None:
    r = 0.04
    c0 = np.array([1000.0, 0.5 * r, 0.0])
    lam1, lam2, ok = line_quadric_roots(sphere_quadric(r).a, c0, np.array([-1.0, 0.0, 0.0]))
    half = math.sqrt(r**2 - (0.5 * r) ** 2)
    assert ok
    assert lam1 == pytest.approx(1000.0 - half, rel=1e-15)
    assert lam2 == pytest.approx(1000.0 + half, rel=1e-15)
    assert not line_quadric_roots(
        sphere_quadric(r).a, np.array([0.0, 2 * r, 0.0]), np.array([1.0, 0.0, 0.0])
    )[2]


def test_box_six_faces_and_bounds() -> None:
    arm = one_link(
        '<collision><origin xyz="0.1 0 0"/><geometry><box size="0.2 0.1 0.06"/>'
        "</geometry></collision>"
    )
    half = np.array([0.1, 0.05, 0.03])
    centre = np.array([0.1, 0.0, 0.0])
    starts, dirs, expect = [], [], []
    for ax in range(3):
        for sgn in (1.0, -1.0):
            off = np.zeros(3)
            off[(ax + 1) % 3] = 0.4 * half[(ax + 1) % 3]  # off-centre, still on the face
            start = centre + off
            start[ax] += sgn * 1.0
            d = np.zeros(3)
            d[ax] = -sgn
            starts.append(start)
            dirs.append(d)
            e = centre + off
            e[ax] += sgn * half[ax]
            expect.append(e)
    hits, _ = hits_of(arm, np.array(starts), np.array(dirs))
    li = arm.link_index("body")
    pts = np.array(starts) + hits.lam[:, li, None] * np.array(dirs)
    np.testing.assert_allclose(pts, np.array(expect), atol=1e-12)
    assert (hits.count[:, li] == 1).all()  # only the entry face: the exit fails p·n < 0
    # a line that meets the face's plane outside the face misses the box
    miss, _ = hits_of(arm, [[1.0, 0.07, 0.0]], [[-1.0, 0.0, 0.0]])
    assert np.isnan(miss.lam[0, li])
    # the normal constraint keeps the face the force pushes into: for +z, the bottom face
    up, _ = hits_of(arm, [[0.1, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    assert up.lam[0, li] == pytest.approx(-0.03, abs=1e-15)
    assert up.count[0, li] == 1


def test_union_rule_discards_points_inside_another_primitive() -> None:
    # a dumbbell: thin cylinder between two larger spheres
    arm = one_link(
        '<collision><geometry><cylinder radius="0.02" length="0.2"/></geometry></collision>'
        '<collision><origin xyz="0 0 0.1"/><geometry><sphere radius="0.04"/></geometry></collision>'
        '<collision><origin xyz="0 0 -0.1"/><geometry><sphere radius="0.04"/></geometry>'
        "</collision>"
    )
    li = arm.link_index("body")
    # across the axis at z = 0.09: the cylinder point (x = 0.02) is inside the sphere
    hits, _ = hits_of(arm, [[1.0, 0.0, 0.09]], [[-1.0, 0.0, 0.0]])
    x_entry = math.sqrt(0.04**2 - 0.01**2)
    assert 1.0 - hits.lam[0, li] == pytest.approx(x_entry, abs=1e-12)
    # at z = 0: the cylinder's lateral surface
    hits, _ = hits_of(arm, [[1.0, 0.0, 0.0]], [[-1.0, 0.0, 0.0]])
    assert 1.0 - hits.lam[0, li] == pytest.approx(0.02, abs=1e-12)
    # along the axis: the cap of the cylinder is inside the sphere; entry at the sphere's pole
    hits, _ = hits_of(arm, [[0.0, 0.0, 1.0]], [[0.0, 0.0, -1.0]])
    assert 1.0 - hits.lam[0, li] == pytest.approx(0.14, abs=1e-12)
    # a line grazing past the waist enters the link twice (two spheres): reported, counted
    hits, _ = hits_of(arm, [[0.03, 0.0, 1.0]], [[0.0, 0.0, -1.0]])
    assert hits.count[0, li] == 2


def test_open_cylinder_and_hemisphere_bounds() -> None:
    arm = one_link(
        '<collision><geometry><cylinder radius="0.04" length="0.1" caps="false"/></geometry>'
        "</collision>"
        '<collision><origin xyz="0 0 0.2"/><geometry><sphere radius="0.04" hemisphere="true"/>'
        "</geometry></collision>"
    )
    li = arm.link_index("body")
    # along the axis from below: no cap, the open cylinder is not hit; the hemisphere's flat side
    # is not surface and its dome is met from inside (p·n > 0): nothing at all
    hits, _ = hits_of(arm, [[0.0, 0.0, -1.0]], [[0.0, 0.0, 1.0]])
    assert np.isnan(hits.lam[0, li])
    # from above: the dome's pole
    hits, _ = hits_of(arm, [[0.0, 0.0, 1.0]], [[0.0, 0.0, -1.0]])
    assert 1.0 - hits.lam[0, li] == pytest.approx(0.24, abs=1e-12)
    # sideways below the hemisphere's equator: not its surface
    hits, _ = hits_of(arm, [[1.0, 0.0, 0.19]], [[-1.0, 0.0, 0.0]])
    assert np.isnan(hits.lam[0, li])


def test_nearest_points() -> None:
    arm = one_link('<collision><geometry><sphere radius="0.05"/></geometry></collision>')
    li = arm.link_index("body")
    poses = forward_kinematics(arm, np.zeros((1, 1)))
    surf = arm_surfaces(arm)
    # a line passing 0.06 from the centre misses; the nearest point is radial toward it
    near = nearest_to_line(surf, poses, np.array([[0.0, 0.06, 0.0]]), np.array([[1.0, 0, 0]]))
    np.testing.assert_allclose(near.point[0, li], [0.0, 0.05, 0.0], atol=1e-15)
    assert near.dist[0, li] == pytest.approx(0.01, abs=1e-15)
    pt, k = nearest_on_link(surf, poses, np.array([[0.3, 0.4, 0.0]]), np.array([li]))
    np.testing.assert_allclose(pt[0], [0.03, 0.04, 0.0], atol=1e-15)
    assert k[0] == 0
    # a point on a cylinder's axis still lands on the surface (and so has a normal)
    q = cylinder_quadric(0.02, 0.1)
    np.testing.assert_allclose(retract(q.a, np.array([0.0, 0.0, 0.03])), [0.02, 0.0, 0.03])
    # projection onto a bounded cylinder patch clamps to the end
    q = cylinder_quadric(0.02, 0.1)
    y = project_to_patch(q.a, q.lo, q.hi, np.array(q.rad2), np.array([0.1, 0.0, 0.3]))
    np.testing.assert_allclose(y, [0.02, 0.0, 0.05])


def test_sampling_is_on_the_union_surface_and_by_area() -> None:
    arm = one_link(
        '<collision><geometry><cylinder radius="0.02" length="0.2"/></geometry></collision>'
        '<collision><origin xyz="0 0 0.1"/><geometry><sphere radius="0.04"/></geometry></collision>'
        '<collision><origin xyz="0.1 0 0"/><geometry><box size="0.05 0.05 0.05"/></geometry>'
        "</collision>"
    )
    surf = arm_surfaces(arm)
    rng = np.random.default_rng(0)
    _link, patch, x, n = sample_surface(surf, 20000, rng)
    d_sph = np.linalg.norm(x - [0, 0, 0.1], axis=1)
    in_sphere = d_sph < 0.04 - 1e-9
    in_cyl = (np.hypot(x[:, 0], x[:, 1]) < 0.02 - 1e-9) & (np.abs(x[:, 2]) < 0.1 - 1e-9)
    in_box = (np.abs(x - [0.1, 0, 0]) < 0.025 - 1e-9).all(axis=1)
    assert not (in_sphere | in_cyl | in_box).any()
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    # box faces: 6 x 0.05² of area, none hidden; the six faces share the box's samples evenly
    box_rows = np.isin(patch, np.flatnonzero(surf.patch_prim == 2))
    faces = np.argmax(np.abs(x[box_rows] - [0.1, 0, 0]), axis=1) * 2 + (
        (x[box_rows] - [0.1, 0, 0])[
            np.arange(box_rows.sum()), np.argmax(np.abs(x[box_rows] - [0.1, 0, 0]), axis=1)
        ]
        > 0
    )
    counts = np.bincount(faces, minlength=6)
    assert counts.min() > 0.8 * counts.mean()


_coord = st.floats(-0.5, 0.5, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    kind=st.sampled_from(["sphere", "cylinder", "plane"]),
    r=st.floats(0.01, 0.2),
    c0=st.tuples(_coord, _coord, _coord),
    d=st.tuples(_coord, _coord, _coord),
)
def test_roots_lie_on_the_quadric_and_the_first_enters(kind, r, c0, d) -> None:
    dv = np.array(d)
    if np.linalg.norm(dv) < 1e-3:
        return
    dv /= np.linalg.norm(dv)
    a = {
        "sphere": sphere_quadric(r).a,
        "cylinder": cylinder_quadric(r, 1.0).a,
        "plane": plane_pair_quadric(1, r, np.full(3, -np.inf), np.full(3, np.inf)).a,
    }[kind]
    c = np.array(c0)
    lam1, lam2, ok = line_quadric_roots(a, c, dv)
    if not ok:
        # a miss: the line's closest approach to the core stays outside
        vertex = -(a * c * dv).sum() / max((a * dv * dv).sum(), 1e-300)
        x = c + vertex * dv
        assert (a * x * x).sum() >= 1.0 - 1e-9 or (a * dv * dv).sum() < 1e-12
        return
    for lam in (lam1, lam2):
        x = c + lam * dv
        assert (a * x * x).sum() == pytest.approx(1.0, rel=1e-9, abs=1e-9)
    x1 = c + lam1 * dv
    assert (a * x1 * dv).sum() <= 1e-9  # entering at the smaller root: d·n <= 0
