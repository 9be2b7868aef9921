"""numba when it is installed: `jit` compiles a plain-Python loop (cached on disk, GIL released);
without numba the loop runs as plain Python (correct, slow).

Nothing is imported or compiled at import time: `jit(fn)` returns a `Kernel` that imports numba
and compiles (or loads from numba's on-disk cache) on its first call. Importing numba alone costs
~0.5 s and loading a cached kernel initialises numba's whole target (another ~0.3 s): commands
that never run a kernel (`cs --help`, `cs info`, `cs evaluate`) pay neither. A kernel that calls
another kernel, or `numba.prange`, gets them resolved when it is compiled: the callees compiled
first and put in its module in place of their `Kernel` (numba must see its own dispatchers).

The first run after an install compiles every kernel (tens of seconds); `on_compile` lets the
application show a progress line meanwhile (core itself never prints).
"""

from __future__ import annotations

import functools
import importlib.util
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

AVAILABLE = importlib.util.find_spec("numba") is not None

#: on_compile(name, seconds) for each kernel numba had to compile (not found in its cache); set by
#: the application to show what the first run after an install is doing. on_compile_start(name)
#: before such a kernel starts compiling.
on_compile: Callable[[str, float], None] | None = None
on_compile_start: Callable[[str], None] | None = None


def _numba() -> Any:
    import numba

    return numba


class Kernel:
    """A numba kernel compiled on its first call (or fn itself, run as Python, without numba)."""

    def __init__(self, fn: Callable[..., Any], options: dict[str, Any]) -> None:
        functools.update_wrapper(self, fn)
        self.py_func = fn
        self.options = options
        self._compiled: Callable[..., Any] | None = None

    def compiled(self) -> Callable[..., Any]:
        """The numba dispatcher (made on first use; its callees' first)."""
        if self._compiled is not None:
            return self._compiled
        if not AVAILABLE:
            self._compiled = self.py_func
            return self.py_func
        numba = _numba()
        g = self.py_func.__globals__
        for name in self.py_func.__code__.co_names:
            v = g.get(name)
            if isinstance(v, Kernel):
                g[name] = v.compiled()
            elif name == "numba" and v is None:
                g[name] = numba  # numba.prange inside the kernel
        disp = numba.njit(**self.options)(self.py_func)
        self._compiled = disp
        return disp

    def __call__(self, *args: Any) -> Any:
        disp = self._compiled
        if disp is None:
            return self._first_call(args)
        return disp(*args)

    def _first_call(self, args: tuple[Any, ...]) -> Any:
        disp = self.compiled()
        if on_compile is None and on_compile_start is None:
            return disp(*args)
        name = self.py_func.__qualname__
        if on_compile_start is not None and not _in_cache(self.py_func):
            on_compile_start(name)
        t0 = time.perf_counter()
        out = disp(*args)
        stats = getattr(disp, "stats", None)
        if on_compile is not None and getattr(stats, "cache_misses", None):
            on_compile(name, time.perf_counter() - t0)
        return out


def _in_cache(fn: Callable[..., Any]) -> bool:
    """Whether numba's cache holds an index for fn (beside its module, in __pycache__, or in
    NUMBA_CACHE_DIR); a guess that errs towards 'not cached' (then only a line is printed)."""
    try:
        src = Path(fn.__code__.co_filename)
        stem = f"{src.stem}.{fn.__qualname__}-{fn.__code__.co_firstlineno}.py"
        dirs = [src.parent / "__pycache__"]
        if os.environ.get("NUMBA_CACHE_DIR"):
            dirs.append(Path(os.environ["NUMBA_CACHE_DIR"]))
        for d in dirs:
            if any(d.glob(stem + "*.nbi")):
                return True
    except OSError:
        pass
    return False


def jit(fn: Callable[..., Any] | None = None, **options: Any) -> Any:
    """fn compiled with numba on first call (cached on disk, GIL released; `options` added to
    numba.njit's), or fn itself without numba. As a decorator: @jit or @jit(parallel=True)."""
    opts = {"cache": True, "nogil": True, **options}

    def wrap(f: Callable[..., Any]) -> Any:
        return Kernel(f, opts) if AVAILABLE else f

    return wrap if fn is None else wrap(fn)
