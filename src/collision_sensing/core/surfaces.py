"""Contact surfaces of the arm as bounded unified quadrics, and lines of action meeting them.

Every surface patch is the unified model of METHOD.md section 3, ``xᵀ A² x = 1`` in the patch's own
frame with ``A² = diag(a)``, ``a = (1/α², 1/β², 1/γ²)`` (an infinite semi-axis gives a zero entry:
sphere ``a = (1, 1, 1)/r²``, cylinder ``(1, 1, 0)/r²``, the plane pair ``x = ±h`` ``(1/h², 0, 0)``),
plus bounds (a box ``lo <= x <= hi`` and a radial bound ``x² + y² <= rad²``). The outward normal is
``A² x / |A² x|`` (eq. 11). A URDF sphere is one patch, a cylinder is its lateral patch plus (with
caps) the plane pair of its two ends, a box is three plane pairs. A link's surface is the boundary of
the union of its primitives: a patch point strictly inside another primitive of the same link is not
surface. Everything is vectorised over samples T, patches K and links L.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from .kinematics import LinkPoses
from .model import Arm, Primitive
from .transforms import Array

IntArray = np.ndarray
BoolArray = np.ndarray

#: Points this close (m) outside a patch's bounds still count as inside them.
BOUND_TOL_M = 1e-9
#: A patch point counts as inside another primitive only when deeper than this (relative, in xᵀA²x).
INSIDE_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class Quadric:
    """One bounded unified quadric in its own frame: ``Σ a_i x_i² = 1``, ``lo <= x <= hi``,
    ``x₀² + x₁² <= rad2``. a, lo, hi (3,) (1/m², m, m); rad2 m² (inf: no radial bound)."""

    a: Array
    lo: Array
    hi: Array
    rad2: float = np.inf


@dataclass(frozen=True, eq=False)
class ArmSurfaces:
    """The contact surfaces of an arm, flattened into arrays for vectorised geometry.

    Patches k = 0..K-1: ``patch_link`` (K,) arm link index, ``patch_prim`` (K,) primitive index,
    ``R_lp`` (K, 3, 3) and ``t_lp`` (K, 3) m the patch frame in its link's frame, ``a`` (K, 3),
    ``lo``/``hi`` (K, 3) m, ``rad2`` (K,) m², ``area`` (K,) m² (of the bounded patch, before the
    union rule). Primitives m = 0..M-1 (solids, for the union rule): ``prim_link`` (M,),
    ``R_lm``/``t_lm`` their frames in the link, ``solid_a`` (M, 3, 3) rows of quadric constraints
    (``Σ a x² < 1`` each, zero rows always hold), ``solid_lo``/``solid_hi`` (M, 3) half-space bounds.
    ``pairs``: (patch k, primitive m) of the same link with m not k's own primitive.
    ``links``: the arm link indices that carry at least one patch, ascending.
    """

    arm: Arm
    primitives: tuple[Primitive, ...]
    patch_link: IntArray
    patch_prim: IntArray
    R_lp: Array
    t_lp: Array
    a: Array
    lo: Array
    hi: Array
    rad2: Array
    area: Array
    prim_link: IntArray
    R_lm: Array
    t_lm: Array
    solid_a: Array
    solid_lo: Array
    solid_hi: Array
    pairs: tuple[tuple[int, int], ...]
    links: tuple[int, ...]

    @property
    def n_patches(self) -> int:
        """Number of surface patches K."""
        return int(self.patch_link.shape[0])


def sphere_quadric(radius: float, hemisphere: bool = False) -> Quadric:
    """A sphere of `radius` m about the origin; `hemisphere` keeps only z >= 0."""
    inf = np.inf
    return Quadric(np.full(3, 1.0 / radius**2), np.array([-inf, -inf, 0.0 if hemisphere else -inf]),
                   np.full(3, inf))


def cylinder_quadric(radius: float, length: float) -> Quadric:
    """The lateral surface of a cylinder about z, |z| <= length/2 (γ → ∞ limit of the ellipsoid)."""
    h = length / 2.0
    return Quadric(np.array([1.0, 1.0, 0.0]) / radius**2, np.array([-np.inf, -np.inf, -h]),
                   np.array([np.inf, np.inf, h]))


def plane_pair_quadric(axis: int, half: float, lo: Array, hi: Array, rad2: float = np.inf) -> Quadric:
    """The two planes x_axis = ±half (the plane limit of the ellipsoid), bounded by lo/hi and rad2."""
    a = np.zeros(3)
    a[axis] = 1.0 / half**2
    return Quadric(a, np.asarray(lo, float), np.asarray(hi, float), rad2)


def primitive_quadrics(prim: Primitive) -> list[Quadric]:
    """The surface patches of one URDF primitive, each in the primitive's own frame."""
    inf = np.inf
    if prim.kind == "sphere":
        return [sphere_quadric(prim.radius, prim.hemisphere)]
    if prim.kind == "cylinder":
        out = [cylinder_quadric(prim.radius, prim.length)]
        if prim.caps:
            h = prim.length / 2.0
            out.append(plane_pair_quadric(2, h, np.full(3, -inf), np.full(3, inf), prim.radius**2))
        return out
    half = np.asarray(prim.size, float) / 2.0
    out = []
    for i in range(3):
        lo, hi = -half.copy(), half.copy()
        lo[i], hi[i] = -inf, inf
        out.append(plane_pair_quadric(i, float(half[i]), lo, hi))
    return out


