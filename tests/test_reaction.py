"""The pipeline through the arm's reaction to a contact (issue 14, METHOD.md section 5).

Until the closed-loop simulator is in, the reaction is a servo-like burst added to the joint
trajectory of the kinematic simulator (tests/reaction.py): the F/T wrench and the currents follow
from that motion, so everything stays physically consistent and the true q̈ is known.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from collision_sensing.app.evaluate import evaluate
from collision_sensing.core.dynamics import sensor_wrench
from collision_sensing.core.pipeline import run
from collision_sensing.core.settings import Settings
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.simulate import simulate

from .mesh_robots import erd_share
from .pin_reference import reference_robots
from .reaction import reacting_simulation

URDF = builtin_urdf("paper-arm")
NOISE = {"noise_force_n": 0.05, "noise_torque_nm": 0.002}


#: Issue 14's reaction-aware fits (opt-in settings): detection on causal fits, breakpoints, the
#: fused q-and-q̇ fit over its own window.
REACTION = {"breakpoints": True, "fuse_joint_velocity": True, "derivative_window_s": 0.321}


def _run(sim, **settings):
    s = Settings().with_values(
        {**NOISE, **REACTION, "torque_constants": sim.torque_constants, **settings}
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(sim.recording, sim.arm, s)
    return res, evaluate(res.events, [te.event for te in sim.truth])


@pytest.fixture(scope="module")
def reacting():
    return [
        reacting_simulation("static", 11, URDF, "ft_sensor", duration_s=4.0),
        reacting_simulation("moving", 21, URDF, "ft_sensor", duration_s=4.0),
    ]


def test_the_reaction_is_as_issue_14_measured(reacting):
    """The simulated bursts: several rad/s² within 10 ms of the onset."""
    sim = reacting[0]
    t = sim.recording.ft_t_ns
    te = sim.truth[0]
    i0 = np.searchsorted(t, te.event.t_onset_ns)
    assert np.abs(sim.qdd[i0 : i0 + 10]).max() > 1.0
    assert np.abs(sim.qdd[i0 : i0 + 60]).max() > 3.0


def test_detections_never_lead_and_summaries_hold_through_the_reaction(reacting):
    onset, pos, ang, size = [], [], [], []
    for sim in reacting:
        res, ev = _run(sim)
        assert not ev.missed and not ev.invented
        assert all(m.truth.link == m.found.link for m in ev.matches)
        onset += [m.onset_ms for m in ev.matches]
        pos += [m.position_mm for m in ev.matches]
        ang += [m.direction_deg for m in ev.matches]
        size += [abs(m.size_pct) for m in ev.matches]
    assert len(onset) >= 4
    onset_a = np.array(onset)
    assert np.abs(onset_a).max() <= 3.0, onset
    assert onset_a.min() >= -2.0, onset
    assert np.median(pos) <= 0.3, pos
    assert np.median(ang) <= 0.15, ang
    assert np.median(size) <= 0.3, size


def test_the_centred_fit_alone_leads_the_contacts(reacting):
    """Without the causal detection and the breakpoints (the method before issue 14), the same
    logs give detections tens of milliseconds early: the test above can fail."""
    _, ev = _run(
        reacting[0], breakpoints=False, fuse_joint_velocity=False, derivative_window_s=0.161
    )
    assert min(m.onset_ms for m in ev.matches) < -20.0


def test_qdd_follows_the_burst_better_than_the_wide_fit(reacting):
    """Inside the contacts, q̈ against the simulator's true q̈: the re-derived fits follow the
    bursts that the wide centred fit smears (RMS over the contact samples)."""
    sim = reacting[1]
    res, _ = _run(sim)
    old, _ = _run(sim, breakpoints=False)
    c = res.detection.contact & res.aligned.valid
    e_new = np.sqrt(((res.aligned.qdd - sim.qdd)[c] ** 2).mean())
    e_old = np.sqrt(((old.aligned.qdd - sim.qdd)[c] ** 2).mean())
    assert e_new < 0.5 * e_old, (e_new, e_old)


@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_free_motion_compensation_near_the_sensor_noise(robot):
    """Collision-free motion at up to 0.5 rad/s, encoder noise 2e-5 rad: the compensated wrench's
    RMS per axis ≤ 0.10 N and ≤ 0.010 N m (the sensor's own noise: 0.05 N, 0.002 N m), beside the
    same with the simulator's true q, q̇, q̈."""
    found = {name: (urdf, link) for name, urdf, link in reference_robots()}
    if robot not in found:
        pytest.skip("example-robot-data is not installed")
    urdf, link = found[robot]
    # Kinematic mode: the motion exact, so that this measures the joint fits against the encoders'
    # noise. Closed loop, the servo's answer to its own encoder noise shakes the arm above what
    # the encoders resolve (UR5: 11 % of q̈'s power above 20 Hz; compensated 0.47 N, 0.33 N m
    # RMS against 0.05 N, 0.002 N m with the true q̈): that needs q̈ from the joint torques.
    sim = simulate(
        "no-collision",
        urdf=urdf,
        sensor_link=link,
        seed=5,
        duration_s=6.0,
        control="kinematic",
        package_paths=(str(erd_share()),),  # its collision meshes (package://example-robot-data)
    )
    assert np.abs(sim.qd).max() > 0.3
    res, ev = _run(sim)
    assert not ev.invented
    v = res.aligned.valid

    def rms(e):
        e = e[v] - np.median(e[v], axis=0)
        return np.sqrt((e**2).mean(axis=0))

    ours = rms(res.external)
    true = rms(
        sim.recording.wrench
        - sensor_wrench(sim.arm, sim.q, sim.qd, sim.qdd, np.array(Settings().gravity))
    )
    assert ours[:3].max() <= 0.10 and ours[3:].max() <= 0.010, (ours, true)
    assert true[3:].max() < 0.003  # the reference: sensor noise only


# --- On the closed-loop simulator (sim/closedloop.py): the arm reacts through its controller. ---

#: The joint stream's time offset is fixed at its true 0 here: the automatic estimate
#: (core/offsets.py) is 4.6 ms off on the static impedance log (see the xfail test below).
FIXED_OFFSETS = {"joint_time_offset_s": 0.0, "current_time_offset_s": 0.0}


@pytest.fixture(scope="module")
def closed_loop():
    out = {}
    for ctrl, scen, seed in (
        ("servo", "static", 11),
        ("servo", "moving", 21),
        ("impedance", "static", 12),
        ("servo", "ambiguous", 41),
        ("impedance", "ambiguous", 42),
    ):
        out[(ctrl, scen)] = simulate(
            scen, urdf=URDF, sensor_link="ft_sensor", seed=seed, duration_s=4.0, control=ctrl
        )
    return out


@pytest.mark.parametrize(
    ("ctrl", "bounds"), [("servo", (0.3, 0.15, 0.3)), ("impedance", (0.5, 0.3, 0.5))]
)
def test_closed_loop_collisions_found_exactly(closed_loop, ctrl, bounds):
    onset, pos, ang, size = [], [], [], []
    for (c, scen), sim in closed_loop.items():
        if c != ctrl or scen == "ambiguous":
            continue
        assert np.abs(sim.qdd).max() > 5.0  # the arm reacts
        _, ev = _run(sim, **FIXED_OFFSETS)
        assert not ev.missed and not ev.invented
        assert all(m.truth.link == m.found.link for m in ev.matches)
        onset += [m.onset_ms for m in ev.matches]
        pos += [m.position_mm for m in ev.matches]
        ang += [m.direction_deg for m in ev.matches]
        size += [abs(m.size_pct) for m in ev.matches]
    assert np.abs(onset).max() <= 3.0 and min(onset) >= -2.0, onset
    assert np.median(pos) <= bounds[0], pos
    assert np.median(ang) <= bounds[1], ang
    assert np.median(size) <= bounds[2], size


def test_closed_loop_old_method_leads_and_errs(closed_loop):
    """The method before issue 14 (centred 161 ms fit of q̇ alone) on the same servo log: early."""
    _, ev = _run(
        closed_loop[("servo", "static")],
        breakpoints=False,
        fuse_joint_velocity=False,
        derivative_window_s=0.161,
        **FIXED_OFFSETS,
    )
    assert min(m.onset_ms for m in ev.matches) < -20.0


@pytest.mark.parametrize("ctrl", ["servo", "impedance"])
@pytest.mark.parametrize("evidence", ["effort", "currents and torque constants", "currents"])
def test_closed_loop_two_candidate_lines_isolated(closed_loop, ctrl, evidence):
    """Lines of action through two links: the right link from the logged effort, from currents
    with torque constants, and from currents alone (scale unknown: ambiguity allowed, a wrong
    unambiguous pick not)."""
    import dataclasses

    sim = closed_loop[(ctrl, "ambiguous")]
    rec = sim.recording
    assert rec.joint_effort is not None
    if evidence != "effort":
        rec = dataclasses.replace(rec, joint_effort=None)
    kt = sim.torque_constants if evidence == "currents and torque constants" else {}
    s = Settings().with_values({**NOISE, **REACTION, **FIXED_OFFSETS, "torque_constants": kt})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(rec, sim.arm, s)
    ev = evaluate(res.events, [te.event for te in sim.truth])
    assert not ev.missed and not ev.invented
    assert any(m.truth.candidates for m in ev.matches)  # really two-candidate lines
    for m in ev.matches:
        if evidence == "currents" and m.found.ambiguous:
            assert m.truth.link in (m.found.link, *m.found.candidates)
        else:
            assert m.truth.link == m.found.link and not m.found.ambiguous


@pytest.mark.xfail(
    strict=True,
    reason="core/offsets.py estimates the joint stream 4.6 ms late on a "
    "static impedance log (true offset 0): the reaction after a contact is taken "
    "as contact-free motion",
)
def test_closed_loop_impedance_with_estimated_offsets(closed_loop):
    _, ev = _run(closed_loop[("impedance", "static")])
    assert np.median([m.position_mm for m in ev.matches]) <= 0.5
