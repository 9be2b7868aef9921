"""Smooth joint trajectories with analytic position, velocity and acceleration (sums of sines).

Times are seconds since the start of the log, arrays (T,); joint values (T, n) rad (or m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.model import Arm
from ..core.types import Array


@dataclass(frozen=True, eq=False)
class SineTrajectory:
    """q_j(t) = q0_j + Σ_k amp_jk sin(omega_jk t + phase_jk); zero amplitudes hold the arm still.

    q0 (n,); amp, omega, phase (n, K) in rad, rad/s, rad.
    """

    q0: Array
    amp: Array
    omega: Array
    phase: Array

    def __call__(self, t_s: Array) -> tuple[Array, Array, Array]:
        """q, q̇, q̈ at times t_s (T,) s, each (T, n)."""
        t = np.asarray(t_s, float)[:, None, None]
        arg = self.omega[None] * t + self.phase[None]
        s, c = np.sin(arg), np.cos(arg)
        q = self.q0[None] + (self.amp[None] * s).sum(-1)
        qd = ((self.amp * self.omega)[None] * c).sum(-1)
        qdd = -((self.amp * self.omega**2)[None] * s).sum(-1)
        return q, qd, qdd

    @property
    def max_speed(self) -> Array:
        """Upper bound of |q̇_j| (n,), rad/s."""
        return np.asarray(np.abs(self.amp * self.omega).sum(-1))


def still(q0: Array) -> SineTrajectory:
    """The arm standing at q0 (n,)."""
    q0 = np.asarray(q0, float)
    z = np.zeros((q0.shape[0], 1))
    return SineTrajectory(q0, z, np.ones_like(z), z.copy())


def random_sines(
    arm: Arm,
    q0: Array,
    rng: np.random.Generator,
    *,
    max_speed: float = 0.5,
    n_terms: int = 3,
    period_s: tuple[float, float] = (2.0, 8.0),
    max_amplitude: float = 0.6,
) -> SineTrajectory:
    """A random smooth motion about q0 (n,) whose every joint speed stays below `max_speed` rad/s
    and whose excursion stays within `max_amplitude` rad and inside the joint limits."""
    n = arm.n_joints
    omega = 2 * np.pi / rng.uniform(*period_s, size=(n, n_terms))
    phase = rng.uniform(0, 2 * np.pi, size=(n, n_terms))
    w = rng.uniform(0.3, 1.0, size=(n, n_terms))
    # Scale so that sum |a ω| = share * max_speed, with a random share per joint.
    share = rng.uniform(0.6, 0.95, size=n)
    amp = w / (w * omega).sum(-1, keepdims=True) * (share * max_speed)[:, None]
    excursion = amp.sum(-1)
    room = np.minimum(q0 - arm.joint_lower, arm.joint_upper - q0)
    limit = np.minimum(max_amplitude, 0.9 * room)
    amp *= np.minimum(1.0, limit / np.maximum(excursion, 1e-12))[:, None]
    return SineTrajectory(np.asarray(q0, float), amp, omega, phase)