def _patch_area(prim: Primitive, q: Quadric) -> float:
    if prim.kind == "sphere":
        return (2.0 if prim.hemisphere else 4.0) * np.pi * prim.radius**2
    if prim.kind == "cylinder":
        if q.a[2] == 0.0:
            return 2.0 * np.pi * prim.radius * prim.length
        return 2.0 * np.pi * prim.radius**2
    i = int(np.argmax(q.a))
    j, k = (m for m in range(3) if m != i)
    return 2.0 * float(prim.size[j] * prim.size[k])


def _solid(prim: Primitive) -> tuple[Array, Array, Array]:
    """Constraint rows (3, 3) and half-space bounds (3,), (3,) describing the primitive's interior."""
    rows = np.zeros((3, 3))
    lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
    if prim.kind == "sphere":
        rows[0] = 1.0 / prim.radius**2
        if prim.hemisphere:
            lo[2] = 0.0
    elif prim.kind == "cylinder":
        rows[0, :2] = 1.0 / prim.radius**2
        rows[1, 2] = 4.0 / prim.length**2
    else:
        for i in range(3):
            rows[i, i] = 4.0 / float(prim.size[i]) ** 2
    return rows, lo, hi


_CACHE: weakref.WeakKeyDictionary[Arm, ArmSurfaces] = weakref.WeakKeyDictionary()


def arm_surfaces(arm: Arm) -> ArmSurfaces:
    """The contact surfaces of every link above the sensor (cached per Arm object)."""
    cached = _CACHE.get(arm)
    if cached is not None:
        return cached
    prims: list[Primitive] = []
    prim_link: list[int] = []
    for i in range(1, len(arm.link_names)):
        for prim in arm.model.links[arm.link_names[i]].collisions:
            prims.append(prim)
            prim_link.append(i)
    pl, pp, R, t, a, lo, hi, rad2, area = [], [], [], [], [], [], [], [], []
    for m, prim in enumerate(prims):
        for q in primitive_quadrics(prim):
            pl.append(prim_link[m])
            pp.append(m)
            R.append(prim.T_link_prim[:3, :3])
            t.append(prim.T_link_prim[:3, 3])
            a.append(q.a)
            lo.append(q.lo)
            hi.append(q.hi)
            rad2.append(q.rad2)
            area.append(_patch_area(prim, q))
    solids = [_solid(p) for p in prims]
    pairs = tuple(
        (k, m) for k in range(len(pl)) for m in range(len(prims)) if prim_link[m] == pl[k] and m != pp[k]
    )
    surf = ArmSurfaces(
        arm=arm,
        primitives=tuple(prims),
        patch_link=np.array(pl, dtype=np.int64),
        patch_prim=np.array(pp, dtype=np.int64),
        R_lp=np.array(R).reshape(-1, 3, 3),
        t_lp=np.array(t).reshape(-1, 3),
        a=np.array(a).reshape(-1, 3),
        lo=np.array(lo).reshape(-1, 3),
        hi=np.array(hi).reshape(-1, 3),
        rad2=np.array(rad2, dtype=float),
        area=np.array(area, dtype=float),
        prim_link=np.array(prim_link, dtype=np.int64),
        R_lm=np.array([p.T_link_prim[:3, :3] for p in prims]).reshape(-1, 3, 3),
        t_lm=np.array([p.T_link_prim[:3, 3] for p in prims]).reshape(-1, 3),
        solid_a=np.array([s[0] for s in solids]).reshape(-1, 3, 3),
        solid_lo=np.array([s[1] for s in solids]).reshape(-1, 3),
        solid_hi=np.array([s[2] for s in solids]).reshape(-1, 3),
        pairs=pairs,
        links=tuple(sorted(set(prim_link))),
    )
    _CACHE[arm] = surf
    return surf


