"""The two contact solvers on a chosen link (METHOD.md 4): weighted least squares on the surface
(Gauss-Newton vectorised over samples, with a Jacobian covariance) and the paper's compatibility
solution (its Figure 5); the chi-square of a fit and the "equivalent 1-sigma" of its position.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .kinematics import LinkPoses
from .soa import (
    Entry,
    Vec3,
    chol,
    chol_inverse,
    chol_solve,
    quad_form,
    soa_cross,
    soa_tangents,
    split3,
    sym2_eig,
)
from .stats import erf
from .surfaces import (
    ArmSurfaces,
    line_hits,
    nearest_on_link,
    patch_normals,
    patch_poses,
    project3,
)
from .transforms import cross
from .types import Array, IntArray

#: Probability of |x| <= 2σ for a 1-D Gaussian: the coverage that "2 sigma" means here.
TWO_SIGMA_P = 0.9544997361036416


@lru_cache(maxsize=1)
def _equiv_table() -> tuple[Array, Array]:
    """g(ρ): radius, in units of the larger std s1, of the circle holding TWO_SIGMA_P of a 2-D
    Gaussian with stds s1 and ρ s1, on a grid of ρ in [0, 1] (g(0) = 2, g(1) = 2.486)."""

    rho = np.linspace(0.0, 1.0, 401)
    xg, wg = np.polynomial.legendre.leggauss(96)
    theta = xg * np.pi / 2.0
    wt = wg * np.pi / 2.0

    def prob(radius: Array) -> Array:
        # P(x² + (ρy)² <= R²), x, y ~ N(0, 1): integrate over x = R sin θ.
        x = radius[:, None] * np.sin(theta)
        half = radius[:, None] * np.cos(theta)
        with np.errstate(divide="ignore"):
            inner = np.where(
                rho[:, None] > 0, erf(half / (np.sqrt(2.0) * np.maximum(rho[:, None], 1e-300))), 1.0
            )
        dens = np.exp(-0.5 * x * x) / np.sqrt(2.0 * np.pi)
        return np.asarray((dens * inner * half * wt).sum(axis=1))

    lo, hi = np.full(rho.shape, 1.9), np.full(rho.shape, 2.6)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = prob(mid) < TWO_SIGMA_P
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return rho, 0.5 * (lo + hi)


def equivalent_sigma(var_major: Array, var_minor: Array) -> Array:
    """The "equivalent 1-sigma" of a 2-D Gaussian error with principal variances (T,) each.

    Defined so that the circle of radius 2·σ_eq about the estimate holds the truth with the 1-D
    two-sigma probability (95.45 %): σ_eq = g(ρ)·s1/2 with s1 = √var_major, ρ = √(var_minor /
    var_major). It equals the ordinary σ for a 1-D error (ρ = 0), and 1.243·σ for an isotropic
    one.
    """
    rho_grid, g = _equiv_table()
    s1 = np.sqrt(var_major)
    rho = np.sqrt(
        np.divide(var_minor, var_major, out=np.zeros_like(var_major), where=var_major > 0)
    )
    return np.asarray(0.5 * np.interp(np.clip(rho, 0.0, 1.0), rho_grid, g) * s1)


def whitener(cov: Array) -> Array:
    """W with Wᵀ W = cov⁻¹ (6, 6) or (T, 6, 6), so that |W r|² is the Mahalanobis norm."""
    L = np.linalg.cholesky(cov)
    eye = np.broadcast_to(np.eye(6), L.shape)
    return np.asarray(np.linalg.solve(L, eye))


def _apply_w(W: Array, x: Array) -> Array:
    """W (6, 6) or (T, 6, 6) applied to rows x (T, 6)."""
    return np.asarray((W @ x[..., None])[..., 0])


def wrench_chi2(W: Array, w: Array, c: Array, p: Array) -> Array:
    """|W (w − (p, c × p))|² per row, (T,)."""
    if W.ndim == 3:
        h = np.concatenate([p, cross(c, p)], axis=1)
        rw = _apply_w(W, w - h)
        return np.asarray((rw * rw).sum(axis=1))
    cs, ps = split3(c), split3(p)
    cp = (
        cs[1] * ps[2] - cs[2] * ps[1],
        cs[2] * ps[0] - cs[0] * ps[2],
        cs[0] * ps[1] - cs[1] * ps[0],
    )
    r = [w[:, i] - ps[i] for i in range(3)] + [w[:, 3 + i] - cp[i] for i in range(3)]
    out = np.zeros(w.shape[0])
    for i in range(6):
        rw = sum(W[i, j] * r[j] for j in range(6) if W[i, j] != 0.0)
        out += np.asarray(rw) ** 2
    return out


@dataclass(frozen=True, eq=False)
class ContactFit:
    """A solver's answer per sample: point, force, normal (T, 3) in S (m, N), patch (T,), chi-square
    (T,), point covariance (T, 3, 3) m² and the equivalent sigmas (NaN for the paper solver)."""

    point: Array
    force: Array
    normal: Array
    patch: IntArray
    chi2: Array
    point_cov: Array
    point_std_mm: Array
    direction_std_deg: Array
    iterations: int


def _to_patch(R: Array, p0: Array, c: Array) -> Array:
    return np.asarray(np.einsum("tji,tj->ti", R, c - p0))


def _rows(x: Array, idx: IntArray | None) -> Array:
    return x if idx is None else x[idx]


class _PatchGeom:
    """One patch's quadric (constants) and its per-sample pose in S (SoA), for Gauss-Newton."""

    def __init__(self, surf: ArmSurfaces, k: int, R: Array, p0: Array) -> None:
        self.R = [[np.ascontiguousarray(R[:, i, j]) for j in range(3)] for i in range(3)]
        self.p0 = [np.ascontiguousarray(p0[:, i]) for i in range(3)]
        self.surf, self.k = surf, k
        self.a = surf.a[k]

    def sub(self, idx: IntArray) -> _PatchGeom:
        out = object.__new__(_PatchGeom)
        out.R = [[x[idx] for x in row] for row in self.R]
        out.p0 = [x[idx] for x in self.p0]
        out.surf, out.k, out.a = self.surf, self.k, self.a
        return out

    def to_patch(self, c: Vec3) -> Vec3:
        d = [c[j] - self.p0[j] for j in range(3)]
        R = self.R
        return (
            R[0][0] * d[0] + R[1][0] * d[1] + R[2][0] * d[2],
            R[0][1] * d[0] + R[1][1] * d[1] + R[2][1] * d[2],
            R[0][2] * d[0] + R[1][2] * d[1] + R[2][2] * d[2],
        )

    def rotate(self, x: Vec3) -> Vec3:
        R = self.R
        return (
            R[0][0] * x[0] + R[0][1] * x[1] + R[0][2] * x[2],
            R[1][0] * x[0] + R[1][1] * x[1] + R[1][2] * x[2],
            R[2][0] * x[0] + R[2][1] * x[1] + R[2][2] * x[2],
        )

    def from_patch(self, x: Vec3) -> Vec3:
        y = self.rotate(x)
        return (y[0] + self.p0[0], y[1] + self.p0[1], y[2] + self.p0[2])

    def project(self, c: Vec3) -> Vec3:
        """Onto the bounded patch (retract, clamp, retract), from S to S."""
        return self.from_patch(project3(self.surf, self.k, self.to_patch(c)))

    def normal(self, c: Vec3) -> Vec3:
        x = self.to_patch(c)
        if self.surf.is_mesh(self.k):  # the face normal of the nearest triangle
            x_a = np.stack(x, axis=-1)
            n = patch_normals(self.surf, np.full(x_a.shape[0], self.k), x_a)
            return self.rotate((n[:, 0], n[:, 1], n[:, 2]))
        a = self.a
        g = self.rotate((a[0] * x[0], a[1] * x[1], a[2] * x[2]))
        inv = 1.0 / np.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
        return (g[0] * inv, g[1] * inv, g[2] * inv)


