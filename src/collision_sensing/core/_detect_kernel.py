"""Compiled loops of the onset detector (numba): the causal jump statistic and the per-contact scan.

Both are sequential scans over samples: the jump statistic is a pair of running means and a 6-dof
quadratic form per sample; the contact scan walks from trigger to trigger, follows each contact with
its baseline frozen and refines its onset, which in numpy costs a dozen small array calls per
contact (about a millisecond each time). The functions are plain Python and run as such (slowly)
when numba is not installed; `detect.py` holds the method and its documentation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._jit import jit as _compile


def _prefix(e: Any, cs: Any) -> None:  # pragma: no cover
    """cs[t + 1] = e[0] + ... + e[t], cs[0] = 0 (row-wise prefix sums of e (T, C) into (T+1, C))."""
    n, c = e.shape
    for j in range(c):
        cs[0, j] = 0.0
    for t in range(n):
        for j in range(c):
            cs[t + 1, j] = cs[t, j] + e[t, j]


def _jump_rows(cs: Any, rows: Any, k: int, W: int, gap: int, jump: Any) -> None:  # pragma: no cover
    """jump[i] = the jump statistic's vector at sample rows[i], from the prefix sums cs (T+1, C)
    of the residual: the mean of rows t-k+1..t (shorter at the start) minus the mean of rows
    t-gap-W .. t-gap-1 (what there is of them; the first row uses itself)."""
    c = cs.shape[1]
    for i in range(rows.size):
        t = rows[i]
        lo = max(t - k + 1, 0)
        hi = max(t - gap, 1)
        lo2 = max(hi - W, 0)
        for j in range(c):
            jump[i, j] = (cs[t + 1, j] - cs[lo, j]) / (t + 1 - lo) - (cs[hi, j] - cs[lo2, j]) / (
                hi - lo2
            )


def _stat(
    cs: Any, k: int, W: int, gap: int, Linv: Any, ea: Any, stat: Any
) -> None:  # pragma: no cover
    """For every sample t: ea[t] the causal k-sample mean and stat[t] = |Linv jump_t|^2 (see
    `_jump_rows`), from the prefix sums cs (T+1, C)."""
    n = cs.shape[0] - 1
    c = cs.shape[1]
    d = np.empty(c)
    for t in range(n):
        lo = max(t - k + 1, 0)
        hi = max(t - gap, 1)
        lo2 = max(hi - W, 0)
        for j in range(c):
            m = (cs[t + 1, j] - cs[lo, j]) / (t + 1 - lo)
            ea[t, j] = m
            d[j] = m - (cs[hi, j] - cs[lo2, j]) / (hi - lo2)
        stat[t] = _q(d, Linv)


def _block_medians(
    x: Any, free: Any, edges: Any, max_rows: int, min_rows: Any, med: Any, ok: Any
) -> None:  # pragma: no cover
    """med[b] = column medians of (at most max_rows evenly spread) free rows of block b; ok[b] False
    when the block has fewer than min_rows[b] free rows."""
    n_b = edges.size - 1
    c = x.shape[1]
    for b in range(n_b):
        a0, a1 = edges[b], edges[b + 1]
        idx = np.flatnonzero(free[a0:a1]) + a0
        if idx.size < min_rows[b]:
            ok[b] = False
            continue
        ok[b] = True
        step = max(1, idx.size // max_rows)
        sel = idx[::step]
        for j in range(c):
            med[b, j] = np.median(x[sel, j])


def _interp_rows(t: Any, c: Any, m: Any, out: Any) -> None:  # pragma: no cover
    """out[i] = m linearly interpolated at t[i] between knots c (ascending), constant beyond them
    (np.interp on every column)."""
    n_c = c.size
    i1 = np.searchsorted(c, t)
    for i in range(t.size):
        k = min(max(i1[i], 1), n_c - 1)
        u = (t[i] - c[k - 1]) / (c[k] - c[k - 1])
        u = min(max(u, 0.0), 1.0)
        for j in range(m.shape[1]):
            out[i, j] = m[k - 1, j] + u * (m[k, j] - m[k - 1, j])


def _scan(
    e: Any,
    ea: Any,
    cand: Any,
    valid: Any,
    Linv_j: Any,
    Linv_e: Any,
    W: int,
    gap: int,
    quiet: int,
    min_len: int,
    search: int,
    need: int,
    thr_on: float,
    thr_off: float,
    onset_sigmas: float,
    events: Any,
    trig: Any,
    base: Any,
) -> int:  # pragma: no cover
    """Walk the trigger candidates (ascending sample indices with a jump statistic above thr_on);
    write each contact's [onset, end), trigger and frozen baseline; return how many there are."""
    n, c = e.shape
    in_event = np.zeros(n, dtype=np.bool_)
    B_last = np.zeros(c)
    B = np.zeros(c)
    S = np.zeros(c)
    d = np.zeros(c)
    n_ev = 0
    i_next = 0
    zone_end = 0
    last_end = 0
    pos = 0
    while pos < cand.size:
        c0 = cand[pos]
        if c0 < i_next:
            pos += 1
            continue
        # The local baseline, leaving out earlier contacts; with too little of it left, the last
        # contact's own pre-onset baseline. A running sum over the zone just after a contact.
        t_hit = -1
        blk_end = max(c0 + 1, min(n, zone_end))
        a_cur = max(0, c0 - gap - W)
        b_cur = max(0, c0 - gap)
        cnt = 0
        for j in range(c):
            S[j] = 0.0
        for r in range(a_cur, b_cur):
            if valid[r] and not in_event[r]:
                cnt += 1
                for j in range(c):
                    S[j] += e[r, j]
        for t in range(c0, blk_end):
            a_new = max(0, t - gap - W)
            b_new = max(0, t - gap)
            for r in range(b_cur, b_new):
                if valid[r] and not in_event[r]:
                    cnt += 1
                    for j in range(c):
                        S[j] += e[r, j]
            for r in range(a_cur, a_new):
                if valid[r] and not in_event[r]:
                    cnt -= 1
                    for j in range(c):
                        S[j] -= e[r, j]
            a_cur, b_cur = a_new, b_new
            for j in range(c):
                B[j] = S[j] / cnt if cnt >= need else B_last[j]
                d[j] = ea[t, j] - B[j]
            if _q(d, Linv_j) > thr_on:
                t_hit = t
                break
        if t_hit < 0:
            while pos < cand.size and cand[pos] < blk_end:
                pos += 1
            continue
        # Follow the contact with its baseline frozen: it ends where `quiet` samples in a row are
        # back in the noise (or not analysable).
        end = n
        run = 0
        for t in range(t_hit, n):
            for j in range(c):
                d[j] = ea[t, j] - B[j]
            if (not valid[t]) or _q(d, Linv_j) < thr_off:
                run += 1
                if run == quiet:
                    end = t - quiet + 1
                    break
            else:
                run = 0
        onset = _onset(e, B, Linv_e, t_hit, end, search, gap, onset_sigmas, last_end)
        if end - onset >= min_len:
            events[n_ev, 0] = onset
            events[n_ev, 1] = end
            trig[n_ev] = t_hit
            for j in range(c):
                base[n_ev, j] = B[j]
                B_last[j] = B[j]
            n_ev += 1
            in_event[onset:end] = True
            zone_end = end + gap + W
            last_end = end
        i_next = end + 1
        while pos < cand.size and cand[pos] < i_next:
            pos += 1
    return n_ev


