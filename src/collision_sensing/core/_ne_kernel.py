"""Compiled Newton-Euler kernels (numba), one pass per sample: the sensor wrench (parallel over
chunks of samples), the joint torques, and forward kinematics.

Same mathematics as `dynamics._chunk_wrench`, `dynamics.joint_torques` and
`kinematics.forward_kinematics` (the numpy paths, kept as the fallback when numba is not installed
and as a cross-check in tests); a compiled loop over samples avoids numpy's per-operation overhead
on 3-vectors, which dominates there (about 10x).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ._jit import AVAILABLE, jit

#: numba itself, put here when `kernel` is compiled (its loop is a numba.prange): not at import.
numba: Any = None

FIXED, REVOLUTE, PRISMATIC = 0, 1, 2
#: The kernels' code of every URDF joint type: the one table the packers use.
JOINT_CODE = {"fixed": FIXED, "revolute": REVOLUTE, "continuous": REVOLUTE, "prismatic": PRISMATIC}


class ArmConsts(NamedTuple):
    """An arm's constants for the kernels, per node (S is node 0; a node's parent comes first).

    parent, jidx (column of q, -1 for none), jtype (`JOINT_CODE`) (L,) int64; Ro (L, 3, 3) and to
    (L, 3) m the fixed rotation and offset from the parent; axis (L, 3) the joint axis in the node's
    frame; K1 = Ro K, K2 = Ro K² (L, 3, 3) with K = skew(axis). Bodies: body (L,) int64 the index
    of node i's body (-1: none); mass (B,) kg; com (B, 3) m in the node's frame; inertia (B, 3, 3)
    kg m² about the CoM (empty for kinematics alone).
    """

    parent: Any
    jidx: Any
    jtype: Any
    Ro: Any
    to: Any
    axis: Any
    K1: Any
    K2: Any
    body: Any
    mass: Any
    com: Any
    inertia: Any


class Work(NamedTuple):
    """One thread's work arrays for `_sample`, per node: R (L, 3, 3), p, w, al, ao, s, F, N (L, 3)."""

    R: Any
    p: Any
    w: Any
    al: Any
    ao: Any
    s: Any
    F: Any
    N: Any


