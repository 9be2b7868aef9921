"""numba when it is installed: `jit` compiles a plain-Python loop (cached, one thread); without
numba the loop runs as plain Python (correct, slow)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

try:
    import numba
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None  # type: ignore[assignment]

AVAILABLE = numba is not None


def jit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """fn compiled with numba (cached on disk, GIL released), or fn itself without numba."""
    if not AVAILABLE:
        return fn
    out: Callable[..., Any] = numba.njit(cache=True, nogil=True)(fn)
    return out
