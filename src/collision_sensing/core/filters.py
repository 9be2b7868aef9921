"""Zero-phase low-pass: a second-order Butterworth run forwards and backwards over (T, C) signals.

The same filter as scipy.signal's `butter(2, fc / (fs / 2), output="sos")` with `sosfiltfilt` and
its defaults (odd extension of 9 samples at each end, steady-state initial conditions), which the
tests check; written out because importing scipy.signal costs more start-up time (about half a
second) than `cs localize` spends filtering a ten-minute log.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._jit import jit
from .types import Array

#: Samples of odd extension at each end (scipy's default for one second-order section).
PADLEN = 9


def butter2(fc_hz: float, fs_hz: float) -> tuple[Array, Array]:
    """Numerator b (3,) and denominator a (3,) of the digital second-order Butterworth low-pass with
    cut-off fc_hz at sampling rate fs_hz (bilinear transform with pre-warping)."""
    if not 0 < fc_hz < 0.5 * fs_hz:
        raise ValueError(f"cut-off {fc_hz} Hz is not between 0 and half of {fs_hz} Hz")
    k = math.tan(math.pi * fc_hz / fs_hz)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    b = np.array([b0, 2.0 * b0, b0])
    a = np.array([1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm])
    return b, a


def filtfilt(b: Array, a: Array, x: Array) -> Array:
    """x (T, C) filtered forwards then backwards by the biquad (b, a): zero phase, the magnitude
    response squared. T must exceed PADLEN."""
    x2 = np.ascontiguousarray(x, dtype=np.float64).reshape(x.shape[0], -1)
    if x2.shape[0] <= PADLEN:
        raise ValueError(f"filtfilt needs more than {PADLEN} samples, got {x2.shape[0]}")
    out = np.empty_like(x2)
    bounds = np.array([[0, x2.shape[0]]], dtype=np.int64)
    _filtfilt(b.astype(np.float64), a.astype(np.float64), x2, bounds, PADLEN, out)
    return out.reshape(x.shape)


def filtfilt_spans(b: Array, a: Array, x: Array, spans: np.ndarray, context: int) -> Array:
    """filtfilt over the rows [start - context, end + context) around each span (S, 2) of x
    (T, C) only (overlapping windows joined); NaN elsewhere. With `context` several time
    constants of the filter, the spans get the values filtering all of x would give."""
    n = x.shape[0]
    out = np.full(x.shape, np.nan)
    if spans.size == 0:
        return out
    lo = np.clip(spans[:, 0] - context, 0, n)
    hi = np.clip(spans[:, 1] + context, 0, n)
    order = np.argsort(lo, kind="stable")
    lo, hi = lo[order], np.maximum.accumulate(hi[order])
    first = np.concatenate([[True], lo[1:] > hi[:-1]])
    last = np.concatenate([first[1:], [True]])
    bounds = np.stack([lo[first], hi[last]], axis=1).astype(np.int64)
    bounds = bounds[bounds[:, 1] - bounds[:, 0] > PADLEN]
    x2 = np.ascontiguousarray(x, dtype=np.float64)
    _filtfilt(b.astype(np.float64), a.astype(np.float64), x2, bounds, PADLEN, out)
    return out


def noise_gain(b: Array, a: Array) -> float:
    """The factor by which filtfilt reduces the variance of white noise (sum of its squared
    impulse response)."""
    imp = np.zeros((4001, 1))
    imp[2000] = 1.0
    h = filtfilt(b, a, imp)
    return float((h**2).sum())


def _filtfilt(b: Any, a: Any, x: Any, bounds: Any, pad: int, out: Any) -> None:  # pragma: no cover
    """out[s:e] = x[s:e] filtered forwards and backwards, for each row [s, e) of bounds."""
    c = x.shape[1]
    g = (b[0] + b[1] + b[2]) / (a[0] + a[1] + a[2])
    zi2 = b[2] - a[2] * g  # steady state of the transposed direct form for a unit step
    zi1 = b[1] - a[1] * g + zi2
    for job in range(bounds.shape[0] * c):
        s0 = bounds[job // c, 0]
        n = bounds[job // c, 1] - s0
        j = job % c
        m = n + 2 * pad
        ext = np.empty(m)
        for i in range(pad):
            ext[i] = 2.0 * x[s0, j] - x[s0 + pad - i, j]
            ext[m - 1 - i] = 2.0 * x[s0 + n - 1, j] - x[s0 + n - 1 - pad + i, j]
        for i in range(n):
            ext[pad + i] = x[s0 + i, j]
        z1 = zi1 * ext[0]
        z2 = zi2 * ext[0]
        for i in range(m):
            v = ext[i]
            y = b[0] * v + z1
            z1 = b[1] * v - a[1] * y + z2
            z2 = b[2] * v - a[2] * y
            ext[i] = y
        z1 = zi1 * ext[m - 1]
        z2 = zi2 * ext[m - 1]
        for i in range(m - 1, -1, -1):
            v = ext[i]
            y = b[0] * v + z1
            z1 = b[1] * v - a[1] * y + z2
            z2 = b[2] * v - a[2] * y
            ext[i] = y
        for i in range(n):
            out[s0 + i, j] = ext[pad + i]


_filtfilt = jit(_filtfilt)
