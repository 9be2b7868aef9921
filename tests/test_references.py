"""Independent references where other tests compare the code with itself (issue 18).

- Gravity in the sensor frame worked out by hand from the URDF's rpy (not via gravity_in_sensor).
- A heavy body bolted to the sensor through a rotated fixed joint, against Pinocchio.
- Simulator against estimator on a tilted and offset sensor mount, end to end.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from collision_sensing.core.dynamics import gravity_wrench, joint_torques, sensor_wrench
from collision_sensing.core.model import build_arm
from collision_sensing.robots import builtin_urdf

from .pin_reference import PinocchioSensor, load_quiet, random_states

G = np.array([0.0, 0.0, -9.81])
UPRIGHT = '<child link="ft_sensor"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>'
LINK0_JOINT = '<child link="link0"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>'


def _mounted(rpy: str, xyz: str = "0 0 0") -> str:
    """The paper arm with its sensor mounted at rpy/xyz from the URDF root."""
    text = builtin_urdf("paper-arm")
    assert UPRIGHT in text
    return text.replace(
        UPRIGHT, f'<child link="ft_sensor"/>\n    <origin xyz="{xyz}" rpy="{rpy}"/>'
    )


def _rotated_base() -> str:
    """The paper arm whose link 0 is bolted to the sensor at rpy (pi/2, 0, 0), made heavy (12 kg)
    with its CoM off every axis: the body rigidly on S whose rotation the compensation must use."""
    text = builtin_urdf("paper-arm")
    assert LINK0_JOINT in text
    text = text.replace(
        LINK0_JOINT,
        '<child link="link0"/>\n    <origin xyz="0.02 -0.01 0.03" rpy="1.5707963267948966 0 0"/>',
    )
    old = (
        '<origin xyz="0 0 0.06" rpy="0 0 0"/>\n      <mass value="1.62860163"/>\n'
        '      <inertia ixx="0.00260576261" ixy="0" ixz="0" iyy="0.00260576261" iyz="0"'
        ' izz="0.00130288131"/>'
    )
    assert old in text
    return text.replace(
        old,
        '<origin xyz="0.05 0.03 0.06" rpy="0 0 0"/>\n      <mass value="12.0"/>\n'
        '      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.04"/>',
    )


# ---------------------------------------------------------------------------------------------
# Gravity in S by hand


def _rot_by_hand(r: float, p: float, y: float) -> np.ndarray:
    """URDF rpy: R = Rz(y) Ry(p) Rx(r), each elementary rotation written out."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@pytest.mark.parametrize(
    ("rpy", "expected"),
    [
        # roll +90 deg: S's y axis is the root's z, S's z the root's -y -> g_S = (0, -9.81, 0)
        ((np.pi / 2, 0.0, 0.0), (0.0, -9.81, 0.0)),
        # pitch +90 deg: S's x axis is the root's -z -> g_S = (+9.81, 0, 0)
        ((0.0, np.pi / 2, 0.0), (9.81, 0.0, 0.0)),
        # yaw only: gravity stays on z
        ((0.0, 0.0, 1.2), (0.0, 0.0, -9.81)),
        # roll 30 deg: g_S = (0, -9.81 sin 30, -9.81 cos 30)
        ((np.pi / 6, 0.0, 0.0), (0.0, -9.81 * 0.5, -9.81 * np.sqrt(3) / 2)),
    ],
)
def test_gravity_in_sensor_by_hand(rpy, expected):
    arm = build_arm(load_quiet(_mounted(" ".join(repr(float(v)) for v in rpy))), "ft_sensor")
    np.testing.assert_allclose(arm.gravity_in_sensor(G), expected, atol=1e-12)


def test_gravity_in_sensor_general_rpy_by_hand():
    rpy = (0.3, -0.5, 1.1)
    arm = build_arm(load_quiet(_mounted("0.3 -0.5 1.1", "0.4 -0.2 0.9")), "ft_sensor")
    R = _rot_by_hand(*rpy)  # columns: S's axes in the root frame
    g_s = np.array([R[:, 0] @ G, R[:, 1] @ G, R[:, 2] @ G])  # gravity's components on S's axes
    np.testing.assert_allclose(arm.gravity_in_sensor(G), g_s, atol=1e-12)
    # a non-symmetric rotation: R g and R^T g differ, so the transpose matters here
    assert np.abs(R @ G - g_s).max() > 1.0


def test_tilted_sensor_weighs_the_arm_along_gravity_in_s():
    """The static force on a sensor pitched by 90 deg: the arm's weight, along +x of S."""
    arm = build_arm(load_quiet(_mounted(f"0 {np.pi / 2!r} 0", "0.1 0.2 0.3")), "ft_sensor")
    rng = np.random.default_rng(5)
    q = random_states(arm, 30, rng)[0]
    w = gravity_wrench(arm, q)
    m = 1.62860163 + 2.03575204 + 2.71433605 + 3.07624753  # the URDF's masses
    np.testing.assert_allclose(w[:, :3], np.broadcast_to([9.81 * m, 0, 0], (30, 3)), atol=1e-9)


# ---------------------------------------------------------------------------------------------
# A heavy body on a rotated fixed joint, against Pinocchio


@pytest.fixture(params=["kernel", "numpy"])
def path(request, monkeypatch):
    from collision_sensing.core import _ne_kernel, dynamics

    if request.param == "kernel" and _ne_kernel.kernel is None:
        pytest.skip("numba is not installed")
    monkeypatch.setattr(dynamics, "USE_KERNEL", request.param == "kernel")
    return request.param


