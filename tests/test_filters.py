"""The zero-phase low-pass against scipy.signal's butter + sosfiltfilt (the independent reference)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from collision_sensing.core.filters import PADLEN, butter2, filtfilt, filtfilt_spans, noise_gain


@pytest.mark.parametrize(
    ("fc", "fs"), [(50.0, 1000.0), (20.0, 500.0), (200.0, 1000.0), (1.0, 1000.0)]
)
def test_butter2_and_filtfilt_equal_scipy(fc, fs):
    b, a = butter2(fc, fs)
    sos = butter(2, fc / (0.5 * fs), output="sos")
    np.testing.assert_allclose(b, sos[0, :3], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a, sos[0, 3:], rtol=1e-12, atol=1e-15)
    rng = np.random.default_rng(int(fc))
    x = np.cumsum(rng.normal(size=(3000, 6)), axis=0) + 5.0 * rng.normal(size=(3000, 6))
    ref = sosfiltfilt(sos, x, axis=0)
    np.testing.assert_allclose(filtfilt(b, a, x), ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_short_signals_and_one_column():
    b, a = butter2(50.0, 1000.0)
    sos = butter(2, 0.1, output="sos")
    x = np.random.default_rng(1).normal(size=PADLEN + 1)
    np.testing.assert_allclose(filtfilt(b, a, x), sosfiltfilt(sos, x), atol=1e-12)
    with pytest.raises(ValueError, match="more than 9 samples"):
        filtfilt(b, a, x[:PADLEN])
    with pytest.raises(ValueError, match="cut-off"):
        butter2(600.0, 1000.0)


def test_noise_gain_is_the_variance_ratio_of_filtered_white_noise():
    b, a = butter2(50.0, 1000.0)
    x = np.random.default_rng(2).normal(size=(400_000, 1))
    ratio = filtfilt(b, a, x).var() / x.var()
    assert abs(ratio / noise_gain(b, a) - 1.0) < 0.02


def test_filtering_around_spans_equals_filtering_everything_there():
    b, a = butter2(50.0, 1000.0)
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(20_000, 6)), axis=0)
    spans = np.array([[50, 300], [1000, 1200], [1150, 1600], [19_900, 20_000], [5000, 5001]])
    y = filtfilt_spans(b, a, x, spans, context=100)
    ref = filtfilt(b, a, x)
    for s0, s1 in spans:
        np.testing.assert_allclose(y[s0:s1], ref[s0:s1], rtol=0, atol=1e-8 * np.abs(ref).max())
    assert np.isnan(y[3000]).all() and np.isfinite(y[:400]).all()
    assert np.isnan(filtfilt_spans(b, a, x, np.zeros((0, 2), dtype=int), 100)).all()
