"""Alignment of joint states onto F/T stamps: interpolation, derivatives, stamp cleaning."""

from __future__ import annotations

import numpy as np
import pytest

from collision_sensing.core import align as align_mod
from collision_sensing.core.align import align, clean_stamps
from collision_sensing.errors import DataError

W = np.array([2 * np.pi * 0.5, 2 * np.pi * 0.3])
A = np.array([0.3, 0.2])


def traj(t_ns):
    s = np.asarray(t_ns) * 1e-9
    ph = s[:, None] * W
    return A * np.sin(ph), A * W * np.cos(ph), -A * W**2 * np.sin(ph)


@pytest.fixture(params=["kernel", "numpy"])
def path(request, monkeypatch):
    """Run a test on the compiled read-off loops and on the numpy fallback."""
    from collision_sensing.core import _align_kernel

    if request.param == "kernel" and _align_kernel.hermite is None:
        pytest.skip("numba is not installed")
    monkeypatch.setattr(align_mod, "USE_KERNEL", request.param == "kernel")
    return request.param


def test_async_jittered_joints_give_accurate_q_qd_qdd(path):
    rng = np.random.default_rng(0)
    t_ft = np.arange(0, 5_000_000_000, 1_000_000)
    tj = np.arange(3_000_000, 5_000_000_000, 2_000_000) + rng.integers(-300_000, 300_000, 2499)
    q, qd, _ = traj(tj)
    a = align(t_ft, np.zeros((t_ft.size, 6)), tj, q)
    qt, qdt, qddt = traj(a.t_ns)
    v = a.valid
    # analysed: inside the joint data less half the derivative window (0.161 s) at each end
    inner = (a.t_ns >= tj[0] + 81_000_000) & (a.t_ns <= tj[-1] - 81_000_000)
    assert v[inner].all()
    assert not v[(a.t_ns < tj[0] + 79_000_000) | (a.t_ns > tj[-1] - 79_000_000)].any()
    assert np.abs(a.q - qt)[v].max() < 1e-6
    assert np.abs(a.qd - qdt)[v].max() < 1e-5
    assert np.abs(a.qdd - qddt)[v].max() < 2e-3
    # logged velocities are used for qd
    b = align(t_ft, np.zeros((t_ft.size, 6)), tj, q, qd=qd)
    assert np.abs(b.qd - qdt)[v].max() < 1e-6
    assert np.abs(b.qdd - qddt)[v].max() < 2e-3


def test_stamp_cleaning_is_reported():
    t = np.array([0, 1, 1, 3, 2, 5], dtype=np.int64)
    x = np.arange(12.0).reshape(6, 2)
    x[5, 1] = np.nan
    tc, xc, notes = clean_stamps(t, x, "F/T")
    assert tc.tolist() == [0, 1, 2, 3]
    assert xc[:, 0].tolist() == [0.0, 2.0, 8.0, 6.0]  # first of the duplicates kept
    assert any("NaN" in n for n in notes)
    assert any("sorted" in n for n in notes)
    assert any("duplicate" in n for n in notes)


def test_joint_gap_marks_samples_invalid(path):
    t_ft = np.arange(0, 2_000_000_000, 1_000_000)
    tj = np.concatenate(
        [np.arange(0, 800_000_000, 2_000_000), np.arange(1_100_000_000, 2_000_000_000, 2_000_000)]
    )
    q, _, _ = traj(tj)
    a = align(t_ft, np.zeros((t_ft.size, 6)), tj, q, max_joint_gap_s=0.1)
    gap = (a.t_ns > 798_000_000) & (a.t_ns < 1_100_000_000)
    assert not a.valid[gap].any()
    assert a.valid[~gap & (a.t_ns >= 81_000_000) & (a.t_ns <= tj[-1] - 81_000_000)].all()
    assert any("gaps" in n for n in a.notes)


def test_too_few_samples():
    with pytest.raises(DataError, match="joint channel has fewer than four usable samples"):
        align(np.arange(10), np.zeros((10, 6)), np.arange(3), np.zeros((3, 2)))


def test_epoch_stamps_lose_nothing(path):
    # Stamps of 2023 in ns (1.7e18) are 256 ns apart as doubles; offsets are taken in int64 first.
    t0 = 1_700_000_000_000_000_000
    rng = np.random.default_rng(4)
    t_ft = np.arange(0, 3_000_000_000, 1_000_000)
    tj = np.arange(300_000, 3_000_000_000, 2_000_000) + rng.integers(-20_000, 20_000, 1500)
    q, qd, _ = traj(tj)
    a = align(t_ft, np.zeros((t_ft.size, 6)), tj, q, qd=qd)
    b = align(t_ft + t0, np.zeros((t_ft.size, 6)), tj + t0, q, qd=qd)
    assert (a.valid == b.valid).all()
    for x, y in ((a.q, b.q), (a.qd, b.qd), (a.qdd, b.qdd)):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9 * np.abs(x).max())
    qt, _, _ = traj(a.t_ns)
    assert np.abs(b.q - qt)[b.valid].max() < 1e-7


