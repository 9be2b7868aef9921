"""The base-wrench regressor against the Newton-Euler compensation, and identification on
synthetic data with known parameters: noise-free recovery, unidentifiable parameters, contacts."""

from __future__ import annotations

import numpy as np
import pytest

from collision_sensing.core import dynamics
from collision_sensing.core.dynamics import contact_wrench, gravity_wrench, sensor_wrench
from collision_sensing.core.kinematics import forward_kinematics
from collision_sensing.core.model import build_arm
from collision_sensing.core.regressor import (
    N_PARAM,
    Segment,
    arm_with_pi,
    body_inertials,
    identify,
    physical_consistency,
    pi_from_arm,
    regressor,
    robust_weights,
)
from collision_sensing.robots import builtin_urdf

from .fixtures import UR5, erd_urdf
from .pin_reference import load_quiet, random_states, reference_robots

G = np.array([0.0, 0.0, -9.81])


_load = load_quiet
_robots = reference_robots
_states = random_states


def test_six_joint_arm_is_available():
    # Must-show 1 needs a 6-joint arm; fail loudly rather than skip when the URDF is missing.
    arm = build_arm(_load(erd_urdf(UR5).read_text()), "world")
    assert arm.n_joints == 6


@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "numpy"])
@pytest.mark.parametrize(("name", "urdf", "sensor"), _robots(), ids=lambda v: str(v)[:10])
def test_regressor_reproduces_sensor_wrench(name, urdf, sensor, kernel, monkeypatch):
    monkeypatch.setattr(dynamics, "USE_KERNEL", kernel)
    arm = build_arm(_load(urdf), sensor)
    rng = np.random.default_rng(3)
    q, qd, qdd = _states(arm, 500, rng)
    g_root = np.array([0.3, -0.2, -9.7])  # a tilted base: gravity in every row
    Y = regressor(arm, q, qd, qdd, g_root)
    assert Y.shape == (500, 6, N_PARAM * len(arm.body_link))
    w = sensor_wrench(arm, q, qd, qdd, g_root)
    scale = np.abs(w).max()
    assert np.abs(Y @ pi_from_arm(arm) - w).max() <= 1e-9 * scale
    zero = np.zeros_like(q)
    np.testing.assert_allclose(
        regressor(arm, q, zero, zero) @ pi_from_arm(arm), gravity_wrench(arm, q), atol=1e-9 * scale
    )


def test_regressor_is_linear_in_any_parameters():
    # Random (also unphysical) parameters: Y pi must still equal the compensation of that arm.
    arm = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    rng = np.random.default_rng(4)
    pi = pi_from_arm(arm) * rng.uniform(0.5, 1.5, size=N_PARAM * len(arm.body_link))
    other = arm_with_pi(arm, pi)
    np.testing.assert_allclose(pi_from_arm(other), pi, rtol=1e-12, atol=1e-15)
    q, qd, qdd = _states(arm, 200, rng)
    w = sensor_wrench(other, q, qd, qdd)
    np.testing.assert_allclose(regressor(arm, q, qd, qdd) @ pi, w, atol=1e-9 * np.abs(w).max())


def test_body_inertials_and_consistency():
    arm = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    pi = pi_from_arm(arm)
    m, c, I_c = body_inertials(pi)
    np.testing.assert_allclose(m, arm.body_mass)
    np.testing.assert_allclose(c, arm.body_com, atol=1e-15)
    np.testing.assert_allclose(I_c, arm.body_inertia, atol=1e-15)
    assert physical_consistency(pi).all()
    bad = pi.reshape(-1, N_PARAM).copy()
    bad[1, 0] = -1.0  # negative mass
    bad[2, 4:] = [1.0, 0, 0, 0.1, 0, 0.1]  # Ixx > Iyy + Izz about the origin and so about the CoM
    ok = physical_consistency(bad.reshape(-1))
    assert ok.tolist() == [True, False, False, True]
    with pytest.raises(ValueError, match="link1"):
        arm_with_pi(arm, bad.reshape(-1))


