"""Onset detection where it is hard (issue 18): small contacts, slow ramps, close pairs, short
contacts, hysteresis, and the false-alarm rate against the configured one.

Synthetic residuals at 1 kHz with the sensor noise of the other detector tests (0.05 N, 0.002 N m,
white) and a constant offset; each contact is a known force profile (truth: the first and one past
the last sample with a non-zero force). "Pure force" contacts act through the sensor's origin (no
torque): for a given force the weakest signal the detector can get. The expected figures below
follow from the noise: the trigger is at sqrt(chi2_isf(1e-10, 6)) = 7.63 sigma of the jump (a 2 ms
mean minus a 200 ms mean: sigma_jump = 0.05 N * sqrt(1/2 + 1/200) = 0.0355 N, so 0.271 N along one
axis) and the release at sqrt(chi2_isf(1e-4, 6)) = 5.28 sigma (0.187 N).
"""

from __future__ import annotations

import numpy as np
import pytest

from collision_sensing.core.detect import detect
from collision_sensing.core.stats import chi2_isf

SIG = np.array([0.05] * 3 + [0.002] * 3)
OFFSET = np.array([3, -2, 1, 0.1, -0.1, 0.05])
SIGMA_JUMP = 0.05 * np.sqrt(1 / 2 + 1 / 200)  # N, along one force axis (see the docstring)


def _profile(up: int, hold: int, down: int) -> np.ndarray:
    p = np.concatenate(
        [np.arange(1, up + 1) / up, np.ones(hold), 1 - np.arange(1, down + 1) / down]
    )
    return p[p > 0]


def _log(n, contacts, rng, lever=0.0):
    """Residual (n, 6) and truth [(onset, end)] for contacts [(start, profile (m,), force N)]."""
    t = np.arange(n, dtype=np.int64) * 1_000_000
    r = rng.normal(size=(n, 6)) * SIG + OFFSET
    truth = []
    for start, prof, size in contacts:
        d = rng.normal(size=3)
        f = size * d / np.linalg.norm(d)
        c = rng.normal(size=3)
        c *= lever / np.linalg.norm(c)
        r[start : start + prof.size] += prof[:, None] * np.concatenate([f, np.cross(c, f)])
        truth.append((start, start + prof.size))
    return t, r, truth


def _errors(contacts, seeds, lever=0.0, n=6000, **kw):
    """Onset and end errors (ms, found - truth) over seeds; every log must give len(contacts)."""
    on, end = [], []
    for s in seeds:
        t, r, truth = _log(n, contacts, np.random.default_rng(s), lever)
        d = detect(t, r, np.ones(n, bool), **kw)
        assert d.events.shape == (len(truth), 2), (s, d.events.tolist(), truth)
        on += [a - ta for (a, _), (ta, _) in zip(d.events, truth, strict=True)]
        end += [b - tb for (_, b), (_, tb) in zip(d.events, truth, strict=True)]
    return np.array(on), np.array(end)


def test_the_stated_thresholds():
    assert np.sqrt(chi2_isf(1e-10, 6)) == pytest.approx(7.63, abs=0.01)
    assert np.sqrt(chi2_isf(1e-4, 6)) == pytest.approx(5.28, abs=0.01)