def test_kernel_and_numpy_paths_agree():
    from collision_sensing.core import _align_kernel

    if _align_kernel.hermite is None:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(8)
    # F/T stamps jittered and reaching past the joint data at both ends; joints, currents slower
    t_ft = np.sort(rng.integers(-50_000_000, 2_050_000_000, 3000))
    tj = np.sort(rng.choice(np.arange(0, 2_000_000_000, 1_000), 800, replace=False))
    tc = np.arange(-10_000_000, 2_000_000_000, 3_000_000)
    q, qd, _ = traj(tj)
    cur = rng.normal(size=(tc.size, 3))
    out = []
    for use in (True, False):
        align_mod.USE_KERNEL = use
        try:
            out.append(align(t_ft, np.zeros((t_ft.size, 6)), tj, q, current_t_ns=tc, current=cur))
        finally:
            align_mod.USE_KERNEL = True
    a, b = out
    for f in ("q", "qd", "qdd", "current"):
        x, y = getattr(a, f), getattr(b, f)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9 * np.abs(y).max(), err_msg=f)
    # currents: linear interpolation, the end values held, as np.interp does it
    for k in range(3):
        np.testing.assert_allclose(a.current[:, k], np.interp(t_ft, tc, cur[:, k]), atol=1e-12)


@pytest.mark.parametrize(("win", "order"), [(7, 2), (81, 5), (161, 5), (31, 3)])
def test_savgol_matches_scipy(win, order):
    from scipy.signal import savgol_filter

    rng = np.random.default_rng(win)
    # a random walk about an offset, longer than one FFT frame, not a multiple of the hop
    x = np.cumsum(rng.normal(size=(3, 9001)), axis=1) * 1e-3 + 1.5
    ours = align_mod._savgol(x, win, order, 0.002, (0, 1, 2))
    for d, y in enumerate(ours):
        ref = savgol_filter(x, win, order, deriv=d, delta=0.002, axis=1, mode="interp")
        # scipy's own coefficients carry about 1e-11 (81 taps) to 1e-8 (161 taps) of rounding
        np.testing.assert_allclose(y, ref, rtol=0, atol=1e-7 * np.abs(ref).max())
    # A polynomial of the fit's order comes out exact, derivatives too (centre and ends alike).
    s = np.arange(9001) * 0.002 - 9.0
    c = rng.normal(size=order + 1)
    p = np.polynomial.Polynomial(c / 9.0 ** np.arange(order + 1))
    ours = align_mod._savgol(p(s)[None, :], win, order, 0.002, (0, 1, 2))
    for d, y in enumerate(ours):
        want = p.deriv(d)(s)
        # rounding of the signal itself, amplified 1/h per derivative
        tol = 1e-9 * np.abs(want).max() + 1e-12 * np.abs(p(s)).max() / 0.002**d
        np.testing.assert_allclose(y[0], want, rtol=0, atol=tol, err_msg=str(d))


def test_grid_index_is_a_search():
    rng = np.random.default_rng(2)
    grid = 123 + np.round(np.arange(5000) * 1999.7).astype(np.int64)
    t = np.sort(rng.integers(grid[0], grid[-1] + 1, 20000))
    t[:3] = grid[0]
    t[-3:] = grid[-1]
    want = np.clip(np.searchsorted(grid, t, side="right") - 1, 0, grid.size - 2)
    assert (align_mod._grid_index(grid, t) == want).all()


def test_several_gaps_each_mark_their_samples(path):
    t_ft = np.arange(0, 3_000_000_000, 1_000_000)
    keep = np.ones(1500, dtype=bool)
    keep[300:400] = keep[700:760] = keep[1000:1030] = False  # steps of 202, 122 and 62 ms
    tj = np.arange(0, 3_000_000_000, 2_000_000)[keep]
    q, _, _ = traj(tj)
    a = align(t_ft, np.zeros((t_ft.size, 6)), tj, q, max_joint_gap_s=0.1)
    inside = np.zeros(t_ft.size, dtype=bool)
    for g in np.flatnonzero(np.diff(tj) > 100_000_000):
        inside |= (t_ft > tj[g]) & (t_ft < tj[g + 1])
    assert inside.sum() == 201 + 121  # the 62 ms step is below the limit
    span = (t_ft >= tj[0] + 80_000_000) & (t_ft <= tj[-1] - 80_000_000)
    assert (a.valid == (span & ~inside)).all()
    assert any("2 gaps" in n for n in a.notes)


def test_local_fits_kernel_numpy_and_polyfit_agree():
    """`local_fits` (compiled and numpy paths) against np.polyfit on each sample's own window:
    centred where the segment allows, else the segment's first or last samples."""
    from collision_sensing.core import _align_kernel
    from collision_sensing.core.align import local_fits

    if _align_kernel.window_fits is None:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(4)
    n, g, h = 2, 400, 0.002
    x = np.cumsum(rng.normal(size=(n, g)), axis=1) * 1e-3
    at = np.sort(rng.choice(g, 120, replace=False))
    bounds = np.array([0, 97, 230, 251, g])  # one segment shorter than the window
    k = np.searchsorted(bounds[1:-1], at, side="right")
    seg_lo, seg_hi = bounds[k], bounds[k + 1]
    half = np.where(at % 2 == 0, 12, 5)
    out = []
    for use in (True, False):
        align_mod.USE_KERNEL = use
        try:
            out.append(local_fits(x, n, at, seg_lo, seg_hi, half, 3, h, 0.0))
        finally:
            align_mod.USE_KERNEL = True
    for a, b in zip(*out, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())
    for i in range(at.size):
        lo = max(seg_lo[i], at[i] - half[i])
        hi = min(seg_hi[i] - 1, lo + 2 * half[i])
        lo = max(seg_lo[i], hi - 2 * half[i])
        t = (np.arange(lo, hi + 1) - at[i]) * h
        for j in range(n):
            p = np.polyfit(t, x[j, lo : hi + 1], min(3, t.size - 1))
            ref = [np.polyval(np.polyder(p, d), 0.0) for d in range(3)]
            for d in range(3):
                assert out[0][d][j, i] == pytest.approx(ref[d], rel=1e-7, abs=1e-9 * 10**d)
