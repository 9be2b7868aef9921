"""URDF <mimic>: a mimic joint follows its leader in the kinematics, the sensor wrench and the
joint torques (the leader drives the pair), against Pinocchio's own mimic model and against the
reference built by expanding q and summing the pair's torques (virtual work)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from collision_sensing.core.dynamics import contact_joint_torques, joint_torques, sensor_wrench
from collision_sensing.core.kinematics import forward_kinematics, joint_axes
from collision_sensing.core.localize import predicted_joint_torques, support_mask
from collision_sensing.core.model import build_arm, fold_mimic, follow_mimic
from collision_sensing.errors import ModelError
from collision_sensing.robots import builtin_urdf

from .pin_reference import PinocchioSensor, load_quiet, subtree_urdf

G = np.array([0.0, 0.0, -9.81])
A, B = -0.7, 0.2  # joint3 = A joint2 + B
MIMIC = builtin_urdf("paper-arm").replace(
    '<joint name="joint3" type="revolute">',
    f'<joint name="joint3" type="revolute"><mimic joint="joint2" multiplier="{A}" offset="{B}"/>',
)


@pytest.fixture(scope="module")
def arm():  # type: ignore[no-untyped-def]
    assert builtin_urdf("paper-arm") != MIMIC
    return build_arm(load_quiet(MIMIC), "ft_sensor")


def _states(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2, 2, (n, 3))
    q[:, 2] = rng.uniform(-9, 9, n)  # whatever the mimic column holds is ignored
    return q, rng.uniform(-2, 2, (n, 3)), rng.uniform(-10, 10, (n, 3))


def test_mimic_is_parsed_and_followed(arm) -> None:  # type: ignore[no-untyped-def]
    assert arm.mimic_leader.tolist() == [-1, -1, 1]
    q, qd, qdd = _states(5, 1)
    qm, qdm, qddm = follow_mimic(arm, q, qd, qdd)
    np.testing.assert_allclose(qm[:, 2], A * q[:, 1] + B)
    np.testing.assert_allclose(qdm[:, 2], A * qd[:, 1])
    np.testing.assert_allclose(qddm[:, 2], A * qdd[:, 1])
    assert np.isfinite(q[:, 2]).all() and not np.allclose(q[:, 2], qm[:, 2])  # input unchanged
    bad = MIMIC.replace('mimic joint="joint2"', 'mimic joint="nope"')
    with pytest.raises(ModelError, match=r"joint3' <mimic joint='nope'>: no such moving joint"):
        build_arm(load_quiet(bad), "ft_sensor")


def test_mimic_wrench_and_torques_match_pinocchio(arm) -> None:  # type: ignore[no-untyped-def]
    q, qd, qdd = _states(40, 2)
    ours_w = sensor_wrench(arm, q, qd, qdd, G)
    ours_t = joint_torques(arm, q, qd, qdd, G)
    g_s = arm.gravity_in_sensor(G)
    # Reference 1: Pinocchio's mimic joint model (buildModelFromXML(..., mimic=True)).
    ref = PinocchioSensor(MIMIC, "ft_sensor", arm.joint_names)
    assert ref.cols == [0, 1]
    m, d = ref.model, ref.data
    m.gravity.linear = g_s
    # Reference 2: the joints independent, q expanded by the constraint, the pair's torques
    # summed by virtual work: tau_leader = tau_2 + A tau_3.
    free = pin.buildModelFromXML(subtree_urdf(MIMIC, "ft_sensor"), pin.JointModelFreeFlyer())
    fd = free.createData()
    free.gravity.linear = g_s
    qe, qde, qdde = q.copy(), qd.copy(), qdd.copy()
    qe[:, 2], qde[:, 2], qdde[:, 2] = A * q[:, 1] + B, A * qd[:, 1], A * qdd[:, 1]
    for t in range(len(q)):
        theirs_w = ref.wrench(q[t], qd[t], qdd[t], g_s)
        qf, v, a = pin.neutral(m), np.zeros(m.nv), np.zeros(m.nv)
        qf[ref.iq], v[ref.iv], a[ref.iv] = q[t, :2], qd[t, :2], qdd[t, :2]
        theirs_t = pin.rnea(m, d, qf, v, a)[ref.iv]
        tau = pin.rnea(
            free,
            fd,
            np.r_[pin.neutral(free)[:7], qe[t]],
            np.r_[np.zeros(6), qde[t]],
            np.r_[np.zeros(6), qdde[t]],
        )
        exp_w = -tau[:6]
        exp_t = np.array([tau[6], tau[7] + A * tau[8]])
        scale = np.abs(theirs_w).max()
        np.testing.assert_allclose(ours_w[t], theirs_w, atol=1e-9 * scale)
        np.testing.assert_allclose(ours_w[t], exp_w, atol=1e-9 * scale)
        np.testing.assert_allclose(ours_t[t, :2], theirs_t, atol=1e-9 * np.abs(theirs_t).max())
        np.testing.assert_allclose(ours_t[t, :2], exp_t, atol=1e-9 * np.abs(exp_t).max())
    assert np.all(ours_t[:, 2] == 0.0)  # the mimic joint has no actuator of its own


def test_mimic_contact_torques_and_jacobian(arm) -> None:  # type: ignore[no-untyped-def]
    q, _, _ = _states(6, 3)
    poses = forward_kinematics(arm, q)
    z, o = joint_axes(arm, poses)
    rng = np.random.default_rng(4)
    link = np.full(6, 4)  # link3, moved by the mimic joint
    c = poses.p[np.arange(6), link] + rng.normal(scale=0.05, size=(6, 3))
    p = rng.normal(scale=30, size=(6, 3))
    ours = contact_joint_torques(arm, z, o, link, c, p)
    ref = PinocchioSensor(MIMIC, "ft_sensor", arm.joint_names)
    m, d = ref.model, ref.data
    m.gravity.linear = np.zeros(3)
    for t in range(6):
        qf = pin.neutral(m)
        qf[ref.iq] = q[t, :2]
        pin.forwardKinematics(m, d, qf)
        fext = [pin.Force.Zero() for _ in range(m.njoints)]
        jid = m.frames[m.getFrameId("link3")].parentJoint
        fext[jid] = d.oMi[jid].actInv(pin.Force(p[t], np.cross(c[t], p[t])))
        tau = pin.rnea(m, d, qf, np.zeros(m.nv), np.zeros(m.nv), fext)[ref.iv]
        np.testing.assert_allclose(-tau, ours[t, :2], atol=1e-10)
    # The localiser's prediction: every point of the line gives the same folded torques, and the
    # leader supports the mimic joint's link.
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    pred, G6 = predicted_joint_torques(arm, poses, w)
    np.testing.assert_allclose(pred, ours, atol=1e-10)
    np.testing.assert_allclose(np.einsum("tkj,tj->tk", G6, w), pred, atol=1e-10)
    mask = support_mask(arm)
    assert mask[4].tolist() == [True, True, False]
    assert fold_mimic(arm, np.eye(3)).tolist() == [[1, 0, 0], [0, 1, 0], [0, A, 0]]


def test_a_log_may_lack_a_mimic_joint_but_not_a_moving_one(arm) -> None:  # type: ignore[no-untyped-def]
    from types import SimpleNamespace

    from collision_sensing.core.columns import joint_positions
    from collision_sensing.core.settings import Settings
    from collision_sensing.errors import MissingJointError

    q, _, _ = _states(7, 5)
    rec = SimpleNamespace(
        joint_names=("joint2", "joint1"),
        joint_position=q[:, [1, 0]],
        joint_velocity=None,
        source="x.mcap",
    )
    qa, qda, notes = joint_positions(rec, arm, Settings())  # type: ignore[arg-type]
    assert qda is None and notes == []
    np.testing.assert_allclose(qa, np.column_stack([q[:, 0], q[:, 1], A * q[:, 1] + B]))
    rec.joint_names, rec.joint_position = ("joint3", "joint2"), q[:, [2, 1]]
    with pytest.raises(MissingJointError, match=r"^x\.mcap: .* moving joint\(s\) joint1 of"):
        joint_positions(rec, arm, Settings())  # type: ignore[arg-type]
    qa, _, notes = joint_positions(rec, arm, Settings(joints_fixed={"joint1": 0.25}))  # type: ignore[arg-type]
    assert np.all(qa[:, 0] == 0.25) and "joint1 held" in notes[0]
    np.testing.assert_allclose(qa[:, 2], A * q[:, 1] + B)  # the log's joint3 is not used