@pytest.mark.parametrize("size", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("lever", [0.0, 0.2], ids=["pure-force", "lever-0.2m"])
def test_small_fast_contacts_onset_and_end_to_a_millisecond(size, lever):
    """1-3 N contacts rising in 2 ms (3.6-11 x the trigger for a pure force): all 40 found, the
    onset exact to 1 ms, the end 0-2 ms late (the last sample still holds half the force)."""
    on, end = _errors([(3000, _profile(2, 100, 2), size)], range(40), lever)
    assert np.abs(on).max() <= 1, on
    assert end.min() >= 0 and end.max() <= 2, end


@pytest.mark.parametrize(
    ("size", "on_med", "end_med"), [(1.0, 40, 40), (2.0, 20, 20), (3.0, 13, 13)]
)
def test_slow_200ms_ramps_onset_and_end_within_a_few_sigma_of_slope(size, on_med, end_med):
    """A pure force ramping up over 200 ms and down over 200 ms: the onset can be found only once the
    force is out of the per-sample noise, the end only down to the release level. Pinned: the median
    onset lag under 4 sigma / slope (sigma 0.05 N, slope size / 200 ms: 40, 20, 13 ms at 1, 2, 3 N)
    and the median early end under the release level / slope (5.28 sigma_jump / slope; 37, 19, 13 ms),
    over 60 logs each. A 4-sigma onset rule, or release at the trigger level, fails these."""
    on, end = _errors([(3000, _profile(200, 100, 200), size)], range(60))
    assert np.all(on >= -1), on  # never before the contact
    assert 0 <= np.median(on) <= on_med, np.median(on)
    assert np.percentile(on, 90) <= 1.25 * on_med, np.percentile(on, 90)
    release_lag = 5.28 * SIGMA_JUMP / (size / 200)
    assert np.all(end <= 1), end  # never after the contact
    assert -np.median(end) <= min(end_med, release_lag + 3), np.median(end)


@pytest.mark.parametrize("size", [1.0, 2.0, 3.0])
def test_slow_ramps_with_a_lever_arm_onset_within_10ms(size):
    """The same ramps 0.2 m from the sensor (the torque makes them 8x stronger in sigma): median
    onset lag and early end each under 8 ms at 1 N, 3 ms at 2 N, 2 ms at 3 N."""
    lim = {1.0: 8, 2.0: 3, 3.0: 2}[size]
    on, end = _errors([(3000, _profile(200, 100, 200), size)], range(40), lever=0.2)
    assert np.median(on) <= lim and -np.median(end) <= lim, (np.median(on), np.median(end))
    assert np.percentile(on, 90) <= 3 * lim + 6


@pytest.mark.parametrize("gap_ms", [30, 50, 80])
def test_two_contacts_30_to_80ms_apart_are_two_events(gap_ms):
    """Two 2 N contacts (60 ms each) with 30-80 ms of no contact between them: two events, each
    onset within 1 ms and each end within 2 ms, the second's onset not in the first's tail."""
    prof = _profile(5, 50, 5)
    contacts = [(3000, prof, 2.0), (3000 + prof.size + gap_ms, prof, 2.0)]
    for lever in (0.0, 0.2):
        on, end = _errors(contacts, range(20), lever)
        assert np.abs(on).max() <= 1, on
        assert np.abs(end).max() <= 2, end


def test_a_15ms_contact_is_one_event_of_its_length():
    """15 ms at 1 N (rising and falling in 3 ms): one event, onset within 1 ms, length 15 +- 2 ms."""
    on, end = _errors([(3000, _profile(3, 9, 3), 1.0)], range(40))
    assert _profile(3, 9, 3).size == 14  # samples with force: 0..13 ms
    assert np.abs(on).max() <= 1
    assert np.abs(end).max() <= 2


def test_a_level_dithering_around_the_trigger_stays_one_event():
    """A 400 ms pure force of 0.30 N +- 0.07 N (25 ms period) on x: the jump statistic crosses the
    trigger level (0.271 N) dozens of times but never falls to the release level (0.187 N), so the
    contact is one event; released at the trigger level it would break into many."""
    n, start, length = 6000, 3000, 400
    for seed in range(10):
        rng = np.random.default_rng(seed)
        t = np.arange(n, dtype=np.int64) * 1_000_000
        r = rng.normal(size=(n, 6)) * SIG + OFFSET
        k = np.arange(length)
        r[start : start + length, 0] += 0.30 + 0.07 * np.sin(2 * np.pi * k / 25)
        d = detect(t, r, np.ones(n, bool))
        # the dither really crosses the trigger: the averaged level falls below it
        assert (0.30 - 0.07) < 7.63 * SIGMA_JUMP < (0.30 + 0.07)
        assert 5.28 * SIGMA_JUMP < 0.30 - 0.07
        assert d.events.shape == (1, 2), (seed, d.events.tolist())
        a, b = d.events[0]
        assert abs(a - start) <= 1 and abs(b - (start + length)) <= 2


@pytest.fixture(scope="module")
def quiet_logs():
    """Contact-free residuals: 4 logs of 5 min at 1 kHz (20 min, 1.2 million samples)."""
    out = []
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        n = 300_000
        t = np.arange(n, dtype=np.int64) * 1_000_000
        out.append((t, rng.normal(size=(n, 6)) * SIG + OFFSET))
    return out


def test_false_alarms_on_contact_free_logs_against_the_configured_rate(quiet_logs):
    """The trigger's per-sample exceedance rate is the configured false_alarm_per_sample: measured
    over 1.2 million noise samples at 1e-3 and 1e-4 within a factor 1.5 (the statistic's noise is
    estimated from the log, the 2 ms mean makes neighbours correlated), and at the default 1e-10
    (4e-4 per hour at 1 kHz) no event in 20 minutes."""
    runs = [detect(t, r, np.ones(t.size, bool)) for t, r in quiet_logs]
    # the documented default (README, [detection]): false_alarm_per_sample = 1e-10
    assert runs[0].threshold == pytest.approx(chi2_isf(1e-10, 6), rel=1e-12)
    assert sum(len(d.events) for d in runs) == 0
    # The statistic does not depend on the configured rate, only its threshold does.
    stat = np.concatenate([d.statistic for d in runs])
    for rate in (1e-3, 1e-4):
        measured = np.mean(stat > chi2_isf(rate, 6))
        assert rate / 1.5 <= measured <= rate * 1.5, (rate, measured)
    # and with a rate that high, the configured one, detect's own threshold gives the same count
    t, r = quiet_logs[0]
    d = detect(t, r, np.ones(t.size, bool), false_alarm_per_sample=1e-3)
    assert d.threshold == pytest.approx(chi2_isf(1e-3, 6))
    assert 1e-3 / 1.5 <= np.mean(d.statistic > d.threshold) <= 1e-3 * 1.5