def _gn_system(
    geo: _PatchGeom, w: list[Array], Q: list[list[Entry]], c: Vec3, p: Vec3
) -> tuple[list[list[Array]], list[Array], Vec3, Vec3]:
    """Normal equations of one Gauss-Newton step at (c, p): N (5x5 lower), g (5), tangents."""
    t1, t2 = soa_tangents(geo.normal(c))
    cp = soa_cross(c, p)
    r = [w[0] - p[0], w[1] - p[1], w[2] - p[2], w[3] - cp[0], w[4] - cp[1], w[5] - cp[2]]
    b1, b2 = soa_cross(t1, p), soa_cross(t2, p)
    cx, cy, cz = c
    cols: list[list[Entry]] = [
        [None, None, None, b1[0], b1[1], b1[2]],
        [None, None, None, b2[0], b2[1], b2[2]],
        [1.0, None, None, None, cz, -cy],  # d(c × p)/dp = [c]×
        [None, 1.0, None, -cz, None, cx],
        [None, None, 1.0, cy, -cx, None],
    ]
    N, g = quad_form(Q, cols, r)
    return N, g, t1, t2


def _q_entries(W: Array, idx: IntArray | None) -> list[list[Entry]]:
    """Q = WᵀW = Σ⁻¹ as nested entries: floats (None for exact zeros) or per-sample arrays."""
    if W.ndim == 2:
        Q = W.T @ W
        return [[None if Q[i, j] == 0.0 else float(Q[i, j]) for j in range(6)] for i in range(6)]
    Wi = _rows(W, idx)
    Q = np.einsum("tki,tkj->tij", Wi, Wi)
    return [[np.ascontiguousarray(Q[:, i, j]) for j in range(6)] for i in range(6)]


