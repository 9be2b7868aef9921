"""Compiled arithmetic of the closed-loop integrator's per-step work (the Pinocchio calls stay in
Python): RK4 stage inputs with the drive's friction, the step's result, Hermite interpolation of a
step, and a contact's spatial force in its joint frame. Small vectors (n <= ~10): one compiled call
replaces a chain of small NumPy operations, whose overhead dominates at this size.

fp: friction parameters (5, n): Coulomb, viscous, ripple amplitude, ripple phase, and in row 4
[0] the Stribeck velocity and [1] the ripple cycles per radian.
"""

from __future__ import annotations

import math

import numpy as np

from ..core._jit import jit
from ..core.types import Array


@jit
def friction(q: Array, v: Array, fp: Array) -> Array:  # pragma: no cover - compiled
    """Motor-side friction torque (n,) at (q, v)."""
    n = q.shape[0]
    out = np.empty(n)
    vs, cyc = fp[4, 0], fp[4, 1]
    for i in range(n):
        out[i] = (
            fp[0, i] * math.tanh(v[i] / vs)
            + fp[1, i] * v[i]
            + fp[2, i] * math.sin(cyc * q[i] + fp[3, i])
        )
    return out


@jit
def stage(
    q: Array, v: Array, dq: Array, dv: Array, s: float, tau: Array, fp: Array
) -> tuple[Array, Array, Array]:  # pragma: no cover - compiled
    """(q + s·dq, v + s·dv, tau − friction there): an RK4 stage's state and net joint torque."""
    n = q.shape[0]
    qs = np.empty(n)
    vs_ = np.empty(n)
    for i in range(n):
        qs[i] = q[i] + s * dq[i]
        vs_[i] = v[i] + s * dv[i]
    fr = friction(qs, vs_, fp)
    net = np.empty(n)
    for i in range(n):
        net[i] = tau[i] - fr[i]
    return qs, vs_, net


@jit
def rk4_end(
    q: Array, v: Array, a1: Array, a2: Array, a3: Array, a4: Array, h: float
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """The RK4 step's end state (q, v) from the four stage accelerations."""
    n = q.shape[0]
    q1 = np.empty(n)
    v1 = np.empty(n)
    for i in range(n):
        q1[i] = q[i] + h * v[i] + (h * h / 6.0) * (a1[i] + a2[i] + a3[i])
        v1[i] = v[i] + (h / 6.0) * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
    return q1, v1


@jit
def hermite(
    q0: Array, v0: Array, q1: Array, v1: Array, u: float, h: float, tau: Array, fp: Array
) -> tuple[Array, Array, Array, Array]:  # pragma: no cover - compiled
    """State at fraction u of a step of length h (cubic Hermite on (q, v) at both ends), the
    net torque tau − friction there, and the friction: (q, v, net, friction)."""
    n = q0.shape[0]
    u2 = u * u
    u3 = u2 * u
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
    d00, d10, d01, d11 = (
        (6 * u2 - 6 * u) / h,
        3 * u2 - 4 * u + 1,
        (6 * u - 6 * u2) / h,
        3 * u2 - 2 * u,
    )
    qs = np.empty(n)
    vs_ = np.empty(n)
    for i in range(n):
        qs[i] = h00 * q0[i] + h10 * h * v0[i] + h01 * q1[i] + h11 * h * v1[i]
        vs_[i] = d00 * q0[i] + d10 * v0[i] + d01 * q1[i] + d11 * v1[i]
    fr = friction(qs, vs_, fp)
    net = np.empty(n)
    for i in range(n):
        net[i] = tau[i] - fr[i]
    return qs, vs_, net, fr


@jit
def joint_force(R: Array, f_s: Array, pt: Array) -> Array:  # pragma: no cover - compiled
    """Spatial force (6,) (linear, angular about the joint origin) in a joint frame of rotation
    R (world <- joint) of the force f_s (3,) in the world applied at pt (3,) in the joint frame."""
    out = np.empty(6)
    for i in range(3):
        out[i] = R[0, i] * f_s[0] + R[1, i] * f_s[1] + R[2, i] * f_s[2]
    out[3] = pt[1] * out[2] - pt[2] * out[1]
    out[4] = pt[2] * out[0] - pt[0] * out[2]
    out[5] = pt[0] * out[1] - pt[1] * out[0]
    return out


@jit
def stage_into(
    q: Array, v: Array, dq: Array, dv: Array, s: float, tau: Array, fp: Array, out: Array
) -> None:  # pragma: no cover - compiled
    """`stage` written into out (3, n): rows q + s·dq, v + s·dv, tau − friction there. dq may be
    out[1] (each element is read before it is overwritten)."""
    n = q.shape[0]
    vs, cyc = fp[4, 0], fp[4, 1]
    for i in range(n):
        qi = q[i] + s * dq[i]
        vi = v[i] + s * dv[i]
        out[0, i] = qi
        out[1, i] = vi
        out[2, i] = tau[i] - (
            fp[0, i] * math.tanh(vi / vs) + fp[1, i] * vi + fp[2, i] * math.sin(cyc * qi + fp[3, i])
        )


@jit
def rk4_into(
    q: Array, v: Array, a1: Array, a2: Array, a3: Array, a4: Array, h: float, out: Array
) -> None:  # pragma: no cover - compiled
    """`rk4_end` written into out (2, n): rows q, v at the step's end."""
    for i in range(q.shape[0]):
        out[0, i] = q[i] + h * v[i] + (h * h / 6.0) * (a1[i] + a2[i] + a3[i])
        out[1, i] = v[i] + (h / 6.0) * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
