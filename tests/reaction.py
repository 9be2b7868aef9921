"""A servo-like reaction to each contact, for tests until the closed-loop simulator lands.

The kinematic simulator computes the F/T wrench and the motor torques from whatever q(t) it is
given, so a joint trajectory with the arm's reaction added stays physically consistent. The
reaction: the deflection of a critically damped joint servo (bandwidth omega) driven by the
contact's force profile (ramp, hold, ramp), along the contact's joint torque J^T f, scaled so
that a push of 50 N accelerates the joints by `peak_qdd` rad/s² (issue 14: up to 5 rad/s² within
10 ms, settling over ~100 ms).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import load_urdf
from collision_sensing.sim.physics import ArmPhysics, Contact
from collision_sensing.sim.scenarios import build_scenario
from collision_sensing.sim.simulate import Simulation, run_scenario


def _ramp_response(t: np.ndarray, w: float) -> np.ndarray:
    """Response (3, T) (value, first, second derivative) of w²/(s + w)² to a unit ramp at t = 0."""
    t = np.maximum(t, 0.0)
    e = np.exp(-w * t)
    return np.array([t - 2 / w + (t + 2 / w) * e, 1 - (1 + w * t) * e, w * w * t * e])


@dataclasses.dataclass(frozen=True, eq=False)
class Reacting:
    """base(t) plus, per contact k, gains[k] (n,) times the servo response to its force profile
    (knots[k]: start, hold start, hold end, stop, s since the log start)."""

    base: Any
    gains: np.ndarray
    knots: np.ndarray
    omega: float

    @property
    def q0(self) -> np.ndarray:
        return np.asarray(self.base.q0)

    def __call__(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, qd, qdd = (np.array(v) for v in self.base(t_s))
        t = np.asarray(t_s, float)
        for g, (a, b, c, d) in zip(self.gains, self.knots, strict=True):
            y = np.zeros((3, t.size))
            for tk, slope in (
                (a, 1 / (b - a)),
                (b, -1 / (b - a)),
                (c, -1 / (d - c)),
                (d, 1 / (d - c)),
            ):
                y += slope * _ramp_response(t - tk, self.omega)
            q += y[0][:, None] * g
            qd += y[1][:, None] * g
            qdd += y[2][:, None] * g
        return q, qd, qdd


def reacting_simulation(
    scenario: str,
    seed: int,
    urdf: str,
    sensor_link: str,
    *,
    peak_qdd: float = 5.0,
    omega: float = 60.0,
    duration_s: float | None = None,
) -> Simulation:
    """The named kinematic scenario with the servo reaction added to its trajectory."""
    arm = build_arm(load_urdf(urdf), sensor_link)
    rng = np.random.default_rng(seed)
    phys = ArmPhysics(arm, urdf)
    scen = build_scenario(scenario, arm, phys, rng, duration_s)
    gains, knots = [], []
    for c in scen.contacts:
        q, _, _ = scen.trajectory(np.array([(c.t_mid_hold_ns - scen.t0_ns) * 1e-9]))
        z = np.zeros_like(q)
        con = Contact(c.link, c.point_start[None], (c.direction * c.force_n)[None])
        dtau = phys.compute(q, z, z, (con,)).tau[0] - phys.compute(q, z, z).tau[0]
        kn = (
            np.array([c.t_start_ns, c.t_hold_start_ns, c.t_hold_end_ns, c.t_stop_ns]) - scen.t0_ns
        ) * 1e-9
        unit = Reacting(lambda t: (np.zeros((t.size, 1)),) * 3, np.ones((1, 1)), kn[None], omega)
        tt = np.linspace(kn[0], kn[3] + 0.3, 4000)
        peak = np.abs(unit(tt)[2]).max()
        u = -dtau / np.abs(dtau).max()
        gains.append(u * peak_qdd * (c.force_n / 50.0) / peak)
        knots.append(kn)
    traj = Reacting(scen.trajectory, np.array(gains), np.array(knots), omega)
    scen = dataclasses.replace(scen, trajectory=traj)
    return run_scenario(scen, arm, urdf, rng, seed=seed)
