"""Named simulation scenarios: what the arm does, where and when it is hit, how it is sensed.

Each builder draws everything from the generator it is given, in a fixed order, so a seed fixes the
scenario. Contacts are scheduled one at a time, the first after 0.8 s of contact-free data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..core.model import Arm
from ..core.types import Array
from ..errors import ModelError
from .contacts import ContactSpec, push_direction
from .geometry import _to_prim, contact_links, inside, line_entries, sample_surface_point
from .physics import GRAVITY_ROOT, ArmPhysics, Contact
from .sensors import ChannelTiming, SensorModel
from .trajectory import SineTrajectory, random_sines, still

#: Log start on the F/T clock (2023-11-14T22:13:20Z), ns: realistic epoch stamps.
T0_NS = 1_700_000_000_000_000_000
#: Home poses of known robots (URDF robot name -> q, rad); others start from mid-range.
HOME: dict[str, tuple[float, ...]] = {"paper_arm": (np.pi / 6, -np.pi / 6, -np.pi / 4)}
#: Largest angle between a simulated force and the inward normal, degrees.
MAX_PUSH_ANGLE_DEG = 50.0
#: Force sizes during the hold, N.
FORCE_RANGE_N = (30.0, 100.0)
#: The ambiguous scenario's contacts must change the joint torques by this much more on one
#: candidate link than on the other, N m (so the currents can tell them apart).
RESOLVABLE_TORQUE_NM = 1.5

MS = 1_000_000


@dataclass(frozen=True, eq=False)
class Scenario:
    """A full simulation recipe: motion, collisions, sensors, over `duration_s` from `t0_ns`."""

    name: str
    description: str
    duration_s: float
    t0_ns: int
    trajectory: SineTrajectory
    contacts: tuple[ContactSpec, ...]
    sensors: SensorModel = field(default_factory=SensorModel)
    gravity_root: Array = field(default_factory=lambda: GRAVITY_ROOT.copy())


def home_pose(arm: Arm, rng: np.random.Generator, spread: float = 0.0) -> Array:
    """A starting pose: the robot's HOME or mid-range, plus a uniform ±spread rad, in limits."""
    if arm.model.name in HOME and len(HOME[arm.model.name]) == arm.n_joints:
        q = np.array(HOME[arm.model.name], float)
    else:
        lo = np.where(np.isfinite(arm.joint_lower), arm.joint_lower, -np.pi)
        hi = np.where(np.isfinite(arm.joint_upper), arm.joint_upper, np.pi)
        q = (lo + hi) / 2
    q = q + rng.uniform(-spread, spread, size=arm.n_joints)
    return np.asarray(np.clip(q, arm.joint_lower, arm.joint_upper))


def _schedule(
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    hold_ms: tuple[float, float] = (100.0, 300.0),
) -> list[tuple[int, int, int, int]]:
    """(t_start, ramp_up, hold, ramp_down) ns of the contacts that fit, one per 1.2 s slot."""
    out: list[tuple[int, int, int, int]] = []
    k = 0
    while True:
        start_s = 0.8 + 1.2 * k + rng.uniform(0.0, 0.1)
        if start_s + 0.9 > duration_s:
            return out
        up = int(rng.uniform(20, 50) * MS)
        hold = int(rng.uniform(*hold_ms) * MS)
        down = int(rng.uniform(20, 50) * MS)
        out.append((t0_ns + round(start_s * 1e9), up, hold, down))
        k += 1


def _clear_of_other_links(
    arm: Arm, physics: ArmPhysics, link: str, points_link: Array, q: Array
) -> bool:
    """Whether contact points (K, 3) on `link` (its frame) stay out of every other link's solid."""
    links = [n for n in contact_links(arm) if n != link]
    R, p = physics.link_poses(q[None], [link, *links])
    pts_s = points_link @ R[0, 0].T + p[0, 0]
    for i, other in enumerate(links, start=1):
        pts_o = (pts_s - p[0, i]) @ R[0, i]
        for prim in arm.model.links[other].collisions:
            if np.any(inside(prim, _to_prim(prim, pts_o), tol=-0.002)):
                return False
    return True


