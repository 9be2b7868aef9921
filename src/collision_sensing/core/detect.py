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

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular
from scipy.stats import chi2

from .transforms import Array

#: Rows further than this many robust sigmas from the median are left out of a noise estimate.
TRIM_SIGMAS = 5.0
#: Rows used for the robust centre and spread of a noise estimate.
MEDIAN_ROWS = 50_000
#: The onset is the last sample within this many sigmas of the pre-contact level (on the contact's
#: direction, where a unit is one sigma of white sensor noise or more).
ONSET_SIGMAS = 2.0
#: Rows used for a covariance (evenly spread): plenty for a 6x6 estimate.
COV_ROWS = 200_000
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


def robust_cov(x: Array, floor: Array | None = None) -> Array:
    """Covariance (C, C) of rows x (N, C) with outlying rows trimmed; `floor` (C,) minimum variances."""
    if x.shape[0] < 3:
        c = np.eye(x.shape[1])
    else:
        # The centre and spread from at most MEDIAN_ROWS evenly spread rows: as good, much cheaper.
        sub = x[:: max(1, x.shape[0] // MEDIAN_ROWS)]
        med = np.median(sub, axis=0)
        mad = np.median(np.abs(sub - med), axis=0) * 1.4826
        mad = np.where(mad > 0, mad, np.abs(x - med).mean(axis=0) + 1e-300)
        x = x[:: max(1, x.shape[0] // COV_ROWS)]
        keep = (np.abs(x - med) <= TRIM_SIGMAS * mad).all(axis=1)
        y = x[keep] if keep.sum() > x.shape[1] + 2 else x
        c = np.atleast_2d(np.cov(y, rowvar=False))
        # trimming at 5 sigma drops ~1e-6 of Gaussian mass: no correction needed
    if floor is not None:
        d = np.diag(c).copy()
        c = c + np.diag(np.maximum(floor - d, 0.0))
    d = np.diag(c)
    return c + np.diag(np.maximum(MIN_RELATIVE_VARIANCE * d.max(initial=1e-300) - d, 0.0))


def block_offset(t_ns: np.ndarray, x: Array, free: np.ndarray, window_s: float) -> Array:
    """Offset (T, C): medians of contact-free rows per block of `window_s`, linearly interpolated."""
    n = x.shape[0]
    if not free.any():
        return np.zeros_like(x)
    span_s = (t_ns[-1] - t_ns[0]) * 1e-9
    n_blocks = max(1, int(span_s // window_s))
    if n_blocks < 2:
        return np.broadcast_to(np.median(x[free], axis=0), x.shape).copy()
    edges = np.linspace(0, n, n_blocks + 1).astype(int)
    centres, meds = [], []
    for a, b in itertools.pairwise(edges):
        f = free[a:b]
        if f.sum() >= max(10, (b - a) // 10):
            rows = x[a:b][f]
            meds.append(np.median(rows[:: max(1, rows.shape[0] // BLOCK_MEDIAN_ROWS)], axis=0))
            centres.append(0.5 * (t_ns[a] + t_ns[b - 1]))
    if not meds:
        return np.broadcast_to(np.median(x[free], axis=0), x.shape).copy()
    m = np.array(meds)
    c = np.array(centres)
    out = np.empty_like(x)
    for k in range(x.shape[1]):
        out[:, k] = np.interp(t_ns.astype(float), c, m[:, k])
    return out


def causal_mean(x: Array, k: int) -> Array:
    """Mean of rows t-k+1 .. t for every t (shorter at the start), (T, C)."""
    cs = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    idx = np.arange(1, x.shape[0] + 1)
    lo = np.maximum(idx - k, 0)
    return (cs[idx] - cs[lo]) / (idx - lo)[:, None]


def lagged_mean(x: Array, window: int, gap: int) -> Array:
    """Mean of rows t-gap-window .. t-gap-1 for every t (the local baseline just before t), (T, C).

    Rows without a full history use what there is (the first row uses itself)."""
    cs = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    idx = np.arange(x.shape[0])
    hi = np.clip(idx - gap, 1, None)
    lo = np.clip(hi - window, 0, None)
    return (cs[hi] - cs[lo]) / (hi - lo)[:, None]


def quad(x: Array, cov: Array) -> Array:
    """x_t^T cov^-1 x_t for rows x (T, C)."""
    L = np.linalg.cholesky(cov)
    y = np.linalg.solve(L, x.T)
    out: Array = np.einsum("ct,ct->t", y, y)
    return out


def quad_chol(x: Array, L: Array) -> Array:
    """x_t^T (L L^T)^-1 x_t for rows x (T, C), given the Cholesky factor L of the covariance."""
    y = solve_triangular(L, x.T, lower=True, check_finite=False)
    out: Array = np.einsum("ct,ct->t", y, y)
    return out


def _masked_lagged_mean(x: Array, mask: np.ndarray, idx: np.ndarray, window: int,
                        gap: int) -> tuple[Array, np.ndarray]:
    """For each t in idx (ascending, contiguous), the mean of the masked rows t-gap-window ..
    t-gap-1 of x, and how many rows that was."""
    lo = max(0, int(idx[0]) - gap - window)
    hi = max(lo + 1, int(idx[-1]) - gap)
    m = mask[lo:hi]
    cs = np.zeros((hi - lo + 1, x.shape[1]))
    np.cumsum(x[lo:hi] * m[:, None], axis=0, out=cs[1:])
    cn = np.concatenate([[0], np.cumsum(m)])
    b = np.clip(idx - gap, lo, hi) - lo
    a = np.clip(idx - gap - window, lo, hi) - lo
    cnt = cn[b] - cn[a]
    mean = (cs[b] - cs[a]) / np.maximum(cnt, 1)[:, None]
    return mean, cnt


def first_quiet(below: np.ndarray, run: int) -> int:
    """Index of the first sample that starts `run` consecutive True values in `below`; -1 if none."""
    if below.size < run:
        return -1
    c = np.convolve(below.astype(np.int64), np.ones(run, dtype=np.int64), mode="valid")
    hits = np.flatnonzero(c == run)
    return int(hits[0]) if hits.size else -1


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
) -> Detection:
    """Find contacts in a residual (T, C) sampled at t_ns (T,); valid (T,) marks analysable samples.

    noise_cov (C, C): the sensor's per-sample noise covariance when known; the residual's spread is
    still estimated (it also holds model error) but never taken below it. noise_floor (C,): the
    smallest variances allowed otherwise. See the module docstring for the method.
    """
    n, n_c = residual.shape
    dt_s = float(np.median(np.diff(t_ns))) * 1e-9 if n > 1 else 1e-3
    k = max(1, round(detect_window_s / dt_s))
    W = max(5, round(baseline_window_s / dt_s))
    gap = max(1, round(baseline_gap_s / dt_s))
    quiet = max(1, round(merge_gap_s / dt_s))
    min_len = max(1, round(min_duration_s / dt_s))
    search = max(1, round(onset_search_s / dt_s))
    thr_on = float(chi2.isf(false_alarm_per_sample, n_c))
    thr_off = float(chi2.isf(release_probability, n_c))

    free = valid.copy()
    events = np.zeros((0, 2), dtype=np.int64)
    triggers = np.zeros(0, dtype=np.int64)
    baselines = np.zeros((0, n_c))
    stat = np.zeros(n)
    cov = np.eye(n_c)
    offset = np.zeros_like(residual)
    prev_events: np.ndarray | None = None
    for _ in range(iterations):
        offset = block_offset(t_ns, residual, free, offset_window_s)
        e = residual - offset
        ea = causal_mean(e, k)
        jump = ea - lagged_mean(e, W, gap)
        # The residual holds sensor noise and model error (q̈ from noisy encoders, inertials):
        # estimate its spread, never below the sensor's own noise when that is known.
        floor = noise_floor if noise_cov is None else np.diag(noise_cov)
        cov = robust_cov(e[free] - np.median(e[free], axis=0) if free.sum() > 10 else e, floor)
        # The jump's covariance: a k-sample mean minus a W-sample mean of independent samples;
        # coloured model error makes the real spread larger, so measure it where possible.
        cov_j = cov * (1.0 / k + 1.0 / W)
        if free.sum() > 10 * W:
            cov_j = robust_cov(jump[free], np.diag(cov_j))
        stat = quad(jump, cov_j)
        stat[~valid] = 0.0
        stat[: min(n, gap + max(3, W // 4))] = 0.0  # no baseline yet at the very start
        cand = np.flatnonzero(stat > thr_on)
        L_j = np.asarray(np.linalg.cholesky(cov_j), dtype=np.float64)
        L_e = np.asarray(np.linalg.cholesky(cov), dtype=np.float64)
        ev: list[tuple[int, int]] = []
        trig: list[int] = []
        base: list[Array] = []
        i_next = 0
        zone_end = 0  # samples before this have a recent contact inside their baseline window
        in_event = np.zeros(n, dtype=bool)
        B_last = np.zeros(n_c)
        need = max(3, W // 4)
        pos = 0
        while pos < cand.size:
            c = int(cand[pos])
            if c < i_next:
                pos = int(np.searchsorted(cand, i_next))
                continue
            # The local baseline, leaving out earlier contacts (right after one, the lagged mean
            # still holds it; its pre-onset baseline stands in until the window is clear). The
            # samples of that zone are re-tested together, not one by one.
            blk = np.arange(c, max(c + 1, min(n, zone_end)))
            B_blk, cnt = _masked_lagged_mean(e, valid & ~in_event, blk, W, gap)
            B_blk[cnt < need] = B_last
            hit = np.flatnonzero(quad_chol(ea[blk] - B_blk, L_j) > thr_on)
            if hit.size == 0:
                pos = int(np.searchsorted(cand, blk[-1] + 1))
                continue
            c = int(blk[hit[0]])
            B = B_blk[hit[0]]
            # Follow the contact with its baseline frozen, in growing windows.
            end = -1
            stop = c
            span = max(4 * quiet, int(1.0 / dt_s))
            while end < 0 and stop < n:
                stop = min(n, stop + span)
                d2 = quad_chol(ea[c:stop] - B, L_j)
                below = (d2 < thr_off) | ~valid[c:stop]
                q0 = first_quiet(below, quiet)
                if q0 >= 0:
                    end = c + q0
                span *= 2
            if end < 0:
                end = n
            # The averaged statistic lags by up to k samples: release at the raw level.
            onset = _refine_onset(e, B, L_e, c, end, search, gap)
            if end - onset >= min_len:
                ev.append((onset, end))
                trig.append(c)
                base.append(B + offset[max(0, onset - 1)])
                in_event[onset:end] = True
                B_last = B
                zone_end = end + gap + W
            i_next = end + 1
            pos = int(np.searchsorted(cand, i_next))
        events = np.array(ev, dtype=np.int64).reshape(-1, 2)
        triggers = np.array(trig, dtype=np.int64)
        baselines = np.array(base).reshape(-1, n_c)
        if prev_events is not None and prev_events.shape == events.shape and (
                np.abs(prev_events - events).max(initial=0) <= 1):
            break  # the same contacts again: offset and noise will not change
        prev_events = events
        new_free = valid.copy()
        pad = gap + k
        for a, b in events:
            new_free[max(0, a - pad) : min(n, b + pad)] = False
        if np.array_equal(new_free, free):
            break
        free = new_free
    contact = np.zeros(n, dtype=bool)
    for a, b in events:
        contact[a:b] = True
    return Detection(events, triggers, offset, baselines, cov, stat, thr_on, contact)


def _refine_onset(e: Array, B: Array, L: Array, trig: int, end: int, search: int,
                  gap: int) -> int:
    """Walk back from the trigger to where the raw residual, projected on the contact's direction,
    leaves the noise: the last sample within ONSET_SIGMAS of the projection's own spread over the
    contact-free stretch before the trigger (model error can make that spread wider than the
    sensor's). L: Cholesky factor of the per-sample noise covariance."""
    seg_end = min(end, trig + 20)
    mean_dir = solve_triangular(L, (e[trig:seg_end] - B).mean(axis=0), lower=True,
                                check_finite=False)
    norm = float(np.linalg.norm(mean_dir))
    if norm == 0.0:
        return trig
    u = mean_dir / norm
    lo = max(0, trig - search)
    s = solve_triangular(L, (e[lo : trig + 1] - B).T, lower=True, check_finite=False).T @ u
    ref = s[: max(0, trig - gap - lo)]
    level = 1.0
    if ref.size >= 10:
        med = float(np.median(ref))
        level = med + ONSET_SIGMAS * max(1.0, 1.4826 * float(np.median(np.abs(ref - med))))
    inside = np.flatnonzero(s <= level)
    return lo + int(inside[-1]) + 1 if inside.size else lo
