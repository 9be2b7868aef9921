"""The simulated sensors: sampling instants per channel (rate, offset, jitter), and the F/T,
joint and current noise, offset and drift models. Stamps are int64 ns, the instants sampled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.types import Array


@dataclass(frozen=True)
class ChannelTiming:
    """A channel sampled every 1/rate_hz s from the log start plus offset_s, each instant moved by
    a uniform jitter in ±jitter_s (kept below half a period, so stamps stay increasing)."""

    rate_hz: float
    offset_s: float = 0.0
    jitter_s: float = 0.0

    def stamps(self, t0_ns: int, duration_s: float, rng: np.random.Generator) -> Array:
        """Sample stamps (N,) int64 ns within [t0, t0 + duration)."""
        period_ns = 1e9 / self.rate_hz
        n = int(np.floor((duration_s - self.offset_s) * self.rate_hz - 1e-9)) + 1
        base = self.offset_s * 1e9 + np.arange(n) * period_ns
        jit = min(self.jitter_s * 1e9, 0.45 * period_ns)
        if jit > 0:
            base = base + rng.uniform(-jit, jit, size=n)
        t = t0_ns + np.round(base).astype(np.int64)
        end = t0_ns + round(duration_s * 1e9)
        return np.asarray(t[(t >= t0_ns) & (t < end)])


@dataclass(frozen=True)
class StreamLatency:
    """A stream stamped late (joint states stamped on receipt): each stamp is its sample instant
    plus latency_s plus Gaussian jitter of jitter_s (1-sigma, clipped at ±4 sigma and at a third
    of the smallest sampling step, so stamps stay increasing)."""

    latency_s: float = 0.0
    jitter_s: float = 0.0

    def stamp(self, t_ns: Array, rng: np.random.Generator) -> Array:
        """The logged stamps (N,) int64 of samples taken at t_ns (N,)."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if self.latency_s == 0.0 and self.jitter_s == 0.0:
            return t_ns
        late = np.full(t_ns.size, self.latency_s * 1e9)
        if self.jitter_s > 0 and t_ns.size:
            step = float(np.diff(t_ns).min()) if t_ns.size > 1 else 1e9
            lim = min(4 * self.jitter_s * 1e9, step / 3)
            late += np.clip(rng.normal(scale=self.jitter_s * 1e9, size=t_ns.size), -lim, lim)
        return np.asarray(t_ns + np.round(late).astype(np.int64))


#: Direction of the F/T drift below: force along (1, -1, 1)/√3, torque the same times 0.03 m.
DRIFT_DIRECTION: Array = np.concatenate(
    [np.ones(3) * [1, -1, 1], 0.03 * np.array([1, -1, 1])]
) / np.sqrt(3)


@dataclass(frozen=True)
class FtDrift:
    """F/T offset drift on top of the linear per-axis drift: a ramp (N/s), a sinusoid (amplitude
    N, period s) and a step (N at step_at_s after the start), all along DRIFT_DIRECTION."""

    ramp_n_per_s: float = 0.0
    sine_n: float = 0.0
    sine_period_s: float = 12.0
    step_n: float = 0.0
    step_at_s: float = 0.0

    @property
    def active(self) -> bool:
        return bool(self.ramp_n_per_s or self.sine_n or self.step_n)

    def wrench(self, elapsed_s: Array) -> Array:
        """The drift (T, 6) N, N m at elapsed_s (T,) after the log's start."""
        e = np.asarray(elapsed_s, dtype=float)
        d = self.ramp_n_per_s * e + self.step_n * (e >= self.step_at_s)
        if self.sine_n:
            d = d + self.sine_n * np.sin(2 * np.pi * e / self.sine_period_s)
        return np.asarray(d[:, None] * DRIFT_DIRECTION[None, :])


@dataclass(frozen=True)
class SensorModel:
    """Sampling and noise of every simulated channel (defaults: CONTRACT.md-realistic values).

    F/T: Gaussian noise per axis (N, N m, 1-sigma); an unknown constant offset drawn uniformly with
    each axis's size in [offset/3, offset]; a linear drift (per second) drawn the same way.
    Joints: position and velocity noise (rad, rad/s). Currents: noise (A); torque constants drawn
    per joint in `torque_constant_nm_per_a` (N m at the joint per A of motor current).
    joint_latency / current_latency: how late those streams are stamped (StreamLatency);
    ft_extra_drift: ramp, sinusoid and step of the F/T offset (FtDrift).
    Every logged value is rounded to its channel's `*_resolution` (as an ADC or encoder does): far
    below the noise, and it keeps the logged bytes independent of last-bit differences between
    CPUs' floating-point kernels, so that a seed gives the same files on any machine.
    """

    ft: ChannelTiming = field(default_factory=lambda: ChannelTiming(1000.0))
    joints: ChannelTiming = field(default_factory=lambda: ChannelTiming(500.0, 0.0003, 20e-6))
    currents: ChannelTiming = field(default_factory=lambda: ChannelTiming(500.0, 0.0007, 20e-6))
    ft_force_sigma_n: float = 0.05
    ft_torque_sigma_nm: float = 0.002
    ft_offset_force_n: float = 3.0
    ft_offset_torque_nm: float = 0.1
    ft_drift_force_n_per_s: float = 0.0
    ft_drift_torque_nm_per_s: float = 0.0
    joint_position_sigma_rad: float = 2e-5
    joint_velocity_sigma_rad_s: float = 2e-3
    current_sigma_a: float = 0.01
    torque_constant_nm_per_a: tuple[float, float] = (4.0, 10.0)
    ft_force_resolution_n: float = 1e-5
    ft_torque_resolution_nm: float = 1e-6
    joint_position_resolution_rad: float = 1e-7
    joint_velocity_resolution_rad_s: float = 1e-6
    current_resolution_a: float = 1e-5
    joint_latency: StreamLatency = field(default_factory=StreamLatency)
    current_latency: StreamLatency = field(default_factory=StreamLatency)
    ft_extra_drift: FtDrift = field(default_factory=FtDrift)

    @property
    def ft_sigma(self) -> Array:
        """Per-axis F/T noise (6,): N, N, N, N m, N m, N m."""
        return np.array([self.ft_force_sigma_n] * 3 + [self.ft_torque_sigma_nm] * 3)


def quantize(x: Array, step: float | Array) -> Array:
    """x rounded to multiples of step (per column when step is an array)."""
    return np.asarray(np.round(np.asarray(x) / step) * step)


def signed_sizes(rng: np.random.Generator, size: float, n: int) -> Array:
    """n values of random sign with |v| uniform in [size/3, size]."""
    return np.asarray(rng.choice([-1.0, 1.0], size=n) * rng.uniform(size / 3, size, size=n) + 0.0)