# --- geometry in patch frames --------------------------------------------------------------------


def outward_normal(a: Array, x: Array) -> Array:
    """Unit outward normal A²x/|A²x| (eq. 11) at patch-frame points x (..., 3); a broadcasts."""
    g = a * x
    return g / np.linalg.norm(g, axis=-1, keepdims=True)


def in_bounds(x: Array, lo: Array, hi: Array, rad2: Array, tol: float = BOUND_TOL_M) -> BoolArray:
    """Whether patch-frame points x (..., 3) satisfy their patch bounds (lo, hi (..., 3), rad2 (...))."""
    box = ((x >= lo - tol) & (x <= hi + tol)).all(axis=-1)
    r2 = x[..., 0] ** 2 + x[..., 1] ** 2
    return np.asarray(box & (r2 <= rad2 + 2.0 * tol * np.sqrt(np.minimum(rad2, 1e300)) + tol**2))


def retract(a: Array, x: Array) -> Array:
    """Move patch-frame points x (..., 3) onto their quadric along its finite axes (radial scaling).

    Exact closest point for a sphere, a cylinder's lateral surface and a plane pair; components
    along infinite axes (a = 0) are kept. A point at the quadric's centre is left where it is.
    """
    s2 = (a * x * x).sum(axis=-1, keepdims=True)
    s = np.sqrt(np.where(s2 > 1e-300, s2, 1.0))
    return np.asarray(np.where(a > 0.0, x / s, x))


def clamp(x: Array, lo: Array, hi: Array, rad2: Array) -> Array:
    """Clip patch-frame points x (..., 3) into their bounds (box, then radial)."""
    y = np.clip(x, lo, hi)
    r2 = y[..., 0] ** 2 + y[..., 1] ** 2
    scale = np.sqrt(np.minimum(1.0, rad2 / np.maximum(r2, 1e-300)))
    y[..., 0] *= scale
    y[..., 1] *= scale
    return y


def project_to_patch(a: Array, lo: Array, hi: Array, rad2: Array, x: Array) -> Array:
    """A point of the bounded patch near x (..., 3): retract, clamp into the bounds, retract again."""
    return retract(a, clamp(retract(a, x), lo, hi, rad2))


def line_quadric_roots(a: Array, c0: Array, d: Array) -> tuple[Array, Array, Array]:
    """Both roots λ₁ <= λ₂ of Σ a (c0 + λ d)² = 1 and whether they exist.

    a, c0, d (..., 3) in the patch frame (d need not be unit). Returns lam1, lam2 (...) and ok (...)
    (False where the line misses the quadric or runs along an infinite axis); the roots use the
    cancellation-free form so that a far-away line still gives full precision.
    """
    A = (a * d * d).sum(axis=-1)
    B = (a * c0 * d).sum(axis=-1)
    C = (a * c0 * c0).sum(axis=-1) - 1.0
    disc = B * B - A * C
    ok = (disc >= 0.0) & (A > 1e-300 * np.maximum(1.0, np.abs(B)))
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -(B + np.where(B >= 0.0, sq, -sq))
    safe_q = np.where(np.abs(q) > 0.0, q, 1.0)
    safe_a = np.where(ok, A, 1.0)
    r1 = q / safe_a
    r2 = np.where(np.abs(q) > 0.0, C / safe_q, r1)
    lam1 = np.minimum(r1, r2)
    lam2 = np.maximum(r1, r2)
    return lam1, lam2, ok


