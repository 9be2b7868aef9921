"""Forward kinematics of the arm above the sensor, vectorised over samples, in the sensor frame S.

Poses are returned as rotations ``R_S_link`` (T, L, 3, 3) and origins ``p_S_link`` (T, L, 3) in metres,
link index as in `Arm.link_names` (index 0 is S itself).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import DataError
from . import _ne_kernel
from .model import Arm, fold_mimic, follow_mimic
from .transforms import cross, skew
from .types import Array, BoolArray

#: Use the compiled kernel when numba is installed (False forces the numpy path, e.g. in tests).
USE_KERNEL = True


@dataclass(frozen=True, eq=False)
class LinkPoses:
    """Every link's pose in S for T samples: R (T, L, 3, 3), p (T, L, 3) m."""

    R: Array
    p: Array

    def T(self, link: int) -> Array:
        """Homogeneous transforms S-from-link (T, 4, 4) of one link."""
        n = self.R.shape[0]
        out = np.zeros((n, 4, 4))
        out[:, :3, :3] = self.R[:, link]
        out[:, :3, 3] = self.p[:, link]
        out[:, 3, 3] = 1.0
        return out


def check_q(arm: Arm, q: Array, name: str = "q") -> Array:
    """q as float64 (T, n); a DataError naming the expected and actual shape otherwise."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != arm.n_joints:
        raise DataError(
            f"{name} has shape {q.shape}; the arm above '{arm.sensor_link}' needs (T, {arm.n_joints}) "
            f"for joints {', '.join(arm.joint_names)}."
        )
    return q


def _compose_const(A: Array, B: Array) -> Array:
    """Stacked rotations (T, 3, 3) times one constant matrix (3, 3) as a single GEMM."""
    return (A.reshape(-1, 3) @ B).reshape(A.shape)


def _apply_const(A: Array, v: Array) -> Array:
    """Stacked rotations (T, 3, 3) applied to one constant vector (3,), shape (T, 3)."""
    return (A.reshape(-1, 3) @ v).reshape(A.shape[:-1])


def joint_frame_rotations(arm: Arm, i: int, A: Array, qi: Array) -> Array:
    """R_S_link for link i given A = R_S_parent R_parent_joint (T, 3, 3) and its joint value (T,)."""
    if arm.joint_type[i] in ("revolute", "continuous"):
        K = skew(arm.axis[i])
        s = np.sin(qi)[:, None, None]
        c = (1.0 - np.cos(qi))[:, None, None]
        return A + s * _compose_const(A, K) + c * _compose_const(A, K @ K)
    return A


#: parent, jidx, jtype, Ro, to, axis, K1, K2 of `_ne_kernel.ArmConsts`.
FrameConsts = tuple[np.ndarray, np.ndarray, np.ndarray, Array, Array, Array, np.ndarray, np.ndarray]


def pack_frames(
    arm: Arm, links: list[int], parents: list[int], T_parent: list[Array]
) -> FrameConsts:
    """The frame constants of `_ne_kernel.ArmConsts` for kernel nodes: node 0 is S, node k >= 1 is
    link ``links[k]`` of the arm, child of node ``parents[k]`` < k through ``T_parent[k]`` (4, 4).

    Returns parent, jidx, jtype (codes of `_ne_kernel.JOINT_CODE`), Ro, to, axis, K1 = Ro K and
    K2 = Ro K² (K = skew(axis)), arrays over the nodes.
    """
    n_n = len(links)
    parent = np.zeros(n_n, dtype=np.int64)
    jidx = -np.ones(n_n, dtype=np.int64)
    jtype = np.zeros(n_n, dtype=np.int64)
    Ro = np.zeros((n_n, 3, 3))
    to = np.zeros((n_n, 3))
    axis = np.zeros((n_n, 3))
    K = np.zeros((n_n, 3, 3))
    for k in range(1, n_n):
        i = links[k]
        parent[k] = parents[k]
        jidx[k] = arm.joint_index[i]
        jtype[k] = _ne_kernel.JOINT_CODE[arm.joint_type[i]] if jidx[k] >= 0 else _ne_kernel.FIXED
        Ro[k], to[k], axis[k] = T_parent[k][:3, :3], T_parent[k][:3, 3], arm.axis[i]
        K[k] = skew(arm.axis[i])
    K1 = np.einsum("lij,ljk->lik", Ro, K)
    return parent, jidx, jtype, Ro, to, axis, K1, np.einsum("lij,ljk->lik", K1, K)


@lru_cache(maxsize=32)
def kernel_links(arm: Arm) -> _ne_kernel.ArmConsts:
    """Every link's constants for `_ne_kernel.fk_kernel` (nodes = links, no bodies)."""
    n_l = len(arm.link_names)
    frames = pack_frames(arm, list(range(n_l)), list(arm.parent), list(arm.T_parent_link))
    return _ne_kernel.ArmConsts(
        *frames,
        body=-np.ones(n_l, dtype=np.int64),
        mass=np.zeros(0),
        com=np.zeros((0, 3)),
        inertia=np.zeros((0, 3, 3)),
    )