def _sample(
    t: int, c: ArmConsts, g: Any, q: Any, qd: Any, qdd: Any, dyn: bool, work: Work
) -> None:  # pragma: no cover - compiled
    """Forward pass for sample t: per node i >= 1 its pose R[i], p[i], motion w, al, ao and joint
    axis s[i] in S, and the wrench its body needs, F[i] = m (a_c - g), N[i] = c x F + I al + w x I w
    about S's origin (zero without a body; velocities and accelerations zero unless dyn)."""
    parent, jidx, jtype, Ro, to = c.parent, c.jidx, c.jtype, c.Ro, c.to
    axis, K1, K2 = c.axis, c.K1, c.K2
    body, mass, com, inertia = c.body, c.mass, c.com, c.inertia
    R, p, w, al, ao, s, F, N = work.R, work.p, work.w, work.al, work.ao, work.s, work.F, work.N
    n_l = parent.shape[0]
    M = np.empty((3, 3))
    r = np.empty(3)
    for i in range(1, n_l):
        par = parent[i]
        j = jidx[i]
        jt = jtype[i]
        qj = q[t, j] if j >= 0 else 0.0
        # M = R_parent_link(q) = Ro (I + sin q K + (1 - cos q) K^2), with Ro K, Ro K^2 given.
        if jt == REVOLUTE:
            sn = np.sin(qj)
            cs1 = 1.0 - np.cos(qj)
            for a in range(3):
                for b in range(3):
                    M[a, b] = Ro[i, a, b] + sn * K1[i, a, b] + cs1 * K2[i, a, b]
        else:
            for a in range(3):
                for b in range(3):
                    M[a, b] = Ro[i, a, b]
        for a in range(3):
            for b in range(3):
                R[i, a, b] = (
                    R[par, a, 0] * M[0, b] + R[par, a, 1] * M[1, b] + R[par, a, 2] * M[2, b]
                )
            r[a] = R[par, a, 0] * to[i, 0] + R[par, a, 1] * to[i, 1] + R[par, a, 2] * to[i, 2]
        # The joint axis in S (a rotation about it leaves it where it is).
        for a in range(3):
            s[i, a] = R[i, a, 0] * axis[i, 0] + R[i, a, 1] * axis[i, 1] + R[i, a, 2] * axis[i, 2]
        if jt == PRISMATIC:
            for a in range(3):
                r[a] += s[i, a] * qj
        for a in range(3):
            p[i, a] = p[par, a] + r[a]
        if dyn:
            wp0, wp1, wp2 = w[par, 0], w[par, 1], w[par, 2]
            ap0, ap1, ap2 = al[par, 0], al[par, 1], al[par, 2]
            # omega x r, then omega x (omega x r) and alpha x r
            u0 = wp1 * r[2] - wp2 * r[1]
            u1 = wp2 * r[0] - wp0 * r[2]
            u2 = wp0 * r[1] - wp1 * r[0]
            ao[i, 0] = ao[par, 0] + ap1 * r[2] - ap2 * r[1] + wp1 * u2 - wp2 * u1
            ao[i, 1] = ao[par, 1] + ap2 * r[0] - ap0 * r[2] + wp2 * u0 - wp0 * u2
            ao[i, 2] = ao[par, 2] + ap0 * r[1] - ap1 * r[0] + wp0 * u1 - wp1 * u0
            if jt == REVOLUTE:
                dq = qd[t, j]
                ddq = qdd[t, j]
                v0, v1, v2 = s[i, 0] * dq, s[i, 1] * dq, s[i, 2] * dq
                w[i, 0] = wp0 + v0
                w[i, 1] = wp1 + v1
                w[i, 2] = wp2 + v2
                al[i, 0] = ap0 + s[i, 0] * ddq + wp1 * v2 - wp2 * v1
                al[i, 1] = ap1 + s[i, 1] * ddq + wp2 * v0 - wp0 * v2
                al[i, 2] = ap2 + s[i, 2] * ddq + wp0 * v1 - wp1 * v0
            else:
                w[i, 0], w[i, 1], w[i, 2] = wp0, wp1, wp2
                al[i, 0], al[i, 1], al[i, 2] = ap0, ap1, ap2
                if jt == PRISMATIC:
                    dq = qd[t, j]
                    ddq = qdd[t, j]
                    v0, v1, v2 = s[i, 0] * dq, s[i, 1] * dq, s[i, 2] * dq
                    ao[i, 0] += s[i, 0] * ddq + 2.0 * (wp1 * v2 - wp2 * v1)
                    ao[i, 1] += s[i, 1] * ddq + 2.0 * (wp2 * v0 - wp0 * v2)
                    ao[i, 2] += s[i, 2] * ddq + 2.0 * (wp0 * v1 - wp1 * v0)
        b = body[i]
        if b < 0:
            for a in range(3):
                F[i, a] = 0.0
                N[i, a] = 0.0
            continue
        m = mass[b]
        rc0 = R[i, 0, 0] * com[b, 0] + R[i, 0, 1] * com[b, 1] + R[i, 0, 2] * com[b, 2]
        rc1 = R[i, 1, 0] * com[b, 0] + R[i, 1, 1] * com[b, 1] + R[i, 1, 2] * com[b, 2]
        rc2 = R[i, 2, 0] * com[b, 0] + R[i, 2, 1] * com[b, 1] + R[i, 2, 2] * com[b, 2]
        c0, c1, c2 = p[i, 0] + rc0, p[i, 1] + rc1, p[i, 2] + rc2
        f0, f1, f2 = -m * g[0], -m * g[1], -m * g[2]
        h0 = h1 = h2 = 0.0
        if dyn:
            w0, w1, w2 = w[i, 0], w[i, 1], w[i, 2]
            a0, a1, a2 = al[i, 0], al[i, 1], al[i, 2]
            u0 = w1 * rc2 - w2 * rc1
            u1 = w2 * rc0 - w0 * rc2
            u2 = w0 * rc1 - w1 * rc0
            ac0 = ao[i, 0] + a1 * rc2 - a2 * rc1 + w1 * u2 - w2 * u1
            ac1 = ao[i, 1] + a2 * rc0 - a0 * rc2 + w2 * u0 - w0 * u2
            ac2 = ao[i, 2] + a0 * rc1 - a1 * rc0 + w0 * u1 - w1 * u0
            f0 += m * ac0
            f1 += m * ac1
            f2 += m * ac2
            # I_S = R I R^T: work in the link frame.
            wl0 = R[i, 0, 0] * w0 + R[i, 1, 0] * w1 + R[i, 2, 0] * w2
            wl1 = R[i, 0, 1] * w0 + R[i, 1, 1] * w1 + R[i, 2, 1] * w2
            wl2 = R[i, 0, 2] * w0 + R[i, 1, 2] * w1 + R[i, 2, 2] * w2
            al0 = R[i, 0, 0] * a0 + R[i, 1, 0] * a1 + R[i, 2, 0] * a2
            al1 = R[i, 0, 1] * a0 + R[i, 1, 1] * a1 + R[i, 2, 1] * a2
            al2 = R[i, 0, 2] * a0 + R[i, 1, 2] * a1 + R[i, 2, 2] * a2
            Iw0 = inertia[b, 0, 0] * wl0 + inertia[b, 0, 1] * wl1 + inertia[b, 0, 2] * wl2
            Iw1 = inertia[b, 1, 0] * wl0 + inertia[b, 1, 1] * wl1 + inertia[b, 1, 2] * wl2
            Iw2 = inertia[b, 2, 0] * wl0 + inertia[b, 2, 1] * wl1 + inertia[b, 2, 2] * wl2
            hl0 = (
                inertia[b, 0, 0] * al0
                + inertia[b, 0, 1] * al1
                + inertia[b, 0, 2] * al2
                + wl1 * Iw2
                - wl2 * Iw1
            )
            hl1 = (
                inertia[b, 1, 0] * al0
                + inertia[b, 1, 1] * al1
                + inertia[b, 1, 2] * al2
                + wl2 * Iw0
                - wl0 * Iw2
            )
            hl2 = (
                inertia[b, 2, 0] * al0
                + inertia[b, 2, 1] * al1
                + inertia[b, 2, 2] * al2
                + wl0 * Iw1
                - wl1 * Iw0
            )
            h0 = R[i, 0, 0] * hl0 + R[i, 0, 1] * hl1 + R[i, 0, 2] * hl2
            h1 = R[i, 1, 0] * hl0 + R[i, 1, 1] * hl1 + R[i, 1, 2] * hl2
            h2 = R[i, 2, 0] * hl0 + R[i, 2, 1] * hl1 + R[i, 2, 2] * hl2
        F[i, 0], F[i, 1], F[i, 2] = f0, f1, f2
        N[i, 0] = c1 * f2 - c2 * f1 + h0
        N[i, 1] = c2 * f0 - c0 * f2 + h1
        N[i, 2] = c0 * f1 - c1 * f0 + h2