# --- the arm's surfaces in S ---------------------------------------------------------------------


def to_link_frames(poses: LinkPoses, x_S: Array, links: IntArray | None = None) -> Array:
    """Points x_S (T, 3) m in S expressed in each link's frame: (T, L, 3) (or (T, len(links), 3))."""
    R = poses.R if links is None else poses.R[:, links]
    p = poses.p if links is None else poses.p[:, links]
    return np.einsum("tlji,tlj->tli", R, x_S[:, None, :] - p)


def dirs_to_link_frames(poses: LinkPoses, v_S: Array, links: IntArray | None = None) -> Array:
    """Directions v_S (T, 3) in S expressed in each link's frame: (T, L, 3)."""
    R = poses.R if links is None else poses.R[:, links]
    return np.einsum("tlji,tj->tli", R, v_S)


def _patch_frame(surf: ArmSurfaces, x_link: Array) -> Array:
    """Per-link points x_link (T, L, 3) into every patch frame: (T, K, 3)."""
    xl = x_link[:, surf.patch_link] - surf.t_lp
    return np.einsum("tki,kij->tkj", xl, surf.R_lp)


def _patch_dirs(surf: ArmSurfaces, v_link: Array) -> Array:
    return np.einsum("tki,kij->tkj", v_link[:, surf.patch_link], surf.R_lp)


def inside_other(surf: ArmSurfaces, x_link_k: Array, tol: float = INSIDE_TOL) -> BoolArray:
    """Union rule: whether points on patch k lie strictly inside another primitive of the same link.

    x_link_k (T, K, ...r, 3): for each patch k, points in that patch's link frame. Returns (T, K, ...r).
    """
    out = np.zeros(x_link_k.shape[:-1], dtype=bool)
    for k, m in surf.pairs:
        y = (x_link_k[:, k] - surf.t_lm[m]) @ surf.R_lm[m]
        q = np.einsum("...j,ij->...i", y * y, surf.solid_a[m])
        inside = (q < 1.0 - tol).all(axis=-1)
        inside &= ((y > surf.solid_lo[m] + tol) & (y < surf.solid_hi[m] - tol)).all(axis=-1)
        out[:, k] |= inside
    return out


@dataclass(frozen=True, eq=False)
class LineHits:
    """Where T lines c0 + λ d (d unit) enter each link's surface (normal constraint d·n < 0).

    lam (T, L) m, the first entry along d on each link (NaN: none); patch (T, L) the patch of that
    entry (-1: none); count (T, L) the number of entry points on the link; lam_patch (T, K, 2),
    ok_patch (T, K, 2): every root of every patch and whether it is a valid entry.
    """

    lam: Array
    patch: IntArray
    count: IntArray
    lam_patch: Array
    ok_patch: BoolArray


