"""Contact surfaces of the arm as bounded unified quadrics, and lines of action meeting them.

Every surface patch is the unified model of METHOD.md section 3, ``xᵀ A² x = 1`` in the patch's own
frame with ``A² = diag(a)``, ``a = (1/α², 1/β², 1/γ²)`` (an infinite semi-axis gives a zero entry:
sphere ``a = (1, 1, 1)/r²``, cylinder ``(1, 1, 0)/r²``, the plane pair ``x = ±h`` ``(1/h², 0, 0)``),
plus bounds (a box ``lo <= x <= hi`` and a radial bound ``x² + y² <= rad²``). The outward normal is
``A² x / |A² x|`` (eq. 11). A URDF sphere is one patch, a cylinder is its lateral patch plus (with
caps) the plane pair of its two ends, a box is three plane pairs. A link's surface is the boundary
of
the union of its primitives: a patch point strictly inside another primitive of the same link is not
surface. Everything is vectorised over samples T, patches K and links L.

Meshes (core/mesh.py): a link's mesh collision elements are merged into one `LinkMesh` in the link
frame, one patch of kind "mesh" (its patch frame is the link frame; ``patch_mesh[k]`` indexes
``meshes``). The union rule joins them with the link's primitives: a mesh point strictly inside a
primitive is not surface, nor a point (of a primitive or of another mesh element) inside a closed
mesh element (by parity of the crossings along the line, or of rays for sampled points).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from .kinematics import LinkPoses
from .mesh import (
    HIT_MERGE_M,
    LinkMesh,
    build_link_mesh,
    closest_points,
    line_mesh_hits,
    nearest_to_lines,
    sample_mesh,
)
from .model import Arm, Primitive
from .soa import Vec3, split3
from .types import Array, BoolArray, IntArray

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
    (``Σ a x² < 1`` each, zero rows always hold), ``solid_lo``/``solid_hi`` (M, 3) half-space
    bounds.
    ``pairs``: (patch k, primitive m) of the same link with m not k's own primitive.
    ``links``: the arm link indices that carry at least one patch, ascending.
    ``patch_mesh`` (K,): index into ``meshes`` for a mesh patch, -1 for a quadric one (whose a, lo,
    hi, rad2 are then unused; its frame is the link frame). ``mesh_patch`` (L,): the mesh patch
    of each arm link (-1: none).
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
    patch_mesh: IntArray
    meshes: tuple[LinkMesh, ...]
    mesh_patch: IntArray

    def is_mesh(self, k: int) -> bool:
        """Whether patch k is a link's mesh."""
        return bool(self.patch_mesh[k] >= 0)

    @property
    def n_patches(self) -> int:
        """Number of surface patches K."""
        return int(self.patch_link.shape[0])


def sphere_quadric(radius: float, hemisphere: bool = False) -> Quadric:
    """A sphere of `radius` m about the origin; `hemisphere` keeps only z >= 0."""
    inf = np.inf
    return Quadric(
        np.full(3, 1.0 / radius**2),
        np.array([-inf, -inf, 0.0 if hemisphere else -inf]),
        np.full(3, inf),
    )


def cylinder_quadric(radius: float, length: float) -> Quadric:
    """The lateral surface of a cylinder about z, |z| <= length/2 (γ → ∞ limit of the ellipsoid)."""
    h = length / 2.0
    return Quadric(
        np.array([1.0, 1.0, 0.0]) / radius**2,
        np.array([-np.inf, -np.inf, -h]),
        np.array([np.inf, np.inf, h]),
    )


def plane_pair_quadric(
    axis: int, half: float, lo: Array, hi: Array, rad2: float = np.inf
) -> Quadric:
    """The two planes x_axis = ±half (the ellipsoid's plane limit), bounded by lo/hi and rad2."""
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
    """Constraint rows (3, 3) and half-space bounds (3,), (3,): the primitive's interior."""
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
#: Link meshes by content (vertices, faces, pose): the same meshes serve every arm of a batch.
_MESH_CACHE: dict[bytes, LinkMesh] = {}


