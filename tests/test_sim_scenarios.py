"""Scenarios and their truth: contact points on the union surface, forces pushing inward, truth
times and values equal to what the simulated sensor saw, ambiguous lines of action, sliding
contacts, channel timing, and robots other than the paper arm."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from collision_sensing.core.kinematics import com_positions, forward_kinematics, joint_axes
from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import load_urdf
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import SCENARIOS, simulate
from collision_sensing.sim.geometry import _to_prim, inside, line_entries, sample_surface_point
from collision_sensing.sim.physics import ArmPhysics, Contact
from collision_sensing.sim.scenarios import CLOSED_LOOP_PROFILE, KINEMATIC_PROFILE

URDF = builtin_urdf("paper-arm")
ARM = build_arm(load_urdf(URDF), "ft_sensor")

#: A robot with a continuous joint, a prismatic joint, a box link and a capsule (cylinder and two
#: spheres), a massive base link below the sensor and a sensor frame rotated against the URDF root.
OTHER = """<robot name="other">
  <link name="base"><inertial><mass value="9"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="base_to_ft" type="fixed"><parent link="base"/><child link="ft"/>
    <origin xyz="0.1 0 0.05" rpy="0.3 0 0.5"/></joint>
  <link name="ft"/>
  <joint name="spin" type="continuous"><parent link="ft"/><child link="boxy"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/></joint>
  <link name="boxy">
    <inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="2"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial>
    <collision><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><box size="0.1 0.12 0.2"/></geometry>
    </collision>
  </link>
  <joint name="slide" type="prismatic"><parent link="boxy"/><child link="capsule"/>
    <origin xyz="0 0 0.25" rpy="0 1.2 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.05" upper="0.1" effort="100" velocity="1"/></joint>
  <link name="capsule">
    <inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="1.5"/>
      <inertia ixx="0.006" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.001"/></inertial>
    <collision><origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.2"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.03"/></geometry>
    </collision>
    <collision><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><sphere radius="0.03"/></geometry>
    </collision>
  </link>
