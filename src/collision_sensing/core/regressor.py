"""The base-wrench regressor and the identification of the arm's inertial parameters from it.

The wrench the contact-free arm exerts on the base sensor is linear in the bodies' inertial
parameters: ``w_gravity + w_dynamics = Y(q, q̇, q̈) π``. Per body b (the rigid groups of `Arm`,
whose frame is that of link ``body_link[b]``) π_b holds ten numbers, all in the body frame:

    π_b = (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)

m kg, c the centre of mass m, I kg m² the inertia tensor about the body frame's **origin** (not the
CoM: that is what makes the model linear; I_o = I_c + m (|c|² 1 - c cᵀ)). `identify` fits π and the
sensor offsets by robust, regularised least squares and says which combinations the data determine.

Identification in brief: whitened least squares with a Gaussian prior at the URDF's values; the
offsets are profiled out (their constant is indistinguishable from the weight of a body fixed on
the sensor or turning about a vertical axis, so those parameters are reported unidentified and
their constant is carried by the offset); the eigen-decomposition of the remaining information in
prior-scaled units separates the directions the data determine (moved) from the numerical null
space (kept at the URDF's values); Huber then redescending weights on the whitened residual norm
keep contacts out; when the result is not a physical body, the null space is used to make it one
without changing the prediction; the uncertainty is a sandwich over blocks of samples.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import cast

import numpy as np
from scipy.stats import chi2

from .detect import robust_cov
from .dynamics import link_motion
from .kinematics import check_q
from .model import Arm, follow_mimic
from .types import Array

#: Names of the ten parameters of one body, in the order of π_b.
PARAM_NAMES: tuple[str, ...] = (
    "m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz"
)  # fmt: skip
#: Units of the ten parameters.
PARAM_UNITS: tuple[str, ...] = ("kg",) + ("kg m",) * 3 + ("kg m²",) * 6
N_PARAM = 10
#: Samples per chunk when accumulating normal equations.
CHUNK = 4096
#: A direction is identified when the data hold this many times the prior's information on it
#: (its posterior standard deviation is at most 1/sqrt(IDENTIFIED_INFO) of the prior's).
IDENTIFIED_INFO = 100.0
#: A single parameter counts as determined by the data when at most this fraction of its (scaled)
#: direction lies in the unidentified subspace, and as untouched when at least 1 - this does.
PARAM_SHARE = 0.01
#: Robust weights: full weight below the 99 % point of the whitened residual norm (chi, 6 dof),
#: Tukey taper to zero at twice that.
ROBUST_FULL = float(np.sqrt(chi2.ppf(0.99, 6)))
ROBUST_ZERO = 2.0 * ROBUST_FULL
#: Huber iterations before the redescending weights, at most, and the change that ends them.
HUBER_ITERATIONS = 6
HUBER_TOL = 1e-2
#: A joint whose range over a segment is below this (rad or m) counts as not moving there.
MIN_JOINT_RANGE = 0.02


def pi_from_arm(arm: Arm) -> Array:
    """The arm's inertial parameters as π (10 B,): per body see the module docstring."""
    out = np.zeros((len(arm.body_link), N_PARAM))
    for b in range(len(arm.body_link)):
        m = float(arm.body_mass[b])
        c = arm.body_com[b]
        I_o = arm.body_inertia[b] + m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        out[b] = [m, *(m * c), I_o[0, 0], I_o[0, 1], I_o[0, 2], I_o[1, 1], I_o[1, 2], I_o[2, 2]]
    return out.reshape(-1)


def body_inertials(pi: Array) -> tuple[Array, Array, Array]:
    """π (10 B,) back to mass (B,) kg, CoM (B, 3) m and inertia about the CoM (B, 3, 3) kg m²,
    in the body frames. A body of zero (or negative) mass gets CoM 0 and keeps I about its origin."""
    p = np.asarray(pi, dtype=float).reshape(-1, N_PARAM)
    mass = p[:, 0].copy()
    first = p[:, 1:4]
    i = p[:, 4:]
    I_o = np.stack(
        [
            np.stack([i[:, 0], i[:, 1], i[:, 2]], -1),
            np.stack([i[:, 1], i[:, 3], i[:, 4]], -1),
            np.stack([i[:, 2], i[:, 4], i[:, 5]], -1),
        ],
        -2,
    )
    com = np.where(mass[:, None] > 0, first / np.where(mass > 0, mass, 1.0)[:, None], 0.0)
    cc = np.einsum("bi,bi->b", com, com)[:, None, None] * np.eye(3) - np.einsum(
        "bi,bj->bij", com, com
    )
    I_c = I_o - np.where(mass > 0, mass, 0.0)[:, None, None] * cc
    return mass, com, I_c