def link_mesh(prims: list[Primitive]) -> LinkMesh:
    """The merged LinkMesh of a link's mesh primitives in the link frame (cached by content;
    the simulator samples its contacts on the same meshes)."""
    import hashlib

    h = hashlib.sha1()
    parts = []
    for prim in prims:
        assert prim.mesh is not None
        V = np.asarray(prim.mesh.vertices, dtype=float)
        F = np.asarray(prim.mesh.faces, dtype=np.int64)
        T = np.asarray(prim.T_link_prim, dtype=float)
        for arr in (V, F, T):
            h.update(np.ascontiguousarray(arr).tobytes())
            h.update(str(arr.shape).encode())
        parts.append((V @ T[:3, :3].T + T[:3, 3], F))
    key = h.digest()
    hit = _MESH_CACHE.get(key)
    if hit is None:
        hit = build_link_mesh(parts)
        if len(_MESH_CACHE) > 512:
            _MESH_CACHE.clear()
        _MESH_CACHE[key] = hit
    return hit


def arm_surfaces(arm: Arm) -> ArmSurfaces:
    """The contact surfaces of every link above the sensor (cached per Arm object).

    ModelError when a mesh collision element has no triangles loaded (core never runs on a model
    with geometry missing; io.meshes.resolve_meshes loads them).
    """
    cached = _CACHE.get(arm)
    if cached is not None:
        return cached
    from ..errors import ModelError

    prims: list[Primitive] = []
    prim_link: list[int] = []
    mesh_prims: dict[int, list[Primitive]] = {}
    for i in range(1, len(arm.link_names)):
        for prim in arm.model.links[arm.link_names[i]].collisions:
            if prim.kind == "mesh":
                if prim.mesh is None:
                    raise ModelError(
                        f"URDF <link '{prim.link}'> <collision '{prim.name}'>: mesh "
                        f"'{prim.uri}' is not loaded; cs does not run on a model with geometry "
                        "missing (load the URDF through cs, which resolves its meshes)."
                    )
                mesh_prims.setdefault(i, []).append(prim)
                continue
            prims.append(prim)
            prim_link.append(i)
    pl, pp, R, t, a, lo, hi, rad2, area, pm = [], [], [], [], [], [], [], [], [], []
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
            pm.append(-1)
    meshes: list[LinkMesh] = []
    mesh_patch = np.full(len(arm.link_names), -1, dtype=np.int64)
    for li, mp in sorted(mesh_prims.items()):
        lm = link_mesh(mp)
        mesh_patch[li] = len(pl)
        pl.append(li)
        pp.append(-1)
        R.append(np.eye(3))
        t.append(np.zeros(3))
        a.append(np.zeros(3))
        lo.append(np.full(3, -np.inf))
        hi.append(np.full(3, np.inf))
        rad2.append(np.inf)
        area.append(float(lm.area.sum()))
        pm.append(len(meshes))
        meshes.append(lm)
    solids = [_solid(p) for p in prims]
    pairs = tuple(
        (k, m)
        for k in range(len(pl))
        for m in range(len(prims))
        if prim_link[m] == pl[k] and m != pp[k]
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
        links=tuple(sorted(set(pl))),
        patch_mesh=np.array(pm, dtype=np.int64),
        meshes=tuple(meshes),
        mesh_patch=mesh_patch,
    )
    _CACHE[arm] = surf
    return surf


def _mesh_of(surf: ArmSurfaces, k: int) -> LinkMesh:
    return surf.meshes[int(surf.patch_mesh[k])]


def inside_closed_parts(mesh: LinkMesh, x: Array) -> BoolArray:
    """(T, P) bool: points x (T, 3) (link frame) strictly inside each closed part of the mesh, by
    ray parity (majority of three rays); False for open parts."""
    n_p = mesh.closed.shape[0]
    out = np.zeros((x.shape[0], n_p), dtype=bool)
    if not mesh.closed.any() or x.shape[0] == 0:
        return out
    votes = np.zeros((x.shape[0], n_p), dtype=np.int64)
    for d in ((0.5773, 0.5774, 0.5775), (-0.6, 0.48, 0.64), (0.28, -0.96, 0.0)):
        dv = np.broadcast_to(np.asarray(d) / np.linalg.norm(d), x.shape)
        h = line_mesh_hits(mesh, x, dv)
        ahead = np.nan_to_num(h.lam, nan=-np.inf) > HIT_MERGE_M
        part = mesh.part[np.where(h.tri >= 0, h.tri, 0)]
        for q in np.flatnonzero(mesh.closed):
            votes[:, q] += ((ahead & (part == q)).sum(axis=1) % 2).astype(np.int64)
    return out | (votes >= 2)


# --- geometry in patch frames --------------------------------------------------------------------


def outward_normal(a: Array, x: Array) -> Array:
    """Unit outward normal A²x/|A²x| (eq. 11) at patch-frame points x (..., 3); a broadcasts."""
    g = a * x
    return np.asarray(g / np.linalg.norm(g, axis=-1, keepdims=True))


