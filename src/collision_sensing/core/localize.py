"""Contact localisation from the external wrench: four constraints, two solvers (METHOD.md 4).

`localize` takes T compensated wrench samples, each with its own arm pose, and returns a
`ContactEstimate`. The front end is shared: line of action (force constraint), its entry points on
every link (geometric and normal-vector constraints), and link disambiguation by joint torques or
joint jumps (current-mutation constraint). The contact is then solved on the chosen link by
``solver="wls"`` (weighted least squares on the surface, Gauss-Newton vectorised over samples, with
a Jacobian covariance) or ``solver="paper"`` (the paper's compatibility solution, its Figure 5).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal, cast

import numpy as np

from ..errors import LocalizationError
from .kinematics import LinkPoses, joint_axes
from .model import Arm, fold_mimic
from .stats import erf
from .surfaces import (
    ArmSurfaces,
    _project3,
    arm_surfaces,
    line_hits,
    nearest_on_link,
    nearest_to_line,
    outward_normal,
    patch_poses,
)
from .transforms import Array, cross
from .types import ContactEstimate

Solver = Literal["wls", "paper"]
BoolArray = np.ndarray
IntArray = np.ndarray

#: Default sensor noise (a small 6-axis F/T sensor): σ_f in N, σ_τ in N m, per axis.
DEFAULT_SIGMA_FORCE_N = 0.05
DEFAULT_SIGMA_TORQUE_NM = 0.002
#: Probability of |x| <= 2σ for a 1-D Gaussian: the coverage that "2 sigma" means here.
TWO_SIGMA_P = 0.9544997361036416


def default_wrench_cov(
    sigma_force_n: float = DEFAULT_SIGMA_FORCE_N, sigma_torque_nm: float = DEFAULT_SIGMA_TORQUE_NM
) -> Array:
    """Diagonal sensor noise covariance (6, 6) in N², N² m² for independent per-axis noise."""
    return np.diag([sigma_force_n**2] * 3 + [sigma_torque_nm**2] * 3)


# --- small vectorised helpers --------------------------------------------------------------------


def _sym2_eig(c11: Array, c12: Array, c22: Array) -> tuple[Array, Array]:
    """Eigenvalues (large, small) of symmetric 2x2 matrices, (T,) each, clipped at 0."""
    m = 0.5 * (c11 + c22)
    r = np.sqrt(np.maximum(0.25 * (c11 - c22) ** 2 + c12**2, 0.0))
    return np.maximum(m + r, 0.0), np.maximum(m - r, 0.0)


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


def line_of_action(wrench: Array) -> tuple[Array, Array, Array, Array]:
    """The line of action of wrenches (T, 6) (N, N m, in S): the force constraint (METHOD.md 4.1).

    Returns c0 (T, 3) m, the line's point nearest the origin ``f × τ / |f|²``; d (T, 3) the unit
    force direction; |f| (T,) N; and the consistency |f·τ|/|f| (T,) N m (0 for one point contact).
    The line uses the nearest consistent torque τ⊥ = τ − (f·τ/|f|²) f, which gives the same c0.
    """
    f, tau = wrench[:, :3], wrench[:, 3:]
    fn = np.linalg.norm(f, axis=1)
    safe = np.where(fn > 0, fn, 1.0)
    c0 = cross(f, tau) / (safe * safe)[:, None]
    d = f / safe[:, None]
    return c0, d, fn, np.abs((f * tau).sum(axis=1)) / safe


def _whitener(cov: Array) -> Array:
    """W with Wᵀ W = cov⁻¹ (6, 6) or (T, 6, 6), so that |W r|² is the Mahalanobis norm."""
    L = np.linalg.cholesky(cov)
    eye = np.broadcast_to(np.eye(6), L.shape)
    return np.asarray(np.linalg.solve(L, eye))


def _apply_w(W: Array, x: Array) -> Array:
    """W (6, 6) or (T, 6, 6) applied to rows x (T, 6)."""
    return np.asarray((W @ x[..., None])[..., 0])


def _chi2(W: Array, w: Array, c: Array, p: Array) -> Array:
    """|W (w − (p, c × p))|² per row, (T,)."""
    if W.ndim == 3:
        h = np.concatenate([p, cross(c, p)], axis=1)
        rw = _apply_w(W, w - h)
        return np.asarray((rw * rw).sum(axis=1))
    cs, ps = _split3(c), _split3(p)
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


# --- the two solvers -----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Fit:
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


def _from_patch(R: Array, p0: Array, x: Array) -> Array:
    return np.asarray(np.einsum("tij,tj->ti", R, x) + p0)


# The Gauss-Newton solver works on structure-of-arrays data: every per-sample scalar is a (T,)
# array, every small matrix a nested list of them. For 5x5 systems over many samples this is
# several times faster than batched LAPACK or matmul, whose per-matrix overhead dominates.
Entry = Array | float | None


def _chol(N: list[list[Array]]) -> list[list[Array]]:
    """Cholesky factors L[i][j] (j <= i) of symmetric positive definite N[i][j] (j <= i)."""
    n = len(N)
    L: list[list[Array]] = [[np.empty(0)] * n for _ in range(n)]
    for j in range(n):
        s = N[j][j].copy()
        for k in range(j):
            s -= L[j][k] * L[j][k]
        L[j][j] = np.sqrt(np.maximum(s, 1e-300))
        inv = 1.0 / L[j][j]
        for i in range(j + 1, n):
            s = N[i][j].copy()
            for k in range(j):
                s -= L[i][k] * L[j][k]
            L[i][j] = s * inv
    return L


def _chol_solve(L: list[list[Array]], g: list[Array]) -> list[Array]:
    """Solve L Lᵀ x = g."""
    n = len(L)
    y: list[Array] = []
    for i in range(n):
        s = g[i].copy()
        for k in range(i):
            s -= L[i][k] * y[k]
        y.append(s / L[i][i])
    x: list[Array] = [np.empty(0)] * n
    for i in range(n - 1, -1, -1):
        s = y[i].copy()
        for k in range(i + 1, n):
            s -= L[k][i] * x[k]
        x[i] = s / L[i][i]
    return x


def _chol_inverse_lists(L: list[list[Array]]) -> list[list[Array]]:
    """(L Lᵀ)⁻¹ as its lower triangle, out[a][b] (b <= a)."""
    n = len(L)
    zero = np.zeros_like(L[0][0])
    M: list[list[Array]] = [[zero] * n for _ in range(n)]
    for i in range(n):
        M[i][i] = 1.0 / L[i][i]
        for j in range(i):
            s = zero.copy()
            for k in range(j, i):
                s += L[i][k] * M[k][j]
            M[i][j] = -s / L[i][i]
    out: list[list[Array]] = [[zero] * n for _ in range(n)]
    for a in range(n):
        for b in range(a + 1):
            s = M[a][a] * M[a][b]
            for k in range(a + 1, n):
                s = s + M[k][a] * M[k][b]
            out[a][b] = s
    return out


def _mul(x: Entry, y: Entry) -> Entry:
    if x is None or y is None:
        return None
    if isinstance(x, float) and x == 1.0:
        return y
    if isinstance(y, float) and y == 1.0:
        return x
    return x * y


def _add(x: Entry, y: Entry) -> Entry:
    if x is None:
        return y
    if y is None:
        return x
    return x + y


def _quad_form(
    Q: list[list[Entry]], cols: list[list[Entry]], r: list[Array]
) -> tuple[list[list[Array]], list[Array]]:
    """N = Jᵀ Q J (lower triangle) and g = Jᵀ Q r for J given by columns of 6 sparse entries."""
    n_c = len(cols)
    if all(Q[i][j] is None for i in range(6) for j in range(6) if i != j):  # diagonal Σ
        QJ = [[_mul(Q[i][i], col[i]) for i in range(6)] for col in cols]
        Qr = [_mul(Q[i][i], r[i]) for i in range(6)]
    else:
        QJ = [[_sum6([_mul(Q[i][j], col[j]) for j in range(6)]) for i in range(6)] for col in cols]
        Qr = [_sum6([_mul(Q[i][j], r[j]) for j in range(6)]) for i in range(6)]
    zero = np.zeros_like(r[0])
    N = [[zero] * n_c for _ in range(n_c)]
    for a in range(n_c):
        for b in range(a + 1):
            v = _sum6([_mul(cols[a][i], QJ[b][i]) for i in range(6)])
            N[a][b] = zero + (0.0 if v is None else v)
    g = [
        zero + (0.0 if (v := _sum6([_mul(cols[a][i], Qr[i]) for i in range(6)])) is None else v)
        for a in range(n_c)
    ]
    return N, g


def _sum6(xs: list[Entry]) -> Entry:
    out: Entry = None
    for x in xs:
        out = _add(out, x)
    return out


def _rows(x: Array, idx: IntArray | None) -> Array:
    return x if idx is None else x[idx]


def _soa_cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _soa_tangents(n: Vec) -> tuple[Vec, Vec]:
    """Unit tangents t1, t2 completing unit normals n (SoA) to a right-handed frame, branch-free
    (Duff et al., "Building an orthonormal basis, revisited", JCGT 2017)."""
    sign = np.copysign(1.0, n[2])
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    t1 = (1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0])
    t2 = (b, sign + n[1] * n[1] * a, -n[1])
    return t1, t2


Vec = tuple[Array, Array, Array]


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

    def to_patch(self, c: Vec) -> Vec:
        d = [c[j] - self.p0[j] for j in range(3)]
        R = self.R
        return (
            R[0][0] * d[0] + R[1][0] * d[1] + R[2][0] * d[2],
            R[0][1] * d[0] + R[1][1] * d[1] + R[2][1] * d[2],
            R[0][2] * d[0] + R[1][2] * d[1] + R[2][2] * d[2],
        )

    def rotate(self, x: Vec) -> Vec:
        R = self.R
        return (
            R[0][0] * x[0] + R[0][1] * x[1] + R[0][2] * x[2],
            R[1][0] * x[0] + R[1][1] * x[1] + R[1][2] * x[2],
            R[2][0] * x[0] + R[2][1] * x[1] + R[2][2] * x[2],
        )

    def from_patch(self, x: Vec) -> Vec:
        y = self.rotate(x)
        return (y[0] + self.p0[0], y[1] + self.p0[1], y[2] + self.p0[2])

    def project(self, c: Vec) -> Vec:
        """Onto the bounded patch (retract, clamp, retract), from S to S."""
        return self.from_patch(_project3(self.surf, self.k, self.to_patch(c)))

    def normal(self, c: Vec) -> Vec:
        x = self.to_patch(c)
        a = self.a
        g = self.rotate((a[0] * x[0], a[1] * x[1], a[2] * x[2]))
        inv = 1.0 / np.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
        return (g[0] * inv, g[1] * inv, g[2] * inv)


def _gn_system(
    geo: _PatchGeom, w: list[Array], Q: list[list[Entry]], c: Vec, p: Vec
) -> tuple[list[list[Array]], list[Array], Vec, Vec]:
    """Normal equations of one Gauss-Newton step at (c, p): N (5x5 lower), g (5), tangents."""
    t1, t2 = _soa_tangents(geo.normal(c))
    cp = _soa_cross(c, p)
    r = [w[0] - p[0], w[1] - p[1], w[2] - p[2], w[3] - cp[0], w[4] - cp[1], w[5] - cp[2]]
    b1, b2 = _soa_cross(t1, p), _soa_cross(t2, p)
    cx, cy, cz = c
    cols: list[list[Entry]] = [
        [None, None, None, b1[0], b1[1], b1[2]],
        [None, None, None, b2[0], b2[1], b2[2]],
        [1.0, None, None, None, cz, -cy],  # d(c × p)/dp = [c]×
        [None, 1.0, None, -cz, None, cx],
        [None, None, 1.0, cy, -cx, None],
    ]
    N, g = _quad_form(Q, cols, r)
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
) -> _Fit:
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
        normal[rows] = np.stack(geo.normal(_split3(c)), axis=1)
        iters = max(iters, it)
    rows_l = [[N_store[i * (i + 1) // 2 + j] for j in range(i + 1)] for i in range(5)]
    cov = _chol_inverse_lists(_chol(rows_l))
    t1a, t2a = t_store[:3].T, t_store[3:].T
    # Position: the 2x2 tangent block, in the basis (t1, t2) of the last linearisation.
    c11, c12, c22 = cov[0][0], cov[1][0], cov[1][1]
    o12 = t1a[:, :, None] * t2a[:, None, :]
    point_cov = (
        c11[:, None, None] * (t1a[:, :, None] * t1a[:, None, :])
        + c22[:, None, None] * (t2a[:, :, None] * t2a[:, None, :])
        + c12[:, None, None] * (o12 + o12.transpose(0, 2, 1))
    )
    big, small_v = _sym2_eig(c11, c12, c22)
    point_std_mm = equivalent_sigma(big, small_v) * 1000.0
    # Direction: the force covariance across the force, over |p|², in rad².
    pc = _split3(p_out)
    pn2 = pc[0] ** 2 + pc[1] ** 2 + pc[2] ** 2
    inv_pn = 1.0 / np.sqrt(pn2)
    e1, e2 = _soa_tangents((pc[0] * inv_pn, pc[1] * inv_pn, pc[2] * inv_pn))

    def cpp(i: int, j: int) -> Array:
        return cov[2 + max(i, j)][2 + min(i, j)]

    q = [
        [
            sum(ea[i] * cpp(i, j) * eb[j] for i in range(3) for j in range(3)) / pn2
            for eb in (e1, e2)
        ]
        for ea in (e1, e2)
    ]
    big, small_v = _sym2_eig(q[0][0], q[0][1], q[1][1])
    dir_std = np.degrees(equivalent_sigma(big, small_v))
    return _Fit(
        c_out,
        p_out,
        normal,
        patch,
        _chi2(W, wrench, c_out, p_out),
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
    c_arr = np.stack(geo.project(_split3(c_start)))  # (3, n)
    p_arr = np.stack(w_all[:3])
    N_store = np.empty((15, n))
    t_store = np.empty((6, n))
    idx: IntArray | None = None
    g_cur, w, Q = geo, w_all, _q_entries(W, None)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007
        c: Vec = (
            (c_arr[0], c_arr[1], c_arr[2])
            if idx is None
            else (c_arr[0, idx], c_arr[1, idx], c_arr[2, idx])
        )
        p: Vec = (
            (p_arr[0], p_arr[1], p_arr[2])
            if idx is None
            else (p_arr[0, idx], p_arr[1, idx], p_arr[2, idx])
        )
        N, g, t1, t2 = _gn_system(g_cur, w, Q, c, p)
        # A whisper of Marquardt damping keeps grazing contacts (force along the surface, where the
        # point's slide along the line is unobservable) solvable; it changes nothing elsewhere.
        for i in range(5):
            N[i][i] = N[i][i] * (1.0 + damping) + 1e-300
        step = _chol_solve(_chol(N), g)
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


def _split3(v: Array) -> Vec:
    return (
        np.ascontiguousarray(v[:, 0]),
        np.ascontiguousarray(v[:, 1]),
        np.ascontiguousarray(v[:, 2]),
    )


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
) -> _Fit:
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
        "tij,tj->ti", Rk, outward_normal(surf.a[np.where(kk >= 0, kk, 0)], _to_patch(Rk, pk, pts))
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
    normal = np.einsum("tij,tj->ti", R, outward_normal(surf.a[patch], _to_patch(R, p0, c)))
    nan = np.full(n_t, np.nan)
    return _Fit(
        c,
        p,
        normal,
        patch,
        _chi2(W, wrench, c, p),
        np.full((n_t, 3, 3), np.nan),
        nan,
        nan.copy(),
        1,
    )


# --- the front end -------------------------------------------------------------------------------


def predicted_joint_torques(arm: Arm, poses: LinkPoses, wrench: Array) -> tuple[Array, Array]:
    """Joint torques a contact on the line of action would cause, if every joint supported it.

    m_k = z_kᵀ((c − o_k) × p) = z_kᵀ(τ − o_k × f) (T, n) N m, the same for every point c of the
    line; the prediction for a candidate on link i is m masked to the joints supporting i. Also
    returns G (T, n, 6), dm/dw, for the prediction's covariance G Σ Gᵀ.
    """
    z, o = joint_axes(arm, poses)
    f, tau = wrench[:, None, :3], wrench[:, None, 3:]
    m = (z * (tau - cross(o, f))).sum(axis=2)
    G = np.concatenate([-cross(z, o), z], axis=2)
    return fold_mimic(arm, m, axis=1), fold_mimic(arm, G, axis=1)


def support_mask(arm: Arm) -> BoolArray:
    """(L, n) bool: joint k supports link i (is on the path from the sensor to it)."""
    mask = np.zeros((len(arm.link_names), arm.n_joints), dtype=bool)
    for i in range(len(arm.link_names)):
        mask[i, arm.joints_supporting(i)] = True
    return fold_mimic(arm, mask, axis=1)


def _check(arm: Arm, poses: LinkPoses, wrench: Array, name: str, cols: int) -> Array:
    x = np.asarray(wrench, dtype=float)
    if x.ndim == 1:
        x = x[None]
    if x.ndim != 2 or x.shape[1] != cols or x.shape[0] != poses.R.shape[0]:
        raise LocalizationError(
            f"{name} has shape {np.shape(wrench)}; localize needs ({poses.R.shape[0]}, {cols}): "
            f"one row per pose of the arm above '{arm.sensor_link}'."
        )
    return x


def localize(
    arm: Arm,
    poses: LinkPoses,
    wrench_ext: Array,
    *,
    cov: Array | None = None,
    solver: Solver = "wls",
    joint_torque: Array | None = None,
    torque_cov: Array | None = None,
    joint_jump: Array | None = None,
    torque_margin: float = 9.0,
    jump_rel: float = 0.1,
    min_force_n: float = 1e-6,
    miss_sigma: float = 5.0,
    max_iter: int = 8,
    chunk_size: int = 65536,
) -> ContactEstimate:
    """Localise one point contact per sample from the external wrench (METHOD.md section 4).

    arm, poses: the arm above the sensor and its T poses in S (`forward_kinematics`).
    wrench_ext (T, 6): external wrench (f N, τ N m about S's origin, in S).
    cov (6, 6) or (T, 6, 6): sensor noise covariance (default: σ_f = 0.05 N, σ_τ = 0.002 N m).
    joint_torque (T, n) N m: measured external joint torques (joint effort residuals, or current
    changes × torque constants), for the model-based current-mutation test; torque_cov (n, n) N² m²
    its noise (default (0.05 N m)² per joint). joint_jump (T, n) bool: which joints' currents
    jumped, for the scale-free rule, used when joint_torque is None.

    Candidates are the first entry of the line of action on every link (p·n < 0, union rule); a
    link the noisy line misses by less than `miss_sigma` line-position sigmas contributes its
    nearest surface point. With joint torques the candidate with the smallest chi-square
    (τ_meas − τ_pred)ᵀ S⁻¹ (τ_meas − τ_pred), S = torque_cov + the prediction's covariance from
    `cov`, wins; it is ambiguous when another candidate link is within `torque_margin`. With jumps,
    the links whose supporting joints contain every jumping joint qualify; the pick is the one
    with no silent supporting joint that should have jumped (one whose moment about the line is
    at least `jump_rel` of the largest), and it is ambiguous when there is no such link or
    several. Without either, or on a tie, the first candidate along the force is reported and
    marked ambiguous when there are several. Two entries on the chosen link are also
    ambiguous (the wrench cannot tell them apart). A line that meets no surface at all starts
    from the surface point nearest it (near_miss True; its residual tells how well it fits).
    Rows with |f| <= min_force_n (or NaN) are not valid and hold NaN.

    Uncertainty (wls only; NaN for paper): point_std_mm is the equivalent 1-sigma of the 2-D
    position error in the tangent plane: the circle of radius 2·point_std_mm about the estimate
    holds the true point with probability 95.45 % (the 1-D two-sigma probability) under the
    linearised Gaussian model; direction_std_deg likewise for the force direction.
    residual: the chi-square of the fit, |W(w − h(c, p))|² (1 degree of freedom for wls).
    """
    if solver not in ("wls", "paper"):
        raise LocalizationError(f"unknown solver '{solver}': use 'wls' or 'paper'.")
    w = _check(arm, poses, wrench_ext, "wrench_ext", 6)
    n_t = w.shape[0]
    covm = default_wrench_cov() if cov is None else np.asarray(cov, dtype=float)
    if covm.shape not in ((6, 6), (n_t, 6, 6)):
        raise LocalizationError(
            f"cov has shape {covm.shape}; localize needs (6, 6) or ({n_t}, 6, 6)."
        )
    tq = (
        None
        if joint_torque is None
        else _check(arm, poses, joint_torque, "joint_torque", arm.n_joints)
    )
    jj = None
    if joint_jump is not None:
        jj = np.asarray(joint_jump, dtype=bool).reshape(n_t, arm.n_joints)
    qcov = (
        np.eye(arm.n_joints) * 0.05**2
        if torque_cov is None
        else np.asarray(torque_cov, dtype=float).reshape(arm.n_joints, arm.n_joints)
    )
    surf = arm_surfaces(arm)
    if not surf.links:
        raise LocalizationError(
            f"no link above '{arm.sensor_link}' has <collision> primitives (sphere, cylinder, box):"
            " there is no surface to localise on; add collision geometry to the URDF."
        )
    parts: list[ContactEstimate] = []
    for s in range(0, n_t, max(1, chunk_size)):
        sl = slice(s, min(n_t, s + chunk_size))
        parts.append(
            _localize_chunk(
                surf,
                LinkPoses(poses.R[sl], poses.p[sl]),
                w[sl],
                covm if covm.ndim == 2 else covm[sl],
                solver,
                None if tq is None else tq[sl],
                qcov,
                None if jj is None else jj[sl],
                torque_margin,
                jump_rel,
                min_force_n,
                miss_sigma,
                max_iter,
            )
        )
    if len(parts) == 1:
        return parts[0]
    return _concat(parts, solver)


def _concat(parts: list[ContactEstimate], solver: str) -> ContactEstimate:
    names = (
        "valid",
        "link",
        "point",
        "force",
        "normal",
        "point_std_mm",
        "direction_std_deg",
        "residual",
        "ambiguous",
        "point_cov",
        "consistency_nm",
        "candidate_point",
        "candidate_score",
        "near_miss",
    )
    vals = {n: np.concatenate([getattr(p, n) for p in parts]) for n in names}
    return ContactEstimate(**vals, solver=solver)


def _torque_chi2(
    arm: Arm, surf: ArmSurfaces, poses: LinkPoses, w: Array, covm: Array, tq: Array, qcov: Array
) -> Array:
    """(T, L) chi-square of the measured joint torques against a contact on each link (inf for
    links without surface): S_l = torque_cov + D_l G Σ Gᵀ D_l, D_l the link's support mask, G the
    Jacobian of the prediction m_k = z_kᵀτ − (z_k × o_k)ᵀf with respect to the wrench."""
    n_t, n_l, n_j = w.shape[0], len(arm.link_names), arm.n_joints
    mask = support_mask(arm)
    z, o = joint_axes(arm, poses)
    wc = [np.ascontiguousarray(w[:, i]) for i in range(6)]
    m: list[Array] = []
    G: list[list[Array]] = []  # G[k] = 6 entries of dm_k/dw
    for k in range(n_j):
        zk = _split3(z[:, k])
        zxo = _soa_cross(zk, _split3(o[:, k]))
        m.append(np.asarray(sum(zk[i] * wc[3 + i] - zxo[i] * wc[i] for i in range(3))))
        G.append([-zxo[0], -zxo[1], -zxo[2], zk[0], zk[1], zk[2]])
    if covm.ndim == 2:
        nz = [(i, j, float(covm[i, j])) for i in range(6) for j in range(6) if covm[i, j] != 0.0]
        P = [
            [sum(G[k][i] * c * G[l][j] for i, j, c in nz) for l in range(k + 1)] for k in range(n_j)
        ]
    else:
        Gm = np.stack([np.stack(g, axis=1) for g in G], axis=1)  # (T, n, 6)
        Pm = Gm @ covm @ Gm.transpose(0, 2, 1)
        P = [[Pm[:, k, l] for l in range(k + 1)] for k in range(n_j)]
    out = np.full((n_t, n_l), np.inf)
    for li in surf.links:
        D = mask[li]
        S = [
            [(P[k][l] if D[k] and D[l] else 0.0) + qcov[k, l] + np.zeros(n_t) for l in range(k + 1)]
            for k in range(n_j)
        ]
        r = [tq[:, k] - m[k] if D[k] else tq[:, k] for k in range(n_j)]
        y = _chol_solve_lower(_chol(S), r)
        out[:, li] = sum(v * v for v in y)
    return out


def _chol_solve_lower(L: list[list[Array]], g: list[Array]) -> list[Array]:
    """y = L⁻¹ g (forward substitution), so that |y|² = gᵀ (L Lᵀ)⁻¹ g."""
    y: list[Array] = []
    for i in range(len(L)):
        s = g[i].copy()
        for k in range(i):
            s -= L[i][k] * y[k]
        y.append(s / L[i][i])
    return y


def _localize_chunk(
    surf: ArmSurfaces,
    poses: LinkPoses,
    w: Array,
    covm: Array,
    solver: str,
    tq: Array | None,
    qcov: Array,
    jj: BoolArray | None,
    torque_margin: float,
    jump_rel: float,
    min_force_n: float,
    miss_sigma: float,
    max_iter: int,
) -> ContactEstimate:
    arm = surf.arm
    n_t, n_l = w.shape[0], len(arm.link_names)
    rows = np.arange(n_t)
    c0, d, fn, consistency = line_of_action(w)
    valid = fn > min_force_n  # False for NaN rows too
    if not valid.all():  # placeholders keep the invalid rows out of harm's way
        d = np.where(valid[:, None], d, np.array([0.0, 0.0, 1.0]))
        c0 = np.where(valid[:, None], c0, 0.0)
        w = np.where(valid[:, None], w, np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    has_link = np.zeros(n_l, dtype=bool)
    has_link[list(surf.links)] = True

    hits = line_hits(surf, poses, c0, d)
    hit = np.isfinite(hits.lam)
    cand_pt = c0[:, None, :] + np.nan_to_num(hits.lam)[..., None] * d[:, None, :]
    cand_patch = hits.patch.copy()
    along = np.where(hit, hits.lam, np.inf)

    # Joint-torque misfit of a contact on each link: the same for every point of the line, so
    # known before the candidates are.
    chi_all = None
    if tq is not None and arm.n_joints > 0:
        chi_all = _torque_chi2(arm, surf, poses, w, covm, tq, qcov)

    # Links the noisy line just misses: their nearest surface point, if within miss_sigma sigmas of
    # the line's position noise there (δc⊥ ≈ (δτ − c × δf)/|f|). Looked for where the line meets
    # nothing, or where joint information prefers a link the line missed.
    missed = has_link[None, :] & ~hit
    need: BoolArray = np.asarray(~hit.any(axis=1))
    if chi_all is not None:
        best_hit = np.where(hit, chi_all, np.inf).min(axis=1)
        best_miss = np.where(missed, chi_all, np.inf).min(axis=1)
        need |= best_miss < best_hit
    elif jj is not None:
        need |= missed.any(axis=1)
    missed &= need[:, None]
    near_from = np.zeros((n_t, n_l), dtype=bool)
    sub = np.flatnonzero(need)
    if sub.size:  # everything below on the rows `sub` only
        near = nearest_to_line(surf, LinkPoses(poses.R[sub], poses.p[sub]), c0[sub], d[sub])
        cov2 = covm[sub] if covm.ndim == 3 else covm[None]
        tr_f = np.trace(cov2[:, :3, :3], axis1=1, axis2=2)
        tr_t = np.trace(cov2[:, 3:, 3:], axis1=1, axis2=2)
        npt = np.nan_to_num(near.point)
        sig = np.sqrt(tr_t[:, None] + (npt**2).sum(axis=2) * tr_f[:, None])
        sig /= np.maximum(fn[sub], 1e-300)[:, None]
        ndist = np.where(np.isfinite(near.dist), near.dist, np.inf)
        close = missed[sub] & (ndist <= miss_sigma * sig)
        near_along = ((npt - c0[sub, None]) * d[sub, None]).sum(axis=2)
        none = ~(hit[sub] | close).any(axis=1)
        if none.any():  # nothing near: the nearest surface point of all, in line-noise sigmas
            score = np.where(has_link[None, :], ndist / sig, np.inf)
            best = np.argmin(score, axis=1)
            r_sub = np.arange(sub.size)
            ok = none & np.isfinite(score[r_sub, best])
            close[r_sub[ok], best[ok]] = True
            near_along[r_sub[ok], best[ok]] = 0.0
            valid[sub[none & ~ok]] = False
        cand_pt[sub] = np.where(close[..., None], near.point, cand_pt[sub])
        cand_patch[sub] = np.where(close, near.patch, cand_patch[sub])
        along[sub] = np.where(close, near_along, along[sub])
        hit[sub] |= close
        near_from[sub] = close

    # Current-mutation constraint: choose among the candidate links.
    first = np.argmin(np.where(hit, along, np.inf), axis=1)
    n_cand = hit.sum(axis=1)
    chosen = first
    ambiguous = n_cand > 1
    score = np.full((n_t, n_l), np.nan)
    if chi_all is not None:
        score = np.where(hit, chi_all, np.nan)
        sc = np.where(hit, chi_all, np.inf)
        chosen = np.argmin(sc, axis=1)
        best = sc[rows, chosen]
        sc2 = sc.copy()
        sc2[rows, chosen] = np.inf
        with np.errstate(invalid="ignore"):  # inf - inf on rows without any candidate
            gap = sc2.min(axis=1) - best
        ambiguous = np.isfinite(best) & ~(gap >= torque_margin)
    elif jj is not None and arm.n_joints > 0:
        mask = support_mask(arm)
        # Which joints should show a jump: the line's moment about them is a real fraction of
        # the largest (a joint the line passes close to may stay quiet).
        m, _ = predicted_joint_torques(arm, poses, w)
        am = np.abs(m)
        loud = am >= jump_rel * am.max(axis=1, keepdims=True)
        consistent = ~(jj[:, None, :] & ~mask[None]).any(axis=2)
        silent = (mask[None] & loud[:, None, :] & ~jj[:, None, :]).sum(axis=2).astype(float)
        sc = np.where(hit & consistent, silent, np.inf)
        score = np.where(hit, np.where(consistent, silent, np.inf), np.nan)
        best = sc.min(axis=1)
        ties = (sc == best[:, None]) & np.isfinite(sc)
        # first along the force among the best-scoring links
        chosen = np.where(
            np.isfinite(best), np.argmin(np.where(ties, along, np.inf), axis=1), first
        )
        ambiguous = ~(best == 0.0) | (ties.sum(axis=1) > 1)
    ambiguous = ambiguous | (hits.count[rows, chosen] > 1)

    valid &= hit[rows, chosen]
    patch = np.where(valid, cand_patch[rows, chosen], 0)
    patch = np.where(patch >= 0, patch, 0)
    c_start = np.where(valid[:, None], cand_pt[rows, chosen], poses.p[:, surf.patch_link[0]])
    chosen = np.where(valid, chosen, surf.patch_link[patch])
    W = _whitener(covm)
    point = np.full((n_t, 3), np.nan)
    force, normal, point_cov = point.copy(), point.copy(), np.full((n_t, 3, 3), np.nan)
    point_std, dir_std, chi2 = np.full(n_t, np.nan), np.full(n_t, np.nan), np.full(n_t, np.nan)
    vi = np.flatnonzero(valid)
    if vi.size:
        sel = slice(None) if vi.size == n_t else vi
        pv = poses if vi.size == n_t else LinkPoses(poses.R[vi], poses.p[vi])
        Wv = W if W.ndim == 2 or vi.size == n_t else W[vi]
        if solver == "wls":
            fit = solve_wls(surf, pv, w[sel], c_start[sel], patch[sel], Wv, max_iter=max_iter)
        else:
            fit = solve_paper(surf, pv, w[sel], chosen[sel], c_start[sel], patch[sel], Wv)
        point[sel], force[sel], normal[sel], point_cov[sel] = (
            fit.point,
            fit.force,
            fit.normal,
            fit.point_cov,
        )
        point_std[sel], dir_std[sel], chi2[sel] = (
            fit.point_std_mm,
            fit.direction_std_deg,
            fit.chi2,
        )
    return ContactEstimate(
        valid=cast(Array, valid),
        link=np.where(valid, chosen, -1),
        point=point,
        force=force,
        normal=normal,
        point_std_mm=point_std,
        direction_std_deg=dir_std,
        residual=chi2,
        ambiguous=valid & ambiguous,
        point_cov=point_cov,
        consistency_nm=consistency,
        candidate_point=np.where(hit[..., None], cand_pt, np.nan),
        candidate_score=score,
        near_miss=near_from[rows, chosen] & valid,
        solver=solver,
    )


def point_in_link(poses: LinkPoses, link: IntArray, point_S: Array) -> Array:
    """Points (T, 3) m in S expressed in the frame of link `link[t]` (T,) (NaN where link < 0):
    the events CSV's link_point."""
    ok = link >= 0
    li = np.where(ok, link, 0)
    t = np.arange(link.shape[0])
    x = np.einsum("tji,tj->ti", poses.R[t, li], np.nan_to_num(point_S) - poses.p[t, li])
    return np.where(ok[:, None], x, np.nan)


__all__ = [
    "DEFAULT_SIGMA_FORCE_N",
    "DEFAULT_SIGMA_TORQUE_NM",
    "TWO_SIGMA_P",
    "default_wrench_cov",
    "equivalent_sigma",
    "line_of_action",
    "localize",
    "point_in_link",
    "predicted_joint_torques",
    "solve_paper",
    "solve_wls",
    "support_mask",
]
