"""Triangle meshes as contact surfaces: a bounding-volume hierarchy, exact line-mesh intersection,
closest points, outward normals (METHOD.md section 3, "Meshes").

A link's meshes are merged into one `LinkMesh` in the link's frame, built once per model (and
cached with the arm's surfaces). Lines are infinite (the line of action has no start): every
crossing c0 + λ d, any λ, is found.

Intersection is Möller-Trumbore in float64 with a closed triangle: barycentric coordinates down to
-BARY_EPS count, so a line through an edge or a vertex hits every triangle that shares it; hits at
the same λ (within HIT_MERGE_M) with the same orientation are one crossing (the shared edge or
vertex is reported once). Outward face normals do not trust the file's winding: each face's side
is decided by ray parity (odd crossings of the rest of the mesh from just off the face = that side
is inside), by majority over three rays, so open and inconsistently wound meshes get a sensible
outside.

Kernels are compiled with numba when it is there (core/_jit.py) and run as plain Python otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._jit import jit
from .types import Array

IntArray = np.ndarray

#: Barycentric slack: a hit this far (relative) outside a triangle still counts (edges, vertices).
BARY_EPS = 1e-10
#: Two crossings of one line closer than this along it (m) with the same orientation are one.
HIT_MERGE_M = 1e-9
#: Triangles per BVH leaf.
LEAF_SIZE = 4
#: Hits per line kept by the intersection kernel (a line crossing a link more often is refused).
MAX_HITS = 256


@dataclass(frozen=True, eq=False)
class LinkMesh:
    """The merged meshes of one link, in the link frame, with a BVH.

    Triangles in BVH order: v0, e1, e2 (m, 3) (corner, edges v1 - v0, v2 - v0), normal (m, 3) unit
    outward, area (m,), part (m,) the collision element each came from, face (m,) its index in
    `faces`. vertices (n, 3), faces (m, 3) as merged (original order). closed (P,): part is a
    closed 2-manifold (every edge shared by exactly two of its faces), so that parity tells inside.
    BVH nodes: lo, hi (N, 3), left (N,) first child (the second is left + 1) or -1 for a leaf,
    start, count (N,) the leaf's triangle range.
    """

    vertices: Array
    faces: IntArray
    v0: Array
    e1: Array
    e2: Array
    normal: Array
    area: Array
    part: IntArray
    face: IntArray
    closed: np.ndarray
    lo: Array
    hi: Array
    left: IntArray
    start: IntArray
    count: IntArray
    scale: float

    @property
    def n_triangles(self) -> int:
        """Number of triangles."""
        return int(self.v0.shape[0])

    @cached_property
    def packed(self) -> tuple[Array, Array, IntArray]:
        """The line kernel's layout (one row per triangle and per node, fewer cache lines per
        step): tri9 (m, 9) v0, e1, e2; box (N, 6) lo0, hi0, lo1, hi1, lo2, hi2; node (N, 3) left,
        start, count."""
        return _pack(self.v0, self.e1, self.e2, self.lo, self.hi, self.left, self.start, self.count)


def _pack(
    v0: Array,
    e1: Array,
    e2: Array,
    lo: Array,
    hi: Array,
    left: IntArray,
    start: IntArray,
    count: IntArray,
) -> tuple[Array, Array, IntArray]:
    """Triangles and BVH nodes packed row-wise for the line kernel (see LinkMesh.packed)."""
    tri9 = np.ascontiguousarray(np.concatenate([v0, e1, e2], axis=1))
    box = np.ascontiguousarray(np.stack([lo, hi], axis=2).reshape(-1, 6))
    node = np.ascontiguousarray(np.stack([left, start, count], axis=1).astype(np.int64))
    return tri9, box, node


def build_link_mesh(parts: list[tuple[Array, IntArray]]) -> LinkMesh:
    """One LinkMesh from several meshes (vertices (n, 3) in the link frame, faces (m, 3))."""
    verts, faces, part = [], [], []
    off = 0
    closed = []
    for i, (v, f) in enumerate(parts):
        verts.append(np.asarray(v, dtype=float))
        faces.append(np.asarray(f, dtype=np.int64) + off)
        part.append(np.full(len(f), i, dtype=np.int64))
        closed.append(_is_closed(np.asarray(f, dtype=np.int64)))
        off += len(v)
    V = np.concatenate(verts)
    F = np.concatenate(faces)
    P = np.concatenate(part)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cen = (a + b + c) / 3.0
    order, lo, hi, left, start, count = _build_bvh(a, b, c, cen)
    v0 = np.ascontiguousarray(a[order])
    e1 = np.ascontiguousarray(b[order] - a[order])
    e2 = np.ascontiguousarray(c[order] - a[order])
    n = np.cross(e1, e2)
    dbl = np.linalg.norm(n, axis=1)
    n = n / np.where(dbl > 0, dbl, 1.0)[:, None]
    scale = float(max(np.ptp(V, axis=0).max(), 1e-9))
    pad = 1e-9 * scale
    lo, hi = lo - pad, hi + pad
    n = _orient_outward(F[order], v0, e1, e2, n, dbl[order], lo, hi, left, start, count, scale)
    return LinkMesh(
        vertices=V,
        faces=F,
        v0=v0,
        e1=e1,
        e2=e2,
        normal=np.ascontiguousarray(n),
        area=0.5 * dbl[order],
        part=P[order],
        face=order,
        closed=np.array(closed, dtype=bool),
        lo=lo,
        hi=hi,
        left=left,
        start=start,
        count=count,
        scale=scale,
    )


def _is_closed(f: IntArray) -> bool:
    """Every undirected edge shared by exactly two faces."""
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    return bool((cnt == 2).all())


def _build_bvh(
    a: Array, b: Array, c: Array, cen: Array
) -> tuple[IntArray, Array, Array, IntArray, IntArray, IntArray]:
    """Median split on the widest centroid axis, LEAF_SIZE triangles per leaf; nodes breadth
    first so that each node's two children are adjacent."""
    m = a.shape[0]
    tlo = np.minimum(np.minimum(a, b), c)
    thi = np.maximum(np.maximum(a, b), c)
    order = np.arange(m)
    # node: (start, count) over `order`; children appended in pairs
    starts, counts, lefts = [0], [m], [-1]
    i = 0
    while i < len(starts):
        s, n = starts[i], counts[i]
        if n > LEAF_SIZE:
            idx = order[s : s + n]
            ext = np.ptp(cen[idx], axis=0)
            ax = int(np.argmax(ext))
            if ext[ax] > 0:
                half = n // 2
                part = np.argpartition(cen[idx, ax], half)
                order[s : s + n] = idx[part]
                lefts[i] = len(starts)
                starts += [s, s + half]
                counts += [half, n - half]
                lefts += [-1, -1]
        i += 1
    N = len(starts)
    start = np.array(starts, dtype=np.int64)
    count = np.array(counts, dtype=np.int64)
    left = np.array(lefts, dtype=np.int64)
    lo = np.empty((N, 3))
    hi = np.empty((N, 3))
    for k in range(N - 1, -1, -1):  # children before parents
        if left[k] < 0:
            idx = order[start[k] : start[k] + count[k]]
            lo[k] = tlo[idx].min(axis=0)
            hi[k] = thi[idx].max(axis=0)
        else:
            lo[k] = np.minimum(lo[left[k]], lo[left[k] + 1])
            hi[k] = np.maximum(hi[left[k]], hi[left[k] + 1])
    return order, lo, hi, left, start, count