def in_bounds(x: Array, lo: Array, hi: Array, rad2: Array, tol: float = BOUND_TOL_M) -> BoolArray:
    """Whether patch-frame points x (..., 3) satisfy their bounds (lo, hi (..., 3), rad2 (...))."""
    box = ((x >= lo - tol) & (x <= hi + tol)).all(axis=-1)
    r2 = x[..., 0] ** 2 + x[..., 1] ** 2
    return np.asarray(box & (r2 <= rad2 + 2.0 * tol * np.sqrt(np.minimum(rad2, 1e300)) + tol**2))


def retract(a: Array, x: Array) -> Array:
    """Move patch-frame points x (..., 3) onto their quadric along its finite axes (radial scaling).

    Exact closest point for a sphere, a cylinder's lateral surface and a plane pair; components
    along infinite axes (a = 0) are kept. A point at the quadric's centre (or on a cylinder's
    axis) goes to the surface along the first finite axis.
    """
    s2 = (a * x * x).sum(axis=-1, keepdims=True)
    centre = s2 <= 1e-300
    s = np.sqrt(np.where(centre, 1.0, s2))
    y = np.where(a > 0.0, x / s, x)
    if centre.any():
        fin = np.broadcast_to(a > 0.0, y.shape)
        first = fin & (np.cumsum(fin, axis=-1) == 1)
        on = np.where(first, 1.0 / np.sqrt(np.where(a > 0.0, a, 1.0)), 0.0)
        y = np.where(centre & fin, on, y)
    return np.asarray(y)


def clamp(x: Array, lo: Array, hi: Array, rad2: Array) -> Array:
    """Clip patch-frame points x (..., 3) into their bounds (box, then radial)."""
    y = np.clip(x, lo, hi)
    r2 = y[..., 0] ** 2 + y[..., 1] ** 2
    scale = np.sqrt(np.minimum(1.0, rad2 / np.maximum(r2, 1e-300)))
    y[..., 0] *= scale
    y[..., 1] *= scale
    return y


def project_to_patch(a: Array, lo: Array, hi: Array, rad2: Array, x: Array) -> Array:
    """A point of the bounded patch near x (..., 3): retract, clamp into the bounds, retract."""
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
    ok = (disc >= 0.0) & (1e-300 * np.maximum(1.0, np.abs(B)) < A)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -(B + np.where(B >= 0.0, sq, -sq))
    safe_q = np.where(np.abs(q) > 0.0, q, 1.0)
    safe_a = np.where(ok, A, 1.0)
    r1 = q / safe_a
    with np.errstate(over="ignore"):  # q ~ 0: a double root at ~0, r1 already holds it
        r2 = np.where(np.abs(q) > 0.0, C / safe_q, r1)
    r2 = np.where(np.isfinite(r2), r2, r1)
    lam1 = np.minimum(r1, r2)
    lam2 = np.maximum(r1, r2)
    return lam1, lam2, ok


# --- the arm's surfaces in S ---------------------------------------------------------------------


# Structure-of-arrays helpers: a point set is a tuple of three (T,) arrays, so that the per-patch
# loops below touch contiguous memory and skip the terms a patch's zero coefficients remove.


def _in_link(
    poses: LinkPoses, li: int, x_S: Array, v_S: Array | None = None
) -> tuple[Vec3, Vec3 | None]:
    """Points x_S (T, 3) (and directions v_S) of S in link li's frame, as SoA triples."""
    R = poses.R[:, li]
    x = split3(np.einsum("tji,tj->ti", R, x_S - poses.p[:, li]))
    if v_S is None:
        return x, None
    return x, split3(np.einsum("tji,tj->ti", R, v_S))


def _affine(R: Array, t: Array, x: Vec3) -> Vec3:
    """R x + t for a constant R (3, 3), t (3,) and SoA points x."""
    return tuple(R[i, 0] * x[0] + R[i, 1] * x[1] + R[i, 2] * x[2] + t[i] for i in range(3))


def _into_patch(
    surf: ArmSurfaces, k: int, x_link: Vec3, v_link: Vec3 | None = None
) -> tuple[Vec3, Vec3 | None]:
    RT = surf.R_lp[k].T
    x = _affine(RT, -RT @ surf.t_lp[k], x_link)
    return x, None if v_link is None else _affine(RT, np.zeros(3), v_link)


