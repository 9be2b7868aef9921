"""Rigid-body physics of the simulator, on Pinocchio: the wrench on the base F/T sensor and the
joint torques of an arm following a trajectory while point forces push on it.

Independent of the estimator's compensation (`core/dynamics.py` is never used here), so that tests
comparing the two are not circular. Pinocchio has no batched RNEA in Python, so the samples are
looped over in C++ calls: about 15 µs per sample, i.e. about a second for a 30 s log at 1 kHz.
Contacts are held over their active windows only, so a long log with many short contacts costs
O(T + Σ contact durations), not O(T × contacts).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import defusedxml.ElementTree as SafeET
import numpy as np

from ..core.model import Arm
from ..core.types import Array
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
    """Point forces on one link over a window of the T instants: rows start .. start + m - 1.

    link: URDF link name. point_link (m, 3) m and force_link (m, 3) N, both in the link's frame,
    row r at instant start + r. Outside the window the contact is inactive, and so are the rows
    whose force is zero. start 0 with m = T covers the whole log.
    """

    link: str
    point_link: Array
    force_link: Array
    start: int = 0

    @property
    def stop(self) -> int:
        """One past the window's last instant."""
        return self.start + int(self.point_link.shape[0])


@dataclass(frozen=True, eq=False)
class PhysicsResult:
    """Physics at T instants. wrench_on_sensor (T, 6) N, N m in S (CONTRACT.md sign, no noise);
    tau (T, n) N m motor torques of `Arm.joint_names`; points[k] (m_k, 3) m and forces[k] (m_k, 3)
    N: contact k's point and force in S over its window, row r at instant starts[k] + r."""

    wrench_on_sensor: Array
    tau: Array
    points: tuple[Array, ...] = ()
    forces: tuple[Array, ...] = ()
    starts: tuple[int, ...] = ()

    def point_at(self, k: int, i: int) -> Array:
        """Contact k's point (3,) m in S at instant i (inside its window)."""
        return np.asarray(self.points[k][self._row(k, i)])

    def force_at(self, k: int, i: int) -> Array:
        """Contact k's force (3,) N in S at instant i (inside its window)."""
        return np.asarray(self.forces[k][self._row(k, i)])

    def _row(self, k: int, i: int) -> int:
        r = i - self.starts[k]
        if not 0 <= r < len(self.points[k]):
            raise IndexError(f"instant {i} is outside contact {k}'s window.")
        return r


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
        self,
        q: Array,
        qd: Array,
        qdd: Array,
        contacts: tuple[Contact, ...] = (),
        free: PhysicsResult | None = None,
    ) -> PhysicsResult:
        """Wrench on the sensor, joint torques and contact points/forces in S at T instants.

        q (T, n) rad or m, qd (T, n), qdd (T, n): the arm's exact state; contacts over windows of
        the same instants. The contact forces are external forces in the RNEA, so the root's torque
        is the support wrench needed against gravity, inertia and the contacts; the sensor reads its
        negative. tau is the motor torque: inverse dynamics minus J^T of the contact forces.
        `free`, the contact-free result at the same instants, is reused where no contact is active.

        Cost: one RNEA per instant (none where `free` serves), plus one RNEA and one forward
        kinematics per instant inside some contact's window, and per (contact, instant) pair of
        the windows a few 3-vector products: O(T + Σ window lengths) time and memory.
        """
        pin, model, data = self.pin, self.model, self.data
        n_t = q.shape[0]
        for c in contacts:
            if c.start < 0 or c.stop > n_t or c.force_link.shape != c.point_link.shape:
                raise ValueError(
                    f"contact on '{c.link}': rows {c.start}..{c.stop} with point {c.point_link.shape}"
                    f" and force {c.force_link.shape} do not fit {n_t} instants."
                )
        if free is not None and free.wrench_on_sensor.shape[0] != n_t:
            raise ValueError(f"free: {free.wrench_on_sensor.shape[0]} instants, not {n_t}.")
        qs, vs, accs = self._configuration(q), self._tangent(qd), self._tangent(qdd)
        frames = [model.frames[model.getFrameId(c.link)] for c in contacts]
        # Constant per contact: the link frame's placement in its Pinocchio joint frame.
        joint_of = [int(f.parentJoint) for f in frames]
        R_jl = [np.array(f.placement.rotation) for f in frames]
        p_jl = [np.array(f.placement.translation) for f in frames]
        pt_j = [
            c.point_link @ R.T + p for c, R, p in zip(contacts, R_jl, p_jl, strict=True)
        ]  # (m, 3) in the joint frame
        f_j = [c.force_link @ R.T for c, R in zip(contacts, R_jl, strict=True)]
        m_j = [np.cross(pt, f) for pt, f in zip(pt_j, f_j, strict=True)]
        active = [np.any(c.force_link != 0.0, axis=1) for c in contacts]

        # (instant, contact, row) of every window row, ordered by instant then contact: the
        # forces add up in contact order, as one pass over the contacts per instant would.
        inst = np.concatenate(
            [np.arange(c.start, c.stop, dtype=np.int64) for c in contacts] + [np.zeros(0, np.int64)]
        )
        kk = np.concatenate(
            [np.full(len(c.point_link), k, np.int64) for k, c in enumerate(contacts)]
            + [np.zeros(0, np.int64)]
        )
        rows = inst - np.array([c.start for c in contacts], np.int64)[kk]
        on = np.concatenate([*active, np.zeros(0, bool)])
        order = np.argsort(inst, kind="stable")
        inst, kk, rows, on = inst[order], kk[order], rows[order], on[order]
        touched, first = np.unique(inst, return_index=True)
        bounds = np.append(first, inst.size)
        hit = np.zeros(n_t, bool)
        hit[inst[on]] = True

        nv = self.model.nv
        zero = pin.Force.Zero()
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(zero)
        if free is None:
            full = np.empty((n_t, nv))
            for t in np.flatnonzero(~hit).tolist():
                full[t] = pin.rnea(model, data, qs[t], vs[t], accs[t], fext)
            wrench = -full[:, :6]
            tau = full[:, self._idx_v]
        else:
            wrench = free.wrench_on_sensor.copy()
            tau = free.tau.copy()
        points = [np.empty((len(c.point_link), 3)) for c in contacts]
        forces = [np.empty((len(c.point_link), 3)) for c in contacts]
        idx_v = np.array(self._idx_v, np.int64)
        kk_l, rows_l, on_l = kk.tolist(), rows.tolist(), on.tolist()
        for g, t in enumerate(touched.tolist()):
            lo, hi = int(bounds[g]), int(bounds[g + 1])
            if hit[t]:
                for a in range(lo, hi):
                    if on_l[a]:
                        k, r = kk_l[a], rows_l[a]
                        jk = joint_of[k]
                        fext[jk] = fext[jk] + pin.Force(f_j[k][r], m_j[k][r])
                out = pin.rnea(model, data, qs[t], vs[t], accs[t], fext)
                wrench[t] = -out[:6]
                tau[t] = out[idx_v]
                for a in range(lo, hi):
                    fext[joint_of[kk_l[a]]] = zero
            # rnea works in local frames and leaves data.oMi stale: place the joints first.
            pin.forwardKinematics(model, data, qs[t])
            for a in range(lo, hi):
                k, r = kk_l[a], rows_l[a]
                oMi = data.oMi[joint_of[k]]
                R = np.asarray(oMi.rotation)
                points[k][r] = R @ pt_j[k][r] + np.asarray(oMi.translation)
                forces[k][r] = R @ f_j[k][r]
        return PhysicsResult(
            wrench, tau, tuple(points), tuple(forces), tuple(c.start for c in contacts)
        )