def solve_wls(
    surf: ArmSurfaces,
    poses: LinkPoses,
    wrench: Array,
    c_start: Array,
    patch: IntArray,
    W: Array,
    *,
    max_iter: int = 8,
    tol_m: float = 1e-6,
    tol_rel: float = 1e-6,
    damping: float = 1e-10,
) -> ContactFit:
    """Weighted least squares on one patch per sample, by Gauss-Newton vectorised over samples.

    Minimises |W (w − h(c, p))|², h = (p, c × p), over the force p and the point c on patch
    `patch[t]` (T,), from c_start (T, 3) m and p = f. The point moves in the tangent plane (two
    parameters) and is pulled back onto the bounded patch after each step; samples whose move is
    below tol_m (point, m) and tol_rel·|p| (force) stop, the others iterate on (at most max_iter
    steps, all active samples of a patch together). The covariance is (JᵀWᵀWJ)⁻¹ at the solution:
    exact for Gaussian noise of covariance (WᵀW)⁻¹ to first order.
    """
    n_t = wrench.shape[0]
    c_out = np.empty((n_t, 3))
    p_out = np.empty((n_t, 3))
    normal = np.empty((n_t, 3))
    N_store = np.empty((15, n_t))
    t_store = np.empty((6, n_t))
    iters = 0
    for k in np.unique(patch):
        rows = np.flatnonzero(patch == k)
        li = int(surf.patch_link[k])
        R_l = poses.R[rows, li] if rows.size < n_t else poses.R[:, li]
        R = R_l @ surf.R_lp[k]
        p0 = (poses.p[rows, li] if rows.size < n_t else poses.p[:, li]) + R_l @ surf.t_lp[k]
        geo = _PatchGeom(surf, int(k), R, p0)
        Wk = W if W.ndim == 2 else W[rows]
        c, p, Nk, tk, it = _gn_group(
            geo, wrench[rows], Wk, c_start[rows], max_iter, tol_m, tol_rel, damping
        )
        c_out[rows], p_out[rows], N_store[:, rows], t_store[:, rows] = c, p, Nk, tk
        normal[rows] = np.stack(geo.normal(split3(c)), axis=1)
        iters = max(iters, it)
    rows_l = [[N_store[i * (i + 1) // 2 + j] for j in range(i + 1)] for i in range(5)]
    cov = chol_inverse(chol(rows_l))
    t1a, t2a = t_store[:3].T, t_store[3:].T
    # Position: the 2x2 tangent block, in the basis (t1, t2) of the last linearisation.
    c11, c12, c22 = cov[0][0], cov[1][0], cov[1][1]
    o12 = t1a[:, :, None] * t2a[:, None, :]
    point_cov = (
        c11[:, None, None] * (t1a[:, :, None] * t1a[:, None, :])
        + c22[:, None, None] * (t2a[:, :, None] * t2a[:, None, :])
        + c12[:, None, None] * (o12 + o12.transpose(0, 2, 1))
    )
    big, small_v = sym2_eig(c11, c12, c22)
    point_std_mm = equivalent_sigma(big, small_v) * 1000.0
    # Direction: the force covariance across the force, over |p|², in rad².
    pc = split3(p_out)
    pn2 = pc[0] ** 2 + pc[1] ** 2 + pc[2] ** 2
    inv_pn = 1.0 / np.sqrt(pn2)
    e1, e2 = soa_tangents((pc[0] * inv_pn, pc[1] * inv_pn, pc[2] * inv_pn))

    def cpp(i: int, j: int) -> Array:
        return cov[2 + max(i, j)][2 + min(i, j)]

    q = [
        [
            sum(ea[i] * cpp(i, j) * eb[j] for i in range(3) for j in range(3)) / pn2
            for eb in (e1, e2)
        ]
        for ea in (e1, e2)
    ]
    big, small_v = sym2_eig(q[0][0], q[0][1], q[1][1])
    dir_std = np.degrees(equivalent_sigma(big, small_v))
    return ContactFit(
        c_out,
        p_out,
        normal,
        patch,
        wrench_chi2(W, wrench, c_out, p_out),
        point_cov,
        point_std_mm,
        dir_std,
        iters,
    )


def _gn_group(
    geo: _PatchGeom,
    wrench: Array,
    W: Array,
    c_start: Array,
    max_iter: int,
    tol_m: float,
    tol_rel: float,
    damping: float,
) -> tuple[Array, Array, Array, Array, int]:
    """Gauss-Newton for the samples of one patch: point (n, 3), force (n, 3), the last normal
    matrix (15, n) (lower triangle, row-major), the last tangents (6, n), iterations used."""
    n = wrench.shape[0]
    w_all = [np.ascontiguousarray(wrench[:, i]) for i in range(6)]
    c_arr = np.stack(geo.project(split3(c_start)))  # (3, n)
    p_arr = np.stack(w_all[:3])
    N_store = np.empty((15, n))
    t_store = np.empty((6, n))
    idx: IntArray | None = None
    g_cur, w, Q = geo, w_all, _q_entries(W, None)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007
        c: Vec3 = (
            (c_arr[0], c_arr[1], c_arr[2])
            if idx is None
            else (c_arr[0, idx], c_arr[1, idx], c_arr[2, idx])
        )
        p: Vec3 = (
            (p_arr[0], p_arr[1], p_arr[2])
            if idx is None
            else (p_arr[0, idx], p_arr[1, idx], p_arr[2, idx])
        )
        N, g, t1, t2 = _gn_system(g_cur, w, Q, c, p)
        # A whisper of Marquardt damping keeps grazing contacts (force along the surface, where the
        # point's slide along the line is unobservable) solvable; it changes nothing elsewhere.
        for i in range(5):
            N[i][i] = N[i][i] * (1.0 + damping) + 1e-300
        step = chol_solve(chol(N), g)
        moved = (
            c[0] + step[0] * t1[0] + step[1] * t2[0],
            c[1] + step[0] * t1[1] + step[1] * t2[1],
            c[2] + step[0] * t1[2] + step[1] * t2[2],
        )
        c_new = g_cur.project(moved)
        dc2 = (c_new[0] - c[0]) ** 2 + (c_new[1] - c[1]) ** 2 + (c_new[2] - c[2]) ** 2
        dp2 = step[2] ** 2 + step[3] ** 2 + step[4] ** 2
        p2 = p[0] ** 2 + p[1] ** 2 + p[2] ** 2
        sel = slice(None) if idx is None else idx
        c_arr[:, sel] = np.stack(c_new)
        p_arr[:, sel] = np.stack((p[0] + step[2], p[1] + step[3], p[2] + step[4]))
        N_store[:, sel] = np.stack([N[i][j] for i in range(5) for j in range(i + 1)])
        t_store[:, sel] = np.stack(t1 + t2)
        done = (dc2 <= tol_m**2) & (dp2 <= tol_rel**2 * p2)
        if done.all():
            break
        left = np.flatnonzero(~done)
        idx = left if idx is None else idx[left]
        g_cur = geo.sub(idx)
        w = [x[idx] for x in w_all]
        Q = _q_entries(W, idx)
    return c_arr.T, p_arr.T, N_store, t_store, it


def solve_paper(
    surf: ArmSurfaces,
    poses: LinkPoses,
    wrench: Array,
    link: IntArray,
    c_start: Array,
    patch_start: IntArray,
    W: Array,
    *,
    singular_tol: float = 0.2,
    rank_tol: float = 1e-12,
    dev_factor: float = 3.0,
    dev_floor_m: float = 1e-6,
    normal_floor_deg: float = 5.0,
) -> ContactFit:
    """The paper's compatibility solution (section 5.5, Figure 5), vectorised over samples.

    When the wrench is consistent (rank(M) = 5: |f·τ| <= rank_tol·|f||τ|) the entry point c_start
    is the solution and p = f. Otherwise six solutions, each from five of the six wrench equations
    plus the surface: leaving out f_j makes τ fix p_j = −Σ_{i≠j} τ_i f_i / τ_j (so that p·τ = 0);
    leaving out τ_j makes τ_j = −Σ_{i≠j} τ_i f_i / f_j; each consistent pair then gives a line
    meeting link `link[t]`'s surface at its entry point. A solution is singular when its divisor is
    below singular_tol of |τ| or |f| (0.2: a divisor that small amplifies the noise five-fold or
    more; the paper leaves the threshold open), or its line misses the link. Solutions whose
    position deviates
    from the median of the others by more than max(dev_factor × the median deviation,
    dev_floor_m), or whose normal does by more than max(dev_factor × the median, normal_floor_deg),
    are dropped; the rest are averaged, the nearest point of the link's surface is taken, and the
    force is the least-squares solution of (25) at that point: p = argmin |f − p|² + |τ − c × p|².
    """
    n_t = wrench.shape[0]
    f, tau = wrench[:, :3], wrench[:, 3:]
    fn = np.linalg.norm(f, axis=1)
    tn = np.linalg.norm(tau, axis=1)
    ft = (f * tau).sum(axis=1)
    ps, ts, sing = [], [], []
    for j in range(3):  # leave out the force equation j
        pj = f.copy()
        div = tau[:, j]
        pj[:, j] = -(ft - tau[:, j] * f[:, j]) / np.where(div != 0, div, 1.0)
        ps.append(pj)
        ts.append(tau)
        sing.append(np.abs(div) < singular_tol * tn)
    for j in range(3):  # leave out the torque equation j
        tj = tau.copy()
        div = f[:, j]
        tj[:, j] = -(ft - tau[:, j] * f[:, j]) / np.where(div != 0, div, 1.0)
        ps.append(f)
        ts.append(tj)
        sing.append(np.abs(div) < singular_tol * fn)
    P = np.concatenate(ps)
    Tq = np.concatenate(ts)
    pn = np.linalg.norm(P, axis=1)
    c0 = cross(P, Tq) / np.maximum(pn, 1e-300)[:, None] ** 2
    d = P / np.maximum(pn, 1e-300)[:, None]
    big = LinkPoses(np.tile(poses.R, (6, 1, 1, 1)), np.tile(poses.p, (6, 1, 1)))
    hits = line_hits(surf, big, c0, d)
    rows = np.arange(6 * n_t)
    link6 = np.tile(link, 6)
    lam = hits.lam[rows, link6]
    kk = hits.patch[rows, link6]
    ok = np.isfinite(lam) & ~np.concatenate(sing)
    pts = c0 + np.nan_to_num(lam)[:, None] * d
    Rk, pk = patch_poses(surf, big, np.where(kk >= 0, kk, 0))
    nrm = np.einsum(
        "tij,tj->ti", Rk, patch_normals(surf, np.where(kk >= 0, kk, 0), _to_patch(Rk, pk, pts))
    )
    pts = pts.reshape(6, n_t, 3).transpose(1, 0, 2)
    nrm = nrm.reshape(6, n_t, 3).transpose(1, 0, 2)
    ok = ok.reshape(6, n_t).T
    ptsm = np.where(ok[..., None], pts, np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: every solution singular
        med = np.nanmedian(ptsm, axis=1)
        dev = np.linalg.norm(pts - med[:, None], axis=2)
        dev = np.where(ok, dev, np.nan)
        thr = np.maximum(dev_factor * np.nanmedian(dev, axis=1), dev_floor_m)
        nmean = np.nansum(np.where(ok[..., None], nrm, 0.0), axis=1)
        nmean /= np.maximum(np.linalg.norm(nmean, axis=1, keepdims=True), 1e-300)
        ang = np.degrees(np.arccos(np.clip((nrm * nmean[:, None]).sum(axis=2), -1.0, 1.0)))
        ang = np.where(ok, ang, np.nan)
        athr = np.maximum(dev_factor * np.nanmedian(ang, axis=1), normal_floor_deg)
    keep = ok & (dev <= thr[:, None]) & (ang <= athr[:, None])
    nk = keep.sum(axis=1)
    avg = np.where(keep[..., None], pts, 0.0).sum(axis=1) / np.maximum(nk, 1)[:, None]
    avg = np.where((nk > 0)[:, None], avg, c_start)
    c, patch = nearest_on_link(surf, poses, avg, link)
    patch = np.where(patch >= 0, patch, patch_start)
    # Least squares of (25) at c: (I(1 + |c|²) − c cᵀ) p = f − c × τ, inverted in closed form.
    v = f - cross(c, tau)
    alpha = 1.0 + (c * c).sum(axis=1)
    p = (v + c * (c * v).sum(axis=1, keepdims=True)) / alpha[:, None]
    exact = np.abs(ft) <= rank_tol * fn * np.maximum(tn, 1e-300)
    c = np.where(exact[:, None], c_start, c)
    patch = np.where(exact, patch_start, patch)
    p = np.where(exact[:, None], f, p)
    R, p0 = patch_poses(surf, poses, patch)
    normal = np.einsum("tij,tj->ti", R, patch_normals(surf, patch, _to_patch(R, p0, c)))
    nan = np.full(n_t, np.nan)
    return ContactFit(
        c,
        p,
        normal,
        patch,
        wrench_chi2(W, wrench, c, p),
        np.full((n_t, 3, 3), np.nan),
        nan,
        nan.copy(),
        1,
    )


__all__ = [
    "TWO_SIGMA_P",
    "ContactFit",
    "equivalent_sigma",
    "solve_paper",
    "solve_wls",
    "whitener",
    "wrench_chi2",
]
