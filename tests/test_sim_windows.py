"""Contacts held over their active windows only: the same physics as over the whole log, the truth
where the force is, and memory that grows with the contacts' durations, not with T per contact."""

from __future__ import annotations

import tracemalloc

import numpy as np

from collision_sensing.core.kinematics import forward_kinematics
from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import load_urdf
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import simulate
from collision_sensing.sim.contacts import ContactSpec
from collision_sensing.sim.physics import ArmPhysics, Contact, PhysicsResult

URDF = builtin_urdf("paper-arm")
ARM = build_arm(load_urdf(URDF), "ft_sensor")


def _state(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(ARM.joint_lower, ARM.joint_upper, size=(n, ARM.n_joints))
    return q, rng.normal(size=q.shape), rng.normal(size=q.shape)


def _windows(n_t: int) -> list[tuple[str, int, int]]:
    # Overlapping windows, two on one link (their forces add on the same joint), one at each end.
    return [("link2", 0, 40), ("link2", 25, 90), ("link3", 60, 200), ("link1", 150, n_t)]


def test_windowed_contacts_match_dense_ones_and_the_point_forces() -> None:
    n_t = 200
    rng = np.random.default_rng(3)
    q, qd, qdd = _state(n_t, 4)
    phys = ArmPhysics(ARM, URDF)
    windowed, dense = [], []
    for link, a, b in _windows(n_t):
        pt = rng.uniform(-0.1, 0.3, size=(b - a, 3))
        f = rng.normal(scale=40.0, size=(b - a, 3))
        f[5] = 0.0  # a zero row inside a window is inactive
        windowed.append(Contact(link, pt, f, start=a))
        pt_d, f_d = np.zeros((n_t, 3)), np.zeros((n_t, 3))
        pt_d[a:b], f_d[a:b] = pt, f
        dense.append(Contact(link, pt_d, f_d))
    free = phys.compute(q, qd, qdd)
    win = phys.compute(q, qd, qdd, tuple(windowed))
    reused = phys.compute(q, qd, qdd, tuple(windowed), free=free)
    full = phys.compute(q, qd, qdd, tuple(dense))
    for res in (win, reused):
        np.testing.assert_allclose(res.wrench_on_sensor, full.wrench_on_sensor, atol=1e-12, rtol=0)
        np.testing.assert_allclose(res.tau, full.tau, atol=1e-12, rtol=0)
        for k, c in enumerate(windowed):
            assert res.points[k].shape == res.forces[k].shape == (c.stop - c.start, 3)
            np.testing.assert_allclose(res.points[k], full.points[k][c.start : c.stop], atol=1e-12)
            np.testing.assert_allclose(res.forces[k], full.forces[k][c.start : c.stop], atol=1e-12)
            assert np.array_equal(res.point_at(k, c.start + 3), res.points[k][3])
    # Independent truth: the contact part of the wrench is Σ (p, c × p) with the core kinematics.
    poses = forward_kinematics(ARM, q)
    expect = np.zeros((n_t, 6))
    for c in windowed:
        i = ARM.link_index(c.link)
        sl = slice(c.start, c.stop)
        pt = np.einsum("tij,tj->ti", poses.R[sl, i], c.point_link) + poses.p[sl, i]
        f = np.einsum("tij,tj->ti", poses.R[sl, i], c.force_link)
        expect[sl] += np.c_[f, np.cross(pt, f)]
    got = reused.wrench_on_sensor - free.wrench_on_sensor
    np.testing.assert_allclose(got, expect, atol=1e-9, rtol=0)
    # Outside every active row the free result is reused as it is.
    idle = np.all(expect == 0.0, axis=1)
    assert idle.sum() >= 1
    assert np.array_equal(reused.wrench_on_sensor[idle], free.wrench_on_sensor[idle])


def test_spec_window_is_exactly_where_the_force_is_nonzero() -> None:
    rng = np.random.default_rng(6)
    ms = 1_000_000
    t = np.cumsum(rng.integers(200_000, 1_800_000, size=4000)).astype(np.int64)
    for _ in range(50):
        start = int(rng.integers(-10 * ms, int(t[-1]) + 10 * ms))
        spec = ContactSpec(
            "link2", np.zeros(3), np.ones(3) * 0.01, np.array([0.0, 0.0, 1.0]),
            np.array([0.0, 0.6, -0.8]), 50.0, start, int(rng.integers(1, 50 * ms)),
            int(rng.integers(0, 300 * ms)), int(rng.integers(1, 50 * ms)),
        )  # fmt: skip
        on = np.flatnonzero(spec.size(t) > 0)
        i0, i1 = spec.window(t)
        assert (i0, i1) == ((int(on[0]), int(on[-1]) + 1) if on.size else (i0, i0))
        c = spec.sampled(t)
        assert c.start == i0 and c.stop == i1
        np.testing.assert_array_equal(c.force_link, spec.size(t[i0:i1])[:, None] * spec.direction)
        np.testing.assert_array_equal(c.point_link, spec.point(t[i0:i1]))


def test_truth_times_are_the_stamps_where_the_force_is() -> None:
    sim = simulate("async", urdf=URDF, sensor_link="ft_sensor", seed=12, duration_s=5.0)
    t = sim.recording.ft_t_ns
    assert len(sim.truth) == len(sim.scenario.contacts) >= 3
    for te, c in zip(sim.truth, sim.scenario.contacts, strict=True):
        on = np.flatnonzero(c.size(t) > 0)
        assert te.event.t_onset_ns == t[on[0]] and te.event.t_end_ns == t[on[-1]]
        assert te.event.t_peak_ns == t[np.argmin(np.abs(t - c.t_mid_hold_ns))]


def test_memory_grows_with_the_contact_durations_not_with_t_per_contact() -> None:
    # 200 000 instants and 150 contacts of 20 rows: held over the whole log, the contacts alone
    # would take 150 × 200 000 × 3 × 8 B × 4 (points, forces, in and out) = 2.9 GB.
    n_t, n_c, m = 200_000, 150, 20
    q = np.tile(np.array([0.3, -0.4, 0.5]), (n_t, 1))
    z = np.zeros_like(q)
    phys = ArmPhysics(ARM, URDF)
    free = PhysicsResult(np.zeros((n_t, 6)), np.zeros((n_t, ARM.n_joints)))
    rng = np.random.default_rng(8)
    starts = np.sort(rng.choice(n_t - m, size=n_c, replace=False))
    contacts = tuple(
        Contact("link3", np.full((m, 3), 0.05), np.tile([0.0, 0.0, -30.0], (m, 1)), int(s))
        for s in starts
    )
    tracemalloc.start()
    res = phys.compute(q, z, z, contacts, free=free)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # The (T, nq) configurations, (T, nv) speeds and accelerations, (T, 6) and (T, n) copies.
    assert peak < 100e6  # measured: 60 MB
    f_z = res.wrench_on_sensor[starts, 2]
    assert np.all(np.abs(f_z) > 1.0)  # the contacts are there
    assert np.count_nonzero(np.any(res.wrench_on_sensor != 0.0, axis=1)) <= n_c * m
