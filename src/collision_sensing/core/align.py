"""Bring joint states and currents onto the F/T stamps: cleaning, interpolation, smoothed derivatives.

Joint positions are interpolated with a cubic spline through their own (jittered, slower) stamps onto a
uniform grid at the F/T rate, then q, q̇ and q̈ come from a centred Savitzky-Golay fit there (logged
velocities are used for q̇ when present), then they are read off at the F/T stamps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import savgol_filter

from ..errors import DataError
from .transforms import Array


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
    ok = np.abs(values) <= max_abs  # False for NaN and inf too
    finite = ok.all(axis=1) if values.ndim == 2 else ok
    if not finite.all():
        notes.append(
            f"{what}: dropped {int((~finite).sum())} samples with NaN, infinite or absurd "
            f"(beyond {max_abs:g}) values"
        )
        t_ns, values = t_ns[finite], values[finite]
    if t_ns.size > 1 and (np.diff(t_ns) < 0).any():
        n_back = int((np.diff(t_ns) < 0).sum())
        notes.append(f"{what}: {n_back} stamps went backwards; samples sorted by stamp")
        order = np.argsort(t_ns, kind="stable")
        t_ns, values = t_ns[order], values[order]
    if t_ns.size > 1:
        dup = np.concatenate([[False], np.diff(t_ns) == 0])  # keep the first of equal stamps
        if dup.any():
            notes.append(f"{what}: dropped {int(dup.sum())} samples with duplicate stamps")
            t_ns, values = t_ns[~dup], values[~dup]
    if t_ns.size > 1:
        # The uniform grid spans first to last stamp: across a jump of years it would not fit.
        jumps = np.flatnonzero(np.diff(t_ns) > max_jump_s * 1e9)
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
    qj = jv[:, :cols]
    qdj = None if qd is None else jv[:, cols:]

    # A uniform grid at the joint rate over the joint data's span (a spline extrapolated past
    # them would bend q̈); the fit runs there, and q, q̇, q̈ are then read off at the F/T stamps.
    grid, h = _uniform_grid(tj)
    if not ((t >= tj[0]) & (t <= tj[-1])).any():
        raise DataError("the joint data do not overlap the F/T data in time.")
    win = max(derivative_polyorder + 2, round(derivative_window_s / h) | 1)
    ts = (tj - tj[0]) * 1e-9
    gs_c = (grid - tj[0]) * 1e-9
    q_grid = CubicSpline(ts, qj, axis=0)(gs_c)
    n_g = q_grid.shape[0]
    win = min(win, n_g if n_g % 2 else n_g - 1)
    if win <= derivative_polyorder:
        raise DataError("the log is too short to differentiate the joint positions.")

    def sg(v: Array, deriv: int) -> Array:
        out: Array = savgol_filter(
            v, win, derivative_polyorder, deriv=deriv, delta=h, axis=0, mode="interp"
        )
        return out

    q_s = sg(q_grid, 0)
    if qdj is None:
        qd_s, qdd_s = sg(q_grid, 1), sg(q_grid, 2)
    else:
        qd_grid = CubicSpline(ts, qdj, axis=0)(gs_c)
        qd_s, qdd_s = sg(qd_grid, 0), sg(qd_grid, 1)

    # Cubic Hermite between grid nodes (q from q and q̇, q̇ from q̇ and q̈; q̈ linearly): exact to the
    # grid's own accuracy at F/T rates above the joint rate.
    tg = grid.astype(np.float64)
    tf = np.clip(t, grid[0], grid[-1]).astype(np.float64)
    i0 = np.clip(np.searchsorted(tg, tf, side="right") - 1, 0, max(0, grid.size - 2))
    hh = (tg[i0 + 1] - tg[i0]) if grid.size > 1 else np.ones_like(tf)
    u = ((tf - tg[i0]) / hh)[:, None]
    hs = (hh * 1e-9)[:, None]
    h00, h10, h01, h11 = (
        2 * u**3 - 3 * u**2 + 1,
        u**3 - 2 * u**2 + u,
        -2 * u**3 + 3 * u**2,
        u**3 - u**2,
    )
    q_ft = h00 * q_s[i0] + h10 * hs * qd_s[i0] + h01 * q_s[i0 + 1] + h11 * hs * qd_s[i0 + 1]
    qd_ft = h00 * qd_s[i0] + h10 * hs * qdd_s[i0] + h01 * qd_s[i0 + 1] + h11 * hs * qdd_s[i0 + 1]
    qdd_ft = (1 - u) * qdd_s[i0] + u * qdd_s[i0 + 1]

    # F/T samples not covered by joint data: outside its span, or inside a gap.
    # Within half a fit window of either end, q̈ comes from an off-centre fit, many times noisier:
    # those samples are not analysed either.
    edge_ns = (win // 2) * h * 1e9
    valid = (t >= tj[0] + edge_ns) & (t <= tj[-1] - edge_ns)
    gaps = np.flatnonzero(np.diff(tj) > max_joint_gap_s * 1e9)
    for g in gaps:
        valid &= ~((t > tj[g]) & (t < tj[g + 1]))
    if gaps.size:
        notes.append(
            f"joints: {gaps.size} gaps longer than {max_joint_gap_s * 1e3:.0f} ms; "
            "F/T samples inside them are not analysed"
        )
    n_out = int((~valid).sum())
    if n_out and not gaps.size:
        notes.append(
            f"joints: {n_out} F/T samples lie outside the joint data's time span (less half the "
            f"{derivative_window_s * 1e3:.0f} ms derivative window at each end) and are not analysed"
        )

    cur = None
    if current is not None and current_t_ns is not None:
        tc, cv, n3 = clean_stamps(current_t_ns, current, "currents")
        notes += n3
        if tc.size >= 2:
            cur = np.empty((t.size, cv.shape[1]))
            for k in range(cv.shape[1]):
                cur[:, k] = np.interp(t, tc, cv[:, k])
        else:
            notes.append("currents: fewer than two usable samples; currents not used")
    return Aligned(t, wrench_sign * w, q_ft, qd_ft, qdd_ft, valid, cur, tuple(notes))
