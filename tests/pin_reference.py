"""Pinocchio as the independent reference for the sensor wrench (test helper, not part of cs).

The subtree above the sensor is rebuilt as its own URDF, rooted at the sensor link with that link's
inertial removed, and loaded with a free-flyer root held at identity: rnea's first six entries are then
the wrench the support exerts on the arm, in the sensor frame, torque about its origin; the wrench on
the sensor is its negative.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from .fixtures import PANDA, UR5, erd_urdf


def subtree_urdf(urdf: str, sensor_link: str) -> str:
    """URDF text of the links distal to `sensor_link`, rooted there, the sensor's inertial removed."""
    root = ET.fromstring(urdf)
    children: dict[str, list[ET.Element]] = {}
    for j in root.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)
    keep_links, keep_joints = {sensor_link}, []
    stack = [sensor_link]
    while stack:
        for j in children.get(stack.pop(), []):
            c = j.find("child").get("link")
            keep_links.add(c)
            keep_joints.append(j)
            stack.append(c)
    out = ET.Element("robot", {"name": root.get("name", "robot")})
    for link in root.findall("link"):
        if link.get("name") in keep_links:
            new = ET.SubElement(out, "link", {"name": link.get("name")})
            if link.get("name") != sensor_link:
                for el in link.findall("inertial"):
                    new.append(el)
    for j in keep_joints:
        for lim in j.findall("limit"):
            lim.attrib.setdefault("effort", "100")
            lim.attrib.setdefault("velocity", "10")
        out.append(j)
    return ET.tostring(out, encoding="unicode")


class PinocchioSensor:
    """Sensor-frame wrench of the arm above `sensor_link`, one sample at a time, via Pinocchio."""

    def __init__(self, urdf: str, sensor_link: str, joint_names: tuple[str, ...]):
        # URDF <mimic> as Pinocchio models it (a mimic joint has no coordinate of its own).
        self.model = pin.buildModelFromXML(
            subtree_urdf(urdf, sensor_link), pin.JointModelFreeFlyer(), True
        )
        self.data = self.model.createData()
        ids = [self.model.getJointId(n) for n in joint_names]
        #: columns of our q that are Pinocchio coordinates (all but the mimic joints)
        self.cols = [k for k, i in enumerate(ids) if self.model.nqs[i] > 0]
        ids = [ids[k] for k in self.cols]
        self.iq = [self.model.idx_qs[i] for i in ids]
        self.nq = [self.model.nqs[i] for i in ids]  # 2 for continuous joints: (cos, sin)
        self.iv = [self.model.idx_vs[i] for i in ids]

    def wrench(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, g_s: np.ndarray) -> np.ndarray:
        """(6,) wrench on the sensor for one state; g_s (3,) gravity in the sensor frame."""
        m = self.model
        m.gravity.linear = np.asarray(g_s, dtype=float)
        qf = pin.neutral(m)
        v = np.zeros(m.nv)
        a = np.zeros(m.nv)
        for k, iq, nq in zip(self.cols, self.iq, self.nq, strict=True):
            if nq == 2:
                qf[iq], qf[iq + 1] = np.cos(q[k]), np.sin(q[k])
            else:
                qf[iq] = q[k]
        v[self.iv] = qd[self.cols]
        a[self.iv] = qdd[self.cols]
        return -pin.rnea(m, self.data, qf, v, a)[:6].copy()


def load_quiet(text: str):  # type: ignore[no-untyped-def]
    """load_urdf without its warnings (third-party URDFs have massless frames)."""
    import warnings

    from collision_sensing.core.urdf import load_urdf

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_urdf(text)


def reference_robots() -> list[tuple[str, str, str]]:
    """(name, URDF text, sensor link): the paper arm, Panda and UR5 (example-robot-data)."""
    from collision_sensing.robots import builtin_urdf

    return [
        ("paper-arm", builtin_urdf("paper-arm"), "ft_sensor"),
        ("panda", erd_urdf(PANDA).read_text(), "panda_link0"),
        ("ur5", erd_urdf(UR5).read_text(), "world"),
    ]


def random_states(
    arm,
    n: int,
    rng: np.random.Generator,
    speed: float = 2.0,  # type: ignore[no-untyped-def]
    accel: float = 10.0,
):
    """Seeded random (q, qd, qdd), each (n, arm.n_joints), q within the joint limits."""
    lo = np.where(np.isfinite(arm.joint_lower), arm.joint_lower, -np.pi)
    hi = np.where(np.isfinite(arm.joint_upper), arm.joint_upper, np.pi)
    q = rng.uniform(lo, hi, size=(n, arm.n_joints))
    qd = rng.uniform(-speed, speed, size=(n, arm.n_joints))
    qdd = rng.uniform(-accel, accel, size=(n, arm.n_joints))
    return q, qd, qdd


def base_wrench_rank(urdf: str, sensor_link: str, n_states: int = 300, seed: int = 0) -> int:
    """How many combinations of the inertial parameters of the moving bodies the sensor wrench
    determines, beside a constant sensor offset: the rank of Pinocchio's joint-torque regressor's
    base rows (the free flyer's six, i.e. the support wrench) over random states, stacked with an
    identity per sample for the offset, minus the offset's 6. The bodies rigidly on the sensor are
    left out (their weight is a constant wrench: part of the offset)."""
    m = pin.buildModelFromXML(subtree_urdf(urdf, sensor_link), pin.JointModelFreeFlyer())
    d = m.createData()
    m.gravity.linear = np.array([0.0, 0.0, -9.81])
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n_states):
        q, v, a = pin.neutral(m), np.zeros(m.nv), np.zeros(m.nv)
        q[7:] = rng.uniform(-2.0, 2.0, m.nq - 7)
        v[6:] = rng.uniform(-2.0, 2.0, m.nv - 6)
        a[6:] = rng.uniform(-10.0, 10.0, m.nv - 6)
        Y = pin.computeJointTorqueRegressor(m, d, q, v, a)
        rows.append(np.hstack([Y[:6, 10:], np.eye(6)]))  # columns 0-9: the free flyer's body
    A = np.vstack(rows)
    norm = np.linalg.norm(A, axis=0)
    A = A[:, norm > 0] / norm[norm > 0]
    s = np.linalg.svd(A, compute_uv=False)
    return int((s > 1e-9 * s[0]).sum()) - 6
