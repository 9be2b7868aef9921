"""Link isolation on an arm with a prismatic joint, against Pinocchio's rnea with external forces.

A slide joint carries the force along its axis, not a moment: a contact beyond it loads it with
z·p, one before it not at all. The joint torques of a point contact (`contact_joint_torques`, the
one routine isolation uses) are checked against Pinocchio, then `localize` must pick the right link
from Pinocchio's torques where the line of action enters both links.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from collision_sensing.core.dynamics import contact_joint_torques
from collision_sensing.core.kinematics import forward_kinematics, joint_axes
from collision_sensing.core.localize import localize, predicted_joint_torques
from collision_sensing.core.model import build_arm
from collision_sensing.core.surfaces import arm_surfaces, line_hits, sample_surface
from collision_sensing.core.urdf import load_urdf

from .pin_reference import PinocchioSensor

#: Sensor, a revolute joint to a box, a prismatic joint (axis tilted against the box) to a rod
#: with a ball at its end; the rod passes beside the box so that one line can enter both.
SLIDER = """<robot name="slider">
  <link name="base"/>
  <joint name="base_to_ft" type="fixed"><parent link="base"/><child link="ft"/>
    <origin xyz="0 0 0.05" rpy="0 0 0.4"/></joint>
  <link name="ft"/>
  <joint name="spin" type="revolute"><parent link="ft"/><child link="boxy"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="1"/></joint>
  <link name="boxy">
    <inertial><origin xyz="0 0 0.1"/><mass value="2"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial>
    <collision><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.12 0.2"/></geometry></collision>
  </link>
  <joint name="slide" type="prismatic"><parent link="boxy"/><child link="rod"/>
    <origin xyz="0.11 0 0.05" rpy="0 -0.3 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.1" effort="100" velocity="1"/></joint>
  <link name="rod">
    <inertial><origin xyz="0 0 0.1"/><mass value="1"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.001"/></inertial>
    <collision><origin xyz="0 0 0.1"/>
      <geometry><cylinder radius="0.025" length="0.2"/></geometry></collision>
    <collision><origin xyz="0 0 0.2"/><geometry><sphere radius="0.04"/></geometry></collision>
  </link>
</robot>"""


def _pinocchio_joint_torques(ref, arm, q, link, c, p):  # type: ignore[no-untyped-def]
    """External joint torques J^T p of contacts (c, p) on `link`, by rnea with fext, (T, n)."""
    m, d = ref.model, ref.data
    m.gravity.linear = np.zeros(3)
    out = np.zeros((q.shape[0], arm.n_joints))
    for t in range(q.shape[0]):
        qf = pin.neutral(m)
        qf[ref.iq] = q[t]
        pin.forwardKinematics(m, d, qf)
        fext = [pin.Force.Zero() for _ in range(m.njoints)]
        jid = m.frames[m.getFrameId(arm.link_names[link[t]])].parentJoint
        if jid > 1:  # on a moving joint (1 is the free flyer holding S)
            fext[jid] = d.oMi[jid].actInv(pin.Force(p[t], np.cross(c[t], p[t])))
        # rnea gives the motor torques that hold the contact: -J^T p.
        out[t] = -pin.rnea(m, d, qf, np.zeros(m.nv), np.zeros(m.nv), fext)[ref.iv]
    return out


def test_prismatic_joint_torques_and_link_isolation_match_pinocchio() -> None:
    arm = build_arm(load_urdf(SLIDER, origin="slider"), "ft")
    assert arm.joint_type[arm.joint_link[1]] == "prismatic"
    ref = PinocchioSensor(SLIDER, "ft", arm.joint_names)
    rng = np.random.default_rng(5)
    n = 400
    q = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(0.0, 0.1, n)])
    poses = forward_kinematics(arm, q)
    link, _, x_l, n_l = sample_surface(arm_surfaces(arm), n, rng)
    t = np.arange(n)
    c = np.einsum("tij,tj->ti", poses.R[t, link], x_l) + poses.p[t, link]
    nrm = np.einsum("tij,tj->ti", poses.R[t, link], n_l)
    v = rng.standard_normal((n, 3))
    v -= (v * nrm).sum(1, keepdims=True) * nrm
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    ang = np.radians(rng.uniform(0.0, 70.0, n))
    p = rng.uniform(10.0, 100.0, n)[:, None] * (
        -np.cos(ang)[:, None] * nrm + np.sin(ang)[:, None] * v
    )
    truth = _pinocchio_joint_torques(ref, arm, q, link, c, p)
    rod = arm.link_index("rod")
    assert np.abs(truth[link == rod, 1]).max() > 10.0  # the slide joint is loaded, by z·p

    z, o = joint_axes(arm, poses)
    ours = contact_joint_torques(arm, z, o, link, c, p)
    np.testing.assert_allclose(ours, truth, rtol=0, atol=1e-9)
    # The isolation's prediction from the wrench alone, masked to the contact's joints, agrees.
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    m, _ = predicted_joint_torques(arm, poses, w)
    carried = np.array([[k in arm.joints_supporting(int(i)) for k in range(2)] for i in link])
    np.testing.assert_allclose(np.where(carried, m, 0.0), truth, rtol=0, atol=1e-9)

    # Link isolation from Pinocchio's torques (0.05 N m / N noise), on the samples whose line of
    # action enters both links: geometry alone cannot tell them apart there.
    hits = line_hits(arm_surfaces(arm), poses, c, p / np.linalg.norm(p, axis=1, keepdims=True))
    both = np.isfinite(hits.lam[:, arm.link_index("boxy")]) & np.isfinite(hits.lam[:, rod])
    assert both.sum() >= 40 and {0, 1} <= set(np.unique(link[both] == rod))
    tq = truth + rng.normal(scale=0.05, size=truth.shape)
    est = localize(arm, poses, w, joint_torque=tq, torque_cov=np.eye(2) * 0.05**2)
    assert est.valid.all()
    np.testing.assert_array_equal(est.link[both], link[both])
    assert est.ambiguous[both].mean() < 0.05  # close calls only (chi-square gap < the margin)
    assert (est.link == link).mean() > 0.97
