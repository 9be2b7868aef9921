"""Rigid-body physics of the simulator, on Pinocchio: the wrench on the base F/T sensor and the
joint torques of an arm following a trajectory while point forces push on it.

Independent of the estimator's compensation (`core/dynamics.py` is never used here), so that tests
comparing the two are not circular. Pinocchio has no batched RNEA in Python, so the samples are
looped over in C++ calls: about 15 µs per sample, i.e. about a second for a 30 s log at 1 kHz.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import defusedxml.ElementTree as SafeET
import numpy as np

from ..core.model import Arm
from ..core.transforms import Array
from ..errors import ModelError

#: Standard gravity along the URDF root's -z (CONTRACT.md), m/s².
GRAVITY_ROOT = np.array([0.0, 0.0, -9.81])


def _import_pinocchio() -> Any:
    try:
        import pinocchio as pin
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ModelError(
            "the simulator needs Pinocchio: install the optional extra `pip install '.[sim]'` "
            f"(PyPI package `pin`) ({err})."
        ) from None
    return pin


def subtree_urdf(urdf_text: str, sensor_link: str) -> str:
    """The URDF of the links distal to `sensor_link`, rooted at it, without its own <inertial>.

    This is exactly the load the sensor measures: links between the URDF root and the sensor, and
    the sensor link's own mass, are not part of it.
    """
    root = SafeET.fromstring(urdf_text, forbid_dtd=False)
    children: dict[str, list[ET.Element]] = {}
    for j in root.findall("joint"):
        par, ch = j.find("parent"), j.find("child")
        if par is None or ch is None:
            continue
        children.setdefault(par.get("link", ""), []).append(j)
    keep = {sensor_link}
    joints: list[ET.Element] = []
    stack = [sensor_link]
    while stack:
        name = stack.pop()
        for j in children.get(name, []):
            child = j.find("child")
            assert child is not None
            keep.add(child.get("link", ""))
            joints.append(j)
            stack.append(child.get("link", ""))
    out = ET.Element("robot", {"name": root.get("name", "robot")})
    for link in root.findall("link"):
        if link.get("name") not in keep:
            continue
        if link.get("name") == sensor_link:
            link = ET.Element("link", {"name": sensor_link})
        out.append(link)
    for j in joints:
        out.append(j)
    return ET.tostring(out, encoding="unicode")


@dataclass(frozen=True, eq=False)
class Contact:
    """Point forces acting over T samples on one link (rows where force is zero are inactive).

    link: URDF link name. point_link (T, 3) m and force_link (T, 3) N, both in the link's frame.
    """

    link: str
    point_link: Array
    force_link: Array


@dataclass(frozen=True, eq=False)
class PhysicsResult:
    """Physics at T instants. wrench_on_sensor (T, 6) N, N m in S (CONTRACT.md sign, no noise);
    tau (T, n) N m motor torques of `Arm.joint_names`; points (K, T, 3) m and forces (K, T, 3) N:
    each contact's point and force in S."""

    wrench_on_sensor: Array
    tau: Array
    points: Array
    forces: Array


