"""Small rigid-body helpers: rotations from rpy and axis-angle, homogeneous transforms, cross products.

Arrays are float64; stacked inputs carry the sample axis first, shape ``(T, ...)``.
"""

from __future__ import annotations

import numpy as np

from .types import Array


def matrix_from_rpy(rpy: Array) -> Array:
    """Rotation matrix ``R = Rz(yaw) Ry(pitch) Rx(roll)`` as URDF defines it; rpy shape (3,) rad."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def transform(R: Array, p: Array) -> Array:
    """Homogeneous 4x4 transform from rotation (3, 3) and translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def transform_from_xyz_rpy(xyz: Array, rpy: Array) -> Array:
    """URDF ``<origin xyz rpy>`` as a 4x4 transform parent_from_child."""
    return transform(matrix_from_rpy(rpy), np.asarray(xyz, dtype=float))


def invert_transform(T: Array) -> Array:
    """Inverse of a rigid transform (4, 4)."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def skew(v: Array) -> Array:
    """Cross-product matrix of a vector (3,): ``skew(a) @ b == a x b``."""
    x, y, z = (float(c) for c in v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a: Array, b: Array, out: Array | None = None) -> Array:
    """Row-wise cross product of (T, 3) arrays (either may be (3,)), without np.cross's overhead."""
    a = np.asarray(a)
    b = np.asarray(b)
    shape = np.broadcast_shapes(a.shape, b.shape)
    if out is None:
        out = np.empty(shape)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def rotate(R: Array, v: Array) -> Array:
    """Apply stacked rotations (T, 3, 3) to stacked vectors (T, 3) or one vector (3,)."""
    if v.ndim == 1:
        return (R.reshape(-1, 3) @ v).reshape(R.shape[:-1])
    out: Array = np.einsum("...ij,...j->...i", R, v)
    return out


def rotate_transposed(R: Array, v: Array) -> Array:
    """Apply the inverses (transposes) of stacked rotations (T, 3, 3) to vectors (T, 3)."""
    out: Array = np.einsum("...ji,...j->...i", R, v)
    return out


def axis_angle_matrices(axis: Array, angle: Array) -> Array:
    """Rotations about a fixed unit axis (3,) by angles (T,) rad, shape (T, 3, 3) (Rodrigues)."""
    K = skew(axis)
    K2 = K @ K
    s = np.sin(angle)[:, None, None]
    c = (1.0 - np.cos(angle))[:, None, None]
    return np.eye(3) + s * K + c * K2
