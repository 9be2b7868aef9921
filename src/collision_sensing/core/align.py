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

import functools
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ..errors import DataError
from . import _align_kernel
from .types import Array

#: Confidence intervals of q̈ in the window choice near contacts, in sigmas (`rederive`).
ICI_SIGMAS = 2.5

#: Use the compiled read-off loops when numba is installed (False forces the numpy path, e.g. in
#: tests).
USE_KERNEL = True


@dataclass(frozen=True, eq=False)
class Aligned:
    """Arrays on the F/T stamps.

    t_ns (T,) int64; wrench (T, 6) raw (sign applied); q, qd, qdd (T, n) rad, rad/s, rad/s²;
    valid (T,) bool: joint data cover the sample (no gap, no extrapolation); current (T, m) A or None.
    notes: what was dropped or repaired, for the user. fit: what `rederive` needs; qdd_sigma
    (T, n): the 1-sigma of q̈ from the joints' noise once `rederive` has chosen the fits (None
    before).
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
    fit: JointFit | None = None
    qdd_sigma: Array | None = None


@dataclass(frozen=True, eq=False)
class JointFit:
    """What `rederive` needs to fit the joints again near breakpoints: the uniform grid (G,) int64
    ns at step h s; the joint values interpolated onto it, x (c, G) (n rows of q, then n of logged
    q̇ when present); the fits of the first pass q, qd, qdd (n, G); the window's half-width and
    polynomial order; r = σ_q / σ_q̇ s, the weight of the q̇ rows (0: q only); the joints' noise
    sigma_q, sigma_qd (n,) as measured (rad, rad/s; sigma_qd zero when q̇ is not used)."""

    grid: np.ndarray
    h: float
    x: Array
    q: Array
    qd: Array
    qdd: Array
    half: int
    polyorder: int
    r: float
    sigma_q: Array
    sigma_qd: Array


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


@functools.lru_cache(maxsize=4096)
def fit_coeffs(lo: int, hi: int, polyorder: int, h: float, r: float) -> tuple[Array, Array]:
    """The linear estimators of q, q̇, q̈ at a sample from the grid samples lo..hi (offsets from it,
    lo <= 0 <= hi) of q and, with weight r = σ_q / σ_q̇ (s; 0: none), of logged q̇: the weighted
    least-squares polynomial of order polyorder through both. Returns (cq, cd), each (3, m),
    applied to the m samples of q and of q̇ (cd is zero when r == 0)."""
    k = np.arange(lo, hi + 1, dtype=np.float64)
    m = k.size
    s = float(max(-lo, hi, 1))
    u = k / s
    p = min(polyorder, m - 1 if r <= 0 else 2 * m - 1)
    aq = u[:, None] ** np.arange(p + 1)
    sc = np.array([1.0, 1.0 / (s * h), 2.0 / (s * h) ** 2])
    cq = np.zeros((3, m))
    cd = np.zeros((3, m))
    if r > 0:
        ad = np.zeros_like(aq)
        ad[:, 1:] = np.arange(1, p + 1) * u[:, None] ** np.arange(p) / (s * h)
        pinv = np.linalg.pinv(np.vstack([aq, r * ad]))
        nr = min(3, p + 1)
        cq[:nr] = pinv[:nr, :m] * sc[:nr, None]
        cd[:nr] = pinv[:nr, m:] * (r * sc[:nr, None])
    else:
        pinv = np.asarray(np.linalg.pinv(aq), dtype=float)
        nr = min(3, p + 1)
        cq[:nr] = pinv[:nr] * sc[:nr, None]
    cq.flags.writeable = False  # cached: shared by every caller
    cd.flags.writeable = False
    return cq, cd


def conv_fits(
    x: Array, n: int, lo: int, hi: int, polyorder: int, h: float, r: float
) -> tuple[Array, Array, Array]:
    """q, q̇, q̈ (n, G) at every grid sample from the fit (`fit_coeffs`) over the samples at offsets
    lo..hi from it (centred: -half..half; causal: -2 half..0), of q rows x[:n] and, when r > 0,
    logged q̇ rows x[n:2n], as FFT convolutions in overlapping frames (one forward transform of
    all rows); where the window leaves the data, the fit of the data's first or last window."""
    cq, cd = fit_coeffs(lo, hi, polyorder, h, r)
    rows = 2 * n if r > 0 else n
    x = x[:rows]
    g = x.shape[1]
    win = hi - lo + 1
    nfft = max(4096, 1 << (4 * win - 1).bit_length())
    hop = nfft - (win - 1)
    nb = -(-g // hop)
    x0 = x.mean(axis=1, keepdims=True)  # constants out, for the rounding
    xp = np.zeros((rows, (nb - 1) * hop + nfft))
    np.subtract(x, x0, out=xp[:, -lo : -lo + g])
    spec = np.fft.rfft(sliding_window_view(xp, nfft, axis=1)[:, ::hop], axis=2)
    outs = []
    for d in range(3):
        # out[i] = sum over offsets o of c[o] x[i + o]: a convolution with c reversed
        y = np.fft.irfft(spec[:n] * np.fft.rfft(cq[d, ::-1], n=nfft), n=nfft, axis=2)
        if r > 0:
            y += np.fft.irfft(spec[n:] * np.fft.rfft(cd[d, ::-1], n=nfft), n=nfft, axis=2)
        y = y[:, :, win - 1 :].reshape(n, nb * hop)[:, :g]
        y += x0[:n] * cq[d].sum()
        if r > 0:
            y += x0[n:] * cd[d].sum()
        outs.append(np.ascontiguousarray(y))
    ends = np.unique(np.concatenate([np.arange(min(-lo, g)), np.arange(max(0, g - hi), g)]))
    if ends.size:
        fits = local_fits(
            x,
            n,
            ends,
            np.zeros(ends.size, np.int64),
            np.full(ends.size, g, np.int64),
            np.full(ends.size, win // 2, np.int64),
            polyorder,
            h,
            r,
        )
        for o, f in zip(outs, fits, strict=True):
            o[:, ends] = f
    return outs[0], outs[1], outs[2]


#: Samples per piece in `local_fits` (memory per piece: n joints x this x window x 8 bytes).
LOCAL_FIT_ROWS = 2048


def local_fits(
    x: Array,
    n: int,
    at: np.ndarray,
    seg_lo: np.ndarray,
    seg_hi: np.ndarray,
    half: np.ndarray,
    polyorder: int,
    h: float,
    r: float,
    sigma: tuple[Array, Array] | None = None,
) -> tuple[Array, ...]:
    """q, q̇, q̈ (n, k) at grid samples `at` (k,), each from a fit (`fit_coeffs`) over 2 half + 1
    samples centred on it where its segment [seg_lo, seg_hi) allows, else the segment's first or
    last 2 half + 1 samples (all of it if shorter): fits that never cross a segment's bounds.
    Rows x[:n] are q, x[n:] logged q̇ (used when r > 0). Samples sharing a window shape share
    one set of coefficients. With sigma = (σ_q, σ_q̇) (n,) each, also the variance (n, k) of
    each q̈ from white noise of those sigmas."""
    at = np.asarray(at, np.int64)
    L = 2 * half
    lo = np.maximum(seg_lo, at - half)
    hi = np.minimum(seg_hi - 1, lo + L)
    lo = np.maximum(seg_lo, hi - L)
    # one int64 key per window shape (np.unique on rows sorts a structured view: 10x slower)
    span = int(np.max(L, initial=0)) + 1
    key = (lo - at + span) * (2 * span + 1) + (hi - at + span)
    uniq, inv = np.unique(key, return_inverse=True)
    inv = inv.reshape(-1)
    u_lo = uniq // (2 * span + 1) - span
    u_hi = uniq % (2 * span + 1) - span
    nout = 3 if sigma is None else 4
    coeffs = [fit_coeffs(int(a), int(b), polyorder, h, r) for a, b in zip(u_lo, u_hi, strict=True)]
    if USE_KERNEL and _align_kernel.window_fits is not None:
        mw = int(np.max(u_hi - u_lo)) + 1
        cq_all = np.zeros((uniq.size, 3, mw))
        cd_all = np.zeros((uniq.size, 3, mw))
        for s_, (cq, cd) in enumerate(coeffs):
            cq_all[s_, :, : cq.shape[1]] = cq
            cd_all[s_, :, : cd.shape[1]] = cd
        res3 = np.empty((3, n, at.size))
        _align_kernel.window_fits(
            np.ascontiguousarray(x), n, at, inv.astype(np.int64), u_lo.astype(np.int64),
            (u_hi - u_lo + 1).astype(np.int64), cq_all, cd_all, r > 0, res3,
        )  # fmt: skip
        out: tuple[Array, ...] = (res3[0], res3[1], res3[2])
        if sigma is not None:
            vq = (cq_all[:, 2] ** 2).sum(axis=1)  # (S,)
            vd = (cd_all[:, 2] ** 2).sum(axis=1)
            var = sigma[0][:, None] ** 2 * vq[None] + sigma[1][:, None] ** 2 * vd[None]  # (n, S)
            out += (var[:, inv],)
        return out
    out = tuple(np.empty((n, at.size)) for _ in range(nout))
    order = np.argsort(inv, kind="stable")
    cuts = np.searchsorted(inv[order], np.arange(1, uniq.size))
    for (a, b), (cq, cd), shape_rows in zip(
        zip(u_lo, u_hi, strict=True), coeffs, np.split(order, cuts), strict=True
    ):
        offs = np.arange(a, b + 1)[None]
        # In pieces of LOCAL_FIT_ROWS samples: the gathered windows (n, k, m) stay in cache
        # instead of a multi-GB array on a long log with many contacts.
        for s in range(0, shape_rows.size, LOCAL_FIT_ROWS):
            rows = shape_rows[s : s + LOCAL_FIT_ROWS]
            idx = at[rows][:, None] + offs  # (k, m)
            res = x[:n][:, idx] @ cq.T  # (n, k, 3): one matrix product (BLAS)
            if r > 0:
                res += x[n:][:, idx] @ cd.T
            for d in range(3):
                out[d][:, rows] = res[:, :, d]
        rows = shape_rows
        if sigma is not None:
            var = sigma[0] ** 2 * (cq[2] ** 2).sum() + sigma[1] ** 2 * (cd[2] ** 2).sum()
            out[3][:, rows] = var[:, None]
    return out


def noise_sigma(x: Array, order: int) -> Array:
    """Robust per-row white-noise sigma (c,) of rows x (c, N) from their order-th differences
    (a smooth signal's are far below the noise): MAD over the binomial coefficients' norm."""
    d = np.diff(x, n=order, axis=1)
    norm = math.sqrt(math.comb(2 * order, order))
    med = np.median(d, axis=1, keepdims=True)
    return np.asarray(np.median(np.abs(d - med), axis=1) * 1.4826 / norm)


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
    fuse_velocity: bool = False,
) -> Aligned:
    """Align joints (T_j, n) and currents (T_c, m) onto the F/T stamps (T,); see `Aligned`.

    fuse_velocity: with logged velocities, fit q and q̇ together, each weighted by its measured
    noise (else q̇, q̈ from the logged q̇ alone, as before issue 14); the default is the settings'
    (`[alignment] fuse_joint_velocity`)."""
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
    r = 0.0
    raw = np.ascontiguousarray(jv.T)
    sig_q = noise_sigma(raw[:cols], 4)
    sig_qd = np.zeros(cols)
    if qd is None:
        q_s, qd_s, qdd_s = _savgol(on_grid, win, derivative_polyorder, h, (0, 1, 2))
    elif not fuse_velocity:
        (q_s,) = _savgol(on_grid[:cols], win, derivative_polyorder, h, (0,))
        qd_s, qdd_s = _savgol(on_grid[cols:], win, derivative_polyorder, h, (0, 1))
    else:
        # q and the logged q̇ in one weighted fit, each by its own noise (measured on the raw
        # samples): q̇ carries the fast part of q̈ far better than twice-differentiated q does in
        # short windows, and q the slow part (issue 14's measurements, METHOD.md section 5).
        sig_qd = noise_sigma(raw[cols:], 3)
        sq, sd = float(np.median(sig_q)), float(np.median(sig_qd))
        r = sq / sd if sd > 0 and sq > 0 else (0.0 if sd > 0 else 1e3 * h)
        half = win // 2
        q_s, qd_s, qdd_s = conv_fits(on_grid, cols, -half, half, derivative_polyorder, h, r)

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
    fit = JointFit(
        grid,
        h,
        on_grid,
        q_s,
        qd_s,
        qdd_s,
        win // 2,
        derivative_polyorder,
        r,
        sig_q,
        sig_qd if r > 0 else np.zeros(cols),
    )
    return Aligned(t, wrench_sign * w, q_ft, qd_ft, qdd_ft, valid, cur, tuple(notes), 1.0 / h, fit)


def causal(al: Aligned, polyorder: int = 3) -> Aligned:
    """q, q̇, q̈ at every sample from fits over the first pass's window length ending at the sample
    (no future data: a contact's reaction cannot show before it starts). Noisier and lagging
    compared to the centred fits, for detection only."""
    f = al.fit
    if f is None:
        return al
    n = f.q.shape[0]
    q, qd, qdd = conv_fits(f.x, n, -2 * f.half, 0, polyorder, f.h, f.r)
    a, b, c = _hermite(f.grid, al.t_ns, q, qd, qdd)
    return replace(al, q=a, qd=b, qdd=c)


def rederive(
    al: Aligned,
    onsets_ns: np.ndarray,
    ends_ns: np.ndarray,
    *,
    min_half_s: float = 0.01,
    growth: float = 1.0,
    polyorder: int = 3,
) -> tuple[Aligned, np.ndarray]:
    """q, q̇, q̈ of the first pass fitted again with breakpoints at contact onsets and ends, where
    the arm's reaction bursts: no fit crosses a breakpoint. Near them (polynomials of order
    polyorder) each sample and joint takes the widest of windows of half-width min_half_s × 2^k
    up to the first pass's whose q̈ agrees with every narrower one's (intersection of confidence
    intervals): a reaction's bursts are followed where they would bias a wide window, and where
    the arm does not react the wide windows' low noise is kept. After an end the half-width is at
    most growth × the distance to it. Beyond the first pass's half window from every breakpoint
    (and outside contacts) nothing changes.

    Returns the new Aligned and the F/T samples (T,) bool whose q, q̇, q̈ changed.
    """
    f = al.fit
    changed = np.zeros(al.t_ns.size, dtype=bool)
    if f is None or onsets_ns.size + ends_ns.size == 0:
        return al, changed
    g = f.grid.size
    n = f.q.shape[0]
    tb = np.concatenate([onsets_ns, ends_ns])
    is_end = np.concatenate([np.zeros(onsets_ns.size, bool), np.ones(ends_ns.size, bool)])
    # b: the first grid node at or after each breakpoint (segments are [b_k, b_k+1))
    b = np.clip(np.searchsorted(f.grid, tb, side="left"), 1, g - 1)
    order = np.lexsort((~is_end, b))
    b, is_end = b[order], is_end[order]
    hmin = max(2, round(min_half_s / f.h))
    keep = np.concatenate([[True], np.diff(b) > 2 * hmin])  # closer: the first one stands
    b, is_end = b[keep], is_end[keep]
    H = f.half
    mark = np.zeros(g + 1, dtype=np.int64)  # the grid nodes within H of a breakpoint ...
    np.add.at(mark, np.clip(b - H - 1, 0, g), 1)
    np.add.at(mark, np.clip(b + H + 1, 0, g), -1)
    on = np.flatnonzero(~is_end[:-1] & is_end[1:])  # ... and inside a contact
    np.add.at(mark, b[on], 1)
    np.add.at(mark, b[on + 1], -1)
    at = np.flatnonzero(np.cumsum(mark[:g]) > 0)
    if at.size == 0:
        return al, changed
    k = np.searchsorted(b, at, side="right")  # segment number
    bounds = np.concatenate([[0], b, [g]])
    seg_lo, seg_hi = bounds[k], bounds[k + 1]
    # After an end the arm settles: windows at most growth × the distance to the end. Inside a
    # contact and before an onset, up to full length, clipped at the breakpoints.
    prev_end = np.concatenate([[False], is_end])[k]  # the segment starts at an end
    next_end = np.concatenate([is_end, [False]])[k]  # the segment ends at an end: in contact
    dist = np.where(prev_end & ~next_end, at - seg_lo + 0.5, np.inf)
    cap = np.clip(np.round(growth * np.minimum(dist, 1e9)), hmin, H).astype(np.int64)
    # Within the cap, the widest window whose estimate of q̈ agrees with every narrower one's
    # (the intersection of confidence intervals, Katkovnik): a reaction's bursts are followed
    # where they bias the wide windows, and where the arm does not react, the wide windows'
    # low noise is kept.
    ladder = np.array(sorted({*(hmin * 2 ** np.arange(8)[hmin * 2 ** np.arange(8) < H]), H}))
    # Every window a ladder step, and whole within its segment: the window shapes (and so the
    # sets of coefficients) stay few however many contacts there are.
    top = np.minimum(cap, np.maximum((seg_hi - seg_lo - 1) // 2, hmin))
    top_step = ladder[np.maximum(np.searchsorted(ladder, top, side="right") - 1, 0)]
    sig = (f.sigma_q, f.sigma_qd)
    fits = [
        local_fits(f.x, n, at, seg_lo, seg_hi, np.minimum(hw, top_step), polyorder, f.h, f.r, sig)
        for hw in ladder
    ]
    est = np.stack([x[2] for x in fits])  # (J, n, k)
    sd = np.sqrt(np.stack([x[3] for x in fits]))
    lo_c = np.maximum.accumulate(est - ICI_SIGMAS * sd, axis=0)
    hi_c = np.minimum.accumulate(est + ICI_SIGMAS * sd, axis=0)
    pick = np.maximum(np.cumprod(lo_c <= hi_c, axis=0).sum(axis=0) - 1, 0)  # (n, k)
    q, qd, qdd = (np.array(v) for v in (f.q, f.qd, f.qdd))
    var = np.broadcast_to(full_var(f)[:, None], q.shape).copy()
    for d, dst in enumerate((q, qd, qdd, var)):
        dst[:, at] = np.take_along_axis(np.stack([x[d] for x in fits]), pick[None], axis=0)[0]
    # the F/T samples whose grid interval touches a changed node
    node = np.zeros(g, dtype=bool)
    node[at] = True
    i0 = _grid_index(f.grid, np.clip(al.t_ns, f.grid[0], f.grid[-1]))
    changed = node[i0] | node[np.minimum(i0 + 1, g - 1)]
    idx = np.flatnonzero(changed)
    q_ft, qd_ft, qdd_ft = (np.array(v) for v in (al.q, al.qd, al.qdd))
    a, bb, c = _hermite(f.grid, al.t_ns[idx], q, qd, qdd)
    q_ft[idx], qd_ft[idx], qdd_ft[idx] = a, bb, c
    sd_ft = np.broadcast_to(np.sqrt(full_var(f)), q_ft.shape).copy()
    sd_ft[idx] = np.sqrt(_interp_linear(f.grid, np.ascontiguousarray(var.T), al.t_ns[idx]))
    return replace(al, q=q_ft, qd=qd_ft, qdd=qdd_ft, qdd_sigma=sd_ft), changed


def full_var(f: JointFit) -> Array:
    """Variance (n,) of the first pass's q̈ (centred full windows) from the joints' noise."""
    cq, cd = fit_coeffs(-f.half, f.half, f.polyorder, f.h, f.r)
    return np.asarray(f.sigma_q**2 * (cq[2] ** 2).sum() + f.sigma_qd**2 * (cd[2] ** 2).sum())
