"""F/T offset drift: the tracker follows a ramp and a 12 s sinusoid once the contacts are known,
and the bias under a 3 s hold is interpolated between its neighbours (not frozen at the pre-onset
level): the held force's size within 1 % during a 0.5 N/s ramp along it."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from collision_sensing.core.pipeline import run
from collision_sensing.core.settings import Settings
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.simulate import simulate

F = 40.0  # N, the held force


@pytest.fixture(scope="module")
def base():  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # kinematic: the arm holds still, so that the sim's own contacts can be replaced by ours
        sim = simulate(
            "static",
            urdf=builtin_urdf("paper-arm"),
            sensor_link="ft_sensor",
            seed=5,
            duration_s=16,
            control="kinematic",
        )
    rec = sim.recording
    t = (rec.ft_t_ns - rec.ft_t_ns[0]) * 1e-9
    c = np.array(sim.truth[0].event.point)
    p = np.array(sim.truth[0].event.force)
    p = F * p / np.linalg.norm(p)
    # a 3 s hold from 5 s (50 ms ramps) and a short one at 12 s, at the sim's first contact
    a = sum(np.clip((t - t0) / 0.05, 0, 1) * np.clip((t0 + d - t) / 0.05, 0, 1)
            for t0, d in ((5.0, 3.0), (12.0, 0.3)))  # fmt: skip
    contact = np.concatenate([a[:, None] * p, a[:, None] * np.cross(c, p)], axis=1)
    clean = rec.wrench - sim.wrench_contact + contact  # the sim's own contacts replaced
    unit = np.concatenate([p / F, [0.0, 0.0, 0.0]])  # drift along the force: worst for its size
    s = Settings(
        torque_constants=sim.torque_constants,
        noise_force_n=0.05,
        noise_torque_nm=0.002,
        joint_time_offset_s=0.0,
        current_time_offset_s=0.0,
    )
    return sim, rec, t, clean, unit, s


@pytest.mark.parametrize(
    ("what", "size_tol", "track_tol"), [("ramp 0.5 N/s", 0.01, 0.1), ("sinusoid", 0.02, 0.1)]
)
def test_drift_is_followed_and_interpolated_under_a_long_hold(base, what, size_tol, track_tol):  # type: ignore[no-untyped-def]
    sim, rec, t, clean, unit, s = base
    d = 0.5 * t if what.startswith("ramp") else 1.5 * np.sin(2 * np.pi * t / 12.0)
    drift = d[:, None] * unit
    res = run(replace(rec, wrench=clean + drift), sim.arm, s)
    assert len(res.events) == 2
    hold = res.events[0]
    assert abs(hold.t_peak_ns * 1e-9 - rec.ft_t_ns[0] * 1e-9 - 6.5) < 0.05
    size = (hold.force_norm - F) / F
    assert abs(size) <= size_tol, size
    assert abs((res.events[1].force_norm - F) / F) <= 0.005
    # the tracker (contact-free samples) against the true drift, its constant part aside
    free = ~res.detection.contact & res.aligned.valid
    err = (res.detection.offset - drift)[free][:, :3]
    err -= np.median(err, axis=0)
    assert np.sqrt((err**2).mean(axis=0)).max() <= track_tol
