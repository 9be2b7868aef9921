"""The closed-loop simulator's physics against independent truth, at every step and sample.

- RNEA: the link-side joint torque it reports equals Pinocchio's RNEA of the simulated (q, q̇, q̈)
  minus Jᵀ of the contact forces (a separately built model, Jacobians from Pinocchio's frames);
- momentum: the F/T reading equals gravity plus the contact wrench minus the rate of change of the
  arm's momentum (Pinocchio's centroidal momentum time variation, another algorithm), and, on the
  integrator's own steps, the momentum's change over each step equals the integral of that rate;
- energy: the work of the motor torques and contact forces minus the friction losses equals the
  change of kinetic (rotor inertia included) plus potential energy, over the whole run;
- the reaction: a contact really moves the arm, and the servo pulls it back.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import load_urdf
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import simulate
from collision_sensing.sim.closedloop import ClosedLoop
from collision_sensing.sim.control import ControlSettings, resolve
from collision_sensing.sim.physics import ArmPhysics
from collision_sensing.sim.scenarios import build_scenario

from .pin_reference import subtree_urdf

URDF = builtin_urdf("paper-arm")
ARM = build_arm(load_urdf(URDF), "ft_sensor")
G = np.array([0.0, 0.0, -9.81])


def _model(rotor: np.ndarray | None = None) -> tuple[pin.Model, pin.Data]:
    """The reference model: fixed base at the sensor, built from the test's own subtree URDF."""
    model = pin.buildModelFromXML(subtree_urdf(URDF, "ft_sensor"))
    model.gravity.linear = G
    if rotor is not None:
        model.armature = np.asarray(rotor, float)
    return model, model.createData()


def _jt_f(model: pin.Model, data: pin.Data, q: np.ndarray, loads) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Σ J_cᵀ f_c for loads [(link, point in link frame, force in S)] at q."""
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    out = np.zeros(model.nv)
    for link, p_link, f in loads:
        fid = model.getFrameId(link)
        oMf = data.oMf[fid]
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        r = oMf.rotation @ p_link  # from the frame origin to the point, in S
        out += J[:3].T @ f + J[3:].T @ np.cross(r, f)
    return out


@pytest.fixture(scope="module")
def run():  # type: ignore[no-untyped-def]
    """A moving paper arm under the servo, two contacts, with the integrator's per-step record."""
    rng = np.random.default_rng(5)
    scen = build_scenario("moving", ARM, ArmPhysics(ARM, URDF), rng, 3.4)
    drive = resolve(ControlSettings(ripple_nm=0.05), ARM)
    cl = ClosedLoop(ARM, URDF, drive)
    t = scen.t0_ns + np.arange(0, 3_400_000_000, 1_000_000)
    tj = scen.t0_ns + 300_000 + np.arange(0, 3_390_000_000, 2_000_000)
    res = cl.run(scen.trajectory, scen.contacts, scen.t0_ns, t, tj, t, rng, record_grid=True)
    assert len(scen.contacts) == 2
    return scen, cl, drive, res, t, tj


def test_link_torque_is_rnea_minus_jt_f_at_every_sample(run) -> None:  # type: ignore[no-untyped-def]
    scen, cl, drive, res, t, tj = run
    model, data = _model()
    loads = cl.loads(scen.contacts, scen.t0_ns, scen.trajectory)
    worst = 0.0
    for stream, stamps in ((res.ft, t), (res.joints, tj)):
        for i in range(stamps.size):
            q, v, a = stream.q[i], stream.qd[i], stream.qdd[i]
            ext = _jt_f(model, data, q, cl.contact_loads(loads, (stamps[i] - scen.t0_ns) * 1e-9))
            tau = pin.rnea(model, data, q, v, a) - ext
            worst = max(worst, float(np.abs(tau - stream.tau_link[i]).max()))
            # and the motor torque is that plus rotor inertia and friction
            fr = drive.friction(q, v)
            np.testing.assert_allclose(
                stream.tau_motor[i], tau + drive.rotor_inertia * a + fr, atol=1e-8
            )
    assert worst < 1e-9, worst
    # The contacts were felt: the external torques are large somewhere.
    assert np.abs(res.ft.tau_link).max() > 5.0


def test_ft_is_gravity_plus_contact_minus_momentum_rate(run) -> None:  # type: ignore[no-untyped-def]
    res, t = run[3], run[4]
    # A free-flyer root held at rest: every body above the sensor counts, link0 (fixed to the
    # sensor link) included.
    model = pin.buildModelFromXML(subtree_urdf(URDF, "ft_sensor"), pin.JointModelFreeFlyer())
    data = model.createData()
    mass = pin.computeTotalMass(model)
    assert mass == pytest.approx(ARM.total_mass)
    err = np.zeros((t.size, 6))
    dyn = np.zeros(t.size)
    for i in range(t.size):
        qf = np.concatenate([[0, 0, 0, 0, 0, 0, 1], res.ft.q[i]])
        vf = np.concatenate([np.zeros(6), res.ft.qd[i]])
        af = np.concatenate([np.zeros(6), res.ft.qdd[i]])
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, qf, vf, af)
        com = np.array(data.com[0])
        dl = np.array(dh.linear)
        dL_O = np.array(dh.angular) + np.cross(com, dl)
        expect = np.concatenate([mass * G - dl, np.cross(com, mass * G) - dL_O])
        err[i] = res.wrench[i] - expect
        dyn[i] = np.linalg.norm(dl)
    # the contact wrench from the sim's own contact points and forces
    for c, f, i0 in zip(res.points, res.forces, res.starts, strict=True):
        err[i0 : i0 + len(c), :3] -= f
        err[i0 : i0 + len(c), 3:] -= np.cross(c, f)
    assert np.abs(err).max() < 1e-9, np.abs(err).max()
    assert dyn.max() > 0.5  # the arm's momentum changes by > 0.5 N: dynamics are in play


