"""numba when it is installed: `jit` compiles a plain-Python loop (cached), `prange` spreads a loop
over cores; without numba both fall back to plain Python (correct, slow)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

try:
    import numba
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None  # type: ignore[assignment]

AVAILABLE = numba is not None

#: A loop over independent iterations, run on all cores when compiled.
prange: Any = numba.prange if AVAILABLE else range


def jit(fn: Callable[..., Any], parallel: bool = False) -> Callable[..., Any]:
    """fn compiled with numba (cached on disk, GIL released), or fn itself without numba."""
    if not AVAILABLE:
        return fn
    out: Callable[..., Any] = numba.njit(cache=True, nogil=True, parallel=parallel)(fn)
    return out