def line_hits(surf: ArmSurfaces, poses: LinkPoses, c0_S: Array, d_S: Array,
              normal_tol: float = 0.0) -> LineHits:
    """Entry points of lines c0_S + λ d_S (T, 3) m, unit d_S, in S, on every link's surface.

    A root is an entry when it lies within its patch's bounds, not strictly inside another primitive
    of the same link (the union rule), and the force direction d points into the surface
    (d·n < -normal_tol, the normal-vector constraint p·n < 0 of eq. 28).
    """
    n_t, n_l = c0_S.shape[0], len(surf.arm.link_names)
    c0_l = to_link_frames(poses, c0_S)
    d_l = dirs_to_link_frames(poses, d_S)
    c0_p = _patch_frame(surf, c0_l)
    d_p = _patch_dirs(surf, d_l)
    lam1, lam2, ok = line_quadric_roots(surf.a, c0_p, d_p)
    lam = np.stack([lam1, lam2], axis=-1)  # (T, K, 2)
    x_p = c0_p[:, :, None, :] + lam[..., None] * d_p[:, :, None, :]
    good = ok[..., None] & in_bounds(x_p, surf.lo[:, None], surf.hi[:, None], surf.rad2[:, None])
    dn = (d_p[:, :, None, :] * surf.a[:, None, :] * x_p).sum(axis=-1)
    gnorm = np.linalg.norm(surf.a[:, None, :] * x_p, axis=-1)
    good &= dn < -normal_tol * gnorm
    if surf.pairs:
        x_l = c0_l[:, surf.patch_link, None, :] + lam[..., None] * d_l[:, surf.patch_link, None, :]
        good &= ~inside_other(surf, x_l)
    lam_masked = np.where(good, lam, np.inf)
    best_lam = np.full((n_t, n_l), np.inf)
    best_patch = np.full((n_t, n_l), -1, dtype=np.int64)
    count = np.zeros((n_t, n_l), dtype=np.int64)
    per_patch = lam_masked.min(axis=-1)  # (T, K)
    for k in range(surf.n_patches):
        li = int(surf.patch_link[k])
        better = per_patch[:, k] < best_lam[:, li]
        best_lam[:, li] = np.where(better, per_patch[:, k], best_lam[:, li])
        best_patch[:, li] = np.where(better, k, best_patch[:, li])
        count[:, li] += good[:, k].sum(axis=-1)
    best_lam = np.where(np.isfinite(best_lam), best_lam, np.nan)
    return LineHits(best_lam, best_patch, count, lam, good)


@dataclass(frozen=True, eq=False)
class NearPoints:
    """The surface point of each link nearest a line (for when noise makes the line miss).

    point (T, L, 3) m in S (NaN: link without patches); patch (T, L); dist (T, L) m from the line.
    """

    point: Array
    patch: IntArray
    dist: Array


def nearest_to_line(surf: ArmSurfaces, poses: LinkPoses, c0_S: Array, d_S: Array,
                    max_cos: float = 0.5) -> NearPoints:
    """Per link, a point of its bounded surface close to the line c0_S + λ d_S (T, 3), unit d_S.

    For each patch the candidates are its line roots, or where the line comes closest to the
    quadric's core when it misses (the vertex of the quadratic in λ), each moved onto the bounded
    patch (`project_to_patch`); candidates where the force would pull (d·n > max_cos) are dropped.
    This is a starting point for the least-squares solver, exact for spheres and for lines
    crossing a cylinder's axis, close otherwise.
    """
    n_t, n_l = c0_S.shape[0], len(surf.arm.link_names)
    c0_l = to_link_frames(poses, c0_S)
    d_l = dirs_to_link_frames(poses, d_S)
    c0_p = _patch_frame(surf, c0_l)
    d_p = _patch_dirs(surf, d_l)
    lam1, lam2, ok = line_quadric_roots(surf.a, c0_p, d_p)
    A = (surf.a * d_p * d_p).sum(axis=-1)
    B = (surf.a * c0_p * d_p).sum(axis=-1)
    vertex = -B / np.where(A > 1e-300, A, 1.0)
    lam = np.stack([np.where(ok, lam1, vertex), np.where(ok, lam2, vertex)], axis=-1)
    x = c0_p[:, :, None, :] + lam[..., None] * d_p[:, :, None, :]
    a_b, lo_b, hi_b, r_b = surf.a[:, None], surf.lo[:, None], surf.hi[:, None], surf.rad2[:, None]
    y = project_to_patch(a_b, lo_b, hi_b, r_b, x)
    rel = y - c0_p[:, :, None, :]
    along = (rel * d_p[:, :, None, :]).sum(axis=-1, keepdims=True)
    dist = np.linalg.norm(rel - along * d_p[:, :, None, :], axis=-1)
    dn = (d_p[:, :, None, :] * outward_normal(a_b, y)).sum(axis=-1)
    dist = np.where(dn <= max_cos, dist, np.inf)
    j = np.argmin(dist, axis=-1)  # (T, K)
    y_best = np.take_along_axis(y, j[..., None, None], axis=2)[:, :, 0]
    d_best = np.take_along_axis(dist, j[..., None], axis=2)[..., 0]
    best = np.full((n_t, n_l), np.inf)
    patch = np.full((n_t, n_l), -1, dtype=np.int64)
    ybest_l = np.full((n_t, n_l, 3), np.nan)
    for k in range(surf.n_patches):
        li = int(surf.patch_link[k])
        better = d_best[:, k] < best[:, li]
        best[:, li] = np.where(better, d_best[:, k], best[:, li])
        patch[:, li] = np.where(better, k, patch[:, li])
        ybest_l[:, li] = np.where(better[:, None], y_best[:, k], ybest_l[:, li])
    links = np.arange(n_l)
    point = np.full((n_t, n_l, 3), np.nan)
    has = patch >= 0
    if has.any():
        kk = np.where(has, patch, 0)
        y_link = np.einsum("tlj,tlij->tli", ybest_l, surf.R_lp[kk]) + surf.t_lp[kk]
        y_S = np.einsum("tlij,tlj->tli", poses.R[:, links], y_link) + poses.p[:, links]
        point = np.where(has[..., None], y_S, np.nan)
    return NearPoints(point, patch, np.where(np.isfinite(best), best, np.nan))


