"""Onset detection on the compensated residual: offset, noise, a causal jump test, hysteresis, refinement.

The residual r = w_meas - w_model holds the sensor offset b (slowly drifting at most), noise and the
contacts. Detection iterates: estimate b from contact-free samples (per-block medians), estimate the
noise, test each sample's causal short average against a local baseline just before it (a chi-square
statistic with 6 degrees of freedom), follow each contact with its pre-onset baseline frozen until the
residual is back in the noise, then refine the onset backwards along the contact's direction.
A centred filter would smear the impact tens of milliseconds into the past: everything here is causal
except the final backward refinement, which only looks at raw samples.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import _detect_kernel as _k
from .stats import chi2_isf
from .types import Array

#: Rows further than this many robust sigmas from the median are left out of a noise estimate.
TRIM_SIGMAS = 5.0
#: Rows used for the robust centre and spread of a noise estimate.
MEDIAN_ROWS = 20_000
#: The onset is the last sample within this many sigmas of the pre-contact level (on the contact's
#: direction, where a unit is one sigma of white sensor noise or more).
ONSET_SIGMAS = 2.0
#: Rows used for a covariance (evenly spread): plenty for a 6x6 estimate.
COV_ROWS = 50_000
#: Rows per offset block used for its median (evenly spread).
BLOCK_MEDIAN_ROWS = 1000
#: Smallest variance any channel is given, relative to the largest (keeps Σ invertible).
MIN_RELATIVE_VARIANCE = 1e-8


@dataclass(frozen=True, eq=False)
class Detection:
    """Result of `detect` for T samples.

    events (E, 2) int: [onset, end) sample indices of each contact; trigger (E,) the sample at which
    it was detected; offset (T, C) the estimated offset b; baseline (E, C) each event's pre-onset
    residual level (offset included); cov (C, C) per-sample noise covariance; statistic (T,) the
    chi-square detection statistic and threshold its trigger level; contact (T,) bool.
    """

    events: np.ndarray
    trigger: np.ndarray
    offset: Array
    baseline: Array
    cov: Array
    statistic: Array
    threshold: float
    contact: np.ndarray
    #: the covariance (C, C) of the jump statistic's mean difference, as used
    cov_jump: Array | None = None


def robust_cov(x: Array, floor: Array | None = None) -> Array:
    """Covariance (C, C) of rows x (N, C) with outlying rows trimmed; `floor` (C,) minimum variances."""
    if x.shape[0] < 3:
        c = np.eye(x.shape[1])
    else:
        # The centre and spread from at most MEDIAN_ROWS evenly spread rows: as good, much cheaper
        # (and column by column on contiguous copies, where the median's partition is fast).
        sub = np.ascontiguousarray(x[:: max(1, x.shape[0] // MEDIAN_ROWS)].T)
        med = np.median(sub, axis=1)
        mad = np.median(np.abs(sub - med[:, None]), axis=1) * 1.4826
        x = x[:: max(1, x.shape[0] // COV_ROWS)]
        mad = np.where(mad > 0, mad, np.abs(x - med).mean(axis=0) + 1e-300)
        keep = (np.abs(x - med) <= TRIM_SIGMAS * mad).all(axis=1)
        y = x[keep] if keep.sum() > x.shape[1] + 2 else x
        c = np.atleast_2d(np.cov(y, rowvar=False))
        # trimming at 5 sigma drops ~1e-6 of Gaussian mass: no correction needed
    if floor is not None:
        d = np.diag(c).copy()
        c = c + np.diag(np.maximum(floor - d, 0.0))
    d = np.diag(c)
    return c + np.diag(np.maximum(MIN_RELATIVE_VARIANCE * d.max(initial=1e-300) - d, 0.0))


#: Once the contacts are known (after the first pass), the offset's blocks are this short (s):
#: a drift is followed closely, and the blocks a long contact covers are left out (interpolated
#: between their neighbours), which the first pass's long blocks cannot do before it knows them.
FOLLOW_WINDOW_S = 1.0


def tracker_window(iteration: int, offset_window_s: float) -> float:
    """The offset tracker's block length in detection pass `iteration`: the settings' window
    first (long enough that an unknown long contact cannot drag a block's median), then at most
    FOLLOW_WINDOW_S with the contacts found left out."""
    return offset_window_s if iteration == 0 else min(offset_window_s, FOLLOW_WINDOW_S)


def block_offset(
    t_ns: np.ndarray, x: Array, free: np.ndarray, window_s: float, origin_ns: int | None = None
) -> Array:
    """Offset (T, C): medians of contact-free rows per block of `window_s`, linearly interpolated.

    origin_ns: blocks on the fixed time grid origin_ns + k window_s (so that a stretch of the log
    gets the same blocks as the whole log: windowed processing); None: n_blocks equal blocks of
    rows over the span."""
    n = x.shape[0]
    if not free.any():
        return np.zeros_like(x)
    span_s = (t_ns[-1] - t_ns[0]) * 1e-9
    n_blocks = max(1, int(span_s // window_s))
    if n_blocks < 2:
        return np.broadcast_to(np.median(x[free], axis=0), x.shape).copy()
    if origin_ns is None:
        edges = np.linspace(0, n, n_blocks + 1).astype(np.int64)
    else:
        w_ns = window_s * 1e9
        k0 = int(np.floor((t_ns[0] - origin_ns) / w_ns))
        k1 = int(np.floor((t_ns[-1] - origin_ns) / w_ns)) + 1
        at = origin_ns + np.round(np.arange(k0 + 1, k1) * w_ns).astype(np.int64)
        edges = np.concatenate([[0], np.searchsorted(t_ns, at), [n]]).astype(np.int64)
        edges = np.unique(edges)
        n_blocks = edges.size - 1
    med = np.zeros((n_blocks, x.shape[1]))
    ok = np.zeros(n_blocks, dtype=bool)
    min_rows = np.maximum(10, np.diff(edges) // 10)
    _k.block_medians(np.ascontiguousarray(x), free, edges, BLOCK_MEDIAN_ROWS, min_rows, med, ok)
    if not ok.any():
        return np.broadcast_to(np.median(x[free], axis=0), x.shape).copy()
    c = 0.5 * (t_ns[edges[:-1]] + t_ns[edges[1:] - 1])[ok]
    m = med[ok]
    if c.size == 1:
        return np.broadcast_to(m[0], x.shape).copy()
    out = np.empty_like(x)
    if origin_ns is None:
        _k.interp_rows(t_ns.astype(float), c, np.ascontiguousarray(m), out)
    else:  # element by element, whatever the arrays' alignment (windowed processing)
        tf = t_ns.astype(float)
        for j in range(x.shape[1]):
            out[:, j] = np.interp(tf, c, m[:, j])
    return out


def _inv_chol(cov: Array) -> Array:
    """Inverse of the lower Cholesky factor of cov (so that x^T cov^-1 x = |L^-1 x|^2)."""
    L = np.linalg.cholesky(cov)
    out: Array = np.ascontiguousarray(np.tril(np.linalg.solve(L, np.eye(L.shape[0]))))
    return out


#: Windowed processing rounds the residual to multiples of 2^-EXACT_BITS (6e-8 N, N m) so that
#: its prefix sums are exact (while below 2^(53 - EXACT_BITS), 5e8): differences of them, the
#: detection's means, then do not depend on where the arrays start.
EXACT_BITS = 24


def _exact_sums(e: Array) -> Array:
    out: Array = np.round(e * 2.0**EXACT_BITS) * 2.0**-EXACT_BITS
    return out


def _subsample(x: Array, rows: np.ndarray, at_most: int) -> Array:
    """At most `at_most` of the rows `rows` of x, evenly spread."""
    out: Array = x[rows[:: max(1, rows.size // at_most)]]
    return out


def detect(
    t_ns: np.ndarray,
    residual: Array,
    valid: np.ndarray,
    *,
    noise_floor: Array | None = None,
    noise_cov: Array | None = None,
    detect_window_s: float = 0.002,
    baseline_window_s: float = 0.2,
    baseline_gap_s: float = 0.01,
    false_alarm_per_sample: float = 1e-10,
    release_probability: float = 1e-4,
    min_duration_s: float = 0.01,
    merge_gap_s: float = 0.02,
    onset_search_s: float = 0.1,
    offset_window_s: float = 5.0,
    iterations: int = 2,
    fixed: tuple[Array, Array, float, int] | None = None,
) -> Detection:
    """Find contacts in a residual (T, C) sampled at t_ns (T,); valid (T,) marks analysable samples.

    noise_cov (C, C): the sensor's per-sample noise covariance when known; the residual's spread is
    still estimated (it also holds model error) but never taken below it. noise_floor (C,): the
    smallest variances allowed otherwise. See the module docstring for the method.
    fixed: (cov, cov_jump, dt_s, origin_ns) measured on the whole log beforehand, for windowed
    processing: every result then depends only on samples nearby (a few offset windows): the
    covariances and sample period are taken as given, the offset's blocks lie on the fixed grid
    from origin_ns and all `iterations` run.
    """
    n, n_c = residual.shape
    dt_s = float(np.median(np.diff(t_ns))) * 1e-9 if n > 1 else 1e-3
    origin: int | None = None
    if fixed is not None:
        dt_s, origin = fixed[2], fixed[3]
    k = max(1, round(detect_window_s / dt_s))
    W = max(5, round(baseline_window_s / dt_s))
    gap = max(1, round(baseline_gap_s / dt_s))
    quiet = max(1, round(merge_gap_s / dt_s))
    min_len = max(1, round(min_duration_s / dt_s))
    search = max(1, round(onset_search_s / dt_s))
    thr_on = chi2_isf(false_alarm_per_sample, n_c)
    thr_off = chi2_isf(release_probability, n_c)

    free = valid.copy()
    events = np.zeros((0, 2), dtype=np.int64)
    triggers = np.zeros(0, dtype=np.int64)
    baselines = np.zeros((0, n_c))
    stat = np.zeros(n)
    cov = np.eye(n_c)
    offset = np.zeros_like(residual)
    prev_events: np.ndarray | None = None
    need = max(3, W // 4)
    for it in range(iterations):
        offset = block_offset(t_ns, residual, free, tracker_window(it, offset_window_s), origin)
        e = np.ascontiguousarray(residual - offset)
        if fixed is not None:
            e = _exact_sums(e)
        cs = np.empty((n + 1, n_c))
        _k.prefix(e, cs)
        # The residual holds sensor noise and model error (q̈ from noisy encoders, inertials):
        # estimate its spread, never below the sensor's own noise when that is known.
        floor = noise_floor if noise_cov is None else np.diag(noise_cov)
        rows = np.flatnonzero(free)
        if fixed is not None:
            cov = fixed[0]
        elif rows.size > 10:
            ef = _subsample(e, rows, COV_ROWS)
            cov = robust_cov(ef - np.median(ef, axis=0), floor)
        else:
            cov = robust_cov(e, floor)
        # The jump's covariance: a k-sample mean minus a W-sample mean of independent samples;
        # coloured model error makes the real spread larger, so measure it where possible (on
        # evenly spread contact-free samples).
        cov_j = cov * (1.0 / k + 1.0 / W)
        if fixed is not None:
            cov_j = fixed[1]
        elif rows.size > 10 * W:
            r = rows[:: max(1, rows.size // COV_ROWS)]
            jump = np.empty((r.size, n_c))
            _k.jump_rows(cs, r, k, W, gap, jump)
            cov_j = robust_cov(jump, np.diag(cov_j))
        Li_j = _inv_chol(cov_j)
        ea = np.empty_like(e)
        stat = np.empty(n)
        _k.stat(cs, k, W, gap, Li_j, ea, stat)
        del cs
        stat[~valid] = 0.0
        stat[: min(n, gap + need)] = 0.0  # no baseline yet at the very start
        cand = np.flatnonzero(stat > thr_on).astype(np.int64)
        ev = np.zeros((cand.size, 2), dtype=np.int64)
        trig = np.zeros(cand.size, dtype=np.int64)
        base = np.zeros((cand.size, n_c))
        # The contact scan (see the module docstring): the local baseline leaves out earlier
        # contacts, each contact is followed with its baseline frozen until `quiet` samples are
        # back in the noise (the averaged statistic lags by up to k samples, so the onset is then
        # refined on raw samples), and contacts shorter than min_len are dropped.
        n_ev = _k.scan(
            e,
            ea,
            cand,
            valid,
            Li_j,
            _inv_chol(cov),
            W,
            gap,
            quiet,
            min_len,
            search,
            need,
            thr_on,
            thr_off,
            ONSET_SIGMAS,
            ev,
            trig,
            base,
        )
        events, triggers = ev[:n_ev], trig[:n_ev]
        baselines = base[:n_ev] + offset[np.maximum(0, events[:, 0] - 1)]
        if (
            fixed is None
            and prev_events is not None
            and prev_events.shape == events.shape
            and (np.abs(prev_events - events).max(initial=0) <= 1)
        ):
            break  # the same contacts again: offset and noise will not change
        prev_events = events
        new_free = valid & ~_spans(n, events, gap + k)
        if fixed is None and np.array_equal(new_free, free):
            break
        free = new_free
    contact = _spans(n, events, 0)
    return Detection(events, triggers, offset, baselines, cov, stat, thr_on, contact, cov_j)


def rebase(
    det: Detection,
    t_ns: np.ndarray,
    residual: Array,
    valid: np.ndarray,
    *,
    noise_floor: Array | None = None,
    noise_cov: Array | None = None,
    baseline_window_s: float = 0.2,
    baseline_gap_s: float = 0.01,
    offset_window_s: float = 5.0,
) -> Detection:
    """The contacts of `det` (found on another residual of the same log) with the offset, noise
    covariance and pre-onset baselines measured again on `residual` (T, C), each as `detect` does
    it: the baseline over the W samples ending `gap` before the trigger, leaving out
    unanalysable samples and earlier contacts."""
    n, n_c = residual.shape
    dt_s = float(np.median(np.diff(t_ns))) * 1e-9 if n > 1 else 1e-3
    W = max(5, round(baseline_window_s / dt_s))
    gap = max(1, round(baseline_gap_s / dt_s))
    k = max(1, round(0.002 / dt_s))
    free = valid & ~_spans(n, det.events, gap + k)
    offset = block_offset(t_ns, residual, free, offset_window_s)
    e = residual - offset
    floor = noise_floor if noise_cov is None else np.diag(noise_cov)
    rows = np.flatnonzero(free)
    ef = _subsample(e, rows, COV_ROWS) if rows.size > 10 else e
    cov = robust_cov(ef - np.median(ef, axis=0), floor)
    use = valid & ~det.contact
    cs = np.concatenate([np.zeros((1, n_c)), np.cumsum(np.where(use[:, None], e, 0.0), axis=0)])
    cn = np.concatenate([[0], np.cumsum(use)])
    hi = np.maximum(0, det.trigger - gap)
    lo = np.maximum(0, det.trigger - gap - W)
    cnt = cn[hi] - cn[lo]
    base = (cs[hi] - cs[lo]) / np.maximum(cnt, 1)[:, None]
    # too little left (a contact right after another): the old baseline, offset-corrected
    old = det.baseline - det.offset[np.maximum(0, det.events[:, 0] - 1)]
    base = np.where((cnt >= max(3, W // 4))[:, None], base, old)
    baseline = base + offset[np.maximum(0, det.events[:, 0] - 1)]
    return replace(det, offset=offset, baseline=baseline, cov=cov)


def _spans(n: int, events: np.ndarray, pad: int) -> np.ndarray:
    """(n,) bool: inside some [onset - pad, end + pad) of events (E, 2)."""
    mark = np.zeros(n + 1, dtype=np.int64)
    np.add.at(mark, np.clip(events[:, 0] - pad, 0, n), 1)
    np.add.at(mark, np.clip(events[:, 1] + pad, 0, n), -1)
    out: np.ndarray = np.cumsum(mark[:n]) > 0
    return out
