"""Error measures of METHOD.md section 6 (the paper's equations 40-42), vectorised over rows.

f_s, f_c: calculated and true forces (N, 3) N; c_s, c_c: calculated and true points (N, 3) m, both in S.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .types import Array


@dataclass(frozen=True, eq=False)
class Errors:
    """size_pct (|f_s| - |f_c|) / |f_c| in %; direction_deg; position_pct |c_s - c_c| / |c_c| in %;
    position_mm |c_s - c_c| in mm. Each (N,)."""

    size_pct: Array
    direction_deg: Array
    position_pct: Array
    position_mm: Array


def errors(f_s: Array, f_c: Array, c_s: Array, c_c: Array) -> Errors:
    """The four error measures for rows of calculated and true forces and points."""
    f_s, f_c = np.atleast_2d(np.asarray(f_s, float)), np.atleast_2d(np.asarray(f_c, float))
    c_s, c_c = np.atleast_2d(np.asarray(c_s, float)), np.atleast_2d(np.asarray(c_c, float))
    ns, nc = np.linalg.norm(f_s, axis=1), np.linalg.norm(f_c, axis=1)
    size = (ns - nc) / nc * 100.0
    # arccos loses precision near 0; atan2 of the cross and dot products keeps it.
    crossn = np.linalg.norm(np.cross(f_s, f_c), axis=1)
    dot = np.einsum("ij,ij->i", f_s, f_c)
    direction = np.degrees(np.arctan2(crossn, dot))
    dist = np.linalg.norm(c_s - c_c, axis=1)
    return Errors(size, direction, dist / np.linalg.norm(c_c, axis=1) * 100.0, dist * 1000.0)