def _qsum(a: Array, x: Vec3, y: Vec3) -> Array:
    """Σ a_i x_i y_i over the nonzero constant coefficients a (3,)."""
    out: Array | float = 0.0
    for i in range(3):
        if a[i] != 0.0:
            out = out + a[i] * x[i] * y[i]
    return np.asarray(out) + np.zeros_like(x[0])


def _retract3(a: Array, x: Vec3) -> Vec3:
    """SoA `retract`; a point on the quadric's centre (or axis) goes to the surface along the
    first finite axis, so that every output has a normal."""
    s2 = _qsum(a, x, x)
    centre = s2 <= 1e-300
    inv = 1.0 / np.sqrt(np.where(centre, 1.0, s2))
    out = [x[i] * inv if a[i] != 0.0 else x[i] for i in range(3)]
    if centre.any():
        first = int(np.flatnonzero(a)[0])
        for i in np.flatnonzero(a):
            out[i] = np.where(centre, 1.0 / np.sqrt(a[i]) if i == first else 0.0, out[i])
    return out[0], out[1], out[2]


def _clamp3(lo: Array, hi: Array, rad2: float, x: Vec3) -> Vec3:
    y = [
        np.clip(x[i], lo[i], hi[i]) if (np.isfinite(lo[i]) or np.isfinite(hi[i])) else x[i]
        for i in range(3)
    ]
    if np.isfinite(rad2):
        r2 = y[0] * y[0] + y[1] * y[1]
        sc = np.sqrt(np.minimum(1.0, rad2 / np.maximum(r2, 1e-300)))
        y[0], y[1] = y[0] * sc, y[1] * sc
    return y[0], y[1], y[2]


def project3(surf: ArmSurfaces, k: int, x: Vec3) -> Vec3:
    """SoA points x in patch k's frame onto the bounded patch: retract, clamp, retract for a
    quadric; the closest point for a mesh."""
    if surf.is_mesh(k):
        y, _, _ = closest_points(_mesh_of(surf, k), np.stack(x, axis=-1))
        return split3(y)
    a = surf.a[k]
    return _retract3(a, _clamp3(surf.lo[k], surf.hi[k], float(surf.rad2[k]), _retract3(a, x)))


def _bounds_ok(surf: ArmSurfaces, k: int, x: Vec3, tol: float = BOUND_TOL_M) -> BoolArray:
    ok = np.ones(x[0].shape, dtype=bool)
    for i in range(3):
        if np.isfinite(surf.lo[k, i]):
            ok &= x[i] >= surf.lo[k, i] - tol
        if np.isfinite(surf.hi[k, i]):
            ok &= x[i] <= surf.hi[k, i] + tol
    if np.isfinite(surf.rad2[k]):
        ok &= np.sqrt(x[0] * x[0] + x[1] * x[1]) <= np.sqrt(surf.rad2[k]) + tol
    return ok


def _inside_others(surf: ArmSurfaces, k: int, x: Vec3, tol: float = INSIDE_TOL) -> BoolArray:
    """Union rule for points x on patch k (patch frame): strictly inside another primitive."""
    out = np.zeros(x[0].shape, dtype=bool)
    for kk, m in surf.pairs:
        if kk != k:
            continue
        RT = surf.R_lm[m].T
        R = RT @ surf.R_lp[k]
        y = _affine(R, RT @ (surf.t_lp[k] - surf.t_lm[m]), x)
        inside = np.ones(x[0].shape, dtype=bool)
        for row in surf.solid_a[m]:
            if row.any():
                inside &= _qsum(row, y, y) < 1.0 - tol
        for i in range(3):
            if np.isfinite(surf.solid_lo[m, i]):
                inside &= y[i] > surf.solid_lo[m, i] + tol
            if np.isfinite(surf.solid_hi[m, i]):
                inside &= y[i] < surf.solid_hi[m, i] - tol
        out |= inside
    return out


def inside_other(surf: ArmSurfaces, k: int, x_patch: Array, tol: float = INSIDE_TOL) -> BoolArray:
    """Union rule: whether points x_patch (..., 3) on patch k (in its frame) lie strictly inside
    another primitive of the same link (and so are not on the link's surface)."""
    shape = x_patch.shape[:-1]
    flat = x_patch.reshape(-1, 3)
    return _inside_others(surf, k, split3(flat), tol).reshape(shape)


