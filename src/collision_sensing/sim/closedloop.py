"""Closed-loop physics: the arm's equations of motion integrated under the contact forces with a
controller in the loop, and the sensors read from the resulting motion.

Model (joint space, n joints, fixed base at the sensor frame S, Pinocchio, independent of
`core/dynamics.py`):

    (M(q) + J_r) q̈ + C(q, q̇) q̇ + g(q) = τ_m − τ_f(q, q̇) + Σ_c J_c(q)ᵀ f_c

τ_m the motor torque the controller commands (zero-order hold at `controller_hz`), J_r the
reflected rotor inertias (Pinocchio's armature), τ_f the drive's friction, f_c the contact forces
(fixed in S during a contact, applied at a material point of the link). Integrated by RK4 with
`substeps` steps per controller period (0.5 ms by default). The link-side joint torque (what a joint
torque sensor reads) is τ_link = τ_m − τ_f − J_r q̈; the motor currents are τ_m / k_t.

Every sensor sample is taken at its own stamp: the state there by cubic Hermite interpolation of
the integrated (q, q̇) over the step that holds it (error ~h⁴), q̈ from the equations of motion at
that state (ABA), and the F/T reading from Pinocchio's RNEA at (q, q̇, q̈) with the contact forces:
the base reaction of the whole arm, which is the rate of change of its momentum minus gravity and
the contact forces. The rotor's own momentum (J_r/gear, small) is not in the F/T.

The Python loop runs over integration steps and samples; each does a few Pinocchio C++ calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.model import Arm
from ..core.types import Array
from ..errors import ModelError
from . import _cl_kernel as kern
from .contacts import ContactSpec
from .control import DriveTrain
from .physics import GRAVITY_ROOT, _import_pinocchio, subtree_urdf
from .trajectory import SineTrajectory

#: Controller ticks per chunk of precomputed references and feedback noise.
_CHUNK = 4096


@dataclass(frozen=True, eq=False)
class StreamOut:
    """The exact physics at one channel's stamps (T,): q, qd, qdd (T, n); tau_motor (T, n) the
    commanded motor torque in effect; tau_link (T, n) link-side joint torque; friction (T, n)."""

    q: Array
    qd: Array
    qdd: Array
    tau_motor: Array
    tau_link: Array
    friction: Array


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """Streams at the F/T, joint and current stamps; wrench (T_ft, 6) on the sensor in S (CONTRACT
    sign, no noise); points[k], forces[k] (m_k, 3): contact k's point and force in S at the F/T
    stamps of its window (row r at F/T index starts[k] + r). grid: per-step record or None."""

    ft: StreamOut
    joints: StreamOut
    currents: StreamOut
    wrench: Array
    points: tuple[Array, ...]
    forces: tuple[Array, ...]
    starts: tuple[int, ...]
    grid: dict[str, Array] | None = None


class _Load:
    """One contact as the integrator applies it: times in s from the log start."""

    def __init__(
        self,
        k: int,
        spec: ContactSpec,
        t0_ns: int,
        joint: int,
        R_jl: Array,
        p_jl: Array,
        d_s: Array,
    ) -> None:
        self.k, self.spec = k, spec
        self.t_start = (spec.t_start_ns - t0_ns) * 1e-9
        self.t_hold = (spec.t_hold_start_ns - t0_ns) * 1e-9
        self.t_hold_end = (spec.t_hold_end_ns - t0_ns) * 1e-9
        self.t_stop = (spec.t_stop_ns - t0_ns) * 1e-9
        self.joint = joint
        self.R_jl, self.p_jl = R_jl, p_jl
        self.force_s = d_s * spec.force_n  # full-size force in S
        self.pt_j0 = R_jl @ spec.point_start + p_jl  # point in the joint frame at hold start
        self.pt_j1 = R_jl @ spec.point_end + p_jl

    def size(self, t: float) -> float:
        """Fraction of full force at t (0 outside (t_start, t_stop), linear ramps)."""
        if t <= self.t_start or t >= self.t_stop:
            return 0.0
        if t < self.t_hold:
            return (t - self.t_start) / (self.t_hold - self.t_start)
        if t > self.t_hold_end:
            return (self.t_stop - t) / (self.t_stop - self.t_hold_end)
        return 1.0

    def point_j(self, t: float) -> Array:
        """Contact point in the joint frame at t (moving linearly during the hold)."""
        if self.t_hold_end <= self.t_hold:
            return self.pt_j0
        s = min(max((t - self.t_hold) / (self.t_hold_end - self.t_hold), 0.0), 1.0)
        return np.asarray(self.pt_j0 + s * (self.pt_j1 - self.pt_j0))


def _unwrapped(urdf_text: str) -> str:
    """The URDF with continuous joints made revolute without limits: the same dynamics, with the
    angle itself as Pinocchio's configuration (a continuous joint's is (cos, sin))."""
    import xml.etree.ElementTree as ET

    import defusedxml.ElementTree as SafeET

    root = SafeET.fromstring(urdf_text, forbid_dtd=False)
    for j in root.findall("joint"):
        if j.get("type") == "continuous":
            j.set("type", "revolute")
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit")
            lim.set("lower", "-1e9")
            lim.set("upper", "1e9")
            lim.attrib.setdefault("effort", "1e9")
            lim.attrib.setdefault("velocity", "1e9")
    return ET.tostring(root, encoding="unicode")


class ClosedLoop:
    """The arm above the sensor as a fixed-base Pinocchio model with its drive train."""

    def __init__(
        self, arm: Arm, urdf_text: str, drive: DriveTrain, gravity_root: Array | None = None
    ) -> None:
        pin = _import_pinocchio()
        self.pin, self.arm, self.drive = pin, arm, drive
        model = pin.buildModelFromXML(_unwrapped(subtree_urdf(urdf_text, arm.sensor_link)))
        g_root = GRAVITY_ROOT if gravity_root is None else np.asarray(gravity_root, float)
        model.gravity.linear = arm.R_root_sensor.T @ g_root
        n = arm.n_joints
        if model.nv != n:
            raise ModelError(f"Pinocchio sees {model.nv} joint speeds above the sensor, cs {n}.")
        idx_q, idx_v = [], []
        for name in arm.joint_names:
            if not model.existJointName(name):
                raise ModelError(f"Pinocchio has no joint '{name}' in the URDF subtree.")
            j = model.joints[model.getJointId(name)]
            if j.nq != 1:
                raise ModelError(f"joint '{name}': {j.nq} configuration values, expected 1.")
            idx_q.append(j.idx_q)
            idx_v.append(j.idx_v)
        if idx_q != list(range(n)) or idx_v != list(range(n)):
            raise ModelError("the URDF's joint order differs from Pinocchio's (not supported).")
        armature = np.zeros(n)
        armature[:] = drive.rotor_inertia
        model.armature = armature
        self.model = model
        self.data = model.createData()
        self.roots = [j for j in range(1, model.njoints) if model.parents[j] == 0]
        # Links fixed to the sensor link are merged into Pinocchio's universe body: their weight
        # is a constant part of the reading, (m g, c × m g) in S.
        i0 = model.inertias[0]
        f0 = i0.mass * np.asarray(model.gravity.linear)
        self.w_fixed = np.concatenate([f0, np.cross(np.asarray(i0.lever), f0)])
        fp = np.zeros((5, n))
        fp[0], fp[1], fp[2], fp[3] = drive.coulomb, drive.viscous, drive.ripple, drive.ripple_phase
        fp[4, 0], fp[4, 1] = drive.settings.stribeck_rad_s, drive.settings.ripple_cycles
        self.fp = fp
        self._W = np.zeros((3, n))
        self._zero = pin.Force.Zero()
        self._fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            self._fext.append(self._zero)

    # -- contacts ------------------------------------------------------------------------------
    def loads(
        self, contacts: tuple[ContactSpec, ...], t0_ns: int, traj: SineTrajectory
    ) -> list[_Load]:
        """The contacts as applied loads: each force is fixed in S at its direction on the link
        at the reference pose of the hold's middle."""
        pin, model = self.pin, self.model
        out = []
        for k, c in enumerate(contacts):
            fid = model.getFrameId(c.link)
            if fid >= len(model.frames):
                raise ModelError(f"contact link '{c.link}' is not above the sensor.")
            fr = model.frames[fid]
            q_mid, _, _ = traj(np.array([(c.t_mid_hold_ns - t0_ns) * 1e-9]))
            pin.framesForwardKinematics(model, self.data, q_mid[0])
            R = np.array(self.data.oMf[fid].rotation)
            d_s = R @ (c.direction / np.linalg.norm(c.direction))
            out.append(
                _Load(
                    k,
                    c,
                    t0_ns,
                    int(fr.parentJoint),
                    np.array(fr.placement.rotation),
                    np.array(fr.placement.translation),
                    d_s,
                )
            )
        return out

    def contact_loads(self, loads: list[_Load], t: float) -> list[tuple[str, Array, Array]]:
        """(link, point in the link frame, force in S) of the loads active at t, for tests."""
        out = []
        for ld in loads:
            s = ld.size(t)
            if s > 0.0:
                p_link = ld.R_jl.T @ (ld.point_j(t) - ld.p_jl)
                out.append((ld.spec.link, p_link, s * ld.force_s))
        return out

    def _apply(self, active: tuple[_Load, ...], t: float) -> bool:
        """Fill the external forces (joint frames) of the loads active at t; needs data.oMi at the
        current q. Returns whether any force is non-zero."""
        pin, fext, data = self.pin, self._fext, self.data
        any_on = False
        for ld in active:
            s = ld.size(t)
            if s == 0.0:
                continue
            w = kern.joint_force(data.oMi[ld.joint].rotation, s * ld.force_s, ld.point_j(t))
            if any_on and any(o.joint == ld.joint for o in active if o is not ld):
                fext[ld.joint] = fext[ld.joint] + pin.Force(w)
            else:
                fext[ld.joint] = pin.Force(w)
            any_on = True
        return any_on

    def _clear(self, active: tuple[_Load, ...]) -> None:
        for ld in active:
            self._fext[ld.joint] = self._zero

    def accel(self, t: float, q: Array, v: Array, net: Array, active: tuple[_Load, ...]) -> Array:
        """q̈ from the equations of motion at (t, q, q̇) under the net joint torque `net` (motor
        torque minus friction) and the active loads."""
        pin, model, data = self.pin, self.model, self.data
        if active:
            pin.forwardKinematics(model, data, q)
            if self._apply(active, t):
                a = pin.aba(model, data, q, v, net, self._fext)
                self._clear(active)
                return np.asarray(a)
        return np.asarray(pin.aba(model, data, q, v, net))

    # -- the controller ------------------------------------------------------------------------
    def command(self, q_m: Array, v_m: Array, q_d: Array, v_d: Array, a_d: Array) -> Array:
        """Motor torque for measured (q_m, v_m) and desired (q_d, v_d, a_d)."""
        pin, model, data, dr = self.pin, self.model, self.data, self.drive
        s = dr.settings
        ff = (
            s.friction_compensation * kern.friction(q_m, v_d, self.fp)
            if s.friction_compensation
            else 0.0
        )
        if s.mode == "servo":
            w = s.bandwidth_rad_s
            a_cmd = a_d + 2.0 * w * (v_d - v_m) + w * w * (q_d - q_m)
            # RNEA with the armature: (M + J_r) a_cmd + C q̇ + g, the computed-torque law.
            return np.asarray(pin.rnea(model, data, q_m, v_m, a_cmd) + ff)
        # Joint impedance with gravity and Coriolis compensation.
        nle = np.asarray(pin.nonLinearEffects(model, data, q_m, v_m))
        return np.asarray(dr.stiffness * (q_d - q_m) + dr.damping * (v_d - v_m) + nle + ff)

    def _rk4(
        self, t: float, q: Array, v: Array, tau: Array, act: tuple[_Load, ...], dt: float
    ) -> tuple[Array, Array, Array, Array]:
        """One RK4 step of length dt from (t, q, v) under tau: (q, v) at t + dt, and q̈ and the net
        joint torque (tau − friction) at the start."""
        fp, W = self.fp, self._W
        st = kern.stage_into
        st(q, v, v, v, 0.0, tau, fp, W)
        net1 = W[2].copy()
        if act:
            acc = self.accel
            a1 = acc(t, q, v, net1, act)
            st(q, v, v, a1, 0.5 * dt, tau, fp, W)
            a2 = acc(t + 0.5 * dt, W[0], W[1], W[2], act)
            st(q, v, W[1], a2, 0.5 * dt, tau, fp, W)
            a3 = acc(t + 0.5 * dt, W[0], W[1], W[2], act)
            st(q, v, W[1], a3, dt, tau, fp, W)
            a4 = acc(t + dt, W[0], W[1], W[2], act)
        else:  # no loads: Pinocchio's ABA directly, no Python call in between
            aba, model, data = self.pin.aba, self.model, self.data
            a1 = aba(model, data, q, v, net1)
            st(q, v, v, a1, 0.5 * dt, tau, fp, W)
            a2 = aba(model, data, W[0], W[1], W[2])
            st(q, v, W[1], a2, 0.5 * dt, tau, fp, W)
            a3 = aba(model, data, W[0], W[1], W[2])
            st(q, v, W[1], a3, dt, tau, fp, W)
            a4 = aba(model, data, W[0], W[1], W[2])
        out = np.empty((2, q.shape[0]))
        kern.rk4_into(q, v, a1, a2, a3, a4, dt, out)
        return out[0], out[1], a1, net1

    def _advance(
        self,
        t: float,
        q: Array,
        v: Array,
        tau: Array,
        act: tuple[_Load, ...],
        t_end: float,
        kinks: tuple[float, ...],
    ) -> tuple[Array, Array]:
        """(q, v) at t_end from (t, q, v), by RK4 steps split at the load kinks in between (a
        force ramp's corners), so that every step integrates a smooth right-hand side."""
        cuts = [x for x in kinks if t < x < t_end] + [t_end]
        for x in cuts:
            if x > t:
                q, v, _, _ = self._rk4(t, q, v, tau, act, x - t)
                t = x
        return q, v

    # -- the run -------------------------------------------------------------------------------
    def run(
        self,
        traj: SineTrajectory,
        contacts: tuple[ContactSpec, ...],
        t0_ns: int,
        t_ft: Array,
        t_joint: Array,
        t_current: Array,
        rng: np.random.Generator,
        record_grid: bool = False,
    ) -> ClosedLoopResult:
        """Integrate from the reference's initial state at t0 and sample every channel.

        rng draws the controller's feedback noise only. record_grid keeps, per integration step,
        t, q, q̇ at its start, the motor torque, and q̈ at both ends under that torque (tests).
        """
        pin, model, data, dr = self.pin, self.model, self.data, self.drive
        s = dr.settings
        n = self.arm.n_joints
        h_ns = round(1e9 / s.controller_hz / s.substeps)
        h = h_ns * 1e-9
        loads = self.loads(contacts, t0_ns, traj)
        rel_ns = [np.asarray(t, np.int64) - t0_ns for t in (t_ft, t_joint, t_current)]
        if min((int(r[0]) for r in rel_ns if r.size), default=0) < 0:
            raise ValueError("sample stamps before the log start")
        rel = [r * 1e-9 for r in rel_ns]
        last_ns = max((int(r[-1]) for r in rel_ns if r.size), default=0)
        n_steps = last_ns // h_ns + 1
        n_ticks = (n_steps + s.substeps - 1) // s.substeps

        # Loads active during each step (by step index), only where some load is.
        active_at: dict[int, tuple[_Load, ...]] = {}
        for ld in loads:
            k0 = max(int(np.floor(ld.t_start / h)) - 1, 0)
            k1 = min(int(np.ceil(ld.t_stop / h)) + 1, n_steps)
            for k in range(k0, k1):
                active_at[k] = (*active_at.get(k, ()), ld)
        # Steps with a corner of some load's force profile strictly inside them.
        kinks_at: dict[int, tuple[float, ...]] = {}
        for ld in loads:
            for x in (ld.t_start, ld.t_hold, ld.t_hold_end, ld.t_stop):
                k = int(np.floor(x / h))
                if 0 <= k < n_steps and x > k * h:
                    kinks_at[k] = tuple(sorted((*kinks_at.get(k, ()), x)))

        # Every sample, merged over the channels: (time, channel, index), in time order.
        times_ns = np.concatenate(rel_ns)
        times = times_ns * 1e-9
        chan = np.concatenate([np.full(r.size, c, np.int64) for c, r in enumerate(rel)])
        index = np.concatenate([np.arange(r.size) for r in rel])
        order = np.argsort(times_ns, kind="stable")
        times, chan, index = times[order], chan[order], index[order]
        step_of = times_ns[order] // h_ns
        bounds = np.searchsorted(step_of, np.arange(n_steps + 1), side="left")

        outs = [
            {k: np.zeros((r.size, n)) for k in ("q", "qd", "qdd", "tm", "tl", "fr")} for r in rel
        ]
        wrench = np.zeros((rel[0].size, 6))
        win = [ld.spec.window(np.asarray(t_ft, np.int64)) for ld in loads]
        points = [np.zeros((i1 - i0, 3)) for i0, i1 in win]
        forces = [np.zeros((i1 - i0, 3)) for i0, i1 in win]
        grid: dict[str, list[Array]] | None = (
            {"t": [], "q": [], "qd": [], "tau": [], "qdd0": [], "qdd1": []} if record_grid else None
        )

        q0, v0, _ = traj(np.zeros(1))
        q, v = q0[0].copy(), v0[0].copy()
        tau = np.zeros(n)
        ref_chunk: tuple[Array, Array, Array, Array, Array] | None = None
        chunk_lo = -1
        times_l, chan_l, index_l = times.tolist(), chan.tolist(), index.tolist()
        fp, rotor, roots = self.fp, dr.rotor_inertia, self.roots
        bounds_l = bounds.tolist()
        no_loads: tuple[_Load, ...] = ()
        for k in range(n_steps):
            t = (k * h_ns) * 1e-9
            act = active_at.get(k, no_loads)
            if k % s.substeps == 0:
                tick = k // s.substeps
                if ref_chunk is None or tick >= chunk_lo + _CHUNK:
                    chunk_lo = tick
                    m = min(_CHUNK, n_ticks - tick)
                    qd_, vd_, ad_ = traj(
                        np.asarray((tick + np.arange(m)) * s.substeps * h_ns * 1e-9, np.float64)
                    )
                    nq = rng.normal(size=(m, n)) * s.feedback_position_sigma_rad
                    nv = rng.normal(size=(m, n)) * s.feedback_velocity_sigma_rad_s
                    ref_chunk = (qd_, vd_, ad_, nq, nv)
                r = tick - chunk_lo
                qd_, vd_, ad_, nq, nv = ref_chunk
                tau = self.command(q + nq[r], v + nv[r], qd_[r], vd_[r], ad_[r])
            # RK4 over [t, t + h] under the held torque, split where a load's ramp has a corner.
            kinks = kinks_at.get(k, ())
            q1, v1, a1, net1 = self._rk4(t, q, v, tau, act, h)
            if kinks:
                q1, v1 = self._advance(t, q, v, tau, act, t + h, kinks)
            if grid is not None:
                grid["t"].append(np.array([t]))
                grid["q"].append(q)
                grid["qd"].append(v)
                grid["tau"].append(tau)
                grid["qdd0"].append(a1)
                _, _, net = kern.stage(q1, v1, v1, v1, 0.0, tau, fp)
                grid["qdd1"].append(self.accel(t + h, q1, v1, net, act))
            for i in range(bounds_l[k], bounds_l[k + 1]):
                ts, c, j = times_l[i], chan_l[i], index_l[i]
                o = outs[c]
                o["tm"][j] = tau
                if c == 2:
                    continue  # currents: the commanded torque is all they need
                if ts == t:  # on the step's start (F/T at the controller rate): stage 1's values
                    qs, vs, a, fr = q, v, a1, tau - net1
                    if c == 0 or act:
                        pin.forwardKinematics(model, data, qs)
                    on = self._apply(act, ts) if act else False
                else:
                    if kinks:  # integrate to the stamp: Hermite assumes a smooth step
                        qs, vs = self._advance(t, q, v, tau, act, ts, kinks)
                        _, _, net = kern.stage(qs, vs, vs, vs, 0.0, tau, fp)
                        fr = tau - net
                    else:
                        qs, vs, net, fr = kern.hermite(q, v, q1, v1, (ts - t) / h, h, tau, fp)
                    pin.forwardKinematics(model, data, qs)
                    on = self._apply(act, ts) if act else False
                    if on:
                        a = np.asarray(pin.aba(model, data, qs, vs, net, self._fext))
                    else:
                        a = np.asarray(pin.aba(model, data, qs, vs, net))
                o["q"][j], o["qd"][j], o["qdd"][j], o["fr"][j] = qs, vs, a, fr
                o["tl"][j] = tau - fr - rotor * a
                if c == 0:
                    if on:
                        pin.rnea(model, data, qs, vs, a, self._fext)
                    else:
                        pin.rnea(model, data, qs, vs, a)
                    w = self.w_fixed.copy()
                    for rj in roots:
                        w -= data.oMi[rj].act(data.f[rj]).vector
                    if on:  # loads on links fixed to the sensor link press on it directly
                        w += self._fext[0].vector
                    wrench[j] = w
                    for ld in act:
                        kk = ld.k
                        i0, i1 = win[kk]
                        if i0 <= j < i1:
                            M = data.oMi[ld.joint]
                            points[kk][j - i0] = M.rotation @ ld.point_j(ts) + M.translation
                            forces[kk][j - i0] = ld.size(ts) * ld.force_s
                if on:
                    self._clear(act)
            q, v = q1, v1

        def stream(o: dict[str, Array]) -> StreamOut:
            return StreamOut(o["q"], o["qd"], o["qdd"], o["tm"], o["tl"], o["fr"])

        rec = None
        if grid is not None:
            rec = {k: np.array(vals).reshape(len(vals), -1) for k, vals in grid.items()}
            rec["t"] = rec["t"][:, 0]
        return ClosedLoopResult(
            stream(outs[0]),
            stream(outs[1]),
            stream(outs[2]),
            wrench,
            tuple(points),
            tuple(forces),
            tuple(i0 for i0, _ in win),
            rec,
        )
