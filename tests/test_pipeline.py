"""The pipeline on simulated recordings with known collisions (METHOD.md section 5, issue 5)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from collision_sensing.app.evaluate import evaluate
from collision_sensing.core.model import build_arm
from collision_sensing.core.pipeline import run
from collision_sensing.core.settings import Settings
from collision_sensing.core.urdf import load_urdf
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.simulate import simulate

URDF = builtin_urdf("paper-arm")


def _arm():
    return build_arm(load_urdf(URDF), "ft_sensor")


def _run(scenario, seed, *, currents=True, torque_constants=True, duration=None, solver="wls"):
    # Kinematic mode: these are the pipeline's results on arms that do not react (issue 14).
    sim = simulate(scenario, urdf=URDF, sensor_link="ft_sensor", seed=seed, duration_s=duration,
                   control="kinematic")  # fmt: skip
    rec = sim.recording
    s = Settings(solver=solver, noise_force_n=0.05, noise_torque_nm=0.002)
    if torque_constants:
        s = s.with_values({"torque_constants": sim.torque_constants})
    if not currents:
        from dataclasses import replace

        rec = replace(rec, current=None, current_t_ns=None, current_names=())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(rec, _arm(), s)
    truth = [te.event for te in sim.truth]
    return res, truth, evaluate(res.events, truth)


def _summary(evs):
    m = [x for ev in evs for x in ev.matches]
    pos = np.array([x.position_mm for x in m])
    ang = np.array([x.direction_deg for x in m])
    size = np.abs([x.size_pct for x in m])
    onset = np.abs([x.onset_ms for x in m])
    right = np.array([x.truth.link == x.found.link for x in m])
    return m, pos, ang, size, onset, right


@pytest.fixture(scope="module")
def static_and_moving():
    return [_run("static", s)[2] for s in (11, 12)] + [_run("moving", s)[2] for s in (21, 22, 23)]


def test_static_and_moving_every_collision_found_accurately(static_and_moving):
    evs = static_and_moving
    assert sum(len(e.missed) for e in evs) == 0
    assert sum(len(e.invented) for e in evs) == 0
    m, pos, ang, size, onset, right = _summary(evs)
    assert len(m) >= 20
    assert right.all()
    assert onset.max() <= 5.0
    assert np.median(pos) <= 1.0
    assert np.median(ang) <= 0.5
    assert np.median(size) <= 1.0
    # what this implementation reaches (kept as a guard against regressions, well inside the bound)
    assert np.median(pos) < 0.3
    assert np.median(onset) <= 1.0


def test_collision_free_motion_gives_no_event():
    res, truth, ev = _run("no-collision", 31, duration=30.0)
    assert truth == []
    assert res.events == []
    assert res.aligned.t_ns.size >= 29_000


def test_async_joints_and_currents_as_accurate_as_synchronous(static_and_moving):
    evs = [_run("async", s)[2] for s in (41, 42, 43)]
    assert sum(len(e.missed) + len(e.invented) for e in evs) == 0
    m, pos, ang, size, onset, right = _summary(evs)
    _, pos0, ang0, size0, _, _ = _summary(static_and_moving)
    assert right.all()
    assert onset.max() <= 5.0
    assert np.median(pos) <= max(1.0, 2 * np.median(pos0))
    assert np.median(ang) <= max(0.5, 2 * np.median(ang0))
    assert np.median(size) <= max(1.0, 2 * np.median(size0))


@pytest.mark.parametrize("torque_constants", [True, False], ids=["model", "jump-rule"])
def test_lines_crossing_two_links_are_isolated_from_the_currents(torque_constants):
    res, truth, ev = _run("ambiguous", 51, torque_constants=torque_constants)
    assert len(truth) >= 2
    assert all(t.ambiguous for t in truth)  # the F/T alone cannot tell
    assert not ev.missed and not ev.invented
    for x in ev.matches:
        assert x.found.link == x.truth.link
        assert not x.found.ambiguous
        assert x.position_mm < 1.0


def test_without_currents_two_link_cases_are_reported_ambiguous():
    res, truth, ev = _run("ambiguous", 51, currents=False)
    assert not ev.missed and not ev.invented
    for x in ev.matches:
        assert x.found.ambiguous
        assert set(x.found.candidates) | {x.found.link} >= {x.truth.link, *x.truth.candidates}


def test_sliding_contact_is_followed():
    res, truth, ev = _run("sliding", 61)
    assert not ev.missed and not ev.invented
    for x in ev.matches:
        assert x.found.link == x.truth.link
        assert x.position_mm < 2.0
    # the per-sample track moves along the link by about the slide length
    sl = simulate("sliding", urdf=URDF, sensor_link="ft_sensor", seed=61, control="kinematic").truth
    assert max(te.slide_mm for te in sl) > 30


def test_paper_solver_is_selectable():
    res, truth, ev = _run("static", 11, solver="paper")
    assert not ev.missed and not ev.invented
    m, pos, ang, size, onset, right = _summary([ev])
    assert right.all()
    assert np.median(pos) < 5.0


def test_per_sample_track_localises_every_contact_sample_and_leaves_events_unchanged():
    sim = simulate("static", urdf=URDF, sensor_link="ft_sensor", seed=11, control="kinematic")
    s = Settings(noise_force_n=0.05, noise_torque_nm=0.002).with_values(
        {"torque_constants": sim.torque_constants}
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        summary = run(sim.recording, _arm(), s)
        full = run(sim.recording, _arm(), s, track_samples=True)
    assert summary.events == full.events  # the summaries never depend on the track
    n_sum = int((summary.track.link >= 0).sum())
    n_full = int((full.track.link >= 0).sum())
    assert n_full >= 4 * n_sum > 0  # blocks of 5 samples at 1 kHz with the 50 Hz low-pass
    for ev in full.events:
        a = np.searchsorted(full.aligned.t_ns, ev.t_onset_ns)
        b = np.searchsorted(full.aligned.t_ns, ev.t_end_ns)
        on = np.flatnonzero(full.track.link[a : b + 1] >= 0) + a
        assert on.size > 0.5 * (b - a)
        # a held contact on a static arm: every sample's point near the event's point
        err = np.linalg.norm(full.track.point[on] - np.array(ev.point), axis=1) * 1e3
        assert np.median(err) < 1.0, (ev.event, np.median(err))


def test_event_uncertainties_cover_the_errors(static_and_moving):
    """point_std_mm and direction_std_deg are equivalent 1-sigmas: about 95 % of the errors within
    two of them (measured: model error that averages out slowly is scaled in from the log)."""
    m = [x for ev in static_and_moving for x in ev.matches]
    z_pos = np.array([x.position_mm / x.found.point_std_mm for x in m])
    z_dir = np.array([x.direction_deg / x.found.direction_std_deg for x in m])
    for z in (z_pos, z_dir):
        assert np.mean(z < 2.0) >= 0.8, np.sort(z)
        assert 0.25 < np.median(z) < 1.5, np.median(z)


def test_block_summaries_equal_per_sample_summaries(monkeypatch):
    """Summaries from block means (5 samples at 1 kHz) against every sample localised, on the
    async scenario whose joints (125 Hz) and F/T (1 kHz, jittered) beat against the blocks."""
    import collision_sensing.core.pipeline as pipeline

    blocks = [_run("async", s)[0].events for s in (41, 42)]
    monkeypatch.setattr(pipeline, "_localise_step", lambda *_: 1)
    every = [_run("async", s)[0].events for s in (41, 42)]
    d_mm = [
        np.linalg.norm(np.subtract(a.point, b.point)) * 1e3
        for ea, eb in zip(blocks, every, strict=True)
        for a, b in zip(ea, eb, strict=True)
    ]
    assert len(d_mm) >= 6
    assert max(d_mm) < 0.01, d_mm  # the sensor noise allows ~0.03 mm