def _q(d: Any, Linv: Any) -> float:  # pragma: no cover
    c = d.size
    s = 0.0
    for i in range(c):
        y = 0.0
        for j in range(i + 1):
            y += Linv[i, j] * d[j]
        s += y * y
    return s


def _onset(
    e: Any,
    B: Any,
    Linv: Any,
    trig: int,
    end: int,
    search: int,
    gap: int,
    onset_sigmas: float,
    not_before: int,
) -> int:  # pragma: no cover
    """Walk back from the trigger to where the raw residual, projected on the contact's whitened
    direction, leaves the noise: the last sample within onset_sigmas of that projection's own
    spread over the stretch before the trigger (at least one white-noise unit). Neither the walk
    nor that stretch reaches before `not_before`, the end of the previous contact."""
    c = e.shape[1]
    seg_end = min(end, trig + 20)
    m = np.zeros(c)
    for t in range(trig, seg_end):
        for j in range(c):
            m[j] += e[t, j] - B[j]
    for j in range(c):
        m[j] /= max(1, seg_end - trig)
    u = np.zeros(c)
    for i in range(c):
        for j in range(i + 1):
            u[i] += Linv[i, j] * m[j]
    norm = np.sqrt((u * u).sum())
    if norm == 0.0:
        return trig
    v = np.zeros(c)  # s_t = (Linv (e_t - B)) . u / |u| = (e_t - B) . v
    for j in range(c):
        for i in range(j, c):
            v[j] += Linv[i, j] * u[i] / norm
    lo = max(0, trig - search, min(not_before, trig))
    # The projection from a further `search` samples back: the reference stretch must reach
    # before a slow contact's start, which is where the walk back is heading.
    lo_ref = max(0, lo - search, min(not_before, trig))
    s = np.empty(trig + 1 - lo_ref)
    for t in range(lo_ref, trig + 1):
        acc = 0.0
        for j in range(c):
            acc += (e[t, j] - B[j]) * v[j]
        s[t - lo_ref] = acc
    # The level from the stretch ending `gap` before the onset found so far (first the trigger):
    # a slow ramp's rising part would otherwise raise it; twice more as the onset moves back.
    onset = trig
    for _ in range(3):
        n_ref = max(0, onset - gap - lo_ref)
        level = 1.0
        if n_ref >= 10:
            ref = s[:n_ref]
            med = np.median(ref)
            mad = 1.4826 * np.median(np.abs(ref - med))
            level = med + onset_sigmas * max(1.0, mad)
        found = lo
        for i in range(s.size - 1, lo - lo_ref - 1, -1):
            if s[i] <= level:
                found = lo_ref + i + 1
                break
        if found == onset:
            break
        onset = found
    return onset


# _q and _onset first: _stat and _scan call them compiled.
_q = _compile(_q)
_onset = _compile(_onset)
prefix = _compile(_prefix)
jump_rows = _compile(_jump_rows)
stat = _compile(_stat)
block_medians = _compile(_block_medians)
interp_rows = _compile(_interp_rows)
scan = _compile(_scan)
