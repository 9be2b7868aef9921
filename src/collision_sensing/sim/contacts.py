"""Simulated collisions: a point force on a link's surface with ramp-up, hold and ramp-down,
fixed on the link or sliding along it. Times: int64 ns, F/T clock; vectors: the link's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.types import Array
from .physics import Contact


@dataclass(frozen=True, eq=False)
class ContactSpec:
    """One collision on `link`.

    point_start, point_end (3,) m: the contact point in the link frame at the start and the end
    of the hold (equal unless the contact slides; it moves linearly during the hold and rests
    during the ramps). normal (3,): the outward surface normal there (the same along a slide).
    direction (3,) unit: the force's direction in the link frame (direction · normal < 0).
    force_n: the size during the hold, N. t_start_ns: the force starts rising (it is zero at that
    instant); then ramp_up_ns, hold_ns, ramp_down_ns.
    """

    link: str
    point_start: Array
    point_end: Array
    normal: Array
    direction: Array
    force_n: float
    t_start_ns: int
    ramp_up_ns: int
    hold_ns: int
    ramp_down_ns: int

    @property
    def t_hold_start_ns(self) -> int:
        """Start of the hold, ns."""
        return self.t_start_ns + self.ramp_up_ns

    @property
    def t_hold_end_ns(self) -> int:
        """End of the hold, ns."""
        return self.t_hold_start_ns + self.hold_ns

    @property
    def t_stop_ns(self) -> int:
        """The force is back to zero at this instant, ns."""
        return self.t_hold_end_ns + self.ramp_down_ns

    @property
    def t_mid_hold_ns(self) -> int:
        """Middle of the hold, ns."""
        return self.t_hold_start_ns + self.hold_ns // 2

    @property
    def slide_m(self) -> float:
        """Distance the contact point travels, m."""
        return float(np.linalg.norm(self.point_end - self.point_start))

    def size(self, t_ns: Array) -> Array:
        """Force size (T,) N at stamps t_ns (T,): 0 outside (t_start, t_stop), linear ramps."""
        t = np.asarray(t_ns, dtype=np.int64)
        up = (t - self.t_start_ns) / self.ramp_up_ns
        down = (self.t_stop_ns - t) / self.ramp_down_ns
        return np.asarray(self.force_n * np.clip(np.minimum(np.minimum(up, down), 1.0), 0.0, None))

    def point(self, t_ns: Array) -> Array:
        """Contact point (T, 3) m in the link frame at stamps t_ns (T,)."""
        t = np.asarray(t_ns, dtype=np.int64)
        s = np.clip((t - self.t_hold_start_ns) / max(self.hold_ns, 1), 0.0, 1.0)
        return np.asarray(
            self.point_start[None] + s[:, None] * (self.point_end - self.point_start)[None]
        )

    def window(self, t_ns: Array) -> tuple[int, int]:
        """Index range [i0, i1) of the increasing stamps t_ns (T,) where the force is non-zero,
        i.e. t_start < t < t_stop; found by bisection, O(log T)."""
        t = np.asarray(t_ns, dtype=np.int64)
        i0 = int(np.searchsorted(t, self.t_start_ns, side="right"))
        i1 = int(np.searchsorted(t, self.t_stop_ns, side="left"))
        return i0, max(i0, i1)

    def sampled(self, t_ns: Array) -> Contact:
        """The contact as the physics takes it, at the increasing stamps t_ns (T,): sampled over
        its window only, O(window) time and memory."""
        i0, i1 = self.window(t_ns)
        t = np.asarray(t_ns)[i0:i1]
        return Contact(
            self.link, self.point(t), self.size(t)[:, None] * self.direction[None], start=i0
        )


def push_direction(normal: Array, rng: np.random.Generator, max_angle_deg: float) -> Array:
    """A random unit force direction within `max_angle_deg` of -normal (uniform angle, azimuth)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    a = rng.normal(size=3)
    u = a - (a @ n) * n
    u /= np.linalg.norm(u)
    ang = np.radians(rng.uniform(0.0, max_angle_deg))
    return np.asarray(-np.cos(ang) * n + np.sin(ang) * u)