def _roots3(a: Array, c: Vec3, d: Vec3) -> tuple[Array, Array, BoolArray, Array, Array]:
    """Roots λ₁ <= λ₂ of Σ a (c + λ d)² = 1, ok, and the quadratic's A and B (SoA, constant a)."""
    A = _qsum(a, d, d)
    B = _qsum(a, c, d)
    C = _qsum(a, c, c) - 1.0
    disc = B * B - A * C
    ok = (disc >= 0.0) & (A > 1e-300)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -(B + np.where(B >= 0.0, sq, -sq))
    r1 = q / np.where(ok, A, 1.0)
    with np.errstate(over="ignore"):  # q ~ 0: a double root at ~0, r1 already holds it
        r2 = np.where(q != 0.0, C / np.where(q != 0.0, q, 1.0), r1)
    r2 = np.where(np.isfinite(r2), r2, r1)
    return np.minimum(r1, r2), np.maximum(r1, r2), ok, A, B


@dataclass(frozen=True, eq=False)
class LineHits:
    """Where T lines c0 + λ d (d unit) enter each link's surface (normal constraint d·n < 0).

    lam (T, L) m, the first entry along d on each link (NaN: none); patch (T, L) the patch of that
    entry (-1: none); count (T, L) the number of entry points on the link; tri (T, L) the mesh
    triangle of the first entry when it is on a mesh (-1 otherwise).
    """

    lam: Array
    patch: IntArray
    count: IntArray
    tri: IntArray | None = None


def _mesh_entries(
    surf: ArmSurfaces, k: int, c: Vec3, d: Vec3, normal_tol: float
) -> tuple[Array, IntArray, IntArray, Array | None]:
    """Entries of the lines (link frame, SoA) on mesh patch k: the first λ (T,) (inf: none), its
    triangle (T,), the number of entries (T,), and every crossing (for parity), union rule
    applied."""
    mesh = _mesh_of(surf, k)
    c_a = np.stack(c, axis=1)
    d_a = np.stack(d, axis=1)
    h = line_mesh_hits(mesh, c_a, d_a)
    ent = h.entry.copy()
    if normal_tol:
        nrm = mesh.normal[np.where(h.tri >= 0, h.tri, 0)]
        ent &= (nrm * d_a[:, None, :]).sum(axis=2) < -normal_tol
    part = mesh.part[np.where(h.tri >= 0, h.tri, 0)]
    lam0 = np.nan_to_num(h.lam, nan=np.inf)
    if mesh.closed.shape[0] > 1:  # inside another closed element of the link's meshes
        for q in np.flatnonzero(mesh.closed):
            isq = (part == q) & (h.tri >= 0)
            before = np.cumsum(isq, axis=1) - isq  # crossings of q strictly before each hit
            ent &= ~((part != q) & (before % 2 == 1))
    if surf.pairs and ent.any():  # inside a primitive of the same link
        rows, cols = np.nonzero(ent)
        x = c_a[rows] + lam0[rows, cols, None] * d_a[rows]
        bad = _inside_others(surf, k, split3(x))
        ent[rows[bad], cols[bad]] = False
    lam = np.where(ent, lam0, np.inf)
    j = np.argmin(lam, axis=1)
    r = np.arange(lam.shape[0])
    first = lam[r, j]
    return first, np.where(np.isfinite(first), h.tri[r, j], -1), ent.sum(axis=1), None


def _inside_link_meshes(surf: ArmSurfaces, li: int, c: Vec3, d: Vec3, lam: Array) -> BoolArray:
    """Points c + λ d (T,) of a primitive of link li strictly inside a closed mesh element of the
    same link (parity of the mesh crossings along the line before λ)."""
    k = int(surf.mesh_patch[li])
    out = np.zeros(lam.shape, dtype=bool)
    if k < 0:
        return out
    mesh = _mesh_of(surf, k)
    if not mesh.closed.any():
        return out
    ok = np.isfinite(lam)
    if not ok.any():
        return out
    h = line_mesh_hits(mesh, np.stack(c, axis=1)[ok], np.stack(d, axis=1)[ok])
    part = mesh.part[np.where(h.tri >= 0, h.tri, 0)]
    lam_ok = lam[ok]
    before = np.nan_to_num(h.lam, nan=np.inf) < lam_ok[:, None] - HIT_MERGE_M
    ins = np.zeros(lam_ok.shape, dtype=bool)
    for q in np.flatnonzero(mesh.closed):
        ins |= ((before & (part == q)).sum(axis=1) % 2) == 1
    out[ok] = ins
    return out


