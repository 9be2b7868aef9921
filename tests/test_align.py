"""Alignment of joint states onto F/T stamps: interpolation, derivatives, stamp cleaning."""

from __future__ import annotations

import numpy as np
import pytest

from collision_sensing.core.align import align, clean_stamps
from collision_sensing.errors import DataError

W = np.array([2 * np.pi * 0.5, 2 * np.pi * 0.3])
A = np.array([0.3, 0.2])


def traj(t_ns):
    s = np.asarray(t_ns) * 1e-9
    ph = s[:, None] * W
    return A * np.sin(ph), A * W * np.cos(ph), -A * W**2 * np.sin(ph)


def test_async_jittered_joints_give_accurate_q_qd_qdd():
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


def test_joint_gap_marks_samples_invalid():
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