def physical_consistency(pi: Array, tol: float = 1e-12) -> np.ndarray:
    """Per body (B,) whether π is a real rigid body: m > 0 and the inertia about the CoM positive
    definite with the triangle inequalities (I_a + I_b >= I_c on its principal moments)."""
    mass, _, I_c = body_inertials(pi)
    ok = mass > 0
    for b in range(mass.size):
        ev = np.linalg.eigvalsh(0.5 * (I_c[b] + I_c[b].T))
        scale = max(float(np.abs(ev).max()), 1e-300)
        ok[b] = (
            ok[b] and bool(ev.min() > -tol * scale) and bool(2 * ev.max() <= ev.sum() + tol * scale)
        )
    return ok


def pseudo_inertia(pi_b: Array) -> Array:
    """The 4 x 4 pseudo-inertia [[tr(I_o)/2 1 - I_o, h], [hᵀ, m]] of one body's π_b (10,): it is
    positive definite exactly when the body is physically consistent (Wensing et al., 2017)."""
    m, h, i = pi_b[0], pi_b[1:4], pi_b[4:]
    I_o = np.array([[i[0], i[1], i[2]], [i[1], i[3], i[4]], [i[2], i[4], i[5]]])
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(I_o) * np.eye(3) - I_o
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


def make_consistent(
    pi: Array, null: Array, scale: Array, bodies: np.ndarray, margin: float = 1e-4
) -> Array | None:
    """π moved along the unidentified directions `null` (10 B, K) (scaled units) as little as
    possible so that every body in `bodies` (indices) has a positive definite pseudo-inertia; the
    prediction Y π is unchanged (to the identification threshold). None when no such point is
    found (the identified combinations themselves are not physical)."""
    from scipy.optimize import minimize

    if null.shape[1] == 0 or bodies.size == 0:
        return None
    ref = np.array([scale[N_PARAM * b + 4] for b in bodies])  # m ℓ² of each body's prior

    dpi_dc = scale[:, None] * null

    def eig(c: Array) -> list[tuple[float, Array]]:
        p = pi + scale * (null @ c)
        out = []
        for b in bodies:
            w, v = np.linalg.eigh(pseudo_inertia(p[N_PARAM * b : N_PARAM * (b + 1)]))
            out.append((float(w[0]), v[:, 0]))
        return out

    def lam(c: Array) -> Array:
        return np.array([w for w, _ in eig(c)]) / ref - margin

    def lam_jac(c: Array) -> Array:
        # d λ_min = vᵀ dJ v, and J is linear in π_b.
        jac = np.zeros((bodies.size, null.shape[1]))
        for k, (b, (_, v)) in enumerate(zip(bodies, eig(c), strict=True)):
            x, n3 = v[:3], float(v[:3] @ v[:3])
            g = np.array([v[3] ** 2, *(2 * x * v[3]), 0.5 * n3 - x[0] ** 2, -2 * x[0] * x[1],
                          -2 * x[0] * x[2], 0.5 * n3 - x[1] ** 2, -2 * x[1] * x[2],
                          0.5 * n3 - x[2] ** 2])  # fmt: skip
            jac[k] = g @ dpi_dc[N_PARAM * b : N_PARAM * (b + 1)] / ref[k]
        return jac

    res = minimize(
        lambda c: float(c @ c), np.zeros(null.shape[1]), jac=lambda c: 2 * c, method="SLSQP",
        constraints=[{"type": "ineq", "fun": lam, "jac": lam_jac}],
        options={"maxiter": 300, "ftol": 1e-12},
    )  # fmt: skip
    if not np.all(lam(res.x) >= -1e-9):
        return None
    out: Array = pi + scale * (null @ res.x)
    return out