</robot>"""


def test_surface_samples_lie_on_the_union_surface_and_are_found_again() -> None:
    arm = build_arm(load_urdf(OTHER), "ft")
    rng = np.random.default_rng(1)
    for link in ("boxy", "capsule", "link3"):
        a = arm if link != "link3" else ARM
        prims = a.model.links[link].collisions
        for _ in range(200):
            sp = sample_surface_point(a, link, rng)
            x = _to_prim(prims[sp.primitive], sp.point)
            assert not inside(prims[sp.primitive], x, tol=1e-9)
            assert inside(
                prims[sp.primitive], _to_prim(prims[sp.primitive], sp.point - 1e-4 * sp.normal)
            )
            for k, o in enumerate(prims):
                assert k == sp.primitive or not inside(o, _to_prim(o, sp.point))
            # A line through the point, pushing inward, enters the surface exactly there.
            d = -sp.normal + 0.3 * np.cross(sp.normal, [0.1, 0.7, 0.2])
            hits = line_entries(a, link, np.eye(3), np.zeros(3), sp.point, d)
            assert min(np.linalg.norm(h.point - sp.point) for h in hits) < 1e-9
    # The paper arm's tip: only the hemisphere on the far side of link 3 is surface.
    tip = [sample_surface_point(ARM, "link3", rng) for _ in range(300)]
    assert all(p.point[0] >= 0.2 - 1e-12 for p in tip if p.primitive == 1)
    assert all(0.045 - 1e-12 <= p.point[0] <= 0.155 + 1e-12 for p in tip if p.primitive == 0)


@pytest.mark.parametrize("control", ["kinematic", "servo"])
@pytest.mark.parametrize("scenario", ["static", "moving", "async", "sliding"])
def test_truth_is_what_the_sensor_saw(scenario: str, control: str) -> None:
    sim = simulate(scenario, urdf=URDF, sensor_link="ft_sensor", seed=31, with_noise=False,
                   control=control)  # fmt: skip
    # closed loop: 25-90 N, slides held 400 ms; the force is fixed in S, so its angle to the
    # link's normal can change by the link's small rotation under the push
    prof = KINEMATIC_PROFILE if control == "kinematic" else CLOSED_LOOP_PROFILE
    f_lo, f_hi = prof.force_n
    hold_lo, hold_hi = prof.slide_hold_ms if scenario == "sliding" else prof.hold_ms
    max_angle = 50.0 if control == "kinematic" else 52.0
    t = sim.recording.ft_t_ns
    touching = np.any(sim.wrench_contact != 0.0, axis=1)
    assert len(sim.truth) >= 4
    assert {te.event.link for te in sim.truth} >= (
        {"link1", "link2", "link3"} if scenario != "sliding" else set()
    )
    spans = []
    for te, spec in zip(sim.truth, sim.scenario.contacts, strict=True):
        e = te.event
        window = (t > spec.t_start_ns - 10**8) & (t < spec.t_stop_ns + 10**8)
        on = np.flatnonzero(touching & window)
        assert e.t_onset_ns == t[on[0]]
        assert e.t_end_ns == t[on[-1]]
        assert not touching[on[0] - 1]
        assert not touching[on[-1] + 1]
        assert abs(e.t_peak_ns - spec.t_mid_hold_ns) <= 500_000 + 20_000
        assert te.t_hold_start_ns < e.t_peak_ns < te.t_hold_end_ns
        assert hold_lo * 1e6 - 1 <= te.t_hold_end_ns - te.t_hold_start_ns <= hold_hi * 1e6
        spans.append((e.t_onset_ns, e.t_end_ns))
        i = int(np.searchsorted(t, e.t_peak_ns))
        f, c = np.array(e.force), np.array(e.point)
        np.testing.assert_allclose(sim.wrench_contact[i], np.r_[f, np.cross(c, f)], atol=1e-9)
        assert f_lo <= e.force_norm <= f_hi
        n = np.array(e.normal)
        assert f @ n < -np.cos(np.radians(max_angle + 1e-9)) * e.force_norm
        # The link point, moved by the link's pose at t_peak, is the point in S.
        poses = forward_kinematics(sim.arm, sim.q[i : i + 1])
        k = sim.arm.link_index(e.link)
        np.testing.assert_allclose(poses.R[0, k] @ e.link_point + poses.p[0, k], c, atol=1e-12)
        hits = line_entries(sim.arm, e.link, poses.R[0, k], poses.p[0, k], c, f)  # link frame
        assert min(np.linalg.norm(h.point - e.link_point) for h in hits) < 1e-9
        if scenario == "sliding":
            assert 30.0 <= te.slide_mm <= 50.0
            np.testing.assert_allclose(
                e.link_point, (spec.point_start + spec.point_end) / 2, atol=te.slide_mm * 5e-3
            )
        else:
            assert te.slide_mm == 0.0
    # One collision at a time, with contact-free time before the first.
    assert spans[0][0] - t[0] >= 0.8e9
    assert all(a[1] < b[0] for a, b in itertools.pairwise(spans))


def test_ambiguous_lines_cross_two_links_and_currents_tell_them_apart() -> None:
    sim = simulate("ambiguous", urdf=URDF, sensor_link="ft_sensor", seed=32, with_noise=False)
    assert len(sim.truth) >= 4
    q = sim.q[:1]
    poses = forward_kinematics(ARM, q)
    zk, ok = joint_axes(ARM, poses)
    for te in sim.truth:
        e = te.event
        assert e.ambiguous
        assert e.candidates
        assert e.link not in e.candidates
        f, c = np.array(e.force), np.array(e.point)
        for other in e.candidates:
            k = ARM.link_index(other)
            alt = line_entries(ARM, other, poses.R[0, k], poses.p[0, k], c, f)
            assert alt  # the same wrench could come from a push on `other`

            # The external joint torques differ: joints beyond `other` are unloaded there.
            def ext(link: str, point: np.ndarray, f: np.ndarray = f) -> np.ndarray:
                tau = np.einsum("kj,kj->k", zk[0], np.cross(point - ok[0], f))
                return np.where(
                    np.isin(np.arange(3), ARM.joints_supporting(ARM.link_index(link))), tau, 0.0
                )

            alt_s = poses.R[0, k] @ alt[0].point + poses.p[0, k]
            np.testing.assert_allclose(np.cross(alt_s - c, f), 0.0, atol=1e-9)  # on the line
            diff = np.abs(ext(e.link, c) - ext(other, alt_s)).max()
            assert diff > 1.0  # N m, against current noise 0.01 A x ~10 N m/A
    # The simulated currents carry that difference (current x torque constant = motor torque).
    kt = np.array([sim.torque_constants[n] for n in ARM.joint_names])
    np.testing.assert_allclose(sim.recording.current * kt, sim.tau_current, atol=1e-12)


def test_channels_keep_their_own_rates_offsets_and_jitter() -> None:
    sim = simulate("async", urdf=URDF, sensor_link="ft_sensor", seed=33, duration_s=3.0)
    rec, sm = sim.recording, sim.scenario.sensors
    for t, ch in (
        (rec.ft_t_ns, sm.ft),
        (rec.joint_t_ns, sm.joints),
        (rec.current_t_ns, sm.currents),
    ):
        assert t is not None
        dt = np.diff(t)
        assert np.all(dt > 0)
        assert np.mean(dt) == pytest.approx(1e9 / ch.rate_hz, rel=2e-3)
        assert dt.std() > 0 if ch.jitter_s > 0 else dt.std() == 0
        assert np.abs(dt - 1e9 / ch.rate_hz).max() <= 2 * ch.jitter_s * 1e9 + 1
        assert abs((t[0] - sim.scenario.t0_ns) - ch.offset_s * 1e9) <= ch.jitter_s * 1e9 + 1
    assert rec.joint_t_ns.shape[0] == pytest.approx(3.0 * 125, abs=1)
    assert rec.current_t_ns.shape[0] == pytest.approx(3.0 * 200, abs=1)
    # The offset and drift are on the wrench: measured minus clean, less the noise.
    resid = rec.wrench - sim.wrench_clean
    elapsed = (rec.ft_t_ns - sim.scenario.t0_ns) * 1e-9
    model = sim.ft_offset + np.outer(elapsed, sim.ft_drift_per_s)
    noise = resid - model
    np.testing.assert_allclose(noise.std(axis=0), sm.ft_sigma, rtol=0.1)
    assert np.all(np.abs(sim.ft_offset[:3]) >= 1.0)
    assert np.all(np.abs(sim.ft_offset[:3]) <= 3.0)
    assert np.all(np.abs(sim.ft_drift_per_s[:3]) > 0)
    # Joint positions are the arm's (closed loop: the integrated motion) plus small noise at the
    # joint stamps.
    assert sim.closed is not None
    q = sim.closed.joints.q
    assert (rec.joint_position - q).std() == pytest.approx(sm.joint_position_sigma_rad, rel=0.1)
    # In kinematic mode, that motion is the trajectory.
    kin = simulate("async", urdf=URDF, sensor_link="ft_sensor", seed=33, duration_s=3.0,
                   control="kinematic")  # fmt: skip
    q, _, _ = kin.scenario.trajectory((kin.recording.joint_t_ns - kin.scenario.t0_ns) * 1e-9)
    assert (kin.recording.joint_position - q).std() == pytest.approx(
        sm.joint_position_sigma_rad, rel=0.1
    )


def test_no_collision_is_thirty_seconds_of_motion_only() -> None:
    sim = simulate("no-collision", urdf=URDF, sensor_link="ft_sensor", seed=34)
    assert sim.truth == ()
    assert sim.recording.duration_s == pytest.approx(30.0, abs=0.002)
    assert not np.any(sim.wrench_contact)
    assert np.ptp(sim.q, axis=0).min() > 0.1


def test_other_robot_weight_point_force_and_scenarios() -> None:
    model = load_urdf(OTHER)
    arm = build_arm(model, "ft")
    g_s = arm.R_root_sensor.T @ np.array([0, 0, -9.81])
    rng = np.random.default_rng(5)
    q = np.c_[rng.uniform(-7, 7, 20), rng.uniform(-0.05, 0.1, 20)]
    z = np.zeros_like(q)
    w = ArmPhysics(arm, OTHER).compute(q, z, z).wrench_on_sensor
    r = com_positions(arm, forward_kinematics(arm, q))
    np.testing.assert_allclose(w[:, :3], np.broadcast_to(3.5 * g_s, (20, 3)), atol=1e-9)
    np.testing.assert_allclose(
        w[:, 3:], np.einsum("b,tbk->tk", arm.body_mass, np.cross(r, g_s)), atol=1e-9
    )
    poses = forward_kinematics(arm, q)
    pt, fl = rng.normal(size=(20, 3)) * 0.1, rng.normal(size=(20, 3)) * 20
    res = ArmPhysics(arm, OTHER, gravity_root=np.zeros(3)).compute(
        q, z, z, (Contact("capsule", pt, fl),)
    )
    k = arm.link_index("capsule")
    c = np.einsum("tij,tj->ti", poses.R[:, k], pt) + poses.p[:, k]
    p = np.einsum("tij,tj->ti", poses.R[:, k], fl)
    np.testing.assert_allclose(res.wrench_on_sensor, np.c_[p, np.cross(c, p)], atol=1e-9)
    for name in sorted(SCENARIOS):
        sim = simulate(name, urdf=OTHER, sensor_link="ft", seed=3, duration_s=2.5)
        assert sim.recording.joint_names == ("spin", "slide")
        if name != "no-collision":
            assert sim.truth
            assert {te.event.link for te in sim.truth} <= {"boxy", "capsule"}
