"""Compensation (gravity + Newton-Euler) against Pinocchio and analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

from collision_sensing.core.dynamics import (
    contact_wrench,
    dynamics_wrench,
    gravity_wrench,
    sensor_wrench,
)
from collision_sensing.core.model import build_arm
from collision_sensing.robots import builtin_urdf

from .pin_reference import (
    PinocchioSensor,
    load_quiet,
    random_states,
    reference_robots,
)

G = np.array([0.0, 0.0, -9.81])


_load = load_quiet
_robots = reference_robots
_random_states = random_states


@pytest.fixture(params=["kernel", "numpy"])
def path(request, monkeypatch):
    """Run a test on the compiled kernel and on the numpy fallback."""
    from collision_sensing.core import _ne_kernel, dynamics

    if request.param == "kernel" and _ne_kernel.kernel is None:
        pytest.skip("numba is not installed")
    monkeypatch.setattr(dynamics, "USE_KERNEL", request.param == "kernel")
    return request.param


@pytest.mark.parametrize(("name", "urdf", "sensor"), _robots(), ids=lambda v: str(v)[:12])
def test_sensor_wrench_matches_pinocchio(name, urdf, sensor, path):
    arm = build_arm(_load(urdf), sensor)
    ref = PinocchioSensor(urdf, sensor, arm.joint_names)
    rng = np.random.default_rng(7)
    q, qd, qdd = _random_states(arm, 250, rng)
    ours = sensor_wrench(arm, q, qd, qdd, chunk=64)  # several chunks, a ragged last one
    g_s = arm.gravity_in_sensor(G)
    theirs = np.array([ref.wrench(q[t], qd[t], qdd[t], g_s) for t in range(len(q))])
    scale = np.abs(theirs).max(axis=1, keepdims=True)
    assert np.abs(ours - theirs).max() / scale.min() < 1e-9
    assert np.max(np.abs(ours - theirs) / scale) < 1e-9
    # Gravity alone is the zero-velocity, zero-acceleration case.
    zero = np.zeros_like(q)
    theirs_g = np.array([ref.wrench(q[t], zero[t], zero[t], g_s) for t in range(20)])
    np.testing.assert_allclose(
        gravity_wrench(arm, q[:20]), theirs_g, rtol=0, atol=1e-9 * scale.max()
    )
    # Dynamics alone: Pinocchio with gravity off.
    theirs_d = np.array([ref.wrench(q[t], qd[t], qdd[t], np.zeros(3)) for t in range(20)])
    np.testing.assert_allclose(
        dynamics_wrench(arm, q[:20], qd[:20], qdd[:20]), theirs_d, rtol=0, atol=1e-9 * scale.max()
    )


def test_static_arm_reads_its_weight_at_its_com(path):
    arm = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    # Paper arm at q = 0: every CoM from the URDF's numbers, by hand.
    masses = np.array([1.62860163, 2.03575204, 2.71433605, 3.07624753])
    coms = np.array(
        [[0, 0, 0.06], [0, 0, 0.195], [0.086256, 0, 0.27], [0.2 + 0.113529412, 0, 0.27]]
    )
    M = masses.sum()
    c = (masses[:, None] * coms).sum(axis=0) / M
    w = gravity_wrench(arm, np.zeros((1, 3)))[0]
    np.testing.assert_allclose(w[:3], [0, 0, -9.81 * M], atol=1e-12)
    np.testing.assert_allclose(w[3:], np.cross(c, [0, 0, -9.81 * M]), atol=1e-9)
    # Turning joint 1 by theta turns the CoM about z; the weight stays.
    th = 0.7
    w2 = gravity_wrench(arm, np.array([[th, 0.0, 0.0]]))[0]
    Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    np.testing.assert_allclose(w2[3:], np.cross(Rz @ c, [0, 0, -9.81 * M]), atol=1e-9)
    # Held still, the dynamics add nothing.
    z = np.zeros((1, 3))
    np.testing.assert_allclose(sensor_wrench(arm, z, z, z), w[None], atol=1e-12)


def test_point_force_on_massless_arm_reads_p_and_c_cross_p():
    # A massless arm compensates to zero whatever it does; a force p at c then reads (p, c x p).
    urdf = builtin_urdf("paper-arm")
    import re

    massless = re.sub(r"<inertial>.*?</inertial>", "", urdf, flags=re.S)
    arm = build_arm(_load(massless), "ft_sensor")
    rng = np.random.default_rng(3)
    q, qd, qdd = _random_states(arm, 50, rng)
    assert np.abs(sensor_wrench(arm, q, qd, qdd)).max() == 0.0
    c = rng.normal(size=(50, 3))
    p = rng.normal(size=(50, 3)) * 50
    w = contact_wrench(c, p)
    np.testing.assert_allclose(w[:, :3], p)
    # torque about S from the lever arm, written out component by component
    tx = c[:, 1] * p[:, 2] - c[:, 2] * p[:, 1]
    ty = c[:, 2] * p[:, 0] - c[:, 0] * p[:, 2]
    tz = c[:, 0] * p[:, 1] - c[:, 1] * p[:, 0]
    np.testing.assert_allclose(w[:, 3:], np.stack([tx, ty, tz], axis=1), atol=1e-12)


def _mounted(rpy: str, xyz: str) -> str:
    """The paper arm with its sensor mounted tilted/offset from the URDF root."""
    urdf = builtin_urdf("paper-arm")
    return urdf.replace(
        '<child link="ft_sensor"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>',
        f'<child link="ft_sensor"/>\n    <origin xyz="{xyz}" rpy="{rpy}"/>',
    )


def test_tilted_offset_sensor_gives_the_same_physics_in_the_sensor_frame(path):
    upright = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    tilted_text = _mounted("0.3 -0.5 1.1", "0.4 -0.2 0.9")
    assert "0.3 -0.5 1.1" in tilted_text
    tilted = build_arm(_load(tilted_text), "ft_sensor")
    rng = np.random.default_rng(11)
    q, qd, qdd = _random_states(upright, 100, rng)
    g_s = tilted.gravity_in_sensor(G)
    assert abs(g_s[2] + 9.81) > 0.5  # gravity really is tilted in S
    # The tilted arm in S is the upright arm under gravity g_s.
    np.testing.assert_allclose(
        sensor_wrench(tilted, q, qd, qdd), sensor_wrench(upright, q, qd, qdd, g_s), atol=1e-10
    )
    # and the tilt is what Pinocchio sees as well
    ref = PinocchioSensor(tilted_text, "ft_sensor", tilted.joint_names)
    np.testing.assert_allclose(
        sensor_wrench(tilted, q[:5], qd[:5], qdd[:5]),
        [ref.wrench(q[t], qd[t], qdd[t], g_s) for t in range(5)],
        atol=1e-9,
    )


def test_sensor_links_own_mass_is_not_measured():
    urdf = builtin_urdf("paper-arm").replace(
        '<link name="ft_sensor"/>',
        '<link name="ft_sensor"><inertial><mass value="5"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
    )
    a = build_arm(_load(urdf), "ft_sensor")
    b = build_arm(_load(builtin_urdf("paper-arm")), "ft_sensor")
    assert a.total_mass == pytest.approx(b.total_mass)


@pytest.mark.parametrize(("name", "urdf", "sensor"), _robots(), ids=lambda v: str(v)[:12])
def test_joint_torques_match_pinocchio_rnea(name, urdf, sensor, path):
    import pinocchio as pin

    from collision_sensing.core.dynamics import joint_torques

    arm = build_arm(_load(urdf), sensor)
    ref = PinocchioSensor(urdf, sensor, arm.joint_names)
    rng = np.random.default_rng(17)
    q, qd, qdd = _random_states(arm, 60, rng)
    ours = joint_torques(arm, q, qd, qdd, chunk=25)
    m, d = ref.model, ref.data
    m.gravity.linear = arm.gravity_in_sensor(G)
    theirs = np.zeros_like(ours)  # a mimic joint's column: 0, its leader drives the pair
    c = ref.cols
    for t in range(len(q)):
        qf, v, a = pin.neutral(m), np.zeros(m.nv), np.zeros(m.nv)
        qf[ref.iq], v[ref.iv], a[ref.iv] = q[t, c], qd[t, c], qdd[t, c]
        theirs[t, c] = pin.rnea(m, d, qf, v, a)[ref.iv]
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9 * np.abs(theirs).max())


def test_contact_joint_torques_match_pinocchio_external_force():
    import pinocchio as pin

    from collision_sensing.core.dynamics import contact_joint_torques
    from collision_sensing.core.kinematics import forward_kinematics, joint_axes

    urdf = builtin_urdf("paper-arm")
    arm = build_arm(_load(urdf), "ft_sensor")
    ref = PinocchioSensor(urdf, "ft_sensor", arm.joint_names)
    m, d = ref.model, ref.data
    m.gravity.linear = np.zeros(3)
    rng = np.random.default_rng(2)
    q = rng.uniform(-1, 1, (8, 3))
    poses = forward_kinematics(arm, q)
    z, o = joint_axes(arm, poses)
    link = np.array([2, 3, 4, 4, 2, 3, 4, 1])  # link1..link3 (and link0: no joint carries it)
    c = poses.p[np.arange(8), link] + rng.normal(scale=0.05, size=(8, 3))
    p = rng.normal(scale=30, size=(8, 3))
    ours = contact_joint_torques(arm, z, o, link, c, p)
    for t in range(8):
        qf = pin.neutral(m)
        qf[ref.iq] = q[t]
        pin.forwardKinematics(m, d, qf)
        fext = [pin.Force.Zero() for _ in range(m.njoints)]
        lname = arm.link_names[link[t]]
        jid = m.frames[m.getFrameId(lname)].parentJoint
        if jid > 1:  # attached to a moving joint (1 is the free flyer)
            oMi = d.oMi[jid]
            f_world = pin.Force(p[t], np.cross(c[t], p[t]))
            fext[jid] = oMi.actInv(f_world)
        tau = pin.rnea(m, d, qf, np.zeros(m.nv), np.zeros(m.nv), fext)[ref.iv]
        # With the contact the motors supply tau (pinocchio) = 0 - J^T p = -ours.
        np.testing.assert_allclose(-tau, ours[t], atol=1e-10)