def test_robust_weights_shape():
    d = np.array([0.0, 2.0, 4.0, 5.0, 7.0, 8.5, 100.0])
    w = robust_weights(d)
    assert w[:3].tolist() == [1.0, 1.0, 1.0]
    assert 0.0 < w[4] < w[3] < 1.0
    assert w[5] == 0.0 and w[6] == 0.0


def _synthetic(arm, pi_true, n, rng, offset, noise, speed=1.0, accel=3.0, still=()):
    q, qd, qdd = _states(arm, n, rng, speed, accel)
    for j in still:
        q[:, j], qd[:, j], qdd[:, j] = 0.3, 0.0, 0.0
    w = regressor(arm, q, qd, qdd) @ pi_true + offset + rng.normal(size=(n, 6)) * noise
    return Segment(q, qd, qdd, w, np.ones(n, dtype=bool), "synthetic")


def test_identify_recovers_what_determines_the_wrench():
    arm = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    rng = np.random.default_rng(5)
    pi0 = pi_from_arm(arm)
    pi_true = pi0 * rng.uniform(0.8, 1.2, size=pi0.size) + rng.normal(size=pi0.size) * 1e-3
    noise = np.array([0.05] * 3 + [0.002] * 3)
    offsets = np.array([[1.0, -2.0, 3.0, 0.1, -0.05, 0.02], [-1.5, 0.5, 2.0, -0.1, 0.05, 0.0]])
    segs = [_synthetic(arm, pi_true, 3000, rng, offsets[k], noise) for k in range(2)]
    fit = identify(arm, segs)
    # The prediction (what compensation needs) is right to the noise's averaging level, on fresh
    # states, once the unidentifiable constant is put with the offset.
    q, qd, qdd = _states(arm, 500, np.random.default_rng(6), 1.0, 3.0)
    Y = regressor(arm, q, qd, qdd)
    err = Y @ (fit.pi - pi_true)
    err -= err.mean(axis=0)
    assert np.all(np.sqrt((err**2).mean(axis=0)) < 0.05 * noise)
    # Identified parameters are within 4 sigma of the truth; unidentified ones did not move.
    st = np.array(["n" if s >= 0.99 else "i" if s <= 0.01 else "c" for s in fit.share_unidentified])
    z = np.abs(fit.pi - pi_true) / fit.pi_std
    assert (st == "i").sum() >= 8
    assert z[st == "i"].max() < 4.0
    assert np.all(np.abs(fit.pi - pi0)[st == "n"] <= 1e-6 * fit.prior_std[st == "n"])
    # link0 sits on the sensor and link1 turns about the vertical: their weights are constants,
    # indistinguishable from the offset.
    assert all(st[k] == "n" for k in (0, 1, 2, 3, 10))
    # The offsets differ by what differs between the logs' offsets.
    np.testing.assert_allclose(
        fit.offset[1] - fit.offset[0], offsets[1] - offsets[0], atol=5 * noise.max()
    )
    # The reported 1-sigma is honest: the normalised errors of identified parameters are ~N(0, 1).
    assert 0.3 < np.sqrt(np.mean(z[st == "i"] ** 2)) < 2.0
    assert fit.condition is not None and np.isfinite(fit.condition)


def test_a_joint_that_never_moves_leaves_its_link_unidentified():
    arm = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    rng = np.random.default_rng(7)
    pi0 = pi_from_arm(arm)
    pi_true = pi0 * rng.uniform(0.8, 1.2, size=pi0.size)
    noise = np.array([0.05] * 3 + [0.002] * 3)
    seg = _synthetic(arm, pi_true, 3000, rng, np.zeros(6), noise, still=(0,))
    # A still joint's logged state still wobbles: differentiation noise must not count as motion.
    seg = Segment(seg.q + rng.normal(size=seg.q.shape) * 1e-4, seg.qd, seg.qdd, seg.wrench,
                  seg.use)  # fmt: skip
    fit = identify(arm, [seg])
    full = identify(arm, [_synthetic(arm, pi_true, 3000, rng, np.zeros(6), noise)])
    assert fit.held_joints == ((0,),)
    assert fit.n_identified < full.n_identified
    link1 = slice(N_PARAM * 1, N_PARAM * 2)  # body 1 is link1, moved by joint1 only
    assert np.all(fit.share_unidentified[link1] >= 0.99)
    # (a physical-consistency repair may move it along the null space by round-off only)
    assert np.all(np.abs(fit.pi - pi0)[link1] <= 1e-6 * fit.prior_std[link1])
    assert not np.all(full.share_unidentified[link1] >= 0.99)
    assert fit.condition == np.inf  # rank deficient on what a full motion identifies


