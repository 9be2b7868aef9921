"""Contact surfaces of the collision geometry, for the simulator: sampling points on a link's
surface (the boundary of the union of its primitives and meshes), inside tests, and where a line of
action enters a surface.

The primitives' geometry is written apart from the estimator's surface code so that the truth does
not share its mistakes. Meshes use core/mesh.py's exact queries (a link's mesh elements merged into
one LinkMesh in the link frame, core.surfaces.link_mesh): points sampled uniformly by area on the
triangles (sample_mesh), outward normals, every crossing of a line (line_mesh_hits), and inside by
ray parity for closed parts. Points and normals are in a primitive's or a link's own frame, metres.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..core.mesh import LinkMesh, closest_points, line_mesh_hits, sample_mesh
from ..core.model import Arm, Primitive
from ..core.surfaces import inside_closed_parts, link_mesh
from ..core.types import Array
from ..errors import ModelError

#: A point closer than this to another primitive's inside does not count as inside it, m.
INSIDE_TOL = 1e-9


@dataclass(frozen=True)
class SurfacePoint:
    """A point on a link's contact surface: point and outward unit normal in the link frame, and the
    primitive (index in the link's collisions) it lies on."""

    link: str
    point: Array
    normal: Array
    primitive: int


@dataclass(frozen=True, eq=False)
class LinkMeshes:
    """A link's mesh collision elements merged in its frame: the LinkMesh and, per part of it, the
    element's index in the link's collisions."""

    mesh: LinkMesh
    element: tuple[int, ...]

    def inside(self, x_link: Array, skip_part: int = -1) -> Array:
        """Whether points (K, 3) (link frame) are strictly inside a closed part (but skip_part)."""
        ins = inside_closed_parts(self.mesh, np.asarray(x_link, float).reshape(-1, 3))
        if skip_part >= 0:
            ins[:, skip_part] = False
        return np.asarray(ins.any(axis=1))


_MESHES: weakref.WeakKeyDictionary[Arm, dict[str, LinkMeshes | None]] = weakref.WeakKeyDictionary()


def link_meshes(arm: Arm, link: str) -> LinkMeshes | None:
    """The link's merged meshes (None when it has none); cached per arm. ModelError when one is
    not loaded (the simulator resolves them through its package path first)."""
    per_arm = _MESHES.setdefault(arm, {})
    if link in per_arm:
        return per_arm[link]
    prims = arm.model.links[link].collisions
    idx = tuple(k for k, p in enumerate(prims) if p.kind == "mesh")
    out = None
    if idx:
        missing = [prims[k].uri for k in idx if prims[k].mesh is None]
        if missing:
            raise ModelError(
                f"URDF link '{link}': mesh '{missing[0]}' is not loaded (pass --package-path)."
            )
        out = LinkMeshes(link_mesh([prims[k] for k in idx]), idx)
    per_arm[link] = out
    return out


def has_meshes(arm: Arm, link: str) -> bool:
    """Whether the link has mesh collision elements."""
    return any(p.kind == "mesh" for p in arm.model.links[link].collisions)


def inside_link(arm: Arm, link: str, x_link: Array, margin: float = 0.0) -> Array:
    """Whether points (K, 3) (link frame) are inside the link's solid, or within `margin` m of its
    surface: its primitives' solids and its closed mesh parts (bool (K,))."""
    x = np.asarray(x_link, float).reshape(-1, 3)
    out = np.zeros(x.shape[0], dtype=bool)
    for prim in arm.model.links[link].collisions:
        if prim.kind != "mesh":
            out |= inside(prim, _to_prim(prim, x), tol=-margin)
    lm = link_meshes(arm, link)
    if lm is not None:
        out |= lm.inside(x)
        if margin > 0:
            out |= closest_points(lm.mesh, x)[2] < margin
    return out


def _to_prim(prim: Primitive, x_link: Array) -> Array:
    """Points (..., 3) from the link frame into the primitive's frame."""
    T = prim.T_link_prim
    return (np.asarray(x_link) - T[:3, 3]) @ T[:3, :3]


def inside(prim: Primitive, x_prim: Array, tol: float = INSIDE_TOL) -> Array:
    """Whether points (..., 3) in the primitive's frame are strictly inside its solid: bool (...).

    A hemisphere primitive's solid is the half ball z >= 0; a cylinder's is the full solid cylinder
    whether or not its caps are contact surface.
    """
    x = np.asarray(x_prim, dtype=float)
    if prim.kind == "sphere":
        ok = np.linalg.norm(x, axis=-1) < prim.radius - tol
        if prim.hemisphere:
            ok &= x[..., 2] > tol
        return np.asarray(ok)
    if prim.kind == "cylinder":
        return np.asarray(
            (np.hypot(x[..., 0], x[..., 1]) < prim.radius - tol)
            & (np.abs(x[..., 2]) < prim.length / 2 - tol)
        )
    half = np.asarray(prim.size, float) / 2
    return np.asarray(np.all(np.abs(x) < half - tol, axis=-1))


def _patches(prim: Primitive) -> list[tuple[str, float]]:
    """The primitive's pieces of contact surface and their areas, m²."""
    r, L = prim.radius, prim.length
    if prim.kind == "sphere":
        return [("sphere", (2.0 if prim.hemisphere else 4.0) * np.pi * r * r)]
    if prim.kind == "cylinder":
        out = [("lateral", 2 * np.pi * r * L)]
        if prim.caps:
            out += [("cap+", np.pi * r * r), ("cap-", np.pi * r * r)]
        return out
    sx, sy, sz = (float(v) for v in prim.size)
    areas = {0: sy * sz, 1: sx * sz, 2: sx * sy}
    return [(f"face{s}{a}", areas[a]) for a in range(3) for s in "+-"]


def _sample_patch(
    prim: Primitive, patch: str, rng: np.random.Generator, margin: float
) -> tuple[Array, Array]:
    """One uniform point (and outward normal) on a patch, at least `margin` m from its edges."""
    r, L = prim.radius, prim.length
    if patch == "sphere":
        while True:
            n = rng.normal(size=3)
            n /= np.linalg.norm(n)
            if prim.hemisphere:
                n[2] = abs(n[2])
                if n[2] * r < margin:
                    continue
            return n * r, n
    if patch == "lateral":
        th = rng.uniform(0, 2 * np.pi)
        z = rng.uniform(-L / 2 + margin, L / 2 - margin)
        n = np.array([np.cos(th), np.sin(th), 0.0])
        return np.array([r * n[0], r * n[1], z]), n
    if patch.startswith("cap"):
        s = 1.0 if patch == "cap+" else -1.0
        rho = (r - margin) * np.sqrt(rng.uniform())
        th = rng.uniform(0, 2 * np.pi)
        return np.array([rho * np.cos(th), rho * np.sin(th), s * L / 2]), np.array([0, 0, s])
    s = 1.0 if patch[4] == "+" else -1.0
    a = int(patch[5])
    half = np.asarray(prim.size, float) / 2
    margin = min(margin, 0.5 * float(half.min()))  # a box smaller than the margins (a 5 mm one)
    x = rng.uniform(-half + margin, half - margin)
    x[a] = s * half[a]
    n = np.zeros(3)
    n[a] = s
    return x, n


def sample_surface_point(
    arm: Arm, link: str, rng: np.random.Generator, *, margin: float = 0.005, max_tries: int = 1000
) -> SurfacePoint:
    """A random point of `link`'s contact surface, uniform by area, `margin` m from primitive patch
    edges and not inside another primitive or closed mesh part of the same link (the union rule of
    METHOD.md section 3). A link's meshes are one piece, sampled by area on their triangles."""
    prims = arm.model.links[link].collisions
    if not prims:
        raise ModelError(f"URDF link '{link}' has no <collision> primitives to push on.")
    lm = link_meshes(arm, link)
    pieces: list[tuple[int, str, float]] = [
        (k, patch, area)
        for k, p in enumerate(prims)
        if p.kind != "mesh"
        for patch, area in _patches(p)
    ]
    if lm is not None:
        pieces.append((-1, "mesh", float(lm.mesh.area.sum())))
    w = np.array([a for _, _, a in pieces])
    for _ in range(max_tries):
        k, patch, _ = pieces[int(rng.choice(len(pieces), p=w / w.sum()))]
        if patch == "mesh":
            assert lm is not None
            x, j = sample_mesh(lm.mesh, 1, rng)
            part = int(lm.mesh.part[j[0]])
            x_link, n_link = x[0], lm.mesh.normal[j[0]].copy()
            k = lm.element[part]
            if lm.inside(x_link[None], skip_part=part)[0]:
                continue
        else:
            prim = prims[k]
            x, n = _sample_patch(prim, patch, rng, margin)
            R, t = prim.T_link_prim[:3, :3], prim.T_link_prim[:3, 3]
            x_link, n_link = R @ x + t, R @ n
            if lm is not None and lm.inside(x_link[None])[0]:
                continue
        others = (o for i, o in enumerate(prims) if i != k and o.kind != "mesh")
        if any(inside(o, _to_prim(o, x_link), tol=-margin) for o in others):
            continue
        return SurfacePoint(link, x_link, n_link, k)
    raise ModelError(f"URDF link '{link}': no surface point found outside its other primitives.")


def contact_links(arm: Arm) -> list[str]:
    """Links above the sensor that have contact surface, in the arm's order."""
    return [n for n in arm.link_names[1:] if arm.model.links[n].collisions]


def _roots(a: float, b: float, c: float) -> list[float]:
    """Real roots of a λ² + b λ + c = 0 (a > 0)."""
    disc = b * b - 4 * a * c
    if a <= 0 or disc < 0:
        return []
    s = np.sqrt(disc)
    return [(-b - s) / (2 * a), (-b + s) / (2 * a)]


def _line_entries(prim: Primitive, a: Array, d: Array) -> list[tuple[float, Array]]:
    """(λ, outward normal) where the line a + λ d (primitive frame) crosses the primitive's contact
    surface going inwards (d · n < 0)."""
    out: list[tuple[float, Array]] = []
    r, L = prim.radius, prim.length
    if prim.kind == "sphere":
        for lam in _roots(float(d @ d), float(2 * a @ d), float(a @ a - r * r)):
            x = a + lam * d
            n = x / r
            if d @ n < 0 and (not prim.hemisphere or x[2] >= 0):
                out.append((lam, n))
        return out
    if prim.kind == "cylinder":
        for lam in _roots(
            d[0] ** 2 + d[1] ** 2, 2 * (a[0] * d[0] + a[1] * d[1]), a[0] ** 2 + a[1] ** 2 - r * r
        ):
            x = a + lam * d
            n = np.array([x[0], x[1], 0.0]) / r
            if d @ n < 0 and abs(x[2]) <= L / 2:
                out.append((lam, n))
        if prim.caps and d[2] != 0:
            for s in (1.0, -1.0):
                lam = (s * L / 2 - a[2]) / d[2]
                x = a + lam * d
                if s * d[2] < 0 and np.hypot(x[0], x[1]) <= r:
                    out.append((lam, np.array([0.0, 0.0, s])))
        return out
    half = np.asarray(prim.size, float) / 2
    for ax in range(3):
        if d[ax] == 0:
            continue
        for s in (1.0, -1.0):
            lam = (s * half[ax] - a[ax]) / d[ax]
            x = a + lam * d
            others = [i for i in range(3) if i != ax]
            if s * d[ax] < 0 and all(abs(x[i]) <= half[i] for i in others):
                n = np.zeros(3)
                n[ax] = s
                out.append((lam, n))
    return out


def line_entries(
    arm: Arm, link: str, R_S_link: Array, p_S_link: Array, c_S: Array, f_S: Array
) -> list[SurfacePoint]:
    """Where the line of action c + λ f (in S) enters `link`'s contact surface with f · n < 0,
    honouring the union rule (primitives first, then the meshes' entries in order along f).
    R_S_link (3, 3), p_S_link (3,): the link's pose in S."""
    prims = arm.model.links[link].collisions
    a_link = R_S_link.T @ (np.asarray(c_S, float) - p_S_link)
    d_link = R_S_link.T @ np.asarray(f_S, float)
    lm = link_meshes(arm, link)
    found: list[SurfacePoint] = []
    for k, prim in enumerate(prims):
        if prim.kind == "mesh":
            continue
        R, t = prim.T_link_prim[:3, :3], prim.T_link_prim[:3, 3]
        for lam, n in _line_entries(prim, R.T @ (a_link - t), R.T @ d_link):
            x_link = a_link + lam * d_link
            if any(
                inside(o, _to_prim(o, x_link))
                for i, o in enumerate(prims)
                if i != k and o.kind != "mesh"
            ):
                continue
            if lm is not None and lm.inside(x_link[None])[0]:
                continue
            found.append(SurfacePoint(link, x_link, R @ n, k))
    if lm is not None:
        h = line_mesh_hits(lm.mesh, a_link[None], d_link[None])
        for i in np.flatnonzero(h.entry[0]):
            j = int(h.tri[0, i])
            part = int(lm.mesh.part[j])
            x_link = a_link + h.lam[0, i] * d_link
            k = lm.element[part]
            if any(inside(o, _to_prim(o, x_link)) for o in prims if o.kind != "mesh"):
                continue
            if lm.inside(x_link[None], skip_part=part)[0]:
                continue
            found.append(SurfacePoint(link, x_link, lm.mesh.normal[j].copy(), k))
    return found