# --- kernels -------------------------------------------------------------------------------------


@jit
def _line_hits_kernel(  # type: ignore[no-untyped-def]
    orig,
    dirs,
    tri9,
    normal,
    box,
    node,
    eps,
    merge,
    max_hits,
    tmin,
    tmax,
    out_lam,
    out_tri,
    out_n,
    out_entry,
):
    """Every crossing of line t (origin, direction (T, 3)) with the mesh (packed: tri9 (m, 9)
    v0, e1, e2 per triangle; box (N, 6) lo0, hi0, lo1, hi1, lo2, hi2 per node; node (N, 3) left,
    start, count), t in [tmin, tmax]:
    out_lam (T, max_hits) sorted, out_tri the triangle (BVH order), out_entry d·n < 0, out_n the
    number (or -1 when more than max_hits). Shared-edge/vertex hits merged when their orientation
    agrees. Entries past out_n are left as they were."""
    n_lines = orig.shape[0]
    stack = np.empty(128, dtype=np.int64)
    buf_l = np.empty(max_hits, dtype=np.float64)
    buf_t = np.empty(max_hits, dtype=np.int64)
    for t in range(n_lines):
        o0, o1, o2 = orig[t, 0], orig[t, 1], orig[t, 2]
        d0, d1, d2 = dirs[t, 0], dirs[t, 1], dirs[t, 2]
        i0 = 1.0 / d0 if d0 != 0.0 else 0.0
        i1 = 1.0 / d1 if d1 != 0.0 else 0.0
        i2 = 1.0 / d2 if d2 != 0.0 else 0.0
        nh = 0
        over = False
        sp = 0
        stack[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            k = stack[sp]
            # slab test of the line against node k's box (inlined: the hot loop)
            t0, t1 = tmin, tmax
            if d0 != 0.0:
                a = (box[k, 0] - o0) * i0
                b = (box[k, 1] - o0) * i0
                if a > b:
                    a, b = b, a
                t0 = max(t0, a)
                t1 = min(t1, b)
                if t0 > t1:
                    continue
            elif o0 < box[k, 0] or o0 > box[k, 1]:
                continue
            if d1 != 0.0:
                a = (box[k, 2] - o1) * i1
                b = (box[k, 3] - o1) * i1
                if a > b:
                    a, b = b, a
                t0 = max(t0, a)
                t1 = min(t1, b)
                if t0 > t1:
                    continue
            elif o1 < box[k, 2] or o1 > box[k, 3]:
                continue
            if d2 != 0.0:
                a = (box[k, 4] - o2) * i2
                b = (box[k, 5] - o2) * i2
                if a > b:
                    a, b = b, a
                t0 = max(t0, a)
                t1 = min(t1, b)
                if t0 > t1:
                    continue
            elif o2 < box[k, 4] or o2 > box[k, 5]:
                continue
            if node[k, 0] >= 0:
                stack[sp] = node[k, 0]
                stack[sp + 1] = node[k, 0] + 1
                sp += 2
                continue
            for j in range(node[k, 1], node[k, 1] + node[k, 2]):
                a0, a1, a2 = tri9[j, 3], tri9[j, 4], tri9[j, 5]
                b0, b1, b2 = tri9[j, 6], tri9[j, 7], tri9[j, 8]
                p0 = d1 * b2 - d2 * b1
                p1 = d2 * b0 - d0 * b2
                p2 = d0 * b1 - d1 * b0
                det = a0 * p0 + a1 * p1 + a2 * p2
                if det == 0.0:
                    continue  # the line lies in the triangle's plane: a touch, not a crossing
                inv = 1.0 / det
                s0, s1, s2 = o0 - tri9[j, 0], o1 - tri9[j, 1], o2 - tri9[j, 2]
                u = (s0 * p0 + s1 * p1 + s2 * p2) * inv
                if u < -eps or u > 1.0 + eps:
                    continue
                q0 = s1 * a2 - s2 * a1
                q1 = s2 * a0 - s0 * a2
                q2 = s0 * a1 - s1 * a0
                v = (d0 * q0 + d1 * q1 + d2 * q2) * inv
                if v < -eps or u + v > 1.0 + eps:
                    continue
                lam = (b0 * q0 + b1 * q1 + b2 * q2) * inv
                if lam < tmin or lam > tmax:
                    continue
                if nh >= max_hits:
                    over = True
                    break
                buf_l[nh] = lam
                buf_t[nh] = j
                nh += 1
            if over:
                break
        if over:
            out_n[t] = -1
            continue
        # insertion sort by lambda (a handful of hits)
        for i in range(1, nh):
            xl, xt = buf_l[i], buf_t[i]
            m = i - 1
            while m >= 0 and buf_l[m] > xl:
                buf_l[m + 1] = buf_l[m]
                buf_t[m + 1] = buf_t[m]
                m -= 1
            buf_l[m + 1] = xl
            buf_t[m + 1] = xt
        # merge hits on shared edges and vertices: same place, same orientation
        w = 0
        for i in range(nh):
            j = buf_t[i]
            sgn = d0 * normal[j, 0] + d1 * normal[j, 1] + d2 * normal[j, 2] < 0.0
            dup = False
            m = w - 1
            while m >= 0 and buf_l[i] - out_lam[t, m] <= merge:
                jm = out_tri[t, m]
                sm = d0 * normal[jm, 0] + d1 * normal[jm, 1] + d2 * normal[jm, 2] < 0.0
                if sm == sgn:
                    dup = True
                    break
                m -= 1
            if not dup:
                out_lam[t, w] = buf_l[i]
                out_tri[t, w] = j
                out_entry[t, w] = sgn
                w += 1
        out_n[t] = w


@jit
def _closest_on_tri(px, py, pz, j, v0, e1, e2):  # type: ignore[no-untyped-def]
    """Closest point of triangle j to p (Ericson, Real-Time Collision Detection 5.1.5)."""
    ax, ay, az = v0[j, 0], v0[j, 1], v0[j, 2]
    abx, aby, abz = e1[j, 0], e1[j, 1], e1[j, 2]
    acx, acy, acz = e2[j, 0], e2[j, 1], e2[j, 2]
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return ax + abx, ay + aby, az + abz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return ax + acx, ay + acy, az + acz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return (
            ax + abx + w * (acx - abx),
            ay + aby + w * (acy - aby),
            az + abz + w * (acz - abz),
        )
    den = 1.0 / (va + vb + vc)
    v = vb * den
    w = vc * den
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@jit
def _closest_kernel(pts, v0, e1, e2, lo, hi, left, start, count, out, out_tri, out_d2):  # type: ignore[no-untyped-def]
    """Closest mesh point to each point (T, 3): branch and bound over the BVH."""
    stack = np.empty(128, dtype=np.int64)
    for t in range(pts.shape[0]):
        px, py, pz = pts[t, 0], pts[t, 1], pts[t, 2]
        best = np.inf
        bj = -1
        bx, by, bz = 0.0, 0.0, 0.0
        stack[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            k = stack[sp]
            dd = 0.0
            for ax in range(3):
                c = px if ax == 0 else (py if ax == 1 else pz)
                if c < lo[k, ax]:
                    dd += (lo[k, ax] - c) ** 2
                elif c > hi[k, ax]:
                    dd += (c - hi[k, ax]) ** 2
            if dd > best:
                continue
            if left[k] >= 0:
                stack[sp] = left[k]
                stack[sp + 1] = left[k] + 1
                sp += 2
                continue
            for j in range(start[k], start[k] + count[k]):
                qx, qy, qz = _closest_on_tri(px, py, pz, j, v0, e1, e2)
                d2 = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                if d2 < best:
                    best = d2
                    bj = j
                    bx, by, bz = qx, qy, qz
        out[t, 0], out[t, 1], out[t, 2] = bx, by, bz
        out_tri[t] = bj
        out_d2[t] = best


@jit
def _parity_flip_kernel(tri9, normal, box, node, scale, eps, faces, out):  # type: ignore[no-untyped-def]
    """out[i]: the normal of face faces[i] points into the solid: odd crossings of the other faces
    by a ray from the face's centroid along its normal (majority of three slightly tilted rays,
    so that a ray through an edge or vertex does not decide alone)."""
    orig = np.empty((1, 3))
    dirs = np.empty((1, 3))
    lam = np.empty((1, 256))
    tri = np.empty((1, 256), dtype=np.int64)
    nn = np.empty(1, dtype=np.int64)
    ent = np.empty((1, 256), dtype=np.bool_)
    tilt = np.array([[0.0, 0.0, 0.0], [0.211, -0.137, 0.093], [-0.173, 0.059, 0.241]])
    for i in range(faces.shape[0]):
        j = faces[i]
        cx = tri9[j, 0] + (tri9[j, 3] + tri9[j, 6]) / 3.0
        cy = tri9[j, 1] + (tri9[j, 4] + tri9[j, 7]) / 3.0
        cz = tri9[j, 2] + (tri9[j, 5] + tri9[j, 8]) / 3.0
        votes = 0
        for r in range(3):
            dx = normal[j, 0] + tilt[r, 0]
            dy = normal[j, 1] + tilt[r, 1]
            dz = normal[j, 2] + tilt[r, 2]
            dn = np.sqrt(dx * dx + dy * dy + dz * dz)
            dirs[0, 0], dirs[0, 1], dirs[0, 2] = dx / dn, dy / dn, dz / dn
            orig[0, 0], orig[0, 1], orig[0, 2] = cx, cy, cz
            _line_hits_kernel(
                orig,
                dirs,
                tri9,
                normal,
                box,
                node,
                eps,
                0.0,
                256,
                1e-7 * scale,
                np.inf,
                lam,
                tri,
                nn,
                ent,
            )
            k = nn[0]
            if k < 0:
                continue
            c = 0
            last = -np.inf
            for q in range(k):  # distinct crossing places (a shared edge is one crossing)
                if tri[0, q] != j and lam[0, q] - last > 1e-12 * scale:
                    c += 1
                    last = lam[0, q]
            votes += c % 2
        out[i] = votes >= 2


#: Faces per connected component that vote on its outward side.
VOTERS = 256


def _orient_outward(
    F: IntArray,
    v0: Array,
    e1: Array,
    e2: Array,
    n: Array,
    dbl: Array,
    lo: Array,
    hi: Array,
    left: IntArray,
    start: IntArray,
    count: IntArray,
    scale: float,
) -> Array:
    """Outward unit normals, whatever the file's winding: (1) a consistent orientation within
    each connected component (neighbours across a two-face edge made to agree, breadth first);
    (2) each component's side by an area-weighted vote of ray parity over up to VOTERS faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    m = F.shape[0]
    a, b = F, np.roll(F, -1, axis=1)  # directed edges a -> b of each face
    lo_v, hi_v = np.minimum(a, b).ravel(), np.maximum(a, b).ravel()
    fwd = (a < b).ravel()
    face = np.repeat(np.arange(m), 3)
    key = lo_v * (int(F.max()) + 1) + hi_v
    srt = np.argsort(key, kind="stable")
    ks = key[srt]
    first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    cnt = np.diff(np.r_[first, ks.size])
    pair = first[cnt == 2]  # manifold edges: exactly two faces
    f1, f2 = face[srt[pair]], face[srt[pair + 1]]
    same = fwd[srt[pair]] == fwd[srt[pair + 1]]  # traversed the same way: orientations disagree
    # graph with a virtual root m joined to one face per component (relation 0)
    g = coo_matrix((np.ones(f1.size), (f1, f2)), shape=(m, m)).tocsr()
    n_comp, label = connected_components(g, directed=False)
    roots = np.unique(label, return_index=True)[1]
    rel = np.r_[same, same, np.zeros(roots.size, dtype=bool)]
    rows = np.r_[f1, f2, np.full(roots.size, m)]
    cols = np.r_[f2, f1, roots]
    G = coo_matrix(
        (np.r_[np.ones(2 * f1.size), np.ones(roots.size)], (rows, cols)), shape=(m + 1, m + 1)
    ).tocsr()
    R = coo_matrix((rel.astype(float) + 1.0, (rows, cols)), shape=(m + 1, m + 1)).tocsr()
    order, pred = breadth_first_order(G, m, directed=True, return_predecessors=True)
    # a face flips if an odd number of the edges on its tree path to the root disagree: the
    # parity by pointer jumping (log2(depth) vectorised passes, no loop over faces)
    parent = np.full(m + 1, m, dtype=np.int64)
    parent[order[1:]] = pred[order[1:]]
    flip = np.zeros(m + 1, dtype=bool)
    flip[order[1:]] = np.asarray(R[pred[order[1:]], order[1:]]).ravel() > 1.5
    while (parent != m).any():
        flip ^= flip[parent]
        parent = parent[parent]
    n = np.where(flip[:m, None], -n, n)
    # each component's side: parity votes of its largest faces
    rng = np.random.default_rng(0)
    voters = []
    for c in range(n_comp):
        fc = np.flatnonzero(label == c)
        if fc.size > VOTERS:
            fc = rng.choice(fc, VOTERS, replace=False, p=dbl[fc] / dbl[fc].sum())
        voters.append(fc)
    vf = np.concatenate(voters).astype(np.int64)
    inward = np.zeros(vf.size, dtype=np.bool_)
    tri9, box, node = _pack(v0, e1, e2, lo, hi, left, start, count)
    _parity_flip_kernel(tri9, n, box, node, scale, BARY_EPS, vf, inward)
    w_in = np.bincount(label[vf], weights=dbl[vf] * inward, minlength=n_comp)
    w_all = np.bincount(label[vf], weights=dbl[vf], minlength=n_comp)
    comp_flip = w_in > 0.5 * w_all
    return np.ascontiguousarray(np.where(comp_flip[label][:, None], -n, n))


# --- vectorised queries --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MeshHits:
    """Every crossing of T lines with a mesh, sorted along each line: lam (T, H) (NaN past n),
    tri (T, H) the triangle (BVH order, -1 past n), n (T,), entry (T, H) d·n < 0."""

    lam: Array
    tri: IntArray
    n: IntArray
    entry: np.ndarray


def line_mesh_hits(mesh: LinkMesh, c0: Array, d: Array) -> MeshHits:
    """All crossings of the lines c0 + λ d (T, 3) (link frame, any λ) with the mesh, exact in
    float64 with edges and vertices included; shared-edge hits reported once.

    One kernel pass fills the outputs (hits sorted and entry sides decided in the kernel); the
    rare lines with more than 16 crossings are queried again with room for MAX_HITS."""
    c0 = np.ascontiguousarray(c0, dtype=float).reshape(-1, 3)
    d = np.ascontiguousarray(d, dtype=float).reshape(-1, 3)
    n_t = c0.shape[0]
    H = 16
    lam: Array
    entry: np.ndarray
    lam, tri, n, entry = _query(mesh, c0, d, H)
    over = np.flatnonzero(n < 0)
    if over.size:
        big = MAX_HITS
        lam2, tri2, n2, entry2 = _query(mesh, c0[over], d[over], big)
        H = max(H, int(n2.max(initial=0)))
        lam = np.concatenate([lam, np.full((n_t, H - lam.shape[1]), np.nan)], axis=1)
        tri = np.concatenate([tri, np.full((n_t, H - tri.shape[1]), -1, dtype=np.int64)], axis=1)
        entry = np.concatenate([entry, np.zeros((n_t, H - entry.shape[1]), dtype=bool)], axis=1)
        valid2 = np.arange(big)[None, :] < np.maximum(n2, 0)[:, None]
        lam[over] = np.where(valid2, lam2, np.nan)[:, :H]
        tri[over] = np.where(valid2, tri2, -1)[:, :H]
        entry[over] = (valid2 & entry2)[:, :H]
        n[over] = np.maximum(n2, 0)  # (more than MAX_HITS: reported as none)
    return MeshHits(lam, tri, n, entry)


def _query(
    mesh: LinkMesh, c0: Array, d: Array, H: int
) -> tuple[Array, IntArray, IntArray, np.ndarray]:
    """One kernel pass with room for H hits per line (n -1 where they did not fit)."""
    n_t = c0.shape[0]
    lam = np.full((n_t, H), np.nan)
    tri = np.full((n_t, H), -1, dtype=np.int64)
    n = np.zeros(n_t, dtype=np.int64)
    entry = np.zeros((n_t, H), dtype=np.bool_)
    tri9, box, node = mesh.packed
    _line_hits_kernel(
        c0,
        d,
        tri9,
        mesh.normal,
        box,
        node,
        BARY_EPS,
        HIT_MERGE_M,
        H,
        -np.inf,
        np.inf,
        lam,
        tri,
        n,
        entry,
    )
    return lam, tri, n, entry


def closest_points(mesh: LinkMesh, x: Array) -> tuple[Array, IntArray, Array]:
    """The mesh point nearest each x (T, 3) (link frame): point (T, 3), triangle (T,), dist (T,)."""
    x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
    out = np.empty_like(x)
    tri = np.empty(x.shape[0], dtype=np.int64)
    d2 = np.empty(x.shape[0])
    ok: np.ndarray = np.asarray(np.isfinite(x).all(axis=1))
    xs = np.where(ok[:, None], x, 0.0)
    _closest_kernel(
        xs,
        mesh.v0,
        mesh.e1,
        mesh.e2,
        mesh.lo,
        mesh.hi,
        mesh.left,
        mesh.start,
        mesh.count,
        out,
        tri,
        d2,
    )
    out[~ok] = np.nan
    return out, tri, np.sqrt(d2)


@jit
def _seg_line(px, py, pz, qx, qy, qz, c0x, c0y, c0z, dx, dy, dz):  # type: ignore[no-untyped-def]
    """Point of segment p-q nearest the line c0 + λ d (|d| = 1): parameter s in [0, 1], dist²."""
    ex, ey, ez = qx - px, qy - py, qz - pz
    rx, ry, rz = px - c0x, py - c0y, pz - c0z
    ee = ex * ex + ey * ey + ez * ez
    ed = ex * dx + ey * dy + ez * dz
    rd = rx * dx + ry * dy + rz * dz
    re = rx * ex + ry * ey + rz * ez
    den = ee - ed * ed
    s = 0.0
    if den > 1e-300:
        s = (ed * rd - re) / den
        s = min(1.0, max(0.0, s))
    # distance of p + s e from the line
    wx, wy, wz = rx + s * ex, ry + s * ey, rz + s * ez
    a = wx * dx + wy * dy + wz * dz
    return s, wx * wx + wy * wy + wz * wz - a * a


@jit
def _near_line_kernel(c0, d, v0, e1, e2, normal, max_cos, out, out_tri, out_d2):  # type: ignore[no-untyped-def]
    """Point of the mesh nearest each line (boundary of each triangle; triangles whose normal
    makes d·n > max_cos are skipped). Brute force over triangles: used for the rare lines that
    miss every surface."""
    m = v0.shape[0]
    for t in range(c0.shape[0]):
        best = np.inf
        bj = -1
        bx, by, bz = 0.0, 0.0, 0.0
        for j in range(m):
            if d[t, 0] * normal[j, 0] + d[t, 1] * normal[j, 1] + d[t, 2] * normal[j, 2] > max_cos:
                continue
            for ed in range(3):
                if ed == 0:
                    px, py, pz = v0[j, 0], v0[j, 1], v0[j, 2]
                    qx, qy, qz = px + e1[j, 0], py + e1[j, 1], pz + e1[j, 2]
                elif ed == 1:
                    px, py, pz = v0[j, 0] + e1[j, 0], v0[j, 1] + e1[j, 1], v0[j, 2] + e1[j, 2]
                    qx, qy, qz = v0[j, 0] + e2[j, 0], v0[j, 1] + e2[j, 1], v0[j, 2] + e2[j, 2]
                else:
                    px, py, pz = v0[j, 0] + e2[j, 0], v0[j, 1] + e2[j, 1], v0[j, 2] + e2[j, 2]
                    qx, qy, qz = v0[j, 0], v0[j, 1], v0[j, 2]
                s, dd = _seg_line(
                    px, py, pz, qx, qy, qz, c0[t, 0], c0[t, 1], c0[t, 2], d[t, 0], d[t, 1], d[t, 2]
                )
                if dd < best:
                    best = dd
                    bj = j
                    bx, by, bz = px + s * (qx - px), py + s * (qy - py), pz + s * (qz - pz)
        out[t, 0], out[t, 1], out[t, 2] = bx, by, bz
        out_tri[t] = bj
        out_d2[t] = max(best, 0.0)


def nearest_to_lines(
    mesh: LinkMesh, c0: Array, d: Array, max_cos: float = 0.5
) -> tuple[Array, IntArray, Array]:
    """The mesh point nearest each line c0 + λ d (T, 3), unit d (link frame), among triangles where
    the force would not pull (d·n <= max_cos): point (T, 3) (NaN if none), triangle, distance."""
    c0 = np.ascontiguousarray(c0, dtype=float).reshape(-1, 3)
    d = np.ascontiguousarray(d, dtype=float).reshape(-1, 3)
    out = np.full_like(c0, np.nan)
    tri = np.full(c0.shape[0], -1, dtype=np.int64)
    d2 = np.full(c0.shape[0], np.inf)
    _near_line_kernel(c0, d, mesh.v0, mesh.e1, mesh.e2, mesh.normal, max_cos, out, tri, d2)
    out[tri < 0] = np.nan
    return out, tri, np.sqrt(d2)


def sample_mesh(mesh: LinkMesh, n: int, rng: np.random.Generator) -> tuple[Array, IntArray]:
    """n points uniformly by area on the mesh: points (n, 3) and their triangles (n,)."""
    w = mesh.area / mesh.area.sum()
    j = rng.choice(mesh.n_triangles, size=n, p=w)
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1.0
    r1 = np.where(flip, 1.0 - r1, r1)
    r2 = np.where(flip, 1.0 - r2, r2)
    x = mesh.v0[j] + r1[:, None] * mesh.e1[j] + r2[:, None] * mesh.e2[j]
    return x, j


def decimated(mesh: LinkMesh, max_triangles: int) -> tuple[Array, IntArray]:
    """Vertices and faces of at most max_triangles of the mesh's triangles (the largest ones), for
    drawing."""
    if mesh.n_triangles <= max_triangles:
        return mesh.vertices, mesh.faces
    keep = np.argsort(mesh.area)[::-1][:max_triangles]
    return mesh.vertices, mesh.faces[mesh.face[keep]]


__all__ = [
    "BARY_EPS",
    "HIT_MERGE_M",
    "LinkMesh",
    "MeshHits",
    "build_link_mesh",
    "closest_points",
    "decimated",
    "line_mesh_hits",
    "nearest_to_lines",
    "sample_mesh",
]