def _scratch(n_l: int) -> Work:  # pragma: no cover - compiled
    """One thread's `Work` over n_l nodes (R the identity at the root)."""
    R = np.zeros((n_l, 3, 3))
    for a in range(3):
        R[0, a, a] = 1.0
    return Work(
        R,
        np.zeros((n_l, 3)),
        np.zeros((n_l, 3)),
        np.zeros((n_l, 3)),
        np.zeros((n_l, 3)),
        np.zeros((n_l, 3)),
        np.zeros((n_l, 3)),
        np.zeros((n_l, 3)),
    )


def _kernel(
    c: ArmConsts, g: Any, q: Any, qd: Any, qdd: Any, dyn: bool, out: Any
) -> None:  # pragma: no cover - compiled
    """The wrench (T, 6) the arm exerts on the sensor: -sum of what its bodies need."""
    n_t = q.shape[0]
    n_l = c.parent.shape[0]
    body, mass, com = c.body, c.mass, c.com
    n_chunks = max(1, min(n_t // 256, 64))
    # the weight of everything rigidly on S (body 0), the same for every sample
    fx0 = fy0 = fz0 = tx0 = ty0 = tz0 = 0.0
    b0 = body[0]
    if b0 >= 0:
        r0, r1, r2 = com[b0, 0], com[b0, 1], com[b0, 2]
        fx0, fy0, fz0 = mass[b0] * g[0], mass[b0] * g[1], mass[b0] * g[2]
        tx0 = r1 * fz0 - r2 * fy0
        ty0 = r2 * fx0 - r0 * fz0
        tz0 = r0 * fy0 - r1 * fx0
    for ch in numba.prange(n_chunks):
        t0 = ch * n_t // n_chunks
        t1 = (ch + 1) * n_t // n_chunks
        work = _scratch_c(n_l)
        F, N = work.F, work.N
        for t in range(t0, t1):
            _sample_c(t, c, g, q, qd, qdd, dyn, work)
            fx, fy, fz, tx, ty, tz = fx0, fy0, fz0, tx0, ty0, tz0
            for i in range(1, n_l):
                fx -= F[i, 0]
                fy -= F[i, 1]
                fz -= F[i, 2]
                tx -= N[i, 0]
                ty -= N[i, 1]
                tz -= N[i, 2]
            out[t, 0] = fx
            out[t, 1] = fy
            out[t, 2] = fz
            out[t, 3] = tx
            out[t, 4] = ty
            out[t, 5] = tz


def _torque_kernel(
    c: ArmConsts, g: Any, q: Any, qd: Any, qdd: Any, out: Any
) -> None:  # pragma: no cover - compiled
    """Inverse dynamics (T, n): each joint's share of the wrenches of the bodies it carries, the
    backward pass summing them from the tips (a node's parent comes before it)."""
    n_l = c.parent.shape[0]
    parent, jidx, jtype = c.parent, c.jidx, c.jtype
    work = _scratch_c(n_l)
    p, s, F, N = work.p, work.s, work.F, work.N
    for t in range(q.shape[0]):
        _sample_c(t, c, g, q, qd, qdd, True, work)
        for i in range(n_l - 1, 0, -1):
            # F, N of node i now hold the sums over its subtree (its children added below)
            f0, f1, f2 = F[i, 0], F[i, 1], F[i, 2]
            if jtype[i] == PRISMATIC:  # a force along the axis
                tau = s[i, 0] * f0 + s[i, 1] * f1 + s[i, 2] * f2
            else:  # the moment about the joint's origin, N - o x F, along the axis
                o0, o1, o2 = p[i, 0], p[i, 1], p[i, 2]
                m0 = N[i, 0] - (o1 * f2 - o2 * f1)
                m1 = N[i, 1] - (o2 * f0 - o0 * f2)
                m2 = N[i, 2] - (o0 * f1 - o1 * f0)
                tau = s[i, 0] * m0 + s[i, 1] * m1 + s[i, 2] * m2
            out[t, jidx[i]] = tau  # every node past S is moved by a joint
            par = parent[i]
            if par > 0:  # S carries nothing a joint needs
                for a in range(3):
                    F[par, a] += F[i, a]
                    N[par, a] += N[i, a]


def _fk_kernel(c: ArmConsts, q: Any, R: Any, p: Any) -> None:  # pragma: no cover - compiled
    """Forward kinematics: every link's R (T, L, 3, 3) and p (T, L, 3) in S, constants per link
    (`kinematics.kernel_links`: S is link 0, a link's parent comes before it)."""
    parent, jidx, jtype, Ro, to = c.parent, c.jidx, c.jtype, c.Ro, c.to
    axis, K1, K2 = c.axis, c.K1, c.K2
    n_l = parent.shape[0]
    M = np.empty((3, 3))
    for t in range(q.shape[0]):
        for a in range(3):
            p[t, 0, a] = 0.0
            for b in range(3):
                R[t, 0, a, b] = 1.0 if a == b else 0.0
        for i in range(1, n_l):
            par = parent[i]
            jt = jtype[i]
            qj = q[t, jidx[i]] if jidx[i] >= 0 else 0.0
            if jt == REVOLUTE:
                sn = np.sin(qj)
                cs1 = 1.0 - np.cos(qj)
                for a in range(3):
                    for b in range(3):
                        M[a, b] = Ro[i, a, b] + sn * K1[i, a, b] + cs1 * K2[i, a, b]
            else:
                for a in range(3):
                    for b in range(3):
                        M[a, b] = Ro[i, a, b]
            for a in range(3):
                for b in range(3):
                    R[t, i, a, b] = (
                        R[t, par, a, 0] * M[0, b]
                        + R[t, par, a, 1] * M[1, b]
                        + R[t, par, a, 2] * M[2, b]
                    )
            for a in range(3):
                r = (
                    R[t, par, a, 0] * to[i, 0]
                    + R[t, par, a, 1] * to[i, 1]
                    + R[t, par, a, 2] * to[i, 2]
                )
                if jt == PRISMATIC:
                    r += (
                        R[t, i, a, 0] * axis[i, 0]
                        + R[t, i, a, 1] * axis[i, 1]
                        + R[t, i, a, 2] * axis[i, 2]
                    ) * qj
                p[t, i, a] = p[t, par, a] + r


if AVAILABLE:
    _sample_c = jit(_sample, fastmath=False, inline="always")
    _scratch_c = jit(_scratch, inline="always")
    kernel: Any = jit(_kernel, parallel=True, fastmath=False)
    # Joint torques and poses run on the contact samples only (tens of thousands): one thread is
    # as fast there, and parallel loops take seconds longer to compile on the first run.
    torque_kernel: Any = jit(_torque_kernel, fastmath=False)
    fk_kernel: Any = jit(_fk_kernel, fastmath=False)
else:  # pragma: no cover - exercised only without numba
    kernel = None
    torque_kernel = None
    fk_kernel = None
