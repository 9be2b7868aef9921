"""Structure-of-arrays linear algebra: every per-sample scalar a (T,) array, a small matrix a nested
list of them, vectors triples of (T,) arrays.

For 5x5 systems over many samples this is several times faster than batched LAPACK or matmul, whose
per-matrix overhead dominates; the sparse `Entry` form (None for an exact zero, a float for a
constant) skips the terms a diagonal covariance or a constant Jacobian column removes.
"""

from __future__ import annotations

import numpy as np

from .types import Array

#: A point or vector set: three (T,) arrays x, y, z.
Vec3 = tuple[Array, Array, Array]
#: A matrix entry: a per-sample array, a constant, or None for an exact zero.
Entry = Array | float | None


def split3(v: Array) -> Vec3:
    """(..., 3) rows as three contiguous (...,) arrays."""
    return (
        np.ascontiguousarray(v[..., 0]),
        np.ascontiguousarray(v[..., 1]),
        np.ascontiguousarray(v[..., 2]),
    )


def soa_cross(a: Vec3, b: Vec3) -> Vec3:
    """Row-wise a × b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def soa_tangents(n: Vec3) -> tuple[Vec3, Vec3]:
    """Unit tangents t1, t2 completing unit normals n (SoA) to a right-handed frame, branch-free
    (Duff et al., "Building an orthonormal basis, revisited", JCGT 2017)."""
    sign = np.copysign(1.0, n[2])
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    t1 = (1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0])
    t2 = (b, sign + n[1] * n[1] * a, -n[1])
    return t1, t2


def sym2_eig(c11: Array, c12: Array, c22: Array) -> tuple[Array, Array]:
    """Eigenvalues (large, small) of symmetric 2x2 matrices, (T,) each, clipped at 0."""
    m = 0.5 * (c11 + c22)
    r = np.sqrt(np.maximum(0.25 * (c11 - c22) ** 2 + c12**2, 0.0))
    return np.maximum(m + r, 0.0), np.maximum(m - r, 0.0)


def chol(N: list[list[Array]]) -> list[list[Array]]:
    """Cholesky factors L[i][j] (j <= i) of symmetric positive definite N[i][j] (j <= i)."""
    n = len(N)
    L: list[list[Array]] = [[np.empty(0)] * n for _ in range(n)]
    for j in range(n):
        s = N[j][j].copy()
        for k in range(j):
            s -= L[j][k] * L[j][k]
        L[j][j] = np.sqrt(np.maximum(s, 1e-300))
        inv = 1.0 / L[j][j]
        for i in range(j + 1, n):
            s = N[i][j].copy()
            for k in range(j):
                s -= L[i][k] * L[j][k]
            L[i][j] = s * inv
    return L


def chol_solve_lower(L: list[list[Array]], g: list[Array]) -> list[Array]:
    """y = L⁻¹ g (forward substitution), so that |y|² = gᵀ (L Lᵀ)⁻¹ g."""
    y: list[Array] = []
    for i in range(len(L)):
        s = g[i].copy()
        for k in range(i):
            s -= L[i][k] * y[k]
        y.append(s / L[i][i])
    return y


def chol_solve(L: list[list[Array]], g: list[Array]) -> list[Array]:
    """Solve L Lᵀ x = g."""
    n = len(L)
    y = chol_solve_lower(L, g)
    x: list[Array] = [np.empty(0)] * n
    for i in range(n - 1, -1, -1):
        s = y[i].copy()
        for k in range(i + 1, n):
            s -= L[k][i] * x[k]
        x[i] = s / L[i][i]
    return x


def chol_inverse(L: list[list[Array]]) -> list[list[Array]]:
    """(L Lᵀ)⁻¹ as its lower triangle, out[a][b] (b <= a)."""
    n = len(L)
    zero = np.zeros_like(L[0][0])
    M: list[list[Array]] = [[zero] * n for _ in range(n)]
    for i in range(n):
        M[i][i] = 1.0 / L[i][i]
        for j in range(i):
            s = zero.copy()
            for k in range(j, i):
                s += L[i][k] * M[k][j]
            M[i][j] = -s / L[i][i]
    out: list[list[Array]] = [[zero] * n for _ in range(n)]
    for a in range(n):
        for b in range(a + 1):
            s = M[a][a] * M[a][b]
            for k in range(a + 1, n):
                s = s + M[k][a] * M[k][b]
            out[a][b] = s
    return out


def entry_mul(x: Entry, y: Entry) -> Entry:
    """x y, skipping exact zeros (None) and ones."""
    if x is None or y is None:
        return None
    if isinstance(x, float) and x == 1.0:
        return y
    if isinstance(y, float) and y == 1.0:
        return x
    return x * y


def entry_add(x: Entry, y: Entry) -> Entry:
    """x + y, skipping exact zeros (None)."""
    if x is None:
        return y
    if y is None:
        return x
    return x + y


def entry_sum(xs: list[Entry]) -> Entry:
    """The sum of entries (None when all are zero)."""
    out: Entry = None
    for x in xs:
        out = entry_add(out, x)
    return out


def quad_form(
    Q: list[list[Entry]], cols: list[list[Entry]], r: list[Array]
) -> tuple[list[list[Array]], list[Array]]:
    """N = Jᵀ Q J (lower triangle) and g = Jᵀ Q r for J given by columns of 6 sparse entries."""
    n_c = len(cols)
    if all(Q[i][j] is None for i in range(6) for j in range(6) if i != j):  # diagonal Σ
        QJ = [[entry_mul(Q[i][i], col[i]) for i in range(6)] for col in cols]
        Qr = [entry_mul(Q[i][i], r[i]) for i in range(6)]
    else:
        QJ = [
            [entry_sum([entry_mul(Q[i][j], col[j]) for j in range(6)]) for i in range(6)]
            for col in cols
        ]
        Qr = [entry_sum([entry_mul(Q[i][j], r[j]) for j in range(6)]) for i in range(6)]
    zero = np.zeros_like(r[0])
    N = [[zero] * n_c for _ in range(n_c)]
    for a in range(n_c):
        for b in range(a + 1):
            v = entry_sum([entry_mul(cols[a][i], QJ[b][i]) for i in range(6)])
            N[a][b] = zero + (0.0 if v is None else v)
    g = [
        zero
        + (0.0 if (v := entry_sum([entry_mul(cols[a][i], Qr[i]) for i in range(6)])) is None else v)
        for a in range(n_c)
    ]
    return N, g


__all__ = [
    "Entry",
    "Vec3",
    "chol",
    "chol_inverse",
    "chol_solve",
    "chol_solve_lower",
    "entry_add",
    "entry_mul",
    "entry_sum",
    "quad_form",
    "soa_cross",
    "soa_tangents",
    "split3",
    "sym2_eig",
]
