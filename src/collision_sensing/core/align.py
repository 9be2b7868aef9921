"""Bring joint states and currents onto the F/T stamps: cleaning, interpolation, smoothed derivatives.

Joint positions (and logged velocities) are interpolated onto a uniform grid at the joint rate over
their own (jittered) stamps by the local cubic through the four nearest stamps; q, q̇ and q̈ come from
a centred Savitzky-Golay fit there (logged velocities are used for q̇ when present), computed by FFT
convolution with one forward transform shared by all derivative orders; then they are read off at
the F/T stamps by cubic Hermite interpolation between grid nodes. Currents are interpolated linearly.
Time offsets are taken as int64 ns before any conversion to float (an epoch stamp in ns as a double
is only good to 256 ns). The read-off loops are compiled (`_align_kernel`) when numba is installed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ..errors import DataError
from . import _align_kernel
from .types import Array

#: Use the compiled read-off loops when numba is installed (False forces the numpy path, e.g. in
#: tests).
USE_KERNEL = True


@dataclass(frozen=True, eq=False)
class Aligned:
    """Arrays on the F/T stamps.

    t_ns (T,) int64; wrench (T, 6) raw (sign applied); q, qd, qdd (T, n) rad, rad/s, rad/s²;
    valid (T,) bool: joint data cover the sample (no gap, no extrapolation); current (T, m) A or None.
    notes: what was dropped or repaired, for the user.
    """

    t_ns: np.ndarray
    wrench: Array
    q: Array
    qd: Array
    qdd: Array
    valid: np.ndarray
    current: Array | None
    notes: tuple[str, ...]
    #: the joint data's own (median) rate, Hz (NaN when not known)
    joint_rate_hz: float = float("nan")


def clean_stamps(
    t_ns: np.ndarray,
    values: Array,
    what: str,
    max_jump_s: float = 3600.0,
    max_abs: float = 1e9,
) -> tuple[np.ndarray, Array, list[str]]:
    """Sort by stamp, drop duplicate stamps and rows with NaN or inf; return notes saying how many.

    Values beyond max_abs (no force, torque, angle or current is that large: a damaged float)
    count as non-finite, since a spline through them overflows. A step of more than max_jump_s
    between neighbouring stamps is a clock jump (a clock set while recording, a corrupted stamp):
    only the longest stretch between jumps is kept.
    """
    notes: list[str] = []
    t_ns = np.asarray(t_ns, dtype=np.int64)
    values = np.asarray(values, dtype=float)
    # The common case (every value sane) costs two reductions; NaN fails both comparisons.
    clean = values.size == 0 or (values.min() >= -max_abs and values.max() <= max_abs)
    if not clean:
        ok = np.abs(values) <= max_abs  # False for NaN and inf too
        finite = ok.all(axis=1) if values.ndim == 2 else ok
        notes.append(
            f"{what}: dropped {int((~finite).sum())} samples with NaN, infinite or absurd "
            f"(beyond {max_abs:g}) values"
        )
        t_ns, values = t_ns[finite], values[finite]
    d = np.diff(t_ns)
    if t_ns.size > 1 and not (d > 0).all():
        if (d < 0).any():
            n_back = int((d < 0).sum())
            notes.append(f"{what}: {n_back} stamps went backwards; samples sorted by stamp")
            order = np.argsort(t_ns, kind="stable")
            t_ns, values = t_ns[order], values[order]
            d = np.diff(t_ns)
        dup = np.concatenate([[False], d == 0])  # keep the first of equal stamps
        if dup.any():
            notes.append(f"{what}: dropped {int(dup.sum())} samples with duplicate stamps")
            t_ns, values = t_ns[~dup], values[~dup]
            d = np.diff(t_ns)
    if t_ns.size > 1:
        # The uniform grid spans first to last stamp: across a jump of years it would not fit.
        jumps = np.flatnonzero(d > max_jump_s * 1e9)
        if jumps.size:
            bounds = np.concatenate([[0], jumps + 1, [t_ns.size]])
            k = int(np.argmax(np.diff(bounds)))
            a, b = int(bounds[k]), int(bounds[k + 1])
            notes.append(
                f"{what}: {jumps.size} clock jump(s) of more than {max_jump_s:g} s; kept the "
                f"longest stretch ({b - a} samples), dropped {t_ns.size - (b - a)} samples"
            )
            t_ns, values = t_ns[a:b], values[a:b]
    return t_ns, values, notes


def _uniform_grid(t_ns: np.ndarray) -> tuple[np.ndarray, float]:
    dt = float(np.median(np.diff(t_ns))) if t_ns.size > 1 else 1e6
    n = int(np.ceil((t_ns[-1] - t_ns[0]) / dt - 1e-9)) + 1  # reaches the last stamp
    return t_ns[0] + np.round(np.arange(n) * dt).astype(np.int64), dt * 1e-9


def _onto_grid(t_ns: np.ndarray, values: Array, grid: np.ndarray) -> Array:
    """Values (c, N) (one row per channel) at sorted stamps t_ns (N >= 4,) onto grid (G,), (c, G):
    the cubic through the four stamps around each grid point (two on either side; the end four
    beyond the data).

    It interpolates like a spline, but locally: its error, at most q'''' h^4 / 43 (midway between
    stamps; 3e-10 rad for a 1 Hz, 0.5 rad motion at 500 Hz), is far below any encoder's noise.
    """
    if USE_KERNEL and _align_kernel.onto_grid is not None:
        res = np.empty((values.shape[0], grid.size))
        _align_kernel.onto_grid(t_ns, values, grid, res)
        return res
    n = t_ns.size
    k = np.clip(np.searchsorted(t_ns, grid, side="right") - 2, 0, n - 4)
    # Node times relative to the grid point, in s (exact int64 differences first).
    x = [(np.take(t_ns, k + m) - grid).astype(np.float64) * 1e-9 for m in range(4)]
    out = np.zeros((values.shape[0], grid.size))
    tmp = np.empty_like(out)
    wm = np.empty(grid.size)
    for m in range(4):
        wm.fill(1.0)
        for j in range(4):
            if j != m:
                wm *= x[j] / (x[j] - x[m])  # the Lagrange basis L_m at the grid point
        out += np.multiply(np.take(values, k + m, axis=1), wm, out=tmp)
    return out


def _savgol_coeffs(win: int, polyorder: int, deriv: int, h: float) -> Array:
    """The convolution kernel (win,) of a centred Savitzky-Golay fit's deriv-th derivative at step
    h s: scipy's `savgol_coeffs` least squares on a Vandermonde scaled to [-1, 1] (scipy's own,
    unscaled, loses digits as the window grows: 1e-11 at 81 taps, 1e-6 at 645, all at 1001)."""
    half = win // 2
    x = np.arange(half, -half - 1, -1, dtype=np.float64) / max(half, 1)  # reversed: a convolution
    a = x[None, :] ** np.arange(polyorder + 1)[:, None]
    y = np.zeros(polyorder + 1)
    y[deriv] = math.factorial(deriv) / (h * max(half, 1)) ** deriv
    k: Array = np.asarray(np.linalg.lstsq(a, y, rcond=None)[0], dtype=np.float64)
    return k


def _end_fit(xw: Array, polyorder: int, deriv: int, h: float, at: np.ndarray) -> Array:
    """The deriv-th derivative, at the window's samples `at`, of the least-squares polynomial of
    order polyorder through each row of xw (c, win) on a grid of step h s (savgol_filter's
    mode="interp" at the ends), on coordinates scaled to [-1, 1]."""
    win = xw.shape[1]
    half = max(1.0, (win - 1) / 2)
    u = (np.arange(win) - (win - 1) / 2) / half
    coef = np.linalg.lstsq(u[:, None] ** np.arange(polyorder + 1), xw.T, rcond=None)[0]
    ua = (at - (win - 1) / 2) / half
    out = np.zeros((xw.shape[0], at.size))
    for j in range(deriv, polyorder + 1):
        out += np.outer(coef[j], ua ** (j - deriv)) * (
            math.factorial(j) / math.factorial(j - deriv)
        )
    out /= (h * half) ** deriv
    return out


def _savgol(x: Array, win: int, polyorder: int, h: float, derivs: tuple[int, ...]) -> list[Array]:
    """Savitzky-Golay fits of the rows of x (c, N) on a uniform grid of step h s, one (c, N) per
    derivative order in derivs, as `savgol_filter(..., mode="interp")` computes them.

    The centred fits are one convolution per order, done by FFT in overlapping frames (overlap-
    save) that stay in cache, with one forward transform shared by all orders; within half a
    window of either end, a polynomial fit of the end window as savgol_filter does it (written
    out: importing scipy.signal costs half a second of start-up).
    """
    c, n = x.shape
    half = win // 2
    nfft = max(4096, 1 << (4 * win - 1).bit_length())
    hop = nfft - (win - 1)
    nb = -(-n // hop)
    x0 = x.mean(axis=1, keepdims=True)  # a fit keeps constants: out with them, for the rounding
    xp = np.zeros((c, (nb - 1) * hop + nfft))
    np.subtract(x, x0, out=xp[:, half : half + n])
    spec = np.fft.rfft(sliding_window_view(xp, nfft, axis=1)[:, ::hop], axis=2)  # (c, nb, f)
    out = []
    for d in derivs:
        k = np.fft.rfft(_savgol_coeffs(win, polyorder, d, h), n=nfft)
        # the last hop samples of each frame are the linear convolution: together, all of it
        y = np.fft.irfft(spec * k, n=nfft, axis=2)[:, :, win - 1 :].reshape(c, nb * hop)[:, :n]
        if d == 0:
            y += x0
        y[:, :half] = _end_fit(x[:, :win], polyorder, d, h, np.arange(half))
        y[:, n - half :] = _end_fit(x[:, n - win :], polyorder, d, h, np.arange(win - half, win))
        out.append(np.ascontiguousarray(y))
    return out


def _grid_index(grid: np.ndarray, t: np.ndarray) -> np.ndarray:
    """i (T,) with grid[i] <= t < grid[i + 1], clipped to [0, G - 2], for a uniform int64 grid
    (G >= 2,) and stamps t (T,) inside it: by arithmetic, then one correction step each way (the
    grid's nodes are rounded to whole ns)."""
    g = grid.size
    step = (grid[-1] - grid[0]) / (g - 1)
    i = np.clip(((t - grid[0]) / step).astype(np.int64), 0, g - 2)
    i -= np.take(grid, i) > t
    i += (np.take(grid, np.minimum(i + 1, g - 1)) <= t) & (i < g - 2)
    np.clip(i, 0, g - 2, out=i)
    return i


def _hermite(
    grid: np.ndarray, t: np.ndarray, q: Array, qd: Array, qdd: Array
) -> tuple[Array, Array, Array]:
    """q, qd, qdd (c, G) on the grid (G,) read off at stamps t (T,), each (T, c): cubic Hermite
    between grid nodes for q (from q and qd) and qd (from qd and qdd), qdd linearly; stamps
    outside the grid take its end values."""
    c = q.shape[0]
    outs = (np.empty((t.size, c)), np.empty((t.size, c)), np.empty((t.size, c)))
    if USE_KERNEL and _align_kernel.hermite is not None:
        _align_kernel.hermite(grid, t, q, qd, qdd, *outs)
        return outs
    i0 = _grid_index(grid, np.clip(t, grid[0], grid[-1]))
    g0 = np.take(grid, i0)
    span = np.take(grid, i0 + 1) - g0
    u = (t - g0).astype(np.float64) / span  # exact int64 offsets: epoch ns do not fit a double
    np.clip(u, 0.0, 1.0, out=u)
    hs = span * 1e-9
    u2 = u * u
    u3 = u2 * u
    h01 = 3.0 * u2 - 2.0 * u3  # h00 = 1 - h01
    b11 = (u3 - u2) * hs
    b1 = (u3 - 2.0 * u2 + u) * hs + b11  # (h10 + h11) times the step
    tmp, acc = np.empty(t.size), np.empty(t.size)

    def at(v: Array) -> tuple[Array, Array]:
        # node values (row of v) and steps to the next node, at every stamp
        return np.take(v, i0), np.take(np.diff(v), i0)

    for j in range(c):
        p0, dp = at(q[j])
        v0, dv = at(qd[j])
        a0, da = at(qdd[j])
        # p0 h00 + p1 h01 + h (v0 h10 + v1 h11) = p0 + h01 dp + h (h10 + h11) v0 + h h11 dv
        for x0, dx, y0, dy, out in ((p0, dp, v0, dv, outs[0]), (v0, dv, a0, da, outs[1])):
            np.multiply(dx, h01, out=acc)
            acc += x0
            acc += np.multiply(y0, b1, out=tmp)
            np.add(acc, np.multiply(dy, b11, out=tmp), out=out[:, j])
        np.add(a0, np.multiply(da, u, out=tmp), out=outs[2][:, j])
    return outs


def _interp_linear(tc: np.ndarray, v: Array, t: np.ndarray) -> Array:
    """`np.interp` of every column of v (N, m) at sorted stamps tc (N >= 2,) onto t (T,), (T, m),
    the end values held beyond the data; the bracketing is found once for all columns."""
    out = np.empty((t.size, v.shape[1]))
    if USE_KERNEL and _align_kernel.interp is not None:
        _align_kernel.interp(tc, v, t, out)
        return out
    j = np.clip(np.searchsorted(tc, t, side="right") - 1, 0, tc.size - 2)
    lo = np.take(tc, j)
    w = (np.clip(t, tc[0], tc[-1]) - lo).astype(np.float64) / (np.take(tc, j + 1) - lo)
    tmp = np.empty(t.size)
    for k in range(v.shape[1]):
        col = np.ascontiguousarray(v[:, k])
        np.multiply(np.take(np.diff(col), j), w, out=tmp)
        np.add(tmp, np.take(col, j), out=out[:, k])
    return out


def align(
    ft_t_ns: np.ndarray,
    wrench: Array,
    joint_t_ns: np.ndarray,
    q: Array,
    *,
    qd: Array | None = None,
    current_t_ns: np.ndarray | None = None,
    current: Array | None = None,
    wrench_sign: float = 1.0,
    derivative_window_s: float = 0.161,
    derivative_polyorder: int = 5,
    max_joint_gap_s: float = 0.1,
) -> Aligned:
    """Align joints (T_j, n) and currents (T_c, m) onto the F/T stamps (T,); see `Aligned`."""
    notes: list[str] = []
    t, w, n1 = clean_stamps(ft_t_ns, wrench, "F/T")
    notes += n1
    if t.size < 2:
        raise DataError("the F/T channel has fewer than two usable samples.")
    cols = q.shape[1]
    jv = q if qd is None else np.concatenate([q, qd], axis=1)
    tj, jv, n2 = clean_stamps(joint_t_ns, jv, "joints")
    notes += n2
    if tj.size < 4:
        raise DataError("the joint channel has fewer than four usable samples.")

    # A uniform grid at the joint rate over the joint data's span (a cubic extrapolated past
    # them would bend q̈); the fit runs there, and q, q̇, q̈ are then read off at the F/T stamps.
    grid, h = _uniform_grid(tj)
    if not ((t >= tj[0]) & (t <= tj[-1])).any():
        raise DataError("the joint data do not overlap the F/T data in time.")
    win = max(derivative_polyorder + 2, round(derivative_window_s / h) | 1)
    n_g = grid.size
    win = min(win, n_g if n_g % 2 else n_g - 1)
    if win <= derivative_polyorder:
        raise DataError("the log is too short to differentiate the joint positions.")
    # One row per channel from here on: every step then works on long contiguous rows.
    on_grid = _onto_grid(tj, np.ascontiguousarray(jv.T), grid)
    if qd is None:
        q_s, qd_s, qdd_s = _savgol(on_grid, win, derivative_polyorder, h, (0, 1, 2))
    else:
        (q_s,) = _savgol(on_grid[:cols], win, derivative_polyorder, h, (0,))
        qd_s, qdd_s = _savgol(on_grid[cols:], win, derivative_polyorder, h, (0, 1))

    # Cubic Hermite between grid nodes (q from q and q̇, q̇ from q̇ and q̈; q̈ linearly): exact to the
    # grid's own accuracy at F/T rates above the joint rate.
    q_ft, qd_ft, qdd_ft = _hermite(grid, t, q_s, qd_s, qdd_s)

    # F/T samples not covered by joint data: outside its span, or inside a gap.
    # Within half a fit window of either end, q̈ comes from an off-centre fit, many times noisier:
    # those samples are not analysed either.
    edge_ns = (win // 2) * h * 1e9
    valid = (t >= tj[0] + edge_ns) & (t <= tj[-1] - edge_ns)
    is_gap = np.diff(tj) > max_joint_gap_s * 1e9
    n_gaps = int(is_gap.sum())
    if n_gaps:
        # k: the joint sample at or before each F/T stamp; strictly after it in a gap is inside
        k = np.clip(np.searchsorted(tj, t, side="right") - 1, 0, tj.size - 2)
        valid &= ~(is_gap[k] & (t > tj[k]) & (t < tj[k + 1]))
        notes.append(
            f"joints: {n_gaps} gaps longer than {max_joint_gap_s * 1e3:.0f} ms; "
            "F/T samples inside them are not analysed"
        )
    n_out = int((~valid).sum())
    if n_out and not n_gaps:
        notes.append(
            f"joints: {n_out} F/T samples lie outside the joint data's time span (less half the "
            f"{derivative_window_s * 1e3:.0f} ms derivative window at each end) and are not analysed"
        )

    cur = None
    if current is not None and current_t_ns is not None:
        tc, cv, n3 = clean_stamps(current_t_ns, current, "currents")
        notes += n3
        if tc.size >= 2:
            cur = _interp_linear(tc, cv, t)
        else:
            notes.append("currents: fewer than two usable samples; currents not used")
    return Aligned(t, wrench_sign * w, q_ft, qd_ft, qdd_ft, valid, cur, tuple(notes), 1.0 / h)