def _inertia_map(v: Array) -> Array:
    """L(v) (T, 3, 6) with I v = L(v) (Ixx, Ixy, Ixz, Iyy, Iyz, Izz) for v (T, 3)."""
    n = v.shape[0]
    L = np.zeros((n, 3, 6))
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    L[:, 0, 0], L[:, 0, 1], L[:, 0, 2] = x, y, z
    L[:, 1, 1], L[:, 1, 3], L[:, 1, 4] = x, y, z
    L[:, 2, 2], L[:, 2, 4], L[:, 2, 5] = x, y, z
    return L


def _skew_t(v: Array) -> Array:
    """Stacked skew matrices (T, 3, 3) of v (T, 3)."""
    S = np.zeros((v.shape[0], 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -v[:, 2], v[:, 1]
    S[:, 1, 0], S[:, 1, 2] = v[:, 2], -v[:, 0]
    S[:, 2, 0], S[:, 2, 1] = -v[:, 1], v[:, 0]
    return S


def regressor(
    arm: Arm, q: Array, qd: Array, qdd: Array, gravity_root: Array | None = None
) -> Array:
    """Y (T, 6, 10 B) with ``sensor_wrench(arm, q, qd, qdd) = Y @ pi_from_arm(arm)``.

    q, qd, qdd (T, n) rad (m), per s, per s²; gravity (3,) m/s² in the URDF root frame. Rows: the
    wrench on the sensor in S (fx, fy, fz N, tx, ty, tz N m about S's origin). Loops over links,
    vectorised over samples; memory is T x 60 B doubles, so chunk long logs (see `normal_equations`).
    """
    # mimic joints follow their leaders, as in dynamics.sensor_wrench
    q_, qd_, qdd_ = follow_mimic(
        arm, check_q(arm, q), check_q(arm, qd, "qd"), check_q(arm, qdd, "qdd")
    )
    q, qd, qdd = q_, cast(Array, qd_), cast(Array, qdd_)
    g_s = arm.gravity_in_sensor(
        np.array([0.0, 0.0, -9.81]) if gravity_root is None else np.asarray(gravity_root, float)
    )
    n_t = q.shape[0]
    mo = link_motion(arm, q, qd, qdd)
    R, p, w, al, ao = mo.R, mo.p, mo.w, mo.al, mo.ao
    Y = np.zeros((n_t, 6, N_PARAM * len(arm.body_link)))
    for b, i in enumerate(arm.body_link):
        Ri = np.ascontiguousarray(R[i])
        # Body-frame quantities: the per-body regressor is simplest there.
        w_l = np.einsum("tji,tj->ti", Ri, w[i])
        a_l = np.einsum("tji,tj->ti", Ri, al[i])
        g_l = np.einsum("tji,tj->ti", Ri, ao[i] - g_s)  # origin acceleration minus gravity
        Sw = _skew_t(w_l)
        Yl = np.zeros((n_t, 6, N_PARAM))
        # Force on the body: m (a_o - g) + alpha x h + omega x (omega x h).
        Yl[:, :3, 0] = g_l
        Yl[:, :3, 1:4] = _skew_t(a_l) + Sw @ Sw
        # Moment about the body origin: h x (a_o - g) + I_o alpha + omega x I_o omega.
        Yl[:, 3:, 1:4] = -_skew_t(g_l)
        Yl[:, 3:, 4:] = _inertia_map(a_l) + Sw @ _inertia_map(w_l)
        # To S, about S's origin (N_S = R N_o + p x R F), with the sign of the wrench on the sensor.
        F_s = Ri @ Yl[:, :3]
        N_s = Ri @ Yl[:, 3:] + _skew_t(p[i]) @ F_s
        Y[:, :3, N_PARAM * b : N_PARAM * (b + 1)] = -F_s
        Y[:, 3:, N_PARAM * b : N_PARAM * (b + 1)] = -N_s
    return Y


@dataclass(frozen=True, eq=False)
class Segment:
    """One log's contact-free samples for identification: aligned states (T, n), the measured
    wrench (T, 6) N, N m on the sensor in S, and a mask (T,) of the samples to use."""

    q: Array
    qd: Array
    qdd: Array
    wrench: Array
    use: np.ndarray
    name: str = ""


@dataclass(frozen=True, eq=False)
class Identification:
    """Result of `identify` for an arm of B bodies and L segments (logs).

    pi (10 B,), pi_prior (10 B,) the URDF's, pi_std (10 B,) 1-sigma (prior std along unidentified
    directions), pi_cov (10 B, 10 B); offset (L, 6) the sensor offset per segment, N, N m;
    prior_std (10 B,) the scale of each parameter used for regularisation and identifiability;
    info (K,) eigenvalues (descending) of the data's information on π in prior-scaled units and
    directions (10 B, K) the matching eigenvectors (in scaled units); identified (K,) bool;
    share_unidentified (10 B,) the part of each scaled parameter lying in unidentified directions
    (0: fully determined by the data, 1: the data say nothing about it); condition: the condition
    number of the scaled, whitened regressor on the structurally identifiable subspace (inf when it
    is rank deficient there), None when no structure was given; noise_cov (6, 6) the robust
    residual covariance; weights: per segment the final robust weights (T,) (0 outside `use`);
    residual_rms (6,) of the weighted fit; consistent (B,) physical consistency; iterations;
    n_samples used; held_joints: per segment the columns of q held still (`hold_still_joints`).
    """

    pi: Array
    pi_prior: Array
    pi_std: Array
    pi_cov: Array
    offset: Array
    prior_std: Array
    info: Array
    directions: Array
    identified: np.ndarray
    share_unidentified: Array
    condition: float | None
    noise_cov: Array
    weights: tuple[Array, ...]
    residual_rms: Array
    consistent: np.ndarray
    iterations: int
    n_samples: int
    held_joints: tuple[tuple[int, ...], ...] = ()

    @property
    def n_identified(self) -> int:
        """Number of parameter combinations the data determine."""
        return int(self.identified.sum())


def body_length_scales(arm: Arm) -> Array:
    """A characteristic size (B,) m of each body: the farthest of its CoM, its links' joint origins
    and its collision primitives from the body frame's origin, at least 5 cm."""
    out = np.full(len(arm.body_link), 0.05)
    for b, i in enumerate(arm.body_link):
        pts = [arm.body_com[b]]
        for k in range(1, len(arm.link_names)):
            if arm.parent[k] == i:
                pts.append(arm.T_parent_link[k][:3, 3])
        for prim in arm.model.links[arm.link_names[i]].collisions:
            pts.append(prim.T_link_prim[:3, 3])
            pts.append(prim.T_link_prim[:3, 3] + max(prim.radius, prim.length / 2))
        out[b] = max(out[b], max(float(np.linalg.norm(v)) for v in pts))
    return out


def prior_scales(arm: Arm, relative: float = 0.5) -> Array:
    """Prior 1-sigma (10 B,) of every parameter: `relative` times a reference mass m_ref (the body's
    mass, at least a tenth of the mean body mass) times its length scale to the power the
    parameter needs (1, ℓ, ℓ²)."""
    n_b = len(arm.body_link)
    ell = body_length_scales(arm)
    m_ref = np.maximum(arm.body_mass, 0.1 * max(arm.total_mass / max(n_b, 1), 1e-3))
    s = np.empty((n_b, N_PARAM))
    s[:, 0] = relative * m_ref
    s[:, 1:4] = (relative * m_ref * ell)[:, None]
    s[:, 4:] = (relative * m_ref * ell**2)[:, None]
    return s.reshape(-1)


def robust_weights(d: Array) -> Array:
    """Weights (T,) for whitened residual norms d (T,): 1 up to ROBUST_FULL, Tukey taper to 0."""
    u = np.clip((d - ROBUST_FULL) / (ROBUST_ZERO - ROBUST_FULL), 0.0, 1.0)
    out: Array = (1.0 - u**2) ** 2
    return out


def structural_basis(
    arm: Arm, scale: Array, gravity_root: Array | None = None, n: int = 400, seed: int = 0
) -> Array:
    """Orthonormal basis (10 B, r) in scaled units of the combinations of π that any motion could
    identify (rich random states: the base parameters), offsets projected out."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(arm.joint_lower), arm.joint_lower, -np.pi)
    hi = np.where(np.isfinite(arm.joint_upper), arm.joint_upper, np.pi)
    q = rng.uniform(lo, hi, size=(n, arm.n_joints))
    qd = rng.uniform(-1.0, 1.0, size=(n, arm.n_joints))
    qdd = rng.uniform(-3.0, 3.0, size=(n, arm.n_joints))
    Y = regressor(arm, q, qd, qdd, gravity_root) * scale
    Y = Y - Y.mean(axis=0)  # a constant is the offset's
    A = Y.reshape(-1, Y.shape[2])
    _, sv, Vt = np.linalg.svd(A, full_matrices=False)
    r = int((sv > 1e-8 * sv[0]).sum()) if sv.size and sv[0] > 0 else 0
    out: Array = Vt[:r].T
    return out


def hold_still_joints(
    segments: list[Segment], min_range: float
) -> tuple[list[Segment], tuple[tuple[int, ...], ...]]:
    """Segments with every joint that moves less than `min_range` over its used samples held at
    its median, with zero velocity and acceleration; and per segment the held joints' columns.

    A still joint's q̇ and q̈ are pure differentiation noise: left in, that noise would pose as
    excitation (and, being noise in the regressor, pull the inertias it multiplies towards zero).
    """
    out: list[Segment] = []
    held: list[tuple[int, ...]] = []
    for sg in segments:
        qu = sg.q[sg.use]
        if qu.shape[0] == 0:
            out.append(sg)
            held.append(())
            continue
        still = np.flatnonzero(np.ptp(qu, axis=0) < min_range)
        if still.size:
            q, qd, qdd = sg.q.copy(), sg.qd.copy(), sg.qdd.copy()
            q[:, still] = np.median(qu[:, still], axis=0)
            qd[:, still] = 0.0
            qdd[:, still] = 0.0
            sg = Segment(q, qd, qdd, sg.wrench, sg.use, sg.name)
        out.append(sg)
        held.append(tuple(int(k) for k in still))
    return out, tuple(held)


def arm_with_pi(arm: Arm, pi: Array) -> Arm:
    """A copy of `arm` whose bodies carry the inertial parameters π (10 B,). A body whose mass is
    not positive cannot be written as (m, c, I_c): ValueError naming it."""
    mass, com, I_c = body_inertials(pi)
    bad = [
        arm.link_names[arm.body_link[b]]
        for b in np.flatnonzero(mass <= 0)
        if np.any(np.asarray(pi).reshape(-1, N_PARAM)[b] != 0)
    ]
    if bad:
        raise ValueError(f"non-positive mass for body {', '.join(bad)}")
    return replace(
        arm, body_mass=mass, body_com=com, body_inertia=0.5 * (I_c + I_c.transpose(0, 2, 1))
    )


class _Blocks:
    """The used samples of every segment in chunks of CHUNK rows: regressor Y (n, 6, P), measured
    wrench (n, 6), rows. Y is kept when all of it fits in 256 MB (60 B doubles per sample), else
    recomputed per chunk and pass: an hour of 1 kHz data would need ~1 GB per body."""

    def __init__(self, arm: Arm, segments: list[Segment], g: Array | None, n_p: int) -> None:
        self.arm, self.segments, self.g = arm, segments, g
        self.idx = [np.flatnonzero(sg.use) for sg in segments]
        self.n_used = int(sum(i.size for i in self.idx))
        self.cache = self.n_used * 6 * n_p * 8 < 256e6
        self.Ys: list[list[Array]] = [[] for _ in segments]
        if self.n_used >= 10 and self.cache:
            for k in range(len(segments)):
                self.Ys[k] = [self._regressor(k, rows) for rows in self._chunks(k)]

    def _chunks(self, k: int) -> list[np.ndarray]:
        ii = self.idx[k]
        return [ii[a : min(a + CHUNK, ii.size)] for a in range(0, ii.size, CHUNK)]

    def _regressor(self, k: int, rows: np.ndarray) -> Array:
        sg = self.segments[k]
        return regressor(self.arm, sg.q[rows], sg.qd[rows], sg.qdd[rows], self.g)

    def of(self, k: int) -> list[tuple[Array, Array, np.ndarray]]:
        """Segment k's chunks: (Y, wrench, rows)."""
        sg = self.segments[k]
        return [
            (self.Ys[k][c] if self.cache else self._regressor(k, rows), sg.wrench[rows], rows)
            for c, rows in enumerate(self._chunks(k))
        ]

    def residuals(self, pi: Array, offset: Array) -> list[Array]:
        """Per segment w - Y π - b_k (n_k, 6) on its used samples."""
        res = []
        for k in range(len(self.segments)):
            parts = [wm - Y @ pi - offset[k] for Y, wm, _ in self.of(k)]
            res.append(np.concatenate(parts) if parts else np.zeros((0, 6)))
        return res


def _normal_equations(
    blocks: _Blocks, weights: list[Array], Lc: Array, pi0: Array, scale: Array
) -> tuple[Array, Array]:
    """H, rhs of the weighted least squares in scaled parameters θ = (δπ / scale, b), rows
    whitened by the residual covariance: cov = Lc Lcᵀ, whitened A_t = Lc⁻¹ A_t."""
    n_p, n_s = pi0.size, len(blocks.segments)
    n_th = n_p + 6 * n_s
    H = np.zeros((n_th, n_th))
    rhs = np.zeros(n_th)
    Li = np.linalg.inv(Lc)
    for k in range(n_s):
        ob = n_p + 6 * k
        pos = 0
        for Y, wm, _ in blocks.of(k):
            sw = np.sqrt(weights[k][pos : pos + Y.shape[0]])
            pos += Y.shape[0]
            A = np.einsum("ij,tjp->tip", Li, Y * scale) * sw[:, None, None]
            r = ((wm - Y @ pi0) @ Li.T) * sw[:, None]  # whitened residual at the prior
            A2 = A.reshape(-1, n_p)
            H[:n_p, :n_p] += A2.T @ A2
            # The offset's whitened design is Li for every sample.
            H[:n_p, ob : ob + 6] += np.einsum("tip,t->pi", A, sw) @ Li
            H[ob : ob + 6, ob : ob + 6] += Li.T @ Li * float((sw**2).sum())
            rhs[:n_p] += A2.T @ r.reshape(-1)
            rhs[ob : ob + 6] += Li.T @ (r * sw[:, None]).sum(axis=0)
    H[n_p:, :n_p] = H[:n_p, n_p:].T
    return H, rhs


@dataclass(frozen=True, eq=False)
class _Step:
    """One solve of the normal equations: information J on π with the offsets marginalised (its
    eigenvalues lam and directions V, descending; ident: the identified ones), the offsets' part
    (Hpb, Hbb_inv), and the new scaled move dz of π and offsets b (n_s, 6)."""

    J: Array
    lam: Array
    V: Array
    ident: np.ndarray
    Hpb: Array
    Hbb_inv: Array
    rhs_b: Array
    dz: Array
    offset: Array

    def offset_for(self, dz: Array) -> Array:
        """The offsets that go with another move dz of π."""
        return (self.Hbb_inv @ (self.rhs_b - self.Hpb.T @ dz)).reshape(self.offset.shape)


def _solve(H: Array, rhs: Array, n_p: int) -> _Step:
    # Information on π with the offsets marginalised (Schur complement).
    Hbb = H[n_p:, n_p:]
    Hpb = H[:n_p, n_p:]
    Hbb_inv: Array = np.asarray(np.linalg.pinv(Hbb), dtype=float)  # none when all are rejected
    J = H[:n_p, :n_p] - Hpb @ Hbb_inv @ Hpb.T
    gp = rhs[:n_p] - Hpb @ Hbb_inv @ rhs[n_p:]
    J = 0.5 * (J + J.T)
    lam, V = np.linalg.eigh(J)
    lam, V = lam[::-1], V[:, ::-1]
    ident = lam >= IDENTIFIED_INFO
    Vi = V[:, ident]
    # The prior adds 1 to every direction's information; unidentified directions do not move.
    dz = Vi @ ((Vi.T @ gp) / (lam[ident] + 1.0))
    db = Hbb_inv @ (rhs[n_p:] - Hpb.T @ dz)
    return _Step(J, lam, V, ident, Hpb, Hbb_inv, rhs[n_p:], dz, db.reshape(-1, 6))


def _score_covariance(
    blocks: _Blocks,
    weights: list[Array],
    Lc: Array,
    pi: Array,
    offset: Array,
    scale: Array,
    G: Array,
    corr_samples: int,
) -> Array:
    """Ω (P, P): the covariance of the scaled scores (offsets profiled out by G), summed over
    blocks of `corr_samples` consecutive samples: errors of the smoothed q̈ in the regressor are
    correlated over the derivative window, and the plain inverse information would understate
    the uncertainty many times."""
    n_p = pi.size
    Om = np.zeros((n_p, n_p))
    Li = np.linalg.inv(Lc)
    for k in range(len(blocks.segments)):
        ob = 6 * k
        pos = 0
        carry = np.zeros(n_p)
        filled = 0
        for Y, wm, _ in blocks.of(k):
            n_c = Y.shape[0]
            wt = weights[k][pos : pos + n_c]
            pos += n_c
            A = np.einsum("ij,tjp->tip", Li, Y * scale)
            r = (wm - Y @ pi - offset[k]) @ Li.T
            sc = np.einsum("tip,ti->tp", A, r) * wt[:, None]
            sc -= (r @ Li * wt[:, None]) @ G[:, ob : ob + 6].T
            # Sum the scores per block, carrying a partial block across chunks.
            start = 0
            while start < n_c:
                take = min(corr_samples - filled, n_c - start)
                carry += sc[start : start + take].sum(axis=0)
                filled += take
                start += take
                if filled == corr_samples:
                    Om += np.outer(carry, carry)
                    carry[:] = 0.0
                    filled = 0
        if filled:
            Om += np.outer(carry, carry)
    return Om


def identify(
    arm: Arm,
    segments: list[Segment],
    *,
    gravity_root: Array | None = None,
    prior_relative: float = 0.5,
    robust: bool = True,
    max_iterations: int = 20,
    tol: float = 1e-3,
    structure: bool = True,
    min_joint_range: float = MIN_JOINT_RANGE,
    corr_samples: int = 1000,
) -> Identification:
    """Fit π and one offset per segment to the segments' contact-free samples.

    Least squares on the whitened residual ``w - Y π - b``, with a Gaussian prior on π at the URDF's
    values (1-sigma `prior_scales`, no prior on the offsets), weighted per sample by `robust_weights`
    of the whitened residual norm (iteratively reweighted; the residual covariance re-estimated
    robustly each iteration), so that contacts the detector missed get no weight. Only the
    directions the data identify (information above IDENTIFIED_INFO times the prior's) are moved;
    the others keep the URDF's values and are reported as unidentified. The uncertainty allows for
    residuals correlated over up to `corr_samples` consecutive samples. Joints that move less than
    `min_joint_range` (rad or m) in a segment are held at their median there (see
    `hold_still_joints`).
    """
    if not segments:
        raise ValueError("identify needs at least one segment")
    segments, held = hold_still_joints(segments, min_joint_range)
    pi0 = pi_from_arm(arm)
    n_p = pi0.size
    n_s = len(segments)
    scale = prior_scales(arm, prior_relative)
    g = None if gravity_root is None else np.asarray(gravity_root, float)
    blocks = _Blocks(arm, segments, g, n_p)
    if blocks.n_used < 10:
        raise ValueError("identify needs at least 10 usable samples")

    weights = [np.ones(i.size) for i in blocks.idx]
    Lc: Array = np.eye(6)
    pi = pi0.copy()
    offset = np.zeros((n_s, 6))
    cov: Array = np.eye(6)
    it = 0
    huber = True
    for it in range(1, max_iterations + 1):
        step = _solve(*_normal_equations(blocks, weights, Lc, pi0, scale), n_p)
        pi_new = pi0 + scale * step.dz
        change = float(np.max(np.abs(pi_new - pi) / scale)) if it > 1 else np.inf
        pi, offset = pi_new, step.offset
        # Residuals, their robust covariance, new weights.
        res = blocks.residuals(pi, offset)
        allr = np.concatenate(res)
        if not robust:
            cov = np.atleast_2d(np.cov(allr, rowvar=False))
            Lc = np.asarray(np.linalg.cholesky(cov), dtype=float)
            if it >= 2:
                break
            continue
        cov = robust_cov(allr)
        Lc = np.asarray(np.linalg.cholesky(cov), dtype=float)
        # Huber weights (never zero) until the fit settles, then the redescending ones: started
        # from a fit that contacts still spoil, a redescending weight could reject good data.
        if huber and (change < HUBER_TOL or it >= HUBER_ITERATIONS):
            huber = False
            change = np.inf
        d = [np.linalg.norm(np.linalg.solve(Lc, r.T), axis=0) for r in res]
        weights = [np.minimum(1.0, ROBUST_FULL / np.maximum(x, 1e-300)) if huber
                   else robust_weights(x) for x in d]  # fmt: skip
        if not huber and change < tol:
            break

    # Covariance of π (scaled): identified directions from the data (a sandwich), the rest the
    # prior's.
    lam, V, ident = step.lam, step.V, step.ident
    Om = _score_covariance(
        blocks, weights, Lc, pi, offset, scale, step.Hpb @ step.Hbb_inv, corr_samples
    )
    Vi = V[:, ident]
    Pi = Vi / (lam[ident] + 1.0)
    cov_z = Pi @ (Vi.T @ Om @ Vi) @ Pi.T + V[:, ~ident] @ V[:, ~ident].T
    cov_z = 0.5 * (cov_z + cov_z.T)
    pi_cov = cov_z * np.outer(scale, scale)
    share = (V[:, ~ident] ** 2).sum(axis=1)
    cond: float | None = None
    if structure:
        B = structural_basis(arm, scale, g)
        if B.shape[1]:
            ev = np.linalg.eigvalsh(B.T @ step.J @ B)
            cond = float(np.sqrt(ev.max() / ev.min())) if ev.min() > 0 else float("inf")
    consistent = physical_consistency(pi)
    if not consistent.all():
        # The data leave the unidentified directions free: use them to make the bodies physical.
        prior_ok = np.flatnonzero(physical_consistency(pi0) & (pi0.reshape(-1, N_PARAM)[:, 0] > 0))
        fixed = make_consistent(pi, V[:, ~ident], scale, prior_ok)
        if fixed is not None:
            pi = fixed
            consistent = physical_consistency(pi)
            # Constant parts of the move (weights on the sensor, on vertical axes) are the offset's.
            offset = step.offset_for((pi - pi0) / scale)
            res = blocks.residuals(pi, offset)
    full_w = []
    for k, sg in enumerate(segments):
        wf = np.zeros(sg.q.shape[0])
        wf[blocks.idx[k]] = weights[k]
        full_w.append(wf)
    wall = np.concatenate(weights)
    allr = np.concatenate(res)
    rms = np.sqrt((wall[:, None] * allr**2).sum(axis=0) / max(wall.sum(), 1e-300))
    return Identification(
        pi=pi,
        pi_prior=pi0,
        pi_std=np.sqrt(np.diag(pi_cov)),
        pi_cov=pi_cov,
        offset=offset,
        prior_std=scale,
        info=lam,
        directions=V,
        identified=ident,
        share_unidentified=share,
        condition=cond,
        noise_cov=cov,
        weights=tuple(full_w),
        residual_rms=rms,
        consistent=consistent,
        iterations=it,
        n_samples=blocks.n_used,
        held_joints=held,
    )


__all__ = [
    "N_PARAM",
    "PARAM_NAMES",
    "PARAM_UNITS",
    "Identification",
    "Segment",
    "arm_with_pi",
    "body_inertials",
    "hold_still_joints",
    "identify",
    "make_consistent",
    "physical_consistency",
    "pi_from_arm",
    "prior_scales",
    "pseudo_inertia",
    "regressor",
    "robust_weights",
    "structural_basis",
]