def line_hits(
    surf: ArmSurfaces, poses: LinkPoses, c0_S: Array, d_S: Array, normal_tol: float = 0.0
) -> LineHits:
    """Entry points of lines c0_S + λ d_S (T, 3) m, unit d_S, in S, on every link's surface.

    In each patch's frame the line meets the quadric where a quadratic in λ vanishes. A root is an
    entry when it lies within the patch's bounds, not strictly inside another primitive of the
    same link (the union rule), and the force direction points into the surface
    (d·n < -normal_tol, the normal-vector constraint p·n < 0 of eq. 28). On a mesh patch every
    crossing of the line with the mesh is found exactly (core/mesh.py) and the entries (d·n < 0
    with the outward face normal) kept under the same union rule.
    """
    n_t, n_l = c0_S.shape[0], len(surf.arm.link_names)
    best_lam = np.full((n_t, n_l), np.nan)
    best_patch = np.full((n_t, n_l), -1, dtype=np.int64)
    best_tri = np.full((n_t, n_l), -1, dtype=np.int64)
    count = np.zeros((n_t, n_l), dtype=np.int64)
    for li in surf.links:
        c_l, d_l = _in_link(poses, li, c0_S, d_S)
        assert d_l is not None
        ks = np.flatnonzero(surf.patch_link == li)
        lams = np.empty((ks.size, n_t))
        tris = np.full((ks.size, n_t), -1, dtype=np.int64)
        for j, k in enumerate(ks):
            c, d = _into_patch(surf, int(k), c_l, d_l)
            assert d is not None
            if surf.is_mesh(int(k)):
                first, tri, n_ent, _ = _mesh_entries(surf, int(k), c, d, normal_tol)
                count[:, li] += n_ent
                lams[j] = first
                tris[j] = tri
                continue
            a = surf.a[k]
            # Every patch quadric bounds a convex set (ellipsoid, cylinder, slab): the line is
            # inside between its roots, so only the smaller root can be an entry (d·n < 0).
            lam, _, ok, _, _ = _roots3(a, c, d)
            x = (c[0] + lam * d[0], c[1] + lam * d[1], c[2] + lam * d[2])
            good = ok & _bounds_ok(surf, int(k), x)
            dn = _qsum(a, d, x)
            good &= (dn < -normal_tol * np.sqrt(_qsum(a * a, x, x))) if normal_tol else (dn < 0.0)
            if surf.pairs:
                good &= ~_inside_others(surf, int(k), x)
            if surf.mesh_patch[li] >= 0 and good.any():
                good &= ~_inside_link_meshes(surf, li, c_l, d_l, np.where(good, lam, np.nan))
            count[:, li] += good
            lams[j] = np.where(good, lam, np.inf)
        jb = np.argmin(lams, axis=0) if ks.size > 1 else np.zeros(n_t, dtype=np.int64)
        lam_best = lams[jb, np.arange(n_t)] if ks.size > 1 else lams[0]
        found = np.isfinite(lam_best)
        best_lam[:, li] = np.where(found, lam_best, np.nan)
        best_patch[:, li] = np.where(found, ks[jb], -1)
        best_tri[:, li] = np.where(found, tris[jb, np.arange(n_t)], -1)
    return LineHits(best_lam, best_patch, count, best_tri)


@dataclass(frozen=True, eq=False)
class NearPoints:
    """The surface point of each link nearest a line (for when noise makes the line miss).

    point (T, L, 3) m in S (NaN: link without patches); patch (T, L); dist (T, L) m from the line.
    """

    point: Array
    patch: IntArray
    dist: Array