def test_momentum_change_per_step_is_the_integral_of_its_rate(run) -> None:  # type: ignore[no-untyped-def]
    res = run[3]
    g = res.grid
    model = pin.buildModelFromXML(subtree_urdf(URDF, "ft_sensor"))
    data = model.createData()
    h = float(g["t"][1] - g["t"][0])
    n = g["t"].size - 1

    def mom(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        hg = pin.computeCentroidalMomentum(model, data, q, v)
        com = np.array(data.com[0])
        return np.concatenate(
            [np.array(hg.linear), np.array(hg.angular) + np.cross(com, hg.linear)]
        )

    def rate(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a)
        com = np.array(data.com[0])
        dl = np.array(dh.linear)
        return np.concatenate([dl, np.array(dh.angular) + np.cross(com, dl)])

    # Steps holding a corner of a force ramp: the trapezoid rule below assumes a smooth step.
    corners = [
        (x - run[0].t0_ns) * 1e-9
        for c in run[0].contacts
        for x in (c.t_start_ns, c.t_hold_start_ns, c.t_hold_end_ns, c.t_stop_ns)
    ]
    kinked = {int(np.floor(x / h)) for x in corners}
    errs, scale = [], 0.0
    for k in range(0, n, 3):
        if k in kinked:
            continue
        d = mom(g["q"][k + 1], g["qd"][k + 1]) - mom(g["q"][k], g["qd"][k])
        integral = (
            0.5
            * h
            * (
                rate(g["q"][k], g["qd"][k], g["qdd0"][k])
                + rate(g["q"][k + 1], g["qd"][k + 1], g["qdd1"][k])
            )
        )
        errs.append(float(np.abs(d - integral).max()))
        scale = max(scale, float(np.abs(d).max()))
    # The trapezoid rule over a 0.5 ms step errs by ~h³/12 × d³h/dt³: ~1e-9 N s on smooth steps,
    # up to ~2e-6 N s where Coulomb friction's tanh turns sharply (a joint speed crossing zero).
    e = np.array(errs)
    assert np.median(e) < 5e-9, np.median(e)
    assert np.percentile(e, 99) < 5e-7, np.percentile(e, 99)
    assert e.max() < 5e-6, e.max()
    assert scale > 1e-4


def test_energy_balance_over_the_run(run) -> None:  # type: ignore[no-untyped-def]
    scen, cl, drive, res, _, _ = run
    g = res.grid
    model, data = _model(drive.rotor_inertia)
    loads = cl.loads(scen.contacts, scen.t0_ns, scen.trajectory)
    h = float(g["t"][1] - g["t"][0])
    n = g["t"].size - 1

    def energy(q: np.ndarray, v: np.ndarray) -> float:
        pin.computeAllTerms(model, data, q, v)
        M = np.triu(data.M) + np.triu(data.M, 1).T  # armature included
        return float(0.5 * v @ M @ v + pin.computePotentialEnergy(model, data, q))

    def power(q: np.ndarray, v: np.ndarray, tau: np.ndarray, tt: float) -> tuple[float, float]:
        """(motor + contact power, friction loss power)."""
        ext = _jt_f(model, data, q, cl.contact_loads(loads, tt))
        return float((tau + ext) @ v), float(drive.friction(q, v) @ v)

    w_in = w_fr = 0.0
    for k in range(n):
        tt = float(g["t"][k])
        p0, f0 = power(g["q"][k], g["qd"][k], g["tau"][k], tt)
        p1, f1 = power(g["q"][k + 1], g["qd"][k + 1], g["tau"][k], tt + h)
        w_in += 0.5 * h * (p0 + p1)
        w_fr += 0.5 * h * (f0 + f1)
    d_e = energy(g["q"][n], g["qd"][n]) - energy(g["q"][0], g["qd"][0])
    gap = abs(w_in - w_fr - d_e)
    assert abs(w_in) > 0.3 and abs(w_fr) > 0.01  # the balance is not trivially 0 = 0
    # 2e-5 measured: the trapezoid rule's error at friction's sharp turns and the ramps' corners
    assert gap < 5e-5 * abs(w_in), (gap, w_in, w_fr, d_e)


def test_a_push_moves_the_servoed_arm_and_the_servo_pulls_it_back() -> None:
    sim = simulate("static", urdf=URDF, sensor_link="ft_sensor", seed=3, duration_s=2.2,
                   with_noise=False)  # fmt: skip
    kin = simulate("static", urdf=URDF, sensor_link="ft_sensor", seed=3, duration_s=2.2,
                   with_noise=False, control="kinematic")  # fmt: skip
    te = sim.truth[0]
    t = sim.recording.ft_t_ns
    i0 = int(np.searchsorted(t, te.event.t_onset_ns))
    i_hold = int(np.searchsorted(t, te.t_hold_start_ns))
    i_end = int(np.searchsorted(t, te.event.t_end_ns))
    # before the contact the servo holds the pose (to the feedback noise)
    assert np.abs(sim.q[:i0] - kin.q[:i0]).max() < 2e-4
    # the push accelerates the joints by rad/s² within the ramp
    assert np.abs(sim.qdd[i0:i_hold]).max() > 1.0
    # and 150 ms after the release the arm is back within 1e-3 rad of its pose
    assert np.abs(sim.q[i_end + 150] - kin.q[i_end + 150]).max() < 1e-3
    # the F/T feels the reaction: it differs from the kinematic arm's by more than the noise
    assert np.abs(sim.wrench_clean - kin.wrench_clean)[:, :3].max() > 0.5