def forward_kinematics(arm: Arm, q: Array) -> LinkPoses:
    """Pose of every link above the sensor, in S, for joint positions q (T, n) rad or m."""
    q = follow_mimic(arm, check_q(arm, q))[0]  # mimic joints follow their leaders
    n_t, n_l = q.shape[0], len(arm.link_names)
    R = np.empty((n_t, n_l, 3, 3))
    p = np.empty((n_t, n_l, 3))
    if USE_KERNEL and _ne_kernel.fk_kernel is not None:
        _ne_kernel.fk_kernel(kernel_links(arm), q, R, p)
        return LinkPoses(R, p)
    R[:, 0] = np.eye(3)
    p[:, 0] = 0.0
    for i in range(1, n_l):
        par = arm.parent[i]
        To = arm.T_parent_link[i]
        A = _compose_const(R[:, par], To[:3, :3])
        pi = p[:, par] + _apply_const(R[:, par], To[:3, 3])
        j = arm.joint_index[i]
        if j >= 0:
            R[:, i] = joint_frame_rotations(arm, i, A, q[:, j])
            if arm.joint_type[i] == "prismatic":
                pi = pi + _apply_const(A, arm.axis[i]) * q[:, j : j + 1]
        else:
            R[:, i] = A
        p[:, i] = pi
    return LinkPoses(R, p)


def joint_axes(arm: Arm, poses: LinkPoses) -> tuple[Array, Array]:
    """Every movable joint's unit axis z_k (T, n, 3) and origin o_k (T, n, 3) m, in S."""
    n_t = poses.R.shape[0]
    z = np.empty((n_t, arm.n_joints, 3))
    o = np.empty((n_t, arm.n_joints, 3))
    for k, i in enumerate(arm.joint_link):
        z[:, k] = _apply_const(poses.R[:, i], arm.axis[i])
        o[:, k] = poses.p[:, i]
    return z, o


def support_mask(arm: Arm) -> BoolArray:
    """(L, n) bool: joint k supports link i (is on the path from the sensor to it)."""
    mask = np.zeros((len(arm.link_names), arm.n_joints), dtype=bool)
    for i in range(len(arm.link_names)):
        mask[i, arm.joints_supporting(i)] = True
    return fold_mimic(arm, mask)  # a mimic joint's links load its leader


def joint_wrench_map(arm: Arm, z: Array, o: Array) -> Array:
    """G (T, n, 6): joint k's torque (N m; N for a prismatic joint) from a wrench w = (f, τ) (N, N m
    about S's origin, in S) on a body joint k carries, τ_k = G_k · w (the transposed Jacobian).

    Revolute: τ_k = z_kᵀ(τ − o_k × f), so G_k = (−z_k × o_k, z_k); prismatic: the force along the
    axis, G_k = (z_k, 0). z, o (T, n, 3) the joint axes and origins in S (`joint_axes`).
    """
    G = np.empty((*z.shape[:-1], 6))
    G[..., :3] = -cross(z, o)
    G[..., 3:] = z
    for k, li in enumerate(arm.joint_link):
        if arm.joint_type[li] == "prismatic":
            G[:, k, :3] = z[:, k]
            G[:, k, 3:] = 0.0
    return fold_mimic(arm, G, axis=-2)  # the leader drives a mimic pair (virtual work)


def wrench_joint_torques(G: Array, wrench: Array) -> Array:
    """τ (T, n) = G w per sample: the joint torques of wrenches (T, 6) through `joint_wrench_map`
    G (T, n, 6) (every joint loaded; mask with `support_mask` for a contact on one link)."""
    w = wrench[:, None, :]
    return np.asarray(sum(G[..., 3 + i] * w[..., 3 + i] + G[..., i] * w[..., i] for i in range(3)))


def com_positions(arm: Arm, poses: LinkPoses) -> Array:
    """Centre of mass of every body (T, B, 3) m, in S."""
    n_t = poses.R.shape[0]
    out = np.empty((n_t, len(arm.body_link), 3))
    for b, i in enumerate(arm.body_link):
        out[:, b] = poses.p[:, i] + _apply_const(poses.R[:, i], arm.body_com[b])
    return out