class ArmPhysics:
    """Pinocchio model of the arm above the sensor, its root (the sensor link) a free flyer held
    still at the origin: the root joint's RNEA torque is then the support wrench, in S."""

    def __init__(self, arm: Arm, urdf_text: str, gravity_root: Array | None = None) -> None:
        pin = _import_pinocchio()
        self.pin = pin
        self.arm = arm
        self.model = pin.buildModelFromXML(
            subtree_urdf(urdf_text, arm.sensor_link), pin.JointModelFreeFlyer()
        )
        g_root = GRAVITY_ROOT if gravity_root is None else np.asarray(gravity_root, float)
        # The free flyer sits at the identity, so Pinocchio's world frame is S.
        self.model.gravity.linear = arm.R_root_sensor.T @ g_root
        self.data = self.model.createData()
        self._jid: list[int] = []
        for name in arm.joint_names:
            if not self.model.existJointName(name):
                raise ModelError(f"Pinocchio has no joint '{name}' in the URDF subtree.")
            self._jid.append(self.model.getJointId(name))
        self._idx_q = [self.model.joints[j].idx_q for j in self._jid]
        self._nq = [self.model.joints[j].nq for j in self._jid]
        self._idx_v = [self.model.joints[j].idx_v for j in self._jid]

    @property
    def gravity_sensor(self) -> Array:
        """Gravity (3,) in S, m/s²."""
        return np.array(self.model.gravity.linear)

    def _configuration(self, q: Array) -> Array:
        """Pinocchio configuration vectors (T, nq) for joint values q (T, n)."""
        out = np.zeros((q.shape[0], self.model.nq))
        out[:, 6] = 1.0  # free-flyer quaternion w: the root at rest at the origin
        for k, (iq, nq) in enumerate(zip(self._idx_q, self._nq, strict=True)):
            if nq == 2:  # continuous joints are (cos, sin) in Pinocchio
                out[:, iq] = np.cos(q[:, k])
                out[:, iq + 1] = np.sin(q[:, k])
            else:
                out[:, iq] = q[:, k]
        return out

    def _tangent(self, v: Array) -> Array:
        out = np.zeros((v.shape[0], self.model.nv))
        for k, iv in enumerate(self._idx_v):
            out[:, iv] = v[:, k]
        return out

    def link_poses(self, q: Array, links: list[str]) -> tuple[Array, Array]:
        """R_S_link (T, L, 3, 3) and p_S_link (T, L, 3) m of the named links at joints q (T, n)."""
        pin, model, data = self.pin, self.model, self.data
        fids = [model.getFrameId(name) for name in links]
        qs = self._configuration(np.atleast_2d(q))
        R = np.empty((qs.shape[0], len(links), 3, 3))
        p = np.empty((qs.shape[0], len(links), 3))
        for t in range(qs.shape[0]):
            pin.framesForwardKinematics(model, data, qs[t])
            for i, f in enumerate(fids):
                R[t, i] = data.oMf[f].rotation
                p[t, i] = data.oMf[f].translation
        return R, p

    def compute(
        self, q: Array, qd: Array, qdd: Array, contacts: tuple[Contact, ...] = ()
    ) -> PhysicsResult:
        """Wrench on the sensor, joint torques and contact points/forces in S at T instants.

        q (T, n) rad or m, qd (T, n), qdd (T, n): the arm's exact state; contacts sampled at the
        same instants. The contact forces are external forces in the RNEA, so the root's torque is
        the support wrench needed against gravity, inertia and the contacts; the sensor reads its
        negative. tau is the motor torque: inverse dynamics minus J^T of the contact forces.
        """
        pin, model, data = self.pin, self.model, self.data
        n_t = q.shape[0]
        qs, vs, accs = self._configuration(q), self._tangent(qd), self._tangent(qdd)
        frames = [model.frames[model.getFrameId(c.link)] for c in contacts]
        # Constant per contact: the link frame's placement in its Pinocchio joint frame.
        joint_of = [f.parentJoint for f in frames]
        R_jl = [np.array(f.placement.rotation) for f in frames]
        p_jl = [np.array(f.placement.translation) for f in frames]
        pt_j = [
            c.point_link @ R.T + p for c, R, p in zip(contacts, R_jl, p_jl, strict=True)
        ]  # (T, 3) in the joint frame
        f_j = [c.force_link @ R.T for c, R in zip(contacts, R_jl, strict=True)]
        m_j = [np.cross(pt, f) for pt, f in zip(pt_j, f_j, strict=True)]
        active = [np.any(c.force_link != 0.0, axis=1) for c in contacts]

        wrench = np.empty((n_t, 6))
        tau = np.empty((n_t, self.arm.n_joints))
        points = np.empty((len(contacts), n_t, 3))
        forces = np.empty((len(contacts), n_t, 3))
        zero = pin.Force.Zero()
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(zero)
        for t in range(n_t):
            for j in range(model.njoints):
                fext[j] = zero
            for k in range(len(contacts)):
                if active[k][t]:
                    jk = joint_of[k]
                    fext[jk] = fext[jk] + pin.Force(f_j[k][t], m_j[k][t])
            out = pin.rnea(model, data, qs[t], vs[t], accs[t], fext)
            wrench[t] = -out[:6]
            for k, iv in enumerate(self._idx_v):
                tau[t, k] = out[iv]
            if contacts:
                # rnea works in local frames and leaves data.oMi stale: place the joints first.
                pin.forwardKinematics(model, data, qs[t])
                for k in range(len(contacts)):
                    oMi = data.oMi[joint_of[k]]
                    R = np.asarray(oMi.rotation)
                    points[k, t] = R @ pt_j[k][t] + np.asarray(oMi.translation)
                    forces[k, t] = R @ f_j[k][t]
        return PhysicsResult(wrench, tau, points, forces)