def patch_poses(surf: ArmSurfaces, poses: LinkPoses, patch: IntArray) -> tuple[Array, Array]:
    """Pose in S of one patch per sample: R_S_patch (T, 3, 3), p_S_patch (T, 3) m; patch (T,)."""
    t = np.arange(patch.shape[0])
    li = surf.patch_link[patch]
    R_l = poses.R[t, li]
    R = R_l @ surf.R_lp[patch]
    p = poses.p[t, li] + np.einsum("tij,tj->ti", R_l, surf.t_lp[patch])
    return R, p


def nearest_on_link(surf: ArmSurfaces, poses: LinkPoses, x_S: Array, link: IntArray
                    ) -> tuple[Array, IntArray]:
    """The point of link `link[t]`'s bounded surface nearest x_S (T, 3) m (union rule not applied).

    Returns the point (T, 3) m in S and its patch (T,) (-1 and NaN when the link has no surface).
    """
    n_t = x_S.shape[0]
    x_l = to_link_frames(poses, x_S)
    x_p = _patch_frame(surf, x_l)
    y = project_to_patch(surf.a, surf.lo, surf.hi, surf.rad2, x_p)
    dist = np.linalg.norm(y - x_p, axis=-1)
    dist = np.where(surf.patch_link[None, :] == link[:, None], dist, np.inf)
    k = np.argmin(dist, axis=-1)
    ok = np.isfinite(dist[np.arange(n_t), k])
    R, p = patch_poses(surf, poses, k)
    out = np.einsum("tij,tj->ti", R, y[np.arange(n_t), k]) + p
    return np.where(ok[:, None], out, np.nan), np.where(ok, k, -1)


# --- sampling, for tests and experiments ---------------------------------------------------------


