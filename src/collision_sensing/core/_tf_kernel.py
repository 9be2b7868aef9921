"""Compiled loop of `tftree.robot_tf`: each movable joint's transform, parent⁻¹·child, from the
links' poses, as translation and unit quaternion (Shepperd's method), in one pass over them."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._jit import AVAILABLE, jit


def _relative(R: Any, p: Any, par: Any, chi: Any, tr: Any, quat: Any) -> None:  # pragma: no cover
    """R (T, L, 3, 3), p (T, L, 3) link poses; par, chi (J,) link indices; out: tr (T, J, 3),
    quat (T, J, 4) x y z w with w >= 0."""
    n_t = R.shape[0]
    M = np.empty((3, 3))
    for t in range(n_t):
        for j in range(par.shape[0]):
            a = par[j]
            c = chi[j]
            for i in range(3):
                for k in range(3):
                    M[i, k] = (
                        R[t, a, 0, i] * R[t, c, 0, k]
                        + R[t, a, 1, i] * R[t, c, 1, k]
                        + (R[t, a, 2, i] * R[t, c, 2, k])
                    )
                tr[t, j, i] = (
                    R[t, a, 0, i] * (p[t, c, 0] - p[t, a, 0])
                    + R[t, a, 1, i] * (p[t, c, 1] - p[t, a, 1])
                    + R[t, a, 2, i] * (p[t, c, 2] - p[t, a, 2])
                )
            m00, m11, m22 = M[0, 0], M[1, 1], M[2, 2]
            trace = m00 + m11 + m22
            if trace >= m00 and trace >= m11 and trace >= m22:
                s = 2.0 * math.sqrt(max(1.0 + trace, 1e-300))
                x, y, z, w = (
                    (M[2, 1] - M[1, 2]) / s,
                    (M[0, 2] - M[2, 0]) / s,
                    (M[1, 0] - M[0, 1]) / s,
                    0.25 * s,
                )
            elif m00 >= m11 and m00 >= m22:
                s = 2.0 * math.sqrt(max(1.0 + 2.0 * m00 - trace, 1e-300))
                x, y, z, w = (
                    0.25 * s,
                    (M[1, 0] + M[0, 1]) / s,
                    (M[0, 2] + M[2, 0]) / s,
                    (M[2, 1] - M[1, 2]) / s,
                )
            elif m11 >= m22:
                s = 2.0 * math.sqrt(max(1.0 + 2.0 * m11 - trace, 1e-300))
                x, y, z, w = (
                    (M[1, 0] + M[0, 1]) / s,
                    0.25 * s,
                    (M[2, 1] + M[1, 2]) / s,
                    (M[0, 2] - M[2, 0]) / s,
                )
            else:
                s = 2.0 * math.sqrt(max(1.0 + 2.0 * m22 - trace, 1e-300))
                x, y, z, w = (
                    (M[0, 2] + M[2, 0]) / s,
                    (M[2, 1] + M[1, 2]) / s,
                    0.25 * s,
                    (M[1, 0] - M[0, 1]) / s,
                )
            n = math.sqrt(x * x + y * y + z * z + w * w)
            if w < 0.0:
                n = -n
            quat[t, j, 0] = x / n
            quat[t, j, 1] = y / n
            quat[t, j, 2] = z / n
            quat[t, j, 3] = w / n


relative_kernel = jit(_relative) if AVAILABLE else None
