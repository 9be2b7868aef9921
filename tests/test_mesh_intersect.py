"""Line-mesh intersection against a brute-force float64 reference over every triangle.

The reference is written independently of core/mesh.py: signed volumes of the line against each
triangle edge (Plücker-style side tests) for the inside test, the plane equation for λ, and the
outward side from trimesh (the sign of the enclosed volume for closed meshes, radial for the
sphere), not from our orientation pass. Lines are random, plus lines through vertices and through
edges (where several triangles are hit at one point, which must be reported once per
orientation). Same hits, to 1e-9 m, on every line.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from collision_sensing.core.mesh import (
    HIT_MERGE_M,
    build_link_mesh,
    closest_points,
    line_mesh_hits,
    nearest_to_lines,
)
from collision_sensing.io.meshes import read_mesh_file

from .fixtures import erd_robots

N_LINES = 10_000
TOL_M = 1e-9


def reference_hits(V, F, outward, c0, d, eps=1e-10):
    """Per line, the sorted list of (λ, entry) crossings, merged like the contract says (one per
    place and orientation). Brute force over every triangle, in chunks of lines."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    N = np.cross(b - a, c - a)
    out = []
    for s in range(0, c0.shape[0], 48):
        o = c0[s : s + 48, None, :]
        dd = d[s : s + 48, None, :]
        A, B, C = a[None] - o, b[None] - o, c[None] - o
        s_ab = (dd * np.cross(A, B)).sum(axis=2)
        s_bc = (dd * np.cross(B, C)).sum(axis=2)
        s_ca = (dd * np.cross(C, A)).sum(axis=2)
        tot = s_ab + s_bc + s_ca
        with np.errstate(divide="ignore", invalid="ignore"):
            bary = np.stack([s_bc, s_ca, s_ab]) / tot
        inside = (tot != 0) & (bary >= -eps).all(axis=0)
        dn = (dd * N[None]).sum(axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (A * N[None]).sum(axis=2) / dn
        ent = (dd * outward[None]).sum(axis=2) < 0
        for i in range(o.shape[0]):
            js = np.flatnonzero(inside[i])
            order = np.argsort(lam[i, js], kind="stable")
            kept: list[tuple[float, bool]] = []
            for j in js[order]:
                lj, ej = float(lam[i, j]), bool(ent[i, j])
                if not any(ej == ek and lj - lk <= HIT_MERGE_M for lk, ek in kept):
                    kept.append((lj, ej))
            out.append(kept)
    return out


def special_lines(V, F, rng, n):
    """n lines: a third through random vertices, a third through random edge points, a third
    random through the mesh's box."""
    k = n // 3
    lo, hi = V.min(axis=0), V.max(axis=0)
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p_vert = V[rng.integers(0, V.shape[0], k)]
    e = F[rng.integers(0, F.shape[0], k)]
    t = rng.random(k)[:, None]
    p_edge = V[e[:, 0]] * (1 - t) + V[e[:, 1]] * t
    p_rand = lo + rng.random((n - 2 * k, 3)) * (hi - lo)
    p = np.concatenate([p_vert, p_edge, p_rand])
    c0 = p - rng.uniform(-0.5, 0.5, (n, 1)) * d  # the special point anywhere along the line
    return c0, d, p


def compare(V, F, outward, rng):
    mesh = build_link_mesh([(V, F)])
    c0, d, _ = special_lines(V, F, rng, N_LINES)
    h = line_mesh_hits(mesh, c0, d)
    ref = reference_hits(V, F, outward, c0, d)
    n_ref = np.array([len(r) for r in ref])
    assert (h.n == n_ref).all(), f"{(h.n != n_ref).sum()} lines differ in their hit count"
    worst = 0.0
    for i in range(N_LINES):
        if n_ref[i] == 0:
            continue
        mine = sorted(zip(h.entry[i, : h.n[i]].tolist(), h.lam[i, : h.n[i]].tolist(), strict=True))
        theirs = sorted((e, lam) for lam, e in ref[i])
        assert [m[0] for m in mine] == [t[0] for t in theirs], f"line {i}: entry flags differ"
        worst = max(worst, max(abs(m[1] - t[1]) for m, t in zip(mine, theirs, strict=True)))
    assert worst <= TOL_M
    return n_ref, worst


def outward_from_trimesh(V, F):
    tm = trimesh.Trimesh(V, F, process=False)
    assert tm.is_watertight
    return tm.face_normals * np.sign(tm.volume)


@pytest.mark.parametrize(
    "rel",
    [
        "ur_description/meshes/ur5/collision/upperarm.stl",
        "panda_description/meshes/collision/link1.stl",
    ],
)
def test_erd_meshes_against_brute_force(rel: str) -> None:
    V, F = read_mesh_file(erd_robots() / rel)
    n_ref, worst = compare(V, F, outward_from_trimesh(V, F), np.random.default_rng(7))
    assert (n_ref > 0).mean() > 0.3  # the lines do meet the mesh, through vertices and edges too


def radial_outward(V, F):
    """Face normals pointing away from the origin (a convex mesh about it)."""
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n * np.sign((n * V[F].mean(axis=1)).sum(axis=1))[:, None]


def test_sphere_against_brute_force() -> None:
    ico = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    V, F = np.asarray(ico.vertices), np.asarray(ico.faces)
    outward = radial_outward(V, F)
    n_ref, _ = compare(V, F, outward, np.random.default_rng(8))
    # a line through a closed convex mesh enters once and leaves once (or touches, 0)
    assert set(np.unique(n_ref)) <= {0, 1, 2}


def test_open_inconsistently_wound_mesh() -> None:
    """Half a sphere (open), every other face's winding reversed: the outward side is still
    decided from the solid (ray parity), the hits match the reference."""
    ico = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    V, F = np.asarray(ico.vertices), np.asarray(ico.faces).copy()
    cen = V[F].mean(axis=1)
    F = F[cen[:, 2] > 0]
    F[::2] = F[::2, ::-1]
    outward = radial_outward(V, F)
    mesh = build_link_mesh([(V, F)])
    agree = (mesh.normal * outward[mesh.face]).sum(axis=1)
    assert (agree > 0.9).all()
    compare(V, F, outward, np.random.default_rng(9))


def test_orientation_ignores_the_files_winding() -> None:
    V, F = read_mesh_file(erd_robots() / "ur_description/meshes/ur5/collision/forearm.stl")
    ref = outward_from_trimesh(V, F)
    rng = np.random.default_rng(3)
    for faces in (F, F[:, ::-1], np.where(rng.random(len(F))[:, None] < 0.5, F, F[:, ::-1])):
        mesh = build_link_mesh([(V, faces)])
        assert ((mesh.normal * ref[mesh.face]).sum(axis=1) > 0.999).all()


def brute_distance(V, F, x):
    """Distance of points x (n, 3) to the mesh: over every triangle, the plane distance where the
    foot is inside, else the nearest of the three edge segments."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = ((x[:, None] - a[None]) * n[None]).sum(axis=2)
    foot = x[:, None] - h[..., None] * n[None]
    sides = [np.cross(q - p, foot - p[None]) for p, q in ((a, b), (b, c), (c, a))]
    inside = np.all([(s_ * n[None]).sum(axis=2) >= 0 for s_ in sides], axis=0)
    best = np.where(inside, np.abs(h), np.inf)
    for p, q in ((a, b), (b, c), (c, a)):
        e = q - p
        t = np.clip(((x[:, None] - p[None]) * e[None]).sum(axis=2) / (e * e).sum(axis=1), 0, 1)
        dseg = np.linalg.norm(x[:, None] - (p[None] + t[..., None] * e[None]), axis=2)
        best = np.minimum(best, dseg)
    return best.min(axis=1)


def test_closest_points_against_brute_force() -> None:
    ico = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    V, F = np.asarray(ico.vertices), np.asarray(ico.faces)
    mesh = build_link_mesh([(V, F)])
    rng = np.random.default_rng(4)
    x = rng.normal(size=(500, 3)) * 0.1
    p, tri, dist = closest_points(mesh, x)
    np.testing.assert_allclose(dist, brute_distance(V, F, x), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(p - x, axis=1), dist, atol=1e-12)
    # nearest point to a line that misses: no closer mesh point on any line point
    c0 = np.tile([[0.0, 0.0, 0.0]], (50, 1)) + rng.normal(size=(50, 3)) * 0.3
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    q, _, dl = nearest_to_lines(mesh, c0, d, max_cos=2.0)
    lam = np.linspace(-1, 1, 4001)
    pts = c0[:, None] + lam[None, :, None] * d[:, None]
    _, _, dd = closest_points(mesh, pts.reshape(-1, 3))
    dmin = dd.reshape(50, -1).min(axis=1)
    hit = line_mesh_hits(mesh, c0, d).n > 0
    np.testing.assert_allclose(dl[~hit], dmin[~hit], atol=1e-6)  # the sampled line: 0.5 mm steps
    assert (dl[~hit] <= dmin[~hit] + 1e-12).all()