def _point_contacts(
    arm: Arm,
    physics: ArmPhysics,
    traj: SineTrajectory,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
) -> tuple[ContactSpec, ...]:
    links = contact_links(arm)
    if not links:
        raise ModelError(f"URDF '{arm.model.name}' has no <collision> primitives above the sensor.")
    order = list(rng.permutation(len(links)))
    out = []
    for k, (start, up, hold, down) in enumerate(_schedule(rng, duration_s, t0_ns)):
        link = links[order[k % len(links)]]
        q_mid, _, _ = traj(np.array([(start + up + hold / 2 - t0_ns) * 1e-9]))
        for _ in range(200):
            sp = sample_surface_point(arm, link, rng)
            if _clear_of_other_links(arm, physics, link, sp.point[None], q_mid[0]):
                break
        else:
            raise ModelError(
                f"no point of link '{link}' is clear of the other links at the simulated pose."
            )
        d = push_direction(sp.normal, rng, MAX_PUSH_ANGLE_DEG)
        size = float(rng.uniform(*FORCE_RANGE_N))
        out.append(ContactSpec(link, sp.point, sp.point, sp.normal, d, size, start, up, hold, down))
    return tuple(out)


def _static(
    arm: Arm, physics: ArmPhysics, rng: np.random.Generator, duration_s: float, t0_ns: int
) -> Scenario:
    traj = still(home_pose(arm, rng, 0.2))
    return Scenario(
        "static",
        "the arm at rest; collisions on each link in turn",
        duration_s,
        t0_ns,
        traj,
        _point_contacts(arm, physics, traj, rng, duration_s, t0_ns),
    )


def _moving(
    arm: Arm, physics: ArmPhysics, rng: np.random.Generator, duration_s: float, t0_ns: int
) -> Scenario:
    traj = random_sines(arm, home_pose(arm, rng, 0.2), rng)
    return Scenario(
        "moving",
        "smooth motion up to 0.5 rad/s; collisions on each link in turn",
        duration_s,
        t0_ns,
        traj,
        _point_contacts(arm, physics, traj, rng, duration_s, t0_ns),
    )


def _async(
    arm: Arm, physics: ArmPhysics, rng: np.random.Generator, duration_s: float, t0_ns: int
) -> Scenario:
    traj = random_sines(arm, home_pose(arm, rng, 0.2), rng)
    sensors = SensorModel(
        ft=ChannelTiming(1000.0, 0.0, 10e-6),
        joints=ChannelTiming(125.0, 0.0037, 0.0006),
        currents=ChannelTiming(200.0, 0.0013, 0.0005),
        ft_drift_force_n_per_s=0.02,
        ft_drift_torque_nm_per_s=0.001,
    )
    return Scenario(
        "async",
        "moving; joints at 125 Hz and currents at 200 Hz, offset and jittered; F/T offset drifting",
        duration_s,
        t0_ns,
        traj,
        _point_contacts(arm, physics, traj, rng, duration_s, t0_ns),
        sensors,
    )


def _no_collision(
    arm: Arm, physics: ArmPhysics, rng: np.random.Generator, duration_s: float, t0_ns: int
) -> Scenario:
    traj = random_sines(arm, home_pose(arm, rng, 0.2), rng)
    return Scenario(
        "no-collision", "smooth motion only, nothing touches the arm", duration_s, t0_ns, traj, ()
    )


def _ambiguous(
    arm: Arm, physics: ArmPhysics, rng: np.random.Generator, duration_s: float, t0_ns: int
) -> Scenario:
    traj = still(home_pose(arm, rng, 0.1))
    q = traj.q0
    links = contact_links(arm)
    if len(links) < 2:
        raise ModelError("the ambiguous scenario needs two links with collision primitives.")
    R, p = physics.link_poses(q[None], links)
    zero = np.zeros((1, arm.n_joints))
    out = []
    for start, up, hold, down in _schedule(rng, duration_s, t0_ns):
        for _ in range(20000):
            ia, ib = rng.choice(len(links), size=2, replace=False)
            a = sample_surface_point(arm, links[ia], rng)
            b = sample_surface_point(arm, links[ib], rng)
            ca, cb = R[0, ia] @ a.point + p[0, ia], R[0, ib] @ b.point + p[0, ib]
            d_s = (cb - ca) / np.linalg.norm(cb - ca)
            na, nb = R[0, ia] @ a.normal, R[0, ib] @ b.normal
            if d_s @ na > -np.cos(np.radians(60)) or d_s @ nb > -0.2:
                continue
            if not _clear_of_other_links(arm, physics, links[ia], a.point[None], q):
                continue
            entries = line_entries(arm, links[ib], R[0, ib], p[0, ib], ca, d_s)
            if not entries:
                continue
            size = float(rng.uniform(*FORCE_RANGE_N))
            f_a = Contact(links[ia], a.point[None], (R[0, ia].T @ d_s * size)[None])
            f_b = Contact(links[ib], entries[0].point[None], (R[0, ib].T @ d_s * size)[None])
            ta = physics.compute(q[None], zero, zero, (f_a,)).tau
            tb = physics.compute(q[None], zero, zero, (f_b,)).tau
            if np.linalg.norm(ta - tb) < RESOLVABLE_TORQUE_NM:
                continue
            out.append(
                ContactSpec(
                    links[ia],
                    a.point,
                    a.point,
                    a.normal,
                    R[0, ia].T @ d_s,
                    size,
                    start,
                    up,
                    hold,
                    down,
                )
            )
            break
        else:
            raise ModelError(f"no ambiguous contact found on URDF '{arm.model.name}'.")
    return Scenario(
        "ambiguous",
        "the arm at rest; each force's line of action enters a second "
        "link's surface, the currents tell which",
        duration_s,
        t0_ns,
        traj,
        tuple(out),
    )