def sample_surface(surf: ArmSurfaces, n: int, rng: np.random.Generator,
                   links: tuple[int, ...] | None = None) -> tuple[IntArray, IntArray, Array, Array]:
    """n points uniformly (by area) on the union surface of the given links (default: all).

    Returns link (n,), patch (n,), the point (n, 3) m and its outward unit normal (n, 3), both in
    the link's own frame. Points strictly inside another primitive of the link are redrawn.
    """
    keep = np.isin(surf.patch_link, links if links is not None else surf.links)
    ks = np.flatnonzero(keep)
    w = surf.area[ks] / surf.area[ks].sum()
    out_k: list[IntArray] = []
    out_x: list[Array] = []
    need = n
    while need > 0:
        m = 2 * need + 16
        k = rng.choice(ks, size=m, p=w)
        x = _sample_patch_points(surf, k, rng)
        x_l = np.einsum("kij,kj->ki", surf.R_lp[k], x) + surf.t_lp[k]
        bad = np.zeros(m, dtype=bool)
        for kk, mm in surf.pairs:
            sel = k == kk
            if sel.any():
                y = (x_l[sel] - surf.t_lm[mm]) @ surf.R_lm[mm]
                q = (y * y) @ surf.solid_a[mm].T
                ins = (q < 1.0 - INSIDE_TOL).all(axis=-1)
                ins &= ((y > surf.solid_lo[mm]) & (y < surf.solid_hi[mm])).all(axis=-1)
                bad[np.flatnonzero(sel)[ins]] = True
        good = np.flatnonzero(~bad)[:need]
        out_k.append(k[good])
        out_x.append(x[good])
        need -= good.size
    k = np.concatenate(out_k)
    x = np.concatenate(out_x)
    nrm = outward_normal(surf.a[k], x)
    x_l = np.einsum("kij,kj->ki", surf.R_lp[k], x) + surf.t_lp[k]
    n_l = np.einsum("kij,kj->ki", surf.R_lp[k], nrm)
    return surf.patch_link[k], k, x_l, n_l


def _sample_patch_points(surf: ArmSurfaces, k: IntArray, rng: np.random.Generator) -> Array:
    """One uniform point on each bounded patch k (m,), in the patch frame (URDF patch types only)."""
    m = k.shape[0]
    a, lo, hi, rad2 = surf.a[k], surf.lo[k], surf.hi[k], surf.rad2[k]
    x = np.zeros((m, 3))
    nz = (a > 0).sum(axis=1)
    sph = nz == 3
    if sph.any():
        r = 1.0 / np.sqrt(a[sph, 0])
        v = rng.standard_normal((int(sph.sum()), 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        half = np.isfinite(lo[sph, 2])
        v[:, 2] = np.where(half, np.abs(v[:, 2]), v[:, 2])
        x[sph] = v * r[:, None]
    cyl = nz == 2
    if cyl.any():
        r = 1.0 / np.sqrt(a[cyl, 0])
        th = rng.uniform(0.0, 2.0 * np.pi, int(cyl.sum()))
        z = rng.uniform(lo[cyl, 2], hi[cyl, 2])
        x[cyl] = np.stack([r * np.cos(th), r * np.sin(th), z], axis=1)
    pl = nz == 1
    if pl.any():
        ax = np.argmax(a[pl], axis=1)
        h = 1.0 / np.sqrt(a[pl].max(axis=1))
        sgn = np.where(rng.random(int(pl.sum())) < 0.5, -1.0, 1.0)
        radial = np.isfinite(rad2[pl])
        # a disc (cylinder cap) or a rectangle (box face)
        rr = np.sqrt(rng.random(int(pl.sum())) * np.where(radial, rad2[pl], 0.0))
        th = rng.uniform(0.0, 2.0 * np.pi, int(pl.sum()))
        u = rng.random((int(pl.sum()), 3))
        box = lo[pl] + u * (hi[pl] - lo[pl])
        box = np.where(np.isfinite(box), box, 0.0)
        disc = np.stack([rr * np.cos(th), rr * np.sin(th), np.zeros_like(rr)], axis=1)
        y = np.where(radial[:, None], disc, box)
        y[np.arange(y.shape[0]), ax] = sgn * h
        x[pl] = y
    return x


__all__ = [
    "ArmSurfaces",
    "LineHits",
    "NearPoints",
    "Quadric",
    "arm_surfaces",
    "clamp",
    "cylinder_quadric",
    "in_bounds",
    "inside_other",
    "line_hits",
    "line_quadric_roots",
    "nearest_on_link",
    "nearest_to_line",
    "outward_normal",
    "patch_poses",
    "plane_pair_quadric",
    "primitive_quadrics",
    "project_to_patch",
    "retract",
    "sample_surface",
    "sphere_quadric",
]
