"""Compiled loops for `align` (numba): stamps onto the grid, the grid onto the F/T stamps, local fits.

Same mathematics as the numpy paths in `align` (kept as the fallback when numba is not installed
and as a cross-check in tests). Each is one pass over sorted stamps with a pointer that only moves
forward, where numpy needs a search, many gathers and a temporary per operation (about 20x).
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None  # type: ignore[assignment]

AVAILABLE = numba is not None


def _onto_grid(t_ns: Any, values: Any, grid: Any, out: Any) -> None:  # pragma: no cover - compiled
    # values (c, N) at sorted t_ns (N >= 4,); out (c, G): the cubic through the stamps
    # k - 1 .. k + 2 around each grid point, k the last stamp at or before it (clipped to the data).
    n = t_ns.shape[0]
    c = values.shape[0]
    k = -1
    x = np.empty(4)
    for i in range(grid.shape[0]):
        g = grid[i]
        while k + 1 < n and t_ns[k + 1] <= g:
            k += 1
        s = min(max(k - 1, 0), n - 4)
        for m in range(4):
            x[m] = (t_ns[s + m] - g) * 1e-9
        x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
        # the Lagrange basis at the grid point: L_m(0) = prod_{j != m} x_j / (x_j - x_m)
        w0 = x1 * x2 * x3 / ((x1 - x0) * (x2 - x0) * (x3 - x0))
        w1 = x0 * x2 * x3 / ((x0 - x1) * (x2 - x1) * (x3 - x1))
        w2 = x0 * x1 * x3 / ((x0 - x2) * (x1 - x2) * (x3 - x2))
        w3 = x0 * x1 * x2 / ((x0 - x3) * (x1 - x3) * (x2 - x3))
        for j in range(c):
            out[j, i] = (
                w0 * values[j, s] + w1 * values[j, s + 1] + w2 * values[j, s + 2]
            ) + w3 * values[j, s + 3]


def _hermite(
    grid: Any, t: Any, q: Any, qd: Any, qdd: Any, q_out: Any, qd_out: Any, qdd_out: Any
) -> None:  # pragma: no cover - compiled
    # q, qd, qdd (c, G) on the uniform grid (G >= 2,) read off at sorted stamps t (T,) into
    # (T, c) arrays: cubic Hermite for q (q, qd) and qd (qd, qdd), qdd linearly; ends held.
    g_n = grid.shape[0]
    c = q.shape[0]
    i = 0
    for r in range(t.shape[0]):
        tr = min(max(t[r], grid[0]), grid[g_n - 1])
        while i < g_n - 2 and grid[i + 1] <= tr:
            i += 1
        span = grid[i + 1] - grid[i]
        u = min(max((tr - grid[i]) / span, 0.0), 1.0)
        hs = span * 1e-9
        u2 = u * u
        u3 = u2 * u
        h01 = 3.0 * u2 - 2.0 * u3
        b11 = (u3 - u2) * hs
        b1 = (u3 - 2.0 * u2 + u) * hs + b11
        for j in range(c):
            p0, p1 = q[j, i], q[j, i + 1]
            v0, v1 = qd[j, i], qd[j, i + 1]
            a0, a1 = qdd[j, i], qdd[j, i + 1]
            q_out[r, j] = p0 + h01 * (p1 - p0) + b1 * v0 + b11 * (v1 - v0)
            qd_out[r, j] = v0 + h01 * (v1 - v0) + b1 * a0 + b11 * (a1 - a0)
            qdd_out[r, j] = a0 + u * (a1 - a0)


def _interp(tc: Any, v: Any, t: Any, out: Any) -> None:  # pragma: no cover - compiled
    # np.interp of every column of v (N, m) at sorted tc (N >= 2,) onto sorted t (T,), (T, m).
    n = tc.shape[0]
    m = v.shape[1]
    j = 0
    for r in range(t.shape[0]):
        tr = min(max(t[r], tc[0]), tc[n - 1])
        while j < n - 2 and tc[j + 1] <= tr:
            j += 1
        w = (tr - tc[j]) / (tc[j + 1] - tc[j])
        for k in range(m):
            out[r, k] = v[j, k] + w * (v[j + 1, k] - v[j, k])


def _window_fits(
    x: Any, n: int, at: Any, shape: Any, lo: Any, m: Any, cq: Any, cd: Any, use_qd: bool, out: Any
) -> None:  # pragma: no cover - compiled
    # q, q̇, q̈ (3, n, k) at grid samples at (k,): sample i takes the fit whose coefficients are
    # cq[s], cd[s] (S, 3, M) with s = shape[i], over its m[s] samples from at[i] + lo[s]; rows
    # x[:n] are q, x[n:2n] logged q̇ (used when use_qd).
    for i in range(at.shape[0]):
        s = shape[i]
        a = at[i] + lo[s]
        w = m[s]
        for j in range(n):
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for o in range(w):
                v = x[j, a + o]
                s0 += cq[s, 0, o] * v
                s1 += cq[s, 1, o] * v
                s2 += cq[s, 2, o] * v
            if use_qd:
                for o in range(w):
                    v = x[n + j, a + o]
                    s0 += cd[s, 0, o] * v
                    s1 += cd[s, 1, o] * v
                    s2 += cd[s, 2, o] * v
            out[0, j, i] = s0
            out[1, j, i] = s1
            out[2, j, i] = s2


def _jit(fn: Any) -> Any:
    return numba.njit(cache=True, fastmath=False, nogil=True)(fn) if AVAILABLE else None


onto_grid: Any = _jit(_onto_grid)
hermite: Any = _jit(_hermite)
interp: Any = _jit(_interp)
window_fits: Any = _jit(_window_fits)