def _sliding(
    arm: Arm, physics: ArmPhysics, rng: np.random.Generator, duration_s: float, t0_ns: int
) -> Scenario:
    traj = still(home_pose(arm, rng, 0.2))
    cyl = [
        (name, k, prim)
        for name in contact_links(arm)
        for k, prim in enumerate(arm.model.links[name].collisions)
        if prim.kind == "cylinder" and prim.length > 0.04
    ]
    if not cyl:
        raise ModelError(
            f"the sliding scenario needs a cylinder primitive (URDF '{arm.model.name}')."
        )
    out = []
    margin = 0.005
    for start, up, hold, down in _schedule(rng, duration_s, t0_ns, hold_ms=(250.0, 300.0)):
        for _ in range(1000):
            name, k, prim = cyl[int(rng.integers(len(cyl)))]
            L = prim.length
            slide = min(0.05, L - 2 * margin - 0.005) * rng.uniform(0.7, 1.0)
            z0 = rng.uniform(-L / 2 + margin, L / 2 - margin - slide)
            sign = rng.choice([-1.0, 1.0])
            z_a, z_b = (z0, z0 + slide) if sign > 0 else (z0 + slide, z0)
            th = rng.uniform(0, 2 * np.pi)
            n_p = np.array([np.cos(th), np.sin(th), 0.0])
            Rp, tp = prim.T_link_prim[:3, :3], prim.T_link_prim[:3, 3]
            path = (
                np.array(
                    [
                        [prim.radius * n_p[0], prim.radius * n_p[1], z]
                        for z in np.linspace(z_a, z_b, 11)
                    ]
                )
                @ Rp.T
                + tp
            )
            others = [o for i, o in enumerate(arm.model.links[name].collisions) if i != k]
            if any(np.any(inside(o, _to_prim(o, path), tol=-margin)) for o in others):
                continue
            if not _clear_of_other_links(arm, physics, name, path, traj.q0):
                continue
            normal = Rp @ n_p
            d = push_direction(normal, rng, 40.0)
            size = float(rng.uniform(*FORCE_RANGE_N))
            out.append(ContactSpec(name, path[0], path[-1], normal, d, size, start, up, hold, down))
            break
    return Scenario(
        "sliding",
        "the arm at rest; each contact slides 35-50 mm along a cylinder during its hold",
        duration_s,
        t0_ns,
        traj,
        tuple(out),
    )


Builder = Callable[[Arm, ArmPhysics, np.random.Generator, float, int], Scenario]

#: name -> (builder, default duration s)
SCENARIOS: dict[str, tuple[Builder, float]] = {
    "static": (_static, 6.0),
    "moving": (_moving, 8.0),
    "async": (_async, 6.0),
    "no-collision": (_no_collision, 30.0),
    "ambiguous": (_ambiguous, 6.0),
    "sliding": (_sliding, 6.0),
}


def build_scenario(
    name: str,
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float | None = None,
    t0_ns: int = T0_NS,
) -> Scenario:
    """The named scenario for `arm`, drawn from `rng`; duration defaults per scenario."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario '{name}'; choose one of {', '.join(SCENARIOS)}")
    builder, default = SCENARIOS[name]
    return builder(arm, physics, rng, default if duration_s is None else float(duration_s), t0_ns)