def test_a_static_log_identifies_nothing():
    arm = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    rng = np.random.default_rng(8)
    n = 2000
    q = np.tile([0.5, -0.4, 0.7], (n, 1)) + rng.normal(size=(n, 3)) * 2e-5
    qd = rng.normal(size=(n, 3)) * 1e-3
    qdd = rng.normal(size=(n, 3)) * 0.05
    w = gravity_wrench(arm, q[:1]) * 1.1 + rng.normal(size=(n, 6)) * 0.05
    fit = identify(arm, [Segment(q, qd, qdd, w, np.ones(n, dtype=bool))])
    assert fit.n_identified == 0
    assert fit.held_joints == ((0, 1, 2),)
    assert np.all(np.abs(fit.pi - pi_from_arm(arm)) <= 1e-6 * fit.prior_std)
    assert np.all(fit.share_unidentified >= 0.99)
    assert fit.condition == np.inf


def test_a_contact_in_the_data_moves_the_fit_less_than_its_uncertainty():
    arm = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    rng = np.random.default_rng(9)
    pi0 = pi_from_arm(arm)
    pi_true = pi0 * rng.uniform(0.8, 1.2, size=pi0.size)
    noise = np.array([0.05] * 3 + [0.002] * 3)
    n = 20000
    # A smooth trajectory (so a contact spans consecutive samples as in a log).
    t = np.arange(n) * 1e-3
    om = np.array([[1.1, 2.3], [1.7, 0.9], [2.9, 1.3]])
    amp = np.array([[0.4, 0.2], [0.3, 0.2], [0.4, 0.3]])
    q = np.array([0.5, -0.4, 0.7]) + (amp[None] * np.sin(om[None] * t[:, None, None])).sum(-1)
    qd = (amp * om)[None] * np.cos(om[None] * t[:, None, None])
    qdd = -(amp * om**2)[None] * np.sin(om[None] * t[:, None, None])
    qd, qdd = qd.sum(-1), qdd.sum(-1)
    clean = regressor(arm, q, qd, qdd) @ pi_true + rng.normal(size=(n, 6)) * noise
    # 80 N on link3's surface for 0.2 s with 30 ms ramps, at 10 s.
    size = np.interp(t, [10.0, 10.03, 10.23, 10.26], [0.0, 80.0, 80.0, 0.0])
    poses = forward_kinematics(arm, q)
    i3 = arm.link_index("link3")
    point = poses.R[:, i3] @ np.array([0.1, 0.0, 0.04]) + poses.p[:, i3]
    force = poses.R[:, i3] @ np.array([0.3, 0.2, -1.0]) / np.sqrt(1.13) * size[:, None]
    hit = clean + contact_wrench(point, force)
    use = np.ones(n, dtype=bool)
    ref = identify(arm, [Segment(q, qd, qdd, clean, use)])
    fit = identify(arm, [Segment(q, qd, qdd, hit, use)])
    moved = fit.share_unidentified < 0.99
    shift = np.abs(fit.pi - ref.pi)[moved] / ref.pi_std[moved]
    assert shift.max() < 1.0
    assert np.all(np.abs(fit.offset - ref.offset) < 0.2 * noise)
    assert (fit.weights[0][size > 1.0] == 0).all()  # the contact got no weight
    # Without the robust weights the same contact spoils the fit by many sigmas.
    ls_ref = identify(arm, [Segment(q, qd, qdd, clean, use)], robust=False)
    ls = identify(arm, [Segment(q, qd, qdd, hit, use)], robust=False)
    moved = ls_ref.share_unidentified < 0.99
    assert (np.abs(ls.pi - ls_ref.pi)[moved] / ls_ref.pi_std[moved]).max() > 5.0