def nearest_to_line(
    surf: ArmSurfaces, poses: LinkPoses, c0_S: Array, d_S: Array, max_cos: float = 0.5
) -> NearPoints:
    """Per link, a point of its bounded surface close to the line c0_S + λ d_S (T, 3), unit d_S.

    For each patch the candidates are its line roots, or where the line comes closest to the
    quadric's core when it misses (the vertex of the quadratic in λ), each moved onto the bounded
    patch (`project_to_patch`); candidates where the force would pull (d·n > max_cos) are dropped.
    This is a starting point for the least-squares solver: exact for spheres and for lines crossing
    a cylinder's axis, close otherwise.
    """
    n_t, n_l = c0_S.shape[0], len(surf.arm.link_names)
    best = np.full((n_t, n_l), np.inf)
    patch = np.full((n_t, n_l), -1, dtype=np.int64)
    point = np.full((n_t, n_l, 3), np.nan)
    for li in surf.links:
        c_l, d_l = _in_link(poses, li, c0_S, d_S)
        assert d_l is not None
        y_best = np.full((n_t, 3), np.nan)
        for k in np.flatnonzero(surf.patch_link == li):
            kk = int(k)
            c, d = _into_patch(surf, kk, c_l, d_l)
            assert d is not None
            if surf.is_mesh(kk):
                y_m, _tri, dist = nearest_to_lines(
                    _mesh_of(surf, kk), np.stack(c, axis=1), np.stack(d, axis=1), max_cos
                )
                dist = np.where(np.isfinite(y_m[:, 0]), dist, np.inf)
                better = dist < best[:, li]
                best[:, li] = np.where(better, dist, best[:, li])
                patch[:, li] = np.where(better, kk, patch[:, li])
                y_best = np.where(better[:, None], y_m, y_best)
                continue
            a = surf.a[kk]
            lam1, lam2, ok, A, B = _roots3(a, c, d)
            vertex = -B / np.where(A > 1e-300, A, 1.0)
            for lam in (np.where(ok, lam1, vertex), np.where(ok, lam2, vertex)):
                y = project3(surf, kk, (c[0] + lam * d[0], c[1] + lam * d[1], c[2] + lam * d[2]))
                rel = (y[0] - c[0], y[1] - c[1], y[2] - c[2])
                al = rel[0] * d[0] + rel[1] * d[1] + rel[2] * d[2]
                dist = np.sqrt(np.maximum(rel[0] ** 2 + rel[1] ** 2 + rel[2] ** 2 - al * al, 0.0))
                g2 = _qsum(a * a, y, y)
                dn = _qsum(a, d, y) / np.sqrt(np.where(g2 > 0, g2, 1.0))
                dist = np.where(dn <= max_cos, dist, np.inf)
                better = dist < best[:, li]
                best[:, li] = np.where(better, dist, best[:, li])
                patch[:, li] = np.where(better, kk, patch[:, li])
                y_link = np.stack(_affine(surf.R_lp[kk], surf.t_lp[kk], y), axis=1)
                y_best = np.where(better[:, None], y_link, y_best)
        point[:, li] = np.einsum("tij,tj->ti", poses.R[:, li], y_best) + poses.p[:, li]
    point = np.where((patch >= 0)[..., None], point, np.nan)
    return NearPoints(point, patch, np.where(np.isfinite(best), best, np.nan))


def patch_normals(surf: ArmSurfaces, patch: IntArray, x_patch: Array) -> Array:
    """Unit outward normals (T, 3), in the patch frames, at points x_patch (T, 3) on patches
    patch (T,): eq. 11 for a quadric, the face normal of the nearest triangle for a mesh."""
    patch = np.asarray(patch, dtype=np.int64)
    quad = surf.patch_mesh[patch] < 0
    out = np.zeros_like(x_patch, dtype=float)
    if quad.any():
        out[quad] = outward_normal(surf.a[patch[quad]], x_patch[quad])
    for k in np.unique(patch):
        if surf.is_mesh(int(k)):
            sel = patch == k
            mesh = _mesh_of(surf, int(k))
            _, tri, _ = closest_points(mesh, x_patch[sel])
            out[sel] = mesh.normal[np.where(tri >= 0, tri, 0)]
    return np.asarray(out)


def patch_poses(surf: ArmSurfaces, poses: LinkPoses, patch: IntArray) -> tuple[Array, Array]:
    """Pose in S of one patch per sample: R_S_patch (T, 3, 3), p_S_patch (T, 3) m; patch (T,)."""
    t = np.arange(patch.shape[0])
    li = surf.patch_link[patch]
    R_l = poses.R[t, li]
    R = R_l @ surf.R_lp[patch]
    p = poses.p[t, li] + np.einsum("tij,tj->ti", R_l, surf.t_lp[patch])
    return R, p


