"""The simulator's physics against independent truth: the arm's weight, (p, c × p) for a point
force, analytic rotating-link dynamics, Pinocchio's centroidal momentum rate, and joint torques."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from collision_sensing.core.kinematics import com_positions, forward_kinematics, joint_axes
from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import load_urdf
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import simulate
from collision_sensing.sim.physics import ArmPhysics, Contact, subtree_urdf

URDF = builtin_urdf("paper-arm")
ARM = build_arm(load_urdf(URDF), "ft_sensor")
G = np.array([0.0, 0.0, -9.81])


def _poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(ARM.joint_lower, ARM.joint_upper, size=(n, ARM.n_joints))


def test_static_arm_reads_its_weight() -> None:
    q = _poses(50, 1)
    z = np.zeros_like(q)
    w = ArmPhysics(ARM, URDF).compute(q, z, z).wrench_on_sensor
    # Weight of every body above the sensor (link0 included, the sensor link's own mass not).
    masses = ARM.body_mass
    assert masses.sum() == pytest.approx(1.62860163 + 2.03575204 + 2.71433605 + 3.07624753)
    r = com_positions(ARM, forward_kinematics(ARM, q))  # (T, B, 3)
    f = masses.sum() * G
    tau = np.einsum("b,tbk->tk", masses, np.cross(r, G))
    np.testing.assert_allclose(w[:, :3], np.broadcast_to(f, (50, 3)), atol=1e-9, rtol=0)
    np.testing.assert_allclose(w[:, 3:], tau, atol=1e-9, rtol=0)
    assert np.all(w[:, 2] < 0)  # the weight points down


def test_sensor_link_mass_and_links_below_are_not_measured() -> None:
    heavy = URDF.replace(
        '<link name="ft_sensor"/>',
        '<link name="ft_sensor"><inertial><mass value="5"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
    ).replace(
        '<link name="world"/>',
        '<link name="world"><inertial><mass value="7"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
    )
    assert "ft_sensor" in subtree_urdf(heavy, "ft_sensor")
    assert 'name="world"' not in subtree_urdf(heavy, "ft_sensor")
    z = np.zeros((1, 3))
    w = ArmPhysics(ARM, heavy).compute(z, z, z).wrench_on_sensor
    assert w[0, 2] == pytest.approx(ARM.total_mass * -9.81, abs=1e-9)


def test_point_force_without_gravity_reads_p_and_c_cross_p() -> None:
    rng = np.random.default_rng(2)
    q = _poses(30, 3)
    z = np.zeros_like(q)
    phys = ArmPhysics(ARM, URDF, gravity_root=np.zeros(3))
    poses = forward_kinematics(ARM, q)
    for link in ("link0", "link1", "link2", "link3"):
        i = ARM.link_index(link)
        pt = rng.uniform(-0.1, 0.3, size=(30, 3))
        f_link = rng.normal(scale=40.0, size=(30, 3))
        res = phys.compute(q, z, z, (Contact(link, pt, f_link),))
        c = np.einsum("tij,tj->ti", poses.R[:, i], pt) + poses.p[:, i]
        p = np.einsum("tij,tj->ti", poses.R[:, i], f_link)
        np.testing.assert_allclose(res.wrench_on_sensor[:, :3], p, atol=1e-9, rtol=0)
        np.testing.assert_allclose(res.wrench_on_sensor[:, 3:], np.cross(c, p), atol=1e-9, rtol=0)
        np.testing.assert_allclose(res.points[0], c, atol=1e-12)
        np.testing.assert_allclose(res.forces[0], p, atol=1e-12)


def test_contact_changes_motor_torques_by_minus_the_external_joint_torques() -> None:
    rng = np.random.default_rng(4)
    q = _poses(20, 5)
    z = np.zeros_like(q)
    phys = ArmPhysics(ARM, URDF)
    poses = forward_kinematics(ARM, q)
    zk, ok = joint_axes(ARM, poses)
    i = ARM.link_index("link2")
    pt = np.tile([0.1, 0.0, 0.04], (20, 1))
    f_link = rng.normal(scale=30.0, size=(20, 3))
    free = phys.compute(q, z, z).tau
    hit = phys.compute(q, z, z, (Contact("link2", pt, f_link),)).tau
    c = np.einsum("tij,tj->ti", poses.R[:, i], pt) + poses.p[:, i]
    p = np.einsum("tij,tj->ti", poses.R[:, i], f_link)
    ext = np.einsum("tkj,tkj->tk", zk, np.cross(c[:, None] - ok, p[:, None]))
    ext[:, 2] = 0.0  # joint 3 is beyond link 2: not loaded
    np.testing.assert_allclose(hit - free, -ext, atol=1e-9, rtol=0)


def test_rotating_link_matches_the_analytic_dynamics() -> None:
    # One link on a vertical revolute joint: CoM at radius r, height h, inertia diagonal.
    m, r, h, izz = 2.0, 0.3, 0.1, 0.025
    urdf = f"""<robot name="spin"><link name="s"/>
      <joint name="j" type="revolute"><parent link="s"/><child link="l"/>
        <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
        <limit lower="-10" upper="10" effort="1" velocity="1"/></joint>
      <link name="l"><inertial><origin xyz="{r} 0 {h}" rpy="0 0 0"/><mass value="{m}"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="{izz}"/></inertial></link>
    </robot>"""
    arm = build_arm(load_urdf(urdf), "s")
    t = np.linspace(0, 2, 201)
    q, qd, qdd = (
        np.sin(1.3 * t)[:, None],
        1.3 * np.cos(1.3 * t)[:, None],
        -1.69 * np.sin(1.3 * t)[:, None],
    )
    w = ArmPhysics(arm, urdf).compute(q, qd, qdd).wrench_on_sensor
    th, om, al = q[:, 0], qd[:, 0], qdd[:, 0]
    c = np.stack([r * np.cos(th), r * np.sin(th), np.full_like(th, h)], axis=1)
    a = np.stack(
        [
            -(om**2) * r * np.cos(th) - al * r * np.sin(th),
            -(om**2) * r * np.sin(th) + al * r * np.cos(th),
            np.zeros_like(th),
        ],
        axis=1,
    )
    f = m * (G - a)
    tau = np.cross(c, f) - np.outer(izz * al, [0, 0, 1])
    np.testing.assert_allclose(w[:, :3], f, atol=1e-9, rtol=0)
    np.testing.assert_allclose(w[:, 3:], tau, atol=1e-9, rtol=0)


@pytest.mark.parametrize("control", ["kinematic", "servo"])
def test_moving_arm_ft_agrees_with_pinocchio_centroidal_momentum_rate(control: str) -> None:
    sim = simulate(
        "moving", urdf=URDF, sensor_link="ft_sensor", seed=7, duration_s=4.0, with_noise=False,
        control=control,
    )  # fmt: skip
    # The logged wrench is the clean one, offset and noise off.
    np.testing.assert_array_equal(sim.recording.wrench, sim.wrench_clean)
    if control == "kinematic":
        # The accelerations are the trajectory's: compare with central differences of q̇.
        dt = 1e-3
        np.testing.assert_allclose((sim.qd[2:] - sim.qd[:-2]) / (2 * dt), sim.qdd[1:-1], atol=1e-5)
    if control == "kinematic":
        assert np.abs(sim.qd).max() <= 0.5 + 1e-12
        assert np.abs(sim.qd).max() > 0.2
    else:  # closed loop: the fastest joint peaks at >= 0.5 rad/s (issue 14), below 0.9
        assert 0.5 <= np.abs(sim.qd).max() <= 0.9 + 0.05
    # Independent algorithm: the wrench on the sensor is M g - dh/dt, torque c × M g - dL_O/dt.
    model = pin.buildModelFromXML(subtree_urdf(URDF, "ft_sensor"), pin.JointModelFreeFlyer())
    data = model.createData()
    M = pin.computeTotalMass(model)
    idx = 400 + np.arange(0, sim.q.shape[0] - 400, 97)
    expect = np.empty((idx.size, 6))
    for k, i in enumerate(idx):
        qf = np.concatenate([[0, 0, 0, 0, 0, 0, 1], sim.q[i]])
        vf = np.concatenate([np.zeros(6), sim.qd[i]])
        af = np.concatenate([np.zeros(6), sim.qdd[i]])
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, qf, vf, af)
        com = data.com[0]
        dl = np.array(dh.linear)
        dL_O = np.array(dh.angular) + np.cross(com, dl)
        expect[k, :3] = M * G - dl
        expect[k, 3:] = np.cross(com, M * G) - dL_O
    measured = sim.wrench_clean[idx] - sim.wrench_contact[idx]
    np.testing.assert_allclose(measured[:, :3], expect[:, :3], atol=1e-6, rtol=0)
    np.testing.assert_allclose(measured[:, 3:], expect[:, 3:], atol=1e-6, rtol=0)
    # Dynamics matter here (so the check is not the static case again).
    static = ArmPhysics(sim.arm, URDF).compute(sim.q[idx], 0 * sim.q[idx], 0 * sim.q[idx])
    assert np.abs(static.wrench_on_sensor - expect).max() > 1e-2


def test_moving_arm_contact_part_is_the_point_force() -> None:
    # Kinematic mode: the force's direction is fixed on the link (closed loop: fixed in S).
    sim = simulate(
        "moving", urdf=URDF, sensor_link="ft_sensor", seed=8, duration_s=4.0, with_noise=False,
        control="kinematic",
    )  # fmt: skip
    poses = forward_kinematics(sim.arm, sim.q)
    expect = np.zeros((sim.q.shape[0], 6))
    t = sim.recording.ft_t_ns
    for c in sim.scenario.contacts:
        i = sim.arm.link_index(c.link)
        pt = np.einsum("tij,tj->ti", poses.R[:, i], c.point(t)) + poses.p[:, i]
        f = np.einsum("tij,j->ti", poses.R[:, i], c.direction) * c.size(t)[:, None]
        expect += np.concatenate([f, np.cross(pt, f)], axis=1)
    assert len(sim.scenario.contacts) >= 2
    np.testing.assert_allclose(sim.wrench_contact, expect, atol=1e-9, rtol=0)


def test_simulator_agrees_with_the_estimators_newton_euler() -> None:
    # Not used by the simulator; agreement cross-checks both implementations.
    from collision_sensing.core.dynamics import sensor_wrench

    sim = simulate(
        "no-collision", urdf=URDF, sensor_link="ft_sensor", seed=9, duration_s=2.0, with_noise=False
    )
    w = sensor_wrench(sim.arm, sim.q, sim.qd, sim.qdd)
    np.testing.assert_allclose(sim.wrench_clean, w, atol=1e-9, rtol=0)