@pytest.mark.parametrize("tilt", [False, True], ids=["upright", "tilted"])
def test_rotated_fixed_heavy_body_matches_pinocchio(path, tilt):
    import pinocchio as pin

    urdf = _rotated_base()
    if tilt:
        urdf = urdf.replace(
            UPRIGHT, '<child link="ft_sensor"/>\n    <origin xyz="0.3 0 1" rpy="0.4 0.2 -0.7"/>'
        )
    arm = build_arm(load_quiet(urdf), "ft_sensor")
    ref = PinocchioSensor(urdf, "ft_sensor", arm.joint_names)
    R = _rot_by_hand(0.4, 0.2, -0.7) if tilt else np.eye(3)
    g_s = R.T @ G
    rng = np.random.default_rng(8)
    q, qd, qdd = random_states(arm, 40, rng)
    ours = sensor_wrench(arm, q, qd, qdd, G)
    theirs = np.array([ref.wrench(q[t], qd[t], qdd[t], g_s) for t in range(len(q))])
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9 * np.abs(theirs).max())
    # The 12 kg body matters: ignoring the mount's rotation of its CoM would be a torque error of
    # |m ((R - I) c) x g| ~ 8 N m, 4000 sigma of a 0.002 N m sensor.
    c_link0 = np.array([0.05, 0.03, 0.06])
    Rm = _rot_by_hand(np.pi / 2, 0, 0)
    err = np.linalg.norm(np.cross((Rm - np.eye(3)) @ c_link0, 12.0 * g_s))
    assert err > 5.0
    # joint torques of the same arm against Pinocchio's rnea
    m, d = ref.model, ref.data
    m.gravity.linear = g_s
    tau = joint_torques(arm, q, qd, qdd, G)
    for t in range(5):
        qf, v, a = pin.neutral(m), np.zeros(m.nv), np.zeros(m.nv)
        qf[ref.iq], v[ref.iv], a[ref.iv] = q[t], qd[t], qdd[t]
        np.testing.assert_allclose(tau[t], pin.rnea(m, d, qf, v, a)[ref.iv], atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Simulator against estimator on a tilted and offset mount


def test_tilted_offset_mount_end_to_end():
    """The simulator (Pinocchio, its own gravity transform) and the estimator on a sensor mounted
    at rpy (0.5, -0.4, 0.9), 0.3 m off the root: every collision found, located as upright."""
    from collision_sensing.app.evaluate import evaluate
    from collision_sensing.core.pipeline import run
    from collision_sensing.core.settings import Settings
    from collision_sensing.core.urdf import load_urdf
    from collision_sensing.sim.simulate import simulate

    urdf = _mounted("0.5 -0.4 0.9", "0.3 -0.1 0.2")
    arm = build_arm(load_urdf(urdf), "ft_sensor")
    assert abs(arm.gravity_in_sensor(G)[2] + 9.81) > 1.0
    pos, onset = [], []
    for scenario, seed in (("moving", 21), ("static", 11)):
        # kinematic mode: the upright arm's figures in test_pipeline are kinematic-mode ones
        sim = simulate(scenario, urdf=urdf, sensor_link="ft_sensor", seed=seed,
                       control="kinematic")  # fmt: skip
        s = Settings(noise_force_n=0.05, noise_torque_nm=0.002).with_values(
            {"torque_constants": sim.torque_constants}
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run(sim.recording, arm, s)
        ev = evaluate(res.events, [te.event for te in sim.truth])
        assert len(ev.missed) == 0 and len(ev.invented) == 0, (ev.missed, ev.invented)
        for x in ev.matches:
            assert x.truth.link == x.found.link
            pos.append(x.position_mm)
            onset.append(abs(x.onset_ms))
    # the same figures as the upright arm (test_pipeline): mm-level points, ms-level onsets
    assert len(pos) >= 8
    assert np.median(pos) < 1.0, pos
    assert max(onset) <= 5.0


def test_ancestors_and_supporting_joints_from_the_urdf_tree():
    """The paper arm's chain read off its URDF by eye: link3 <- joint3 - link2 <- joint2 - link1 <-
    joint1 - link0 <- fixed - ft_sensor."""
    arm = build_arm(load_quiet(builtin_urdf("paper-arm")), "ft_sensor")
    names = [arm.link_names[i] for i in arm.ancestors(arm.link_index("link3"))]
    assert names == ["link3", "link2", "link1", "link0", "ft_sensor"]
    assert arm.ancestors(0) == [0]
    assert arm.joints_supporting(arm.link_index("link0")) == []
    assert [arm.joint_names[j] for j in arm.joints_supporting(arm.link_index("link2"))] == [
        "joint1",
        "joint2",
    ]


def test_contact_wrench_of_one_and_two_points_by_hand():
    """h(c, p) = (p, c x p) for c = (0.1, 0.2, 0.3) m, p = (1, 0, 0) N: torque (0, 0.3, -0.2) N m;
    one row in, one row out (and two in, two out)."""
    from collision_sensing.core.dynamics import contact_wrench

    w = contact_wrench(np.array([[0.1, 0.2, 0.3]]), np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(w, [[1.0, 0.0, 0.0, 0.0, 0.3, -0.2]], atol=1e-15)
    w2 = contact_wrench(np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 1.0]]), np.array([[1.0, 0, 0]] * 2))
    np.testing.assert_allclose(w2[1], [1.0, 0.0, 0.0, 0.0, 1.0, 0.0], atol=1e-15)
    assert w2.shape == (2, 6)
