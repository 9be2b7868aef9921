"""Contact localisation from the external wrench: the front end of METHOD.md 4.

`localize` takes T compensated wrench samples, each with its own arm pose, and returns a
`ContactEstimate`. The front end: line of action (force constraint), its entry points on every link
(geometric and normal-vector constraints), and link disambiguation by joint torques or joint jumps
(current-mutation constraint). The contact is then solved on the chosen link by ``solver="wls"`` or
``solver="paper"`` (`solvers`), on the structure-of-arrays algebra of `soa`.
"""

from __future__ import annotations

from typing import Literal, cast

import numpy as np

from ..errors import LocalizationError
from .kinematics import (
    LinkPoses,
    joint_axes,
    joint_wrench_map,
    support_mask,
    wrench_joint_torques,
)
from .model import Arm
from .soa import chol, chol_solve_lower
from .solvers import TWO_SIGMA_P, equivalent_sigma, solve_paper, solve_wls, whitener
from .surfaces import ArmSurfaces, arm_surfaces, line_hits, nearest_to_line
from .transforms import cross
from .types import Array, BoolArray, ContactEstimate, IntArray

Solver = Literal["wls", "paper"]


#: Default sensor noise (a small 6-axis F/T sensor): σ_f in N, σ_τ in N m, per axis.
DEFAULT_SIGMA_FORCE_N = 0.05
DEFAULT_SIGMA_TORQUE_NM = 0.002


def default_wrench_cov(
    sigma_force_n: float = DEFAULT_SIGMA_FORCE_N, sigma_torque_nm: float = DEFAULT_SIGMA_TORQUE_NM
) -> Array:
    """Diagonal sensor noise covariance (6, 6) in N², N² m² for independent per-axis noise."""
    return np.diag([sigma_force_n**2] * 3 + [sigma_torque_nm**2] * 3)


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


def predicted_joint_torques(arm: Arm, poses: LinkPoses, wrench: Array) -> tuple[Array, Array]:
    """Joint torques a contact on the line of action would cause, if every joint supported it.

    m = G w (T, n) (N m, N for a prismatic joint) with G (T, n, 6) from `joint_wrench_map`: for a
    revolute joint m_k = z_kᵀ((c − o_k) × p) = z_kᵀ(τ − o_k × f), the same for every point c of
    the line; for a prismatic one the force along its axis. The prediction for a candidate on link
    i is m masked to the joints supporting i. G = dm/dw also gives the prediction's covariance
    G Σ Gᵀ.
    """
    z, o = joint_axes(arm, poses)
    G = joint_wrench_map(arm, z, o)
    return wrench_joint_torques(G, wrench), G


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
            f"no link above '{arm.sensor_link}' has <collision> geometry (sphere, cylinder, box, mesh):"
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
    Jacobian of the prediction m = G w with respect to the wrench (`predicted_joint_torques`)."""
    n_t, n_l, n_j = w.shape[0], len(arm.link_names), arm.n_joints
    mask = support_mask(arm)
    m_all, G_all = predicted_joint_torques(arm, poses, w)
    m = [m_all[:, k] for k in range(n_j)]
    G = [[G_all[:, k, i] for i in range(6)] for k in range(n_j)]  # G[k] = 6 entries of dm_k/dw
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
        y = chol_solve_lower(chol(S), r)
        out[:, li] = sum(v * v for v in y)
    return out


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
    W = whitener(covm)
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
