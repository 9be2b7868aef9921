"""Contact surfaces of the collision primitives, for the simulator: sampling points on a link's
surface (the boundary of the union of its primitives), inside tests, and where a line of action
enters a surface.

Written apart from the estimator's surface code so that the truth does not share its mistakes.
Points and normals are in a primitive's or a link's own frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.model import Arm, Primitive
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
    x = rng.uniform(-half + margin, half - margin)
    x[a] = s * half[a]
    n = np.zeros(3)
    n[a] = s
    return x, n


def sample_surface_point(
    arm: Arm, link: str, rng: np.random.Generator, *, margin: float = 0.005, max_tries: int = 1000
) -> SurfacePoint:
    """A random point of `link`'s contact surface, uniform by area, `margin` m from patch edges and
    not inside another primitive of the same link (the union rule of METHOD.md section 3)."""
    prims = arm.model.links[link].collisions
    if not prims:
        raise ModelError(f"URDF link '{link}' has no <collision> primitives to push on.")
    pieces = [(k, patch, area) for k, p in enumerate(prims) for patch, area in _patches(p)]
    w = np.array([a for _, _, a in pieces])
    for _ in range(max_tries):
        k, patch, _ = pieces[int(rng.choice(len(pieces), p=w / w.sum()))]
        prim = prims[k]
        x, n = _sample_patch(prim, patch, rng, margin)
        R, t = prim.T_link_prim[:3, :3], prim.T_link_prim[:3, 3]
        x_link, n_link = R @ x + t, R @ n
        if any(inside(o, _to_prim(o, x_link), tol=-margin) for i, o in enumerate(prims) if i != k):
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
    honouring the union rule. R_S_link (3, 3), p_S_link (3,): the link's pose in S."""
    prims = arm.model.links[link].collisions
    a_link = R_S_link.T @ (np.asarray(c_S, float) - p_S_link)
    d_link = R_S_link.T @ np.asarray(f_S, float)
    found: list[SurfacePoint] = []
    for k, prim in enumerate(prims):
        R, t = prim.T_link_prim[:3, :3], prim.T_link_prim[:3, 3]
        for lam, n in _line_entries(prim, R.T @ (a_link - t), R.T @ d_link):
            x_link = a_link + lam * d_link
            if any(inside(o, _to_prim(o, x_link)) for i, o in enumerate(prims) if i != k):
                continue
            found.append(SurfacePoint(link, x_link, R @ n, k))
    return found
