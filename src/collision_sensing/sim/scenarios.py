"""Named simulation scenarios: what the arm does, where and when it is hit, how it is sensed.

Each builder draws everything from the generator it is given, in a fixed order, so a seed fixes the
scenario. Contacts are scheduled one at a time, the first after 0.8 s of contact-free data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..core.model import Arm
from ..core.types import Array
from ..errors import ModelError
from .contacts import ContactSpec, push_direction
from .control import ControlSettings
from .geometry import (
    SurfacePoint,
    _to_prim,
    contact_links,
    has_meshes,
    inside,
    inside_link,
    line_entries,
    sample_surface_point,
)
from .physics import GRAVITY_ROOT, ArmPhysics, Contact
from .sensors import ChannelTiming, FtDrift, SensorModel, StreamLatency
from .trajectory import SineTrajectory, random_sines, still

#: Log start on the F/T clock (2023-11-14T22:13:20Z), ns: realistic epoch stamps.
T0_NS = 1_700_000_000_000_000_000
#: Home poses of known robots (URDF robot name -> q, rad); others start from mid-range.
HOME: dict[str, tuple[float, ...]] = {
    "paper_arm": (np.pi / 6, -np.pi / 6, -np.pi / 4),
    "ur5e_like": (0.0, -1.2, 1.4, -1.8, -1.57, 0.0),
    "panda": (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
}
#: Largest angle between a simulated force and the inward normal, degrees.
MAX_PUSH_ANGLE_DEG = 50.0
#: Force sizes during the hold, N.
FORCE_RANGE_N = (30.0, 100.0)
#: The ambiguous scenario's contacts must change the joint torques by this much more on one
#: candidate link than on the other, N m (so the currents can tell them apart).
RESOLVABLE_TORQUE_NM = 1.5

MS = 1_000_000


@dataclass(frozen=True)
class Profile:
    """The collisions' sizes and timing: force during the hold (N), ramp and hold lengths (ms),
    and the sliding contacts' hold (ms). The draws are the same in number whatever the ranges, so
    a seed draws the same scenario shape under either profile. max_speed bounds Σ|a ω| of each
    joint's sines (the moving scenarios' fastest joint peaks at ~0.6-0.9 of it)."""

    force_n: tuple[float, float] = FORCE_RANGE_N
    ramp_ms: tuple[float, float] = (20.0, 50.0)
    hold_ms: tuple[float, float] = (100.0, 300.0)
    slide_hold_ms: tuple[float, float] = (250.0, 300.0)
    max_speed: float = 0.5


#: The kinematic mode's collisions (as the simulator always drew them).
KINEMATIC_PROFILE = Profile()
#: Closed loop: 25-90 N, 20 ms ramps, 100-300 ms holds, slides over 400 ms (issue 14's logs).
CLOSED_LOOP_PROFILE = Profile((25.0, 90.0), (20.0, 20.0), (100.0, 300.0), (400.0, 400.0), 0.9)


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
    control: ControlSettings = field(default_factory=ControlSettings)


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
    ramp_ms: tuple[float, float] = (20.0, 50.0),
) -> list[tuple[int, int, int, int]]:
    """(t_start, ramp_up, hold, ramp_down) ns of the contacts that fit, one per 1.2 s slot."""
    out: list[tuple[int, int, int, int]] = []
    k = 0
    while True:
        start_s = 0.8 + 1.2 * k + rng.uniform(0.0, 0.1)
        if start_s + 0.9 > duration_s:
            return out
        up = int(rng.uniform(*ramp_ms) * MS)
        hold = int(rng.uniform(*hold_ms) * MS)
        down = int(rng.uniform(*ramp_ms) * MS)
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
        if np.any(inside_link(arm, other, pts_o, margin=0.002)):
            return False
    return True


def _consistent_on_mesh(
    arm: Arm,
    physics: ArmPhysics,
    link: str,
    point: Array,
    d: Array,
    size: float,
    q: Array,
) -> bool:
    """A contact on a link with mesh geometry as a real push makes it, and as the wrench and the
    joint torques can tell it (q: the pose of the hold's middle; point, d in the link frame):

    - it is where the line of action first enters the link along the force (no entry of the same
      link before it: the pusher comes from outside; a re-entering line on a concave mesh would
      otherwise put the truth on the second of two equivalent points);
    - every other link whose surface the line enters loads the joints differently, by
      RESOLVABLE_TORQUE_NM or more (links rigidly joined, such as the UR5's 1 cm ee_link box
      inside wrist_3_link's mesh or the Panda's hand and a finger pushed across its slide, give the
      same wrench and the same joint torques: no measurement can tell them apart).
    """
    ahead = [
        e
        for e in line_entries(arm, link, np.eye(3), np.zeros(3), point, d)
        if (e.point - point) @ d < -1e-7
    ]
    if ahead:
        return False
    links = contact_links(arm)
    R, p = physics.link_poses(q[None], links)
    i_own = links.index(link)
    c_s, d_s = R[0, i_own] @ point + p[0, i_own], R[0, i_own] @ d
    zero = np.zeros((1, arm.n_joints))
    tau = None
    for i, other in enumerate(links):
        if other == link:
            continue
        entries = line_entries(arm, other, R[0, i], p[0, i], c_s, d_s)
        if not entries:
            continue
        if tau is None:
            f = Contact(link, point[None], (d * size)[None])
            tau = physics.compute(q[None], zero, zero, (f,)).tau
        for e in entries:
            fo = Contact(other, e.point[None], (R[0, i].T @ d_s * size)[None])
            to = physics.compute(q[None], zero, zero, (fo,)).tau
            if np.linalg.norm(tau - to) < RESOLVABLE_TORQUE_NM:
                return False
    return True


def _point_contacts(
    arm: Arm,
    physics: ArmPhysics,
    traj: SineTrajectory,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
) -> tuple[ContactSpec, ...]:
    links = contact_links(arm)
    if not links:
        raise ModelError(f"URDF '{arm.model.name}' has no <collision> primitives above the sensor.")
    order = list(rng.permutation(len(links)))
    out = []
    sched = _schedule(rng, duration_s, t0_ns, prof.hold_ms, prof.ramp_ms)
    meshy = any(has_meshes(arm, n) for n in links)  # (primitive-only arms keep their draws)
    for k, (start, up, hold, down) in enumerate(sched):
        link = links[order[k % len(links)]]
        q_mid, _, _ = traj(np.array([(start + up + hold / 2 - t0_ns) * 1e-9]))
        if meshy:
            # the link in turn, or the next one in the order where a consistent contact exists
            for step in range(len(links)):
                link = links[order[(k + step) % len(links)]]
                if _mimic_moved(arm, link):
                    continue
                got = _mesh_contact(arm, physics, link, q_mid[0], rng, prof)
                if got is not None:
                    break
            else:
                raise ModelError(f"no consistent contact found on URDF '{arm.model.name}'.")
            sp, d, size = got
        else:
            sp = _clear_point(arm, physics, link, q_mid[0], rng)
            d = push_direction(sp.normal, rng, MAX_PUSH_ANGLE_DEG)
            size = float(rng.uniform(*prof.force_n))
        out.append(ContactSpec(link, sp.point, sp.point, sp.normal, d, size, start, up, hold, down))
    return tuple(out)


def _clear_point(
    arm: Arm, physics: ArmPhysics, link: str, q: Array, rng: np.random.Generator
) -> SurfacePoint:
    """A surface point of `link` clear of the other links at pose q."""
    for _ in range(200):
        sp = sample_surface_point(arm, link, rng)
        if _clear_of_other_links(arm, physics, link, sp.point[None], q):
            return sp
    raise ModelError(
        f"no point of link '{link}' is clear of the other links at the simulated pose."
    )


def _mimic_moved(arm: Arm, link: str) -> bool:
    """Whether a joint that loads `link` is a URDF <mimic> joint or one that another mimics (the
    Panda's fingers): the closed loop integrates every joint independently, with no mimic
    constraint nor joint limits, so a push on such a link would slide it off as no gripper does."""
    if not arm.has_mimic:
        return False
    lead = {int(j) for j in arm.mimic_leader if j >= 0}
    cols = arm.joints_supporting(arm.link_names.index(link))
    return any(arm.mimic_leader[j] >= 0 or j in lead for j in cols)


#: Draws of a contact on a link of a mesh arm before the link is passed over.
MESH_TRIES = 60


def _mesh_contact(
    arm: Arm,
    physics: ArmPhysics,
    link: str,
    q: Array,
    rng: np.random.Generator,
    prof: Profile,
) -> tuple[SurfacePoint, Array, float] | None:
    """A contact (point, direction, size) on `link` of an arm with meshes that _consistent_on_mesh
    accepts, or None after MESH_TRIES draws (a link every line through which also enters a rigidly
    attached neighbour, such as the UR5's 1 cm ee_link box on wrist_3_link's flange)."""
    for _ in range(MESH_TRIES):
        sp = _clear_point(arm, physics, link, q, rng)
        d = push_direction(sp.normal, rng, MAX_PUSH_ANGLE_DEG)
        size = float(rng.uniform(*prof.force_n))
        if _consistent_on_mesh(arm, physics, link, sp.point, d, size, q):
            return sp, d, size
    return None


def _static(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
) -> Scenario:
    traj = still(home_pose(arm, rng, 0.2))
    return Scenario(
        "static",
        "the arm at rest; collisions on each link in turn",
        duration_s,
        t0_ns,
        traj,
        _point_contacts(arm, physics, traj, rng, duration_s, t0_ns, prof),
    )


def _moving(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
) -> Scenario:
    traj = random_sines(arm, home_pose(arm, rng, 0.2), rng, max_speed=prof.max_speed)
    return Scenario(
        "moving",
        f"smooth motion, joint speeds below {prof.max_speed:g} rad/s; collisions on each link",
        duration_s,
        t0_ns,
        traj,
        _point_contacts(arm, physics, traj, rng, duration_s, t0_ns, prof),
    )


def _async(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
) -> Scenario:
    traj = random_sines(arm, home_pose(arm, rng, 0.2), rng, max_speed=prof.max_speed)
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
        _point_contacts(arm, physics, traj, rng, duration_s, t0_ns, prof),
        sensors,
    )


def _no_collision(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
) -> Scenario:
    traj = random_sines(arm, home_pose(arm, rng, 0.2), rng)  # <= 0.5 rad/s (issue 14 must-show 5)
    return Scenario(
        "no-collision", "smooth motion only, nothing touches the arm", duration_s, t0_ns, traj, ()
    )


def _ambiguous(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
    moving: bool = False,
) -> Scenario:
    home = home_pose(arm, rng, 0.1)
    traj = random_sines(arm, home, rng, max_speed=prof.max_speed) if moving else still(home)
    links = contact_links(arm)
    if len(links) < 2:
        raise ModelError("the ambiguous scenario needs two links with collision primitives.")
    zero = np.zeros((1, arm.n_joints))
    meshy = any(has_meshes(arm, n) for n in links)  # (primitive-only arms keep their draws)
    out = []
    for start, up, hold, down in _schedule(rng, duration_s, t0_ns, prof.hold_ms, prof.ramp_ms):
        # the line is drawn through two links at the pose of the hold's middle
        q = traj(np.array([(start + up + hold / 2 - t0_ns) * 1e-9]))[0][0] if moving else traj.q0
        R, p = physics.link_poses(q[None], links)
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
            size = float(rng.uniform(*prof.force_n))
            f_a = Contact(links[ia], a.point[None], (R[0, ia].T @ d_s * size)[None])
            f_b = Contact(links[ib], entries[0].point[None], (R[0, ib].T @ d_s * size)[None])
            ta = physics.compute(q[None], zero, zero, (f_a,)).tau
            tb = physics.compute(q[None], zero, zero, (f_b,)).tau
            if np.linalg.norm(ta - tb) < RESOLVABLE_TORQUE_NM:
                continue
            if meshy and (
                _mimic_moved(arm, links[ia])
                or not _consistent_on_mesh(
                    arm, physics, links[ia], a.point, R[0, ia].T @ d_s, size, q
                )
            ):
                continue  # (as _point_contacts: every candidate resolvable, first entry)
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
        "ambiguous-moving" if moving else "ambiguous",
        (f"smooth motion below {prof.max_speed:g} rad/s" if moving else "the arm at rest")
        + "; each force's line of action enters a second link's surface, the currents tell which",
        duration_s,
        t0_ns,
        traj,
        tuple(out),
    )


def _ambiguous_moving(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
) -> Scenario:
    return _ambiguous(arm, physics, rng, duration_s, t0_ns, prof, moving=True)


def _sliding(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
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
    sched = _schedule(rng, duration_s, t0_ns, prof.slide_hold_ms, prof.ramp_ms)
    for start, up, hold, down in sched:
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
            size = float(rng.uniform(*prof.force_n))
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


def _impedance(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
) -> Scenario:
    traj = random_sines(arm, home_pose(arm, rng, 0.2), rng, max_speed=prof.max_speed)
    return Scenario(
        "impedance",
        "joint impedance control (a Franka's: K, D per joint, gravity and Coriolis compensated); "
        f"smooth motion below {prof.max_speed:g} rad/s; the arm yields by mm to cm",
        duration_s,
        t0_ns,
        traj,
        _point_contacts(arm, physics, traj, rng, duration_s, t0_ns, prof),
        control=ControlSettings(mode="impedance"),
    )


def _friction(
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float,
    t0_ns: int,
    prof: Profile,
) -> Scenario:
    traj = random_sines(arm, home_pose(arm, rng, 0.2), rng, max_speed=prof.max_speed)
    return Scenario(
        "friction",
        "moving under the servo with strong joint friction (3x Coulomb and viscous, ripple 30 % "
        "of Coulomb), none of it compensated; /joint_states effort is the motor-side torque",
        duration_s,
        t0_ns,
        traj,
        _point_contacts(arm, physics, traj, rng, duration_s, t0_ns, prof),
        control=ControlSettings(
            friction_scale=3.0, ripple_fraction=0.3, friction_compensation=0.0, effort="motor"
        ),
    )


Builder = Callable[[Arm, ArmPhysics, np.random.Generator, float, int, Profile], Scenario]


#: name -> (builder, default duration s)
def _field(name: str, description: str, **sensors: Any) -> Builder:
    """A moving scenario with field-recording sensor effects (sim/sensors.py) set."""

    def build(
        arm: Arm,
        physics: ArmPhysics,
        rng: np.random.Generator,
        duration_s: float,
        t0_ns: int,
        prof: Profile,
    ) -> Scenario:
        scen = _moving(arm, physics, rng, duration_s, t0_ns, prof)
        return replace(
            scen, name=name, description=description, sensors=replace(scen.sensors, **sensors)
        )

    return build


SCENARIOS: dict[str, tuple[Builder, float]] = {
    "static": (_static, 6.0),
    "moving": (_moving, 8.0),
    "async": (_async, 6.0),
    "no-collision": (_no_collision, 30.0),
    "ambiguous": (_ambiguous, 6.0),
    "ambiguous-moving": (_ambiguous_moving, 6.0),
    "sliding": (_sliding, 6.0),
    "impedance": (_impedance, 6.0),
    "friction": (_friction, 6.0),
    # field recordings: joint states stamped 8 ms late (currents 3 ms), 0.2 ms jitter; F/T drift
    "late-joints": (
        _field(
            "late-joints",
            "moving; joint stamps 8 ms late and currents 3 ms late, 0.2 ms jitter",
            joint_latency=StreamLatency(0.008, 0.0002),
            current_latency=StreamLatency(0.003, 0.0002),
        ),
        20.0,
    ),
    "field": (
        _field(
            "field",
            "moving; joint stamps 8 ms late (0.2 ms jitter) and the F/T "
            "offset drifting 3 N over 30 s plus a 1 N, 12 s sinusoid",
            joint_latency=StreamLatency(0.008, 0.0002),
            ft_extra_drift=FtDrift(0.1, 1.0, 12.0),
        ),
        20.0,
    ),
}
#: Scenarios whose own controller is not the default servo.
DEFAULT_MODE: dict[str, str] = {"impedance": "impedance"}


def build_scenario(
    name: str,
    arm: Arm,
    physics: ArmPhysics,
    rng: np.random.Generator,
    duration_s: float | None = None,
    t0_ns: int = T0_NS,
    closed_loop: bool = True,
) -> Scenario:
    """The named scenario for `arm`, drawn from `rng`; duration defaults per scenario.

    closed_loop picks the collisions' profile (CLOSED_LOOP_PROFILE, else KINEMATIC_PROFILE, the
    ranges the kinematic mode always drew from); the draws are the same either way.
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario '{name}'; choose one of {', '.join(SCENARIOS)}")
    builder, default = SCENARIOS[name]
    prof = CLOSED_LOOP_PROFILE if closed_loop else KINEMATIC_PROFILE
    dur = default if duration_s is None else float(duration_s)
    return builder(arm, physics, rng, dur, t0_ns, prof)
