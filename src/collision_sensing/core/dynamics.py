"""Gravity and Newton-Euler compensation: the wrench the arm itself exerts on the base sensor.

    w_gravity  = sum_i (m_i g_S, r_i x m_i g_S)
    w_dynamics = -sum_i (m_i a_i, r_i x m_i a_i + I_i alpha_i + omega_i x I_i omega_i)

(METHOD.md section 2), in the sensor frame S, torque about S's origin, vectorised over samples and
computed in chunks that stay in cache. Wrenches are (T, 6): force N then torque N m.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import _ne_kernel
from .kinematics import (
    _apply_const,
    _compose_const,
    check_q,
    joint_frame_rotations,
    joint_wrench_map,
    pack_frames,
    support_mask,
    wrench_joint_torques,
)
from .model import Arm, fold_mimic, follow_mimic
from .transforms import cross
from .types import Array

#: Default gravity in the URDF root frame, m/s².
GRAVITY_ROOT: Array = np.array([0.0, 0.0, -9.81])
#: Samples per chunk: small enough for the working set to stay in cache, large enough for numpy.
CHUNK = 4096
#: Use the compiled kernel when numba is installed (False forces the numpy path, e.g. in tests).
USE_KERNEL = True


@lru_cache(maxsize=32)
def kernel_nodes(arm: Arm) -> _ne_kernel.ArmConsts:
    """The arm's constants for the compiled dynamics kernels, fixed joints folded away.

    Kernel nodes are S (node 0) and the links moved by a joint; a fixed link becomes part of the
    nearest such node (its transform pre-composed), and everything rigidly on S becomes one body at
    node 0, whose wrench is its weight alone.
    """
    n_l = len(arm.link_names)
    node_of = [0] * n_l
    T_node_link = [np.eye(4)] * n_l
    nodes = [0]
    for i in range(1, n_l):
        if arm.joint_index[i] >= 0:
            node_of[i] = len(nodes)
            nodes.append(i)
        else:
            node_of[i] = node_of[arm.parent[i]]
            T_node_link[i] = T_node_link[arm.parent[i]] @ arm.T_parent_link[i]
    n_n = len(nodes)
    parents = [0] + [node_of[arm.parent[i]] for i in nodes[1:]]
    T_parent = [np.eye(4)] + [T_node_link[arm.parent[i]] @ arm.T_parent_link[i] for i in nodes[1:]]
    frames = pack_frames(arm, nodes, parents, T_parent)
    # Bodies: one per moving node (as in Arm), plus the ground body merged into node 0.
    body = -np.ones(n_n, dtype=np.int64)
    mass: list[float] = []
    com: list[Array] = []
    inertia: list[Array] = []
    m0, first0 = 0.0, np.zeros(3)
    for b, li in enumerate(arm.body_link):
        if arm.body_mass[b] == 0.0 and not arm.body_inertia[b].any():
            continue
        if arm.joint_index[li] >= 0:
            body[node_of[li]] = len(mass)
            mass.append(float(arm.body_mass[b]))
            com.append(arm.body_com[b])
            inertia.append(arm.body_inertia[b])
        else:  # rigidly on S: only its weight acts, at its CoM in S
            T = T_node_link[li]
            m0 += arm.body_mass[b]
            first0 += arm.body_mass[b] * (T[:3, :3] @ arm.body_com[b] + T[:3, 3])
    if m0 > 0.0:
        body[0] = len(mass)
        mass.append(m0)
        com.append(first0 / m0)
        inertia.append(np.zeros((3, 3)))
    return _ne_kernel.ArmConsts(
        *frames,
        body=body,
        mass=np.array(mass, dtype=float),
        com=np.array(com, dtype=float).reshape(-1, 3),
        inertia=np.array(inertia, dtype=float).reshape(-1, 3, 3),
    )


@dataclass(frozen=True, eq=False)
class LinkMotion:
    """Every link's pose and motion in S for T samples (lists indexed like `Arm.link_names`).

    R (T, 3, 3), p (T, 3) m: the link frame; w (T, 3) rad/s, al (T, 3) rad/s²: its angular velocity
    and acceleration; ao (T, 3) m/s²: the acceleration of its origin; z, o (T, n, 3): every movable
    joint's axis and origin. S is fixed to the ground, so these are inertial quantities.
    """

    R: list[Array]
    p: list[Array]
    w: list[Array]
    al: list[Array]
    ao: list[Array]
    z: Array
    o: Array


def link_motion(arm: Arm, q: Array, qd: Array | None, qdd: Array | None) -> LinkMotion:
    """The forward (velocity and acceleration) pass of Newton-Euler, vectorised over samples.

    qd or qdd None: the arm held still (zero velocities and accelerations).
    """
    n_t = q.shape[0]
    n_l = len(arm.link_names)
    zero = np.zeros((n_t, 3))
    R: list[Array] = [np.broadcast_to(np.eye(3), (n_t, 3, 3))] * n_l
    p: list[Array] = [zero] * n_l
    w: list[Array] = [zero] * n_l
    al: list[Array] = [zero] * n_l
    ao: list[Array] = [zero] * n_l
    z = np.zeros((n_t, arm.n_joints, 3))
    o = np.zeros((n_t, arm.n_joints, 3))
    dyn = qd is not None and qdd is not None
    for i in range(1, n_l):
        par = arm.parent[i]
        To = arm.T_parent_link[i]
        Rp = np.ascontiguousarray(R[par])
        A = _compose_const(Rp, To[:3, :3])
        r = _apply_const(Rp, To[:3, 3])
        j = arm.joint_index[i]
        jt = arm.joint_type[i]
        R[i] = joint_frame_rotations(arm, i, A, q[:, j]) if j >= 0 else A
        s = _apply_const(A, arm.axis[i])  # the joint axis in S (a rotation about it keeps it)
        if jt == "prismatic":
            r = r + s * q[:, j : j + 1]
        p[i] = p[par] + r
        if j >= 0:
            z[:, j], o[:, j] = s, p[i]
        if not dyn:
            continue
        assert qd is not None and qdd is not None
        wp, alp = w[par], al[par]
        a_i = ao[par] + cross(alp, r) + cross(wp, cross(wp, r))
        if j >= 0 and jt != "prismatic":
            sqd = s * qd[:, j : j + 1]
            w[i] = wp + sqd
            al[i] = alp + s * qdd[:, j : j + 1] + cross(wp, sqd)
        else:
            w[i], al[i] = wp, alp
            if jt == "prismatic":
                a_i = a_i + s * qdd[:, j : j + 1] + 2.0 * cross(wp, s * qd[:, j : j + 1])
        ao[i] = a_i
    return LinkMotion(R, p, w, al, ao, z, o)


def _body_wrenches(
    arm: Arm, q: Array, qd: Array | None, qdd: Array | None, g_s: Array
) -> tuple[Array, Array, Array, Array]:
    """Per body the wrench its motion and weight need, about S's origin, in S: (F, N) each (T, B, 3).

    F_b = m_b (a_b - g), N_b = c_b x F_b + I_b alpha_b + omega_b x I_b omega_b (zero velocities and
    accelerations when qd or qdd is None). Also every movable joint's axis z and origin o (T, n, 3).
    The arm exerts -sum_b (F_b, N_b) on the sensor.
    """
    n_t = q.shape[0]
    n_b = len(arm.body_link)
    mo = link_motion(arm, q, qd, qdd)
    dyn = qd is not None and qdd is not None
    F = np.zeros((n_t, n_b, 3))
    N = np.zeros((n_t, n_b, 3))
    for b, i in enumerate(arm.body_link):
        if arm.body_mass[b] == 0.0 and not arm.body_inertia[b].any():
            continue
        m = arm.body_mass[b]
        Ri = mo.R[i]
        rc = _apply_const(np.ascontiguousarray(Ri), arm.body_com[b])
        c = mo.p[i] + rc
        if dyn:
            wi, ali = mo.w[i], mo.al[i]
            ac = mo.ao[i] + cross(ali, rc) + cross(wi, cross(wi, rc))
            f = m * (ac - g_s)
            # I_S v = R I R^T v, evaluated in the link frame.
            Ib = arm.body_inertia[b]
            wl = np.einsum("tji,tj->ti", Ri, wi)
            alpha_l = np.einsum("tji,tj->ti", Ri, ali)
            hl = alpha_l @ Ib.T + cross(wl, wl @ Ib.T)
            N[:, b] = cross(c, f) + np.einsum("tij,tj->ti", Ri, hl)
        else:
            f = np.broadcast_to(-m * g_s, (n_t, 3)).copy()
            N[:, b] = cross(c, f)
        F[:, b] = f
    return F, N, mo.z, mo.o


def _chunk_wrench(arm: Arm, q: Array, qd: Array | None, qdd: Array | None, g_s: Array) -> Array:
    F, N, _, _ = _body_wrenches(arm, q, qd, qdd, g_s)
    out = np.empty((q.shape[0], 6))
    out[:, :3] = -F.sum(axis=1)
    out[:, 3:] = -N.sum(axis=1)
    return out


@lru_cache(maxsize=32)
def _joint_bodies(arm: Arm) -> tuple[tuple[int, ...], ...]:
    """For each movable joint, the bodies it carries (those distal to it)."""
    out = []
    for li in arm.joint_link:
        out.append(tuple(b for b, bl in enumerate(arm.body_link) if li in arm.ancestors(bl)))
    return tuple(out)


def joint_torques(
    arm: Arm,
    q: Array,
    qd: Array,
    qdd: Array,
    gravity_root: Array | None = None,
    *,
    chunk: int = CHUNK,
) -> Array:
    """Inverse dynamics: the torque (force for a prismatic joint) every movable joint must supply,
    (T, n) N m or N, for the contact-free arm in state (q, qd, qdd) (T, n) with its base fixed.
    Mimic joints follow their leaders (their columns of q are ignored) and the leader supplies
    the pair's torque (`model.fold_mimic`); a mimic joint's own column is 0.

    tau_k = z_k . sum over the bodies b it carries of (N_b - o_k x F_b). A contact force p at c on a
    link adds -z_k . ((c - o_k) x p) to every joint k that carries that link (see
    `contact_joint_torques`). Computed by the compiled kernel (a backward pass summing the body
    wrenches from the tips) when numba is installed, else by numpy in chunks of `chunk` samples.
    """
    q, qd_, qdd_ = follow_mimic(arm, check_q(arm, q), check_q(arm, qd, "qd"),
                                check_q(arm, qdd, "qdd"))
    assert qd_ is not None and qdd_ is not None
    qd, qdd = qd_, qdd_
    g_s = arm.gravity_in_sensor(GRAVITY_ROOT if gravity_root is None else gravity_root)
    out = np.zeros((q.shape[0], arm.n_joints))
    if USE_KERNEL and _ne_kernel.torque_kernel is not None:
        _ne_kernel.torque_kernel(kernel_nodes(arm), g_s, q, qd, qdd, out)
        return fold_mimic(arm, out)
    carried = _joint_bodies(arm)
    for s in range(0, q.shape[0], chunk):
        e = min(s + chunk, q.shape[0])
        F, N, z, o = _body_wrenches(arm, q[s:e], qd[s:e], qdd[s:e], g_s)
        for k, bodies in enumerate(carried):
            if not bodies:
                continue
            Fk = F[:, list(bodies)].sum(axis=1)
            Nk = N[:, list(bodies)].sum(axis=1)
            if arm.joint_type[arm.joint_link[k]] == "prismatic":  # a force along the axis
                out[s:e, k] = np.einsum("ti,ti->t", z[:, k], Fk)
            else:
                out[s:e, k] = np.einsum("ti,ti->t", z[:, k], Nk - cross(o[:, k], Fk))
    return fold_mimic(arm, out)


def _run(
    arm: Arm, q: Array, qd: Array | None, qdd: Array | None, gravity_root: Array | None, chunk: int
) -> Array:
    q = check_q(arm, q)
    if qd is not None:
        qd = check_q(arm, qd, "qd")
    if qdd is not None:
        qdd = check_q(arm, qdd, "qdd")
    q, qd, qdd = follow_mimic(arm, q, qd, qdd)
    g_s = arm.gravity_in_sensor(GRAVITY_ROOT if gravity_root is None else gravity_root)
    out = np.empty((q.shape[0], 6))
    if USE_KERNEL and _ne_kernel.kernel is not None:
        dyn = qd is not None and qdd is not None
        _ne_kernel.kernel(
            kernel_nodes(arm), g_s, q, q if qd is None else qd, q if qdd is None else qdd, dyn, out
        )
        return out
    for s in range(0, q.shape[0], chunk):
        e = min(s + chunk, q.shape[0])
        out[s:e] = _chunk_wrench(
            arm, q[s:e], None if qd is None else qd[s:e], None if qdd is None else qdd[s:e], g_s
        )
    return out


def gravity_wrench(
    arm: Arm, q: Array, gravity_root: Array | None = None, *, chunk: int = CHUNK
) -> Array:
    """w_gravity (T, 6) in S for joint positions q (T, n); gravity (3,) m/s² in the URDF root frame."""
    return _run(arm, q, None, None, gravity_root, chunk)


def sensor_wrench(
    arm: Arm,
    q: Array,
    qd: Array,
    qdd: Array,
    gravity_root: Array | None = None,
    *,
    chunk: int = CHUNK,
) -> Array:
    """w_gravity + w_dynamics (T, 6) in S: what the contact-free arm exerts on the sensor.

    q (T, n) rad or m, qd (T, n) per s, qdd (T, n) per s², gravity (3,) m/s² in the URDF root frame
    (default -9.81 along its z).
    """
    return _run(arm, q, qd, qdd, gravity_root, chunk)


def dynamics_wrench(arm: Arm, q: Array, qd: Array, qdd: Array, *, chunk: int = CHUNK) -> Array:
    """w_dynamics (T, 6) in S alone (gravity excluded)."""
    return _run(arm, q, qd, qdd, np.zeros(3), chunk)


def contact_wrench(point: Array, force: Array) -> Array:
    """h(c, p) = (p, c x p): the wrench (N, 6) on the sensor of point forces p (N, 3) N at c (N, 3) m."""
    point = np.atleast_2d(np.asarray(point, dtype=float))
    force = np.atleast_2d(np.asarray(force, dtype=float))
    out = np.empty((max(point.shape[0], force.shape[0]), 6))
    out[:, :3] = force
    cross(point, force, out=out[:, 3:])
    return out


def contact_joint_torques(
    arm: Arm, z: Array, o: Array, link: Array, point: Array, force: Array
) -> Array:
    """External joint torques of point contacts, J_kᵀ p for every joint k that carries the
    contact's link (z_k · ((c − o_k) × p) for a revolute joint, z_k · p for a prismatic one), 0 for
    the others, shape (T, n) N m (N for a prismatic joint).

    z, o (T, n, 3) joint axes and origins in S (from `kinematics.joint_axes`); link (T,) indices
    into `arm.link_names` (-1: no contact); point c and force p (T, 3) in S, m and N. The motors
    answer with the opposite torque: a contact changes the measured joint torques by -tau.
    """
    link = np.asarray(link, dtype=np.int64)
    tau = wrench_joint_torques(joint_wrench_map(arm, z, o), contact_wrench(point, force))
    carries = support_mask(arm)[np.clip(link, 0, None)] & (link >= 0)[:, None]
    return np.where(carries, tau, 0.0)
