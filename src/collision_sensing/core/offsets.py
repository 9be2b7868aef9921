"""Stream time offsets estimated from the log: how late the joint and current stamps are against
the F/T stamps (METHOD.md section 5, "Alignment"; CONTRACT.md "Stamps").

A joint stream stamped late by δ (on receipt, say) makes the model wrench computed from it lag the
true one: M_0(t) = M(t - δ). So on contact-free motion the measured wrench matches the model
wrench read ahead by δ, w(t) ≈ M_0(t + δ) + b(t), and δ is the shift that minimises the residual.
Everything runs on bins of BIN_S (block means of the F/T samples; the model on a uniform grid of the
same step, interpolated linearly):

1. the bias and its drift, b(t), are nuisance: a straight line per BLOCK_S block and axis, fitted
   to the residual (weighted least squares) and taken off both the residual and its derivative;
2. a coarse search over ±SEARCH_S in COARSE_STEP_S steps of a robust cost (each bin's whitened
   chi-square capped at CAP: contacts cost the same at every shift);
3. the bins whose residual stays below the cap at that shift, dilated by DILATE_S, are the
   contact-free ones; Gauss-Newton on the shift there, with dM/dt, to well below a millisecond;
4. the uncertainty: a delete-one jackknife over JACKKNIFE_CHUNKS stretches of the log (model error
   is coloured, so the white-noise formula would be too optimistic), never below that formula.

The current stream: the measured currents against the joint torques the (offset-corrected) model
predicts, with, per joint, a scale (1 / torque constant), rotor inertia (q̈), viscous and Coulomb
friction (q̇, tanh(q̇ / 0.05 rad/s)) and a constant profiled out by least squares at each shift;
coarse search, then parabolic refinement of the cost; jackknife as above.

A log with too little motion (an uncertainty above MAX_STD_S, or too few contact-free bins) says so
and the offset is 0. Pure numpy; the model calls are the core's vectorised kinematics and dynamics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .align import align, clean_stamps
from .dynamics import joint_torques, sensor_wrench
from .model import Arm
from .types import Array, StreamOffset

#: Shifts searched, s (either sign).
SEARCH_S = 0.05
#: Bin (and model grid) step, s.
BIN_S = 0.004
#: Step of the coarse search, s.
COARSE_STEP_S = 0.002
#: Length of the blocks over which bias and drift are a straight line, s.
BLOCK_S = 3.0
#: A bin's whitened chi-square (6 axes) is capped here in the robust cost; above it, not contact-free.
CAP = 36.0
#: Low-pass of the fine estimate: triangular, this long each side, s.
SMOOTH_S = 0.1
#: Contact-free bins: those below the cap, less DILATE_S on either side of any above it, s.
DILATE_S = 0.05
#: Stretches of the log for the jackknife.
JACKKNIFE_CHUNKS = 20
#: Above this uncertainty the log has too little motion to tell, s.
MAX_STD_S = 0.002
#: Fewest contact-free bins for an estimate.
MIN_BINS = 250
#: At most this many bins enter the estimate (evenly spread stretches of a longer log).
MAX_BINS = 5_000


@dataclass(frozen=True, eq=False)
class ModelGrid:
    """The model on a uniform grid: t0_ns and step h (s); value (G, c) and its time derivative
    (G, c); ok (G,) where the model is valid."""

    t0_ns: int
    h: float
    value: Array
    deriv: Array
    ok: np.ndarray

    def at(
        self, t: Array, shift: float, deriv: bool = True
    ) -> tuple[Array, Array | None, np.ndarray]:
        """Value and derivative (N, c) (derivative None unless `deriv`) at times t + shift (s
        after t0_ns), by cubic Hermite interpolation between nodes (values and derivatives), and
        (N,) whether both neighbouring nodes are valid."""
        u = (t + shift) / self.h
        g = self.value.shape[0]
        i = np.clip(np.floor(u).astype(np.int64), 0, g - 2)
        f = np.clip(u - i, 0.0, 1.0)[:, None]
        ok = np.take(self.ok, i) & np.take(self.ok, i + 1) & (u >= 0) & (u <= g - 1)
        p0, p1 = np.take(self.value, i, axis=0), np.take(self.value, i + 1, axis=0)
        m0 = np.take(self.deriv, i, axis=0) * self.h
        m1 = np.take(self.deriv, i + 1, axis=0) * self.h
        f2 = f * f
        f3 = f2 * f
        dp = p1 - p0
        v = p0 + (3 * f2 - 2 * f3) * dp + (f3 - 2 * f2 + f) * m0 + (f3 - f2) * m1
        if not deriv:
            return v, None, ok
        d = (6 * f - 6 * f2) * dp + (3 * f2 - 4 * f + 1) * m0 + (3 * f2 - 2 * f) * m1
        return v, d / self.h, ok


def smoothed(grid: ModelGrid, span: int) -> ModelGrid:
    """The grid's value and derivative low-passed as `_smooth` does (valid nodes only), valid
    where the whole window was."""
    nodes = np.flatnonzero(grid.ok)  # the others are neither used nor filled
    both = np.concatenate([grid.value[nodes], grid.deriv[nodes]], axis=1)
    sm_ok, full_ok = _smooth(both, nodes, np.ones(nodes.size), span)
    sm = np.zeros((grid.value.shape[0], both.shape[1]))
    full = np.zeros(grid.value.shape[0], dtype=bool)
    sm[nodes], full[nodes] = sm_ok, full_ok
    c = grid.value.shape[1]
    return ModelGrid(
        grid.t0_ns,
        grid.h,
        np.ascontiguousarray(sm[:, :c]),
        np.ascontiguousarray(sm[:, c:]),
        grid.ok & full,
    )


def grid_stamps(t_lo_ns: int, t_hi_ns: int) -> np.ndarray:
    """The uniform grid (int64 ns) of step BIN_S covering [t_lo, t_hi]."""
    step = round(BIN_S * 1e9)
    n = max(2, int((t_hi_ns - t_lo_ns) // step) + 1)
    return np.int64(t_lo_ns) + np.arange(n, dtype=np.int64) * step


def make_grid(t_ns: np.ndarray, value: Array, ok: np.ndarray) -> ModelGrid:
    """A ModelGrid from values (G, c) at the uniform stamps t_ns (from `grid_stamps`)."""
    h = BIN_S
    value = np.asarray(value, dtype=float)
    return ModelGrid(int(t_ns[0]), h, value, np.gradient(value, h, axis=0), np.asarray(ok, bool))


def bin_means(
    t_ns: np.ndarray, x: Array, use: np.ndarray, t0_ns: int
) -> tuple[Array, Array, np.ndarray]:
    """Means of the used samples x (N, c) at stamps t_ns in bins of BIN_S from t0_ns: the bins'
    mean times (s after t0_ns) (B,), mean values (B, c) and their bin numbers (B,), occupied bins
    only."""
    step = round(BIN_S * 1e9)
    k = ((t_ns[use] - t0_ns) // step).astype(np.int64)
    if k.size == 0:
        return np.zeros(0), np.zeros((0, x.shape[1])), np.zeros(0, np.int64)
    k0 = int(k.min())
    k = k - k0
    n = np.bincount(k)
    occ = n > 0
    ts = np.bincount(k, weights=(t_ns[use] - t0_ns) * 1e-9)[occ] / n[occ]
    xs = (
        np.stack(
            [np.bincount(k, weights=x[use, c], minlength=n.size)[occ] for c in range(x.shape[1])],
            axis=1,
        )
        / n[occ, None]
    )
    return ts, xs, np.flatnonzero(occ) + k0


def spread_bins(nbin: int, max_bins: int = MAX_BINS, stretch: int = 500) -> np.ndarray:
    """Indices of at most max_bins bins of nbin: all of them, or evenly spread stretches of
    `stretch` consecutive bins."""
    if nbin <= max_bins:
        return np.arange(nbin)
    n_st = max(1, max_bins // stretch)
    starts = np.linspace(0, nbin - stretch, n_st).astype(np.int64)
    return np.unique((starts[:, None] + np.arange(stretch)[None, :]).ravel())


def _detrend(y: Array, t: Array, blk: np.ndarray, w: Array) -> Array:
    """y (N, c) less, per block blk (N,) and column, its weighted (w (N,)) least-squares line in t."""
    nb = int(blk.max()) + 1 if blk.size else 0
    s0 = np.bincount(blk, weights=w, minlength=nb)
    s1 = np.bincount(blk, weights=w * t, minlength=nb)
    s2 = np.bincount(blk, weights=w * t * t, minlength=nb)
    tm = s1 / np.maximum(s0, 1e-300)
    var = s2 / np.maximum(s0, 1e-300) - tm * tm
    out = np.empty_like(y)
    dt = t - tm[blk]
    for c in range(y.shape[1]):
        sy = np.bincount(blk, weights=w * y[:, c], minlength=nb)
        sty = np.bincount(blk, weights=w * dt * y[:, c], minlength=nb)
        a = sy / np.maximum(s0, 1e-300)
        b = np.where(var > 1e-12, sty / np.maximum(s0 * var, 1e-300), 0.0)
        out[:, c] = y[:, c] - a[blk] - b[blk] * dt
    return out


def _smooth(y: Array, bins: np.ndarray, wt: Array, span: int) -> tuple[Array, np.ndarray]:
    """y (N, c) at sorted bin numbers bins (N,) low-passed by a triangular window of about
    2 span + 1 bins (a centred box applied twice), as a normalised convolution with weights wt
    (N,): bins of weight 0 (contacts) neither contribute nor are filled from nowhere. Also
    (N,) whether a bin's whole window had weight 1 (a symmetric window: its value is comparable
    with the same filter's output on complete data)."""
    if bins.size == 0:  # nothing to smooth (a log too short or too damaged for any node)
        return np.zeros((0, y.shape[1])), np.zeros(0, dtype=bool)
    h = max(1, span // 2)
    pad = 2 * h + 1
    # Gaps wider than the window are shortened to just over it (the spread stretches of a long
    # log would otherwise make the dense rows span the whole log).
    step = np.minimum(np.diff(bins), 2 * pad + 2)
    pos = np.concatenate([[0], np.cumsum(step)]) + pad
    n = int(pos[-1]) - pad + 1
    dense = np.zeros((n + 2 * pad, y.shape[1] + 1))
    dense[pos, :-1] = y * wt[:, None]
    dense[pos, -1] = wt
    for _ in range(2):  # a centred box of 2 h + 1, twice
        c = np.cumsum(dense, axis=0)
        out = np.zeros_like(dense)
        out[h + 1 : -h] = c[2 * h + 1 :] - c[: -2 * h - 1]
        dense = out
    got = dense[pos]
    full = got[:, -1] > (2 * h + 1) ** 2 - 1e-6
    return got[:, :-1] / np.maximum(got[:, -1:], 1e-12), full


def _block_median(y: Array, blk: np.ndarray) -> Array:
    """Per block (blk (N,) sorted, 0..nb-1) and column the median of y (N, c), (nb, c)."""
    nb = int(blk[-1]) + 1
    start = np.searchsorted(blk, np.arange(nb))
    end = np.searchsorted(blk, np.arange(nb), side="right")
    out = np.zeros((nb, y.shape[1]))
    for c in range(y.shape[1]):
        srt = y[np.lexsort((y[:, c], blk)), c]  # by block, then value
        lo, hi = (start + end - 1) // 2, (start + end) // 2
        ok = end > start
        out[ok, c] = 0.5 * (srt[lo[ok]] + srt[np.minimum(hi[ok], y.shape[0] - 1)])
    return out


def _dilate(bad: np.ndarray, bins: np.ndarray, n: int) -> np.ndarray:
    """True for bins within n bin numbers of a bad one (bins: sorted bin numbers)."""
    if not bad.any():
        return bad
    b = bins[bad]
    lo = np.searchsorted(b, bins - n, side="left")
    hi = np.searchsorted(b, bins + n, side="right")
    return hi > lo


def _jackknife(num: Array, den: Array, chunk: np.ndarray, k: int) -> float:
    """Jackknife standard error of sum(num)/sum(den) over k chunks (chunk (N,) in 0..k-1)."""
    a = np.bincount(chunk, weights=num, minlength=k)
    b = np.bincount(chunk, weights=den, minlength=k)
    keep = b > 0
    if keep.sum() < 3:
        return float("inf")
    a, b = a[keep], b[keep]
    loo = (a.sum() - a) / np.maximum(b.sum() - b, 1e-300)
    m = keep.sum()
    return float(np.sqrt((m - 1) / m * ((loo - loo.mean()) ** 2).sum()))


@dataclass(frozen=True, eq=False)
class WrenchFit:
    """The F/T match: the offset, its uncertainty, the contact-free bins (bin numbers) and a note
    when there is no estimate."""

    offset: StreamOffset
    free_bins: np.ndarray


def estimate_wrench_shift(
    t: Array, w: Array, bins: np.ndarray, model: ModelGrid, stream: str = "joints"
) -> WrenchFit:
    """The shift τ (s) with w(t) ≈ model(t + τ) + bias line per block, on the bins' mean times t
    (B,) (s after model.t0_ns), mean wrenches w (B, 6) and bin numbers bins (B,)."""
    none = np.zeros(0, np.int64)

    def fail(why: str) -> WrenchFit:
        return WrenchFit(StreamOffset(stream, 0.0, 0.0, "too little motion", why), none)

    if t.size < MIN_BINS:
        return fail(f"only {t.size} bins of data")
    blk = ((t - t[0]) // BLOCK_S).astype(np.int64)
    ok0 = model.at(t, -SEARCH_S)[2] & model.at(t, SEARCH_S)[2]
    if ok0.sum() < MIN_BINS:
        return fail("too little joint data overlaps the F/T data")
    t, w, bins, blk = t[ok0], w[ok0], bins[ok0], blk[ok0]

    def resid(tau: float, weight: Array, sub: slice = slice(None)) -> Array:
        m, _, _ = model.at(t[sub], tau, deriv=False)
        return _detrend(w[sub] - m, t[sub], blk[sub], weight[sub])

    def scale(r: Array) -> Array:
        med = np.median(r, axis=0)
        return np.maximum(1.4826 * np.median(np.abs(r - med), axis=0), 1e-9)

    dil = max(1, round(DILATE_S / BIN_S))
    # A first, lenient scale per axis: the residual at no shift against a robust level per block
    # (the block's median: contacts would drag a least-squares line).
    r = w - model.at(t, 0.0)[0]
    r = r - _block_median(r, blk)[blk]
    s = scale(r)
    free = ~_dilate(((r / s) ** 2).sum(axis=1) > CAP, bins, dil)

    def search(shifts: Array, s: Array, free: np.ndarray, sub: slice) -> tuple[float, Array]:
        """The shift of least robust cost, and each bin's least chi-square over the shifts: a
        contact fits no shift, a bin of motion fits some (so the contact-free bins are chosen
        whatever the shift, without favouring one)."""
        wt = free.astype(float)
        costs = np.empty(shifts.size)
        least = np.full(t[sub].size, np.inf)
        for k, tau in enumerate(shifts):  # whole-array evaluations, one per shift
            chi = ((resid(float(tau), wt, sub) / s) ** 2).sum(axis=1)
            np.minimum(least, chi, out=least)
            costs[k] = np.minimum(chi, CAP).sum()
        return float(shifts[int(np.argmin(costs))]), least

    # Every other bin over the whole range, then every bin near the best shift.
    tau, _ = search(
        np.arange(-SEARCH_S, SEARCH_S + 1e-12, COARSE_STEP_S), s, free, slice(None, None, 2)
    )
    near = tau + np.arange(-2, 3) * COARSE_STEP_S
    tau, least = search(near[np.abs(near) <= SEARCH_S], s, free, slice(None))
    free = ~_dilate(least > CAP, bins, dil)
    if free.sum() < MIN_BINS:
        return fail(f"only {int(free.sum())} contact-free bins")
    # Gauss-Newton on the contact-free bins, both sides low-passed alike (the model's error from
    # differentiated encoders is broadband; the motion that tells the shift is slow).
    span = max(1, round(SMOOTH_S / BIN_S))
    fw, full = _smooth(w, bins, free.astype(float), span)
    ms = smoothed(model, span)
    free &= full & ms.at(t, -SEARCH_S, deriv=False)[2] & ms.at(t, SEARCH_S, deriv=False)[2]
    if free.sum() < MIN_BINS:
        return fail(f"only {int(free.sum())} contact-free bins")
    wt = free.astype(float)

    def resid_lp(tau: float) -> tuple[Array, Array]:
        m, d, _ = ms.at(t, tau)
        assert d is not None
        return _detrend(fw - m, t, blk, wt), _detrend(d, t, blk, wt)

    r, _ = resid_lp(tau)
    s = scale(r[free])
    for _ in range(8):
        r, j = resid_lp(tau)
        rw, jw = (r / s)[free], (j / s)[free]
        den = float((jw * jw).sum())
        if den <= 0:
            return fail("the model wrench does not change")
        step = float((rw * jw).sum()) / den
        tau += float(np.clip(step, -COARSE_STEP_S, COARSE_STEP_S))
        if abs(step) < 1e-7:
            break
    r, j = resid_lp(tau)
    rw, jw = (r / s)[free], (j / s)[free]
    den = float((jw * jw).sum())
    # white-noise formula with one independent value per low-pass span
    chi = float((rw * rw).sum()) / max(1, rw.size - 1)
    formal = float(np.sqrt(chi / den * span))
    tf = t[free]
    chunk = np.minimum(
        ((tf - tf[0]) / max(tf[-1] - tf[0], 1e-9) * JACKKNIFE_CHUNKS).astype(np.int64),
        JACKKNIFE_CHUNKS - 1,
    )
    num = (rw * jw).sum(axis=1)
    jk = _jackknife(num, (jw * jw).sum(axis=1), chunk, JACKKNIFE_CHUNKS)
    std = max(formal, jk)
    if not np.isfinite(std) or std > MAX_STD_S:
        return fail(f"uncertainty {std * 1e3:.1f} ms")
    if abs(tau) >= SEARCH_S - 1e-9:
        return WrenchFit(
            StreamOffset(
                stream, 0.0, 0.0, "not estimated", f"beyond the ±{SEARCH_S * 1e3:.0f} ms searched"
            ),
            none,
        )
    return WrenchFit(StreamOffset(stream, tau, std, "estimated"), bins[free])


FRICTION_SCALE = 0.05  # rad/s: the Coulomb friction regressor is tanh(q̇ / FRICTION_SCALE)


def estimate_current_shift(
    t: Array,
    cur: Array,
    bins: np.ndarray,
    free_bins: np.ndarray,
    regress: Callable[[Array, float], tuple[Array, np.ndarray]],
    stream: str = "currents",
) -> StreamOffset:
    """The shift τ (s) with cur(t) ≈ per joint a linear combination of regress(t, -τ) (the
    model's joint torques and friction/inertia terms at t - τ): bins' mean times t (B,), mean
    currents cur (B, m), bin numbers bins (B,); free_bins: the contact-free bin numbers (from
    the F/T match). regress(t, shift) -> X (B, m, p), ok (B,)."""

    def fail(why: str) -> StreamOffset:
        return StreamOffset(stream, 0.0, 0.0, "too little motion", why)

    keep = np.isin(bins, free_bins)
    t, cur, bins = t[keep], cur[keep], bins[keep]
    if t.size < MIN_BINS:
        return fail(f"only {t.size} contact-free bins of currents")
    ok = regress(t, SEARCH_S)[1] & regress(t, -SEARCH_S)[1]
    t, cur, bins = t[ok], cur[ok], bins[ok]
    if t.size < MIN_BINS:
        return fail("too little joint data overlaps the currents")
    chunk = np.minimum(
        ((t - t[0]) / max(t[-1] - t[0], 1e-9) * JACKKNIFE_CHUNKS).astype(np.int64),
        JACKKNIFE_CHUNKS - 1,
    )
    # Both sides low-passed alike, as for the wrench (the gaps left by contacts are not filled).
    span = max(1, round(SMOOTH_S / BIN_S))
    cur, full = _smooth(cur, bins, np.ones(t.size), span)
    t, cur, chunk = t[full], cur[full], chunk[full]
    if t.size < MIN_BINS:
        return fail(f"only {t.size} contact-free bins of currents")

    def rss(tau: float, sub: slice = slice(None)) -> Array:
        """Per chunk and joint the residual sum of squares (K, m) at shift tau."""
        X, _ = regress(t[sub], -tau)
        y = cur[sub]
        xtx = np.einsum("bmp,bmq->mpq", X, X)
        xty = np.einsum("bmp,bm->mp", X, y)
        ridge = 1e-9 * np.trace(xtx, axis1=1, axis2=2)[:, None, None] * np.eye(X.shape[2])
        beta = np.linalg.solve(xtx + ridge, xty[..., None])[..., 0]
        e = y - np.einsum("bmp,mp->bm", X, beta)
        return np.stack(
            [
                np.bincount(chunk[sub], weights=e[:, k] ** 2, minlength=JACKKNIFE_CHUNKS)
                for k in range(cur.shape[1])
            ],
            axis=1,
        )

    shifts = np.arange(-SEARCH_S, SEARCH_S + 1e-12, COARSE_STEP_S)
    per = np.stack([rss(float(x), slice(None, None, 4)) for x in shifts])  # (S, K, m)
    var = np.maximum(per.sum(axis=1).min(axis=0) / t[::4].size, 1e-30)  # per joint, at its best
    active = per.sum(axis=1).max(axis=0) > per.sum(axis=1).min(axis=0) * (1 + 1e-6)
    if not active.any():
        return fail("the currents do not follow the model")
    cost = (per[:, :, active].sum(axis=1) / var[active]).sum(axis=1)
    tau = float(shifts[int(np.argmin(cost))])
    h = COARSE_STEP_S
    for _ in range(3):  # parabola through three costs, the step shrinking
        c3 = np.stack([rss(tau + d) for d in (-h, 0.0, h)])[:, :, active] / var[active]
        tot = c3.sum(axis=(1, 2))
        curv = tot[0] - 2 * tot[1] + tot[2]
        if curv <= 0:
            return fail("the cost has no minimum")
        tau += float(np.clip(0.5 * h * (tot[0] - tot[2]) / curv, -h, h))
        h /= 4
    c3 = np.stack([rss(tau + d) for d in (-h, 0.0, h)])[:, :, active] / var[active]
    per_chunk = c3.sum(axis=2)  # (3, K)
    tot = per_chunk.sum(axis=1)
    curv = (tot[0] - 2 * tot[1] + tot[2]) / h**2
    # cost = chi-square: var = 2 / C'', one independent value per low-pass span
    formal = float(np.sqrt(2.0 * span / max(curv, 1e-300)))
    loo = tot[:, None] - per_chunk  # leave one chunk out
    cl = loo[0] - 2 * loo[1] + loo[2]
    if (cl <= 0).any():
        return fail("the cost has no minimum without one stretch of the log")
    vert = tau + 0.5 * h * (loo[0] - loo[2]) / cl
    k = vert.size
    jk = float(np.sqrt((k - 1) / k * ((vert - vert.mean()) ** 2).sum()))
    std = max(formal, jk)
    if not np.isfinite(std) or std > MAX_STD_S:
        return fail(f"uncertainty {std * 1e3:.1f} ms")
    if abs(tau) >= SEARCH_S - 1e-9:
        return StreamOffset(
            stream, 0.0, 0.0, "not estimated", f"beyond the ±{SEARCH_S * 1e3:.0f} ms searched"
        )
    return StreamOffset(stream, tau, std, "estimated")


def _model_nodes(n_grid: int) -> tuple[np.ndarray, np.ndarray]:
    """The grid nodes the estimate uses (all, or evenly spread stretches, each with SEARCH_S of
    margin) and, among them, those whose neighbours are computed too (for dM/dt)."""
    use = np.zeros(n_grid, dtype=bool)
    margin = int(np.ceil(SEARCH_S / BIN_S)) + 2
    sel = spread_bins(n_grid)
    use[sel] = True
    if sel.size < n_grid:
        near = _dilate(use, np.arange(n_grid), margin)
        use = near
    inner = use.copy()
    inner[1:] &= use[:-1]
    inner[:-1] &= use[1:]
    inner[[0, -1]] = False
    return use, inner


def estimate_offsets(
    arm: Arm,
    ft_t_ns: np.ndarray,
    wrench: Array,
    joint_t_ns: np.ndarray,
    q: Array,
    qd: Array | None,
    current_t_ns: np.ndarray | None,
    current: Array | None,
    *,
    gravity: Array,
    joint_setting: float | str = "auto",
    current_setting: float | str = "auto",
    align_kw: dict[str, Any] | None = None,
) -> tuple[StreamOffset, StreamOffset | None]:
    """The joint and current streams' offsets against the F/T stream (see the module docstring):
    a number in the settings is taken as it is, "auto" is estimated. wrench (T, 6) with the
    settings' sign applied; q, qd (T_j, n) the arm's joint columns (mimic and fixed joints
    filled); current (T_c, n) per arm joint (NaN-free columns; a joint without a current channel
    all zero)."""
    kw = align_kw or {}
    has_cur = current is not None and current_t_ns is not None and current_t_ns.size > 1
    cur_fixed = None
    if not isinstance(current_setting, str):
        cur_fixed = StreamOffset("currents", float(current_setting), 0.0, "settings")
    if not isinstance(joint_setting, str):
        j_off = StreamOffset("joints", float(joint_setting), 0.0, "settings")
        if not has_cur or cur_fixed is not None:
            return j_off, cur_fixed if has_cur else None
    tf, wf, _ = clean_stamps(ft_t_ns, wrench, "F/T")
    tj, _, _ = clean_stamps(joint_t_ns, q, "joints")
    if tj.size < 8 or tf.size < 8:
        why = StreamOffset("joints", 0.0, 0.0, "too little motion", "too few samples")
        return why, (
            cur_fixed or StreamOffset("currents", 0.0, 0.0, "too little motion", "too few samples")
        ) if has_cur else None
    grid = grid_stamps(max(int(tf[0]), int(tj[0])), min(int(tf[-1]), int(tj[-1])))
    use, inner = _model_nodes(grid.size)
    al = align(grid[use], np.zeros((int(use.sum()), 6)), joint_t_ns, q, qd=qd, **kw)
    ok = np.zeros(grid.size, dtype=bool)
    ok[use] = al.valid
    ok &= inner

    def on_grid(x: Array) -> Array:
        full = np.zeros((grid.size, x.shape[1]))
        full[use] = x
        return full

    if isinstance(joint_setting, str):
        mw = make_grid(grid, on_grid(sensor_wrench(arm, al.q, al.qd, al.qdd, gravity)), ok)
        tb, wb, kb = bin_means(tf, wf, np.ones(tf.size, dtype=bool), int(grid[0]))
        sel = ok[np.clip(kb, 0, grid.size - 1)] & (kb >= 0) & (kb < grid.size)
        fit = estimate_wrench_shift(tb[sel], wb[sel], kb[sel], mw, "joints")
        j_off, free = fit.offset, fit.free_bins
    else:
        free = np.flatnonzero(ok)  # the F/T match did not run: every bin counts as free
    if not has_cur:
        return j_off, None
    if cur_fixed is not None:
        return j_off, cur_fixed
    assert current is not None and current_t_ns is not None
    if j_off.how not in ("estimated", "settings"):  # no contact-free bins from the F/T match
        free = np.flatnonzero(ok)
    tau = on_grid(joint_torques(arm, al.q, al.qd, al.qdd, gravity))
    qd_g, qdd_g = on_grid(al.qd), on_grid(al.qdd)
    cols = np.flatnonzero(np.nanmax(np.abs(current), axis=0) > 0)
    if cols.size == 0:
        return j_off, StreamOffset("currents", 0.0, 0.0, "not estimated", "no current data")
    feats = np.stack(
        [tau[:, cols], qdd_g[:, cols], qd_g[:, cols], np.tanh(qd_g[:, cols] / FRICTION_SCALE)],
        axis=2,
    )  # (G, m, 4)
    g_feat = smoothed(
        make_grid(grid, feats.reshape(grid.size, -1), ok), max(1, round(SMOOTH_S / BIN_S))
    )
    m = cols.size

    def regress(t: Array, shift: float) -> tuple[Array, np.ndarray]:
        v, _, good = g_feat.at(t, shift + j_off.offset_s, deriv=False)
        X = np.concatenate([v.reshape(-1, m, 4), np.ones((t.size, m, 1))], axis=2)
        return X, good

    tc, cc, _ = clean_stamps(current_t_ns, current[:, cols], "currents")
    tb, cb, kb = bin_means(tc, cc, np.ones(tc.size, dtype=bool), int(grid[0]))
    inside = (kb >= 0) & (kb < grid.size)
    return j_off, estimate_current_shift(tb[inside], cb[inside], kb[inside], free, regress)


__all__ = [
    "StreamOffset",
    "bin_means",
    "estimate_current_shift",
    "estimate_offsets",
    "estimate_wrench_shift",
    "grid_stamps",
    "make_grid",
    "spread_bins",
]
