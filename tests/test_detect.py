"""Onset detection on synthetic residuals with known contacts, offset and drift."""

from __future__ import annotations

import numpy as np

from collision_sensing.core.detect import detect

SIG = np.array([0.05] * 3 + [0.002] * 3)


def _pulses(n, pulses, rng, drift=0.0):
    t = np.arange(n, dtype=np.int64) * 1_000_000
    r = rng.normal(size=(n, 6)) * SIG + np.array([3, -2, 1, 0.1, -0.1, 0.05])
    r[:, :3] += drift * (t * 1e-9)[:, None]  # N per s
    truth = []
    for start, up, hold, down, size in pulses:
        d = rng.normal(size=3)
        f = size * d / np.linalg.norm(d)
        c = rng.uniform(-0.3, 0.3, 3)
        prof = np.concatenate(
            [np.arange(1, up + 1) / up, np.ones(hold), 1 - np.arange(1, down + 1) / down]
        )
        r[start : start + prof.size] += prof[:, None] * np.concatenate([f, np.cross(c, f)])
        truth.append((start, start + prof.size - 1))
    return t, r, truth


def test_contacts_found_with_exact_onsets_and_ends():
    rng = np.random.default_rng(1)
    pulses = [
        (5000, 20, 150, 20, 50),
        (12000, 5, 100, 5, 25),
        (20000, 30, 300, 30, 90),
        (20800, 30, 300, 30, 40),
        (26000, 40, 100, 40, 25),
    ]
    t, r, truth = _pulses(30000, pulses, rng, drift=0.02)
    d = detect(t, r, np.ones(t.size, bool))
    assert d.events.shape == (len(pulses), 2)
    for (a, b), (ta, tb) in zip(d.events, truth, strict=True):
        assert abs(a - ta) <= 1  # onset within 1 ms
        assert abs((b - 1) - tb) <= 2
    # the estimated noise is the simulated one
    np.testing.assert_allclose(np.sqrt(np.diag(d.cov)), SIG, rtol=0.1)
    # the offset follows the drift: 0.02 N/s over 30 s
    free = ~d.contact
    assert np.abs((r - d.offset)[free].mean(axis=0)[:3]).max() < 0.01


def test_noise_alone_gives_no_event():
    rng = np.random.default_rng(2)
    t, r, _ = _pulses(60000, [], rng, drift=0.01)
    d = detect(t, r, np.ones(t.size, bool))
    assert d.events.shape == (0, 2)
    assert not d.contact.any()


def test_invalid_samples_are_not_detected():
    rng = np.random.default_rng(3)
    t, r, _ = _pulses(20000, [(8000, 10, 100, 10, 50)], rng)
    valid = np.ones(t.size, bool)
    valid[7000:9000] = False
    d = detect(t, r, valid)
    assert d.events.shape == (0, 2)
