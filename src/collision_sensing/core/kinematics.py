"""Forward kinematics of the arm above the sensor, vectorised over samples, in the sensor frame S.

Poses are returned as rotations ``R_S_link`` (T, L, 3, 3) and origins ``p_S_link`` (T, L, 3) in metres,
link index as in `Arm.link_names` (index 0 is S itself).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError
from .model import Arm
from .transforms import Array, skew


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


def forward_kinematics(arm: Arm, q: Array) -> LinkPoses:
    """Pose of every link above the sensor, in S, for joint positions q (T, n) rad or m."""
    q = check_q(arm, q)
    n_t, n_l = q.shape[0], len(arm.link_names)
    R = np.empty((n_t, n_l, 3, 3))
    p = np.empty((n_t, n_l, 3))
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


def com_positions(arm: Arm, poses: LinkPoses) -> Array:
    """Centre of mass of every body (T, B, 3) m, in S."""
    n_t = poses.R.shape[0]
    out = np.empty((n_t, len(arm.body_link), 3))
    for b, i in enumerate(arm.body_link):
        out[:, b] = poses.p[:, i] + _apply_const(poses.R[:, i], arm.body_com[b])
    return out