def nearest_on_link(
    surf: ArmSurfaces, poses: LinkPoses, x_S: Array, link: IntArray
) -> tuple[Array, IntArray]:
    """The point of link `link[t]`'s bounded surface nearest x_S (T, 3) m (union rule not applied).

    Returns the point (T, 3) m in S and its patch (T,) (-1 and NaN when the link has no surface).
    """
    n_t = x_S.shape[0]
    best = np.full(n_t, np.inf)
    out = np.full((n_t, 3), np.nan)
    kbest = np.full(n_t, -1, dtype=np.int64)
    for li in surf.links:
        mine = link == li
        if not mine.any():
            continue
        x_l, _ = _in_link(poses, li, x_S)
        for k in np.flatnonzero(surf.patch_link == li):
            kk = int(k)
            x, _ = _into_patch(surf, kk, x_l)
            if surf.is_mesh(kk):  # a BVH query for the rows of this link only
                y = (x[0].copy(), x[1].copy(), x[2].copy())
                yy = project3(surf, kk, (x[0][mine], x[1][mine], x[2][mine]))
                for i in range(3):
                    y[i][mine] = yy[i]
            else:
                y = project3(surf, kk, x)
            dist = np.sqrt((y[0] - x[0]) ** 2 + (y[1] - x[1]) ** 2 + (y[2] - x[2]) ** 2)
            better = mine & (dist < best)
            best = np.where(better, dist, best)
            kbest = np.where(better, kk, kbest)
            y_link = np.stack(_affine(surf.R_lp[kk], surf.t_lp[kk], y), axis=1)
            y_S = np.einsum("tij,tj->ti", poses.R[:, li], y_link) + poses.p[:, li]
            out = np.where(better[:, None], y_S, out)
    return out, kbest


# --- sampling, for tests and experiments ---------------------------------------------------------


def sample_surface(
    surf: ArmSurfaces, n: int, rng: np.random.Generator, links: tuple[int, ...] | None = None
) -> tuple[IntArray, IntArray, Array, Array]:
    """n points uniformly (by area) on the union surface of the given links (default: all).

    Returns link (n,), patch (n,), the point (n, 3) m and its outward unit normal (n, 3), both in
    the link's own frame. Points strictly inside another primitive of the link are redrawn.
    """
    keep = np.isin(surf.patch_link, links if links is not None else surf.links)
    ks = np.flatnonzero(keep)
    w = surf.area[ks] / surf.area[ks].sum()
    out_k: list[IntArray] = []
    out_x: list[Array] = []
    out_n: list[Array] = []
    need = n
    while need > 0:
        m = 2 * need + 16
        k = rng.choice(ks, size=m, p=w)
        x = _sample_patch_points(surf, k, rng)
        nrm = np.zeros_like(x)
        quad = surf.patch_mesh[k] < 0
        nrm[quad] = outward_normal(surf.a[k[quad]], x[quad])
        x_l = np.einsum("kij,kj->ki", surf.R_lp[k], x) + surf.t_lp[k]
        bad = np.zeros(m, dtype=bool)
        for kk in np.unique(k[~quad]):  # mesh points, and their redraw under the union rule
            sel = np.flatnonzero(k == kk)
            mesh = _mesh_of(surf, int(kk))
            xm, tri = sample_mesh(mesh, sel.size, rng)
            x[sel], x_l[sel], nrm[sel] = xm, xm, mesh.normal[tri]
            if mesh.closed.shape[0] > 1:
                ins = inside_closed_parts(mesh, xm)
                ins[np.arange(sel.size), mesh.part[tri]] = False
                bad[sel[ins.any(axis=1)]] = True
        for li in np.unique(surf.patch_link[k[quad]]):  # primitive points inside a link mesh
            if surf.mesh_patch[li] >= 0:
                sel = np.flatnonzero(quad & (surf.patch_link[k] == li))
                mesh = _mesh_of(surf, int(surf.mesh_patch[li]))
                bad[sel[inside_closed_parts(mesh, x_l[sel]).any(axis=1)]] = True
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
        out_n.append(nrm[good])
        need -= good.size
    k = np.concatenate(out_k)
    x = np.concatenate(out_x)
    nrm = np.concatenate(out_n)
    x_l = np.einsum("kij,kj->ki", surf.R_lp[k], x) + surf.t_lp[k]
    n_l = np.einsum("kij,kj->ki", surf.R_lp[k], nrm)
    return surf.patch_link[k], k, x_l, n_l


def _sample_patch_points(surf: ArmSurfaces, k: IntArray, rng: np.random.Generator) -> Array:
    """One uniform point on each bounded patch k (m,), in the patch frame (URDF patch types)."""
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
        lo_f = np.where(np.isfinite(lo[pl]), lo[pl], 0.0)
        hi_f = np.where(np.isfinite(hi[pl]), hi[pl], 0.0)
        box = lo_f + u * (hi_f - lo_f)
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
    "inside_closed_parts",
    "inside_other",
    "line_hits",
    "line_quadric_roots",
    "link_mesh",
    "nearest_on_link",
    "nearest_to_line",
    "outward_normal",
    "patch_normals",
    "patch_poses",
    "plane_pair_quadric",
    "primitive_quadrics",
    "project3",
    "project_to_patch",
    "retract",
    "sample_surface",
    "sphere_quadric",
]
