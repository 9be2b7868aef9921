"""Chi-square tail quantiles for whole degrees of freedom in closed form, and a vectorised error
function: no scipy.stats or scipy.special import at start-up (the detector needs three numbers
from them per log, the uncertainty table one grid of erf)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._jit import jit
from .types import Array


def chi2_sf(x: float, dof: int) -> float:
    """P(X > x) for X chi-square with `dof` (a positive whole number) degrees of freedom."""
    if dof < 1 or dof != int(dof):
        raise ValueError(f"degrees of freedom must be a positive whole number, got {dof}")
    if x <= 0:
        return 1.0
    y = 0.5 * x
    # Q(k/2, y): a finite series for whole and half-whole shape (Abramowitz & Stegun 26.4.4-5).
    if dof % 2 == 0:
        terms = [i * math.log(y) - math.lgamma(i + 1) - y for i in range(dof // 2)]
        base = 0.0
    else:
        terms = [(i + 0.5) * math.log(y) - math.lgamma(i + 1.5) - y for i in range(dof // 2)]
        base = math.erfc(math.sqrt(y))
    if not terms:
        return base
    top = max(terms)
    return base + math.exp(top) * math.fsum(math.exp(t - top) for t in terms)


def chi2_isf(p: float, dof: int) -> float:
    """The x with P(X > x) = p (0 < p < 1) for X chi-square with `dof` degrees of freedom, to
    about 1e-12 relative (bisection on log P)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"a tail probability must lie strictly between 0 and 1, got {p}")
    lo, hi = 0.0, float(max(dof, 1))
    while chi2_sf(hi, dof) > p:
        lo, hi = hi, 2.0 * hi
    target = math.log(p)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if math.log(max(chi2_sf(mid, dof), 1e-320)) > target:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * hi:
            break
    return 0.5 * (lo + hi)


def erf(x: Array) -> Array:
    """The error function of every element of x (math.erf, compiled into a loop)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(a)
    _erf(a.reshape(-1), out.reshape(-1))
    return out


def _erf(x: Any, out: Any) -> None:  # pragma: no cover - compiled
    for i in range(x.size):
        out[i] = math.erf(x[i])


_erf = jit(_erf)
