"""Run a scenario: exact physics at every channel's instants, then the sensors' noise, offset and
drift; the truth as events; and the files (log, `<stem>.truth.csv`, `<stem>.toml` settings).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.model import Arm, build_arm
from ..core.types import EVENT_COLUMNS, Array, Event, Recording
from ..core.urdf import load_urdf
from ..io.tables import seconds_str
from .closedloop import ClosedLoop, ClosedLoopResult
from .control import ControlSettings, resolve
from .geometry import contact_links, line_entries
from .physics import ArmPhysics, PhysicsResult
from .scenarios import DEFAULT_MODE, T0_NS, Scenario, build_scenario
from .sensors import quantize, signed_sizes

#: Columns the truth CSV has after EVENT_COLUMNS: the first two as in `cs localize`'s events CSV
#: (direction_std_deg, 0 here; candidates: the other links whose surface the true line of action
#: enters, ';'-separated), then the hold's exact limits (s) and how far the contact slid (mm).
TRUTH_EXTRA_COLUMNS: tuple[str, ...] = (
    "direction_std_deg", "candidates", "t_hold_start", "t_hold_end", "slide_mm"
)  # fmt: skip

#: Log formats by name (the CLI's --format) -> the io writer's format name.
FORMATS: dict[str, str] = {"mcap": "mcap", "bag": "ros1", "ros1": "ros1", "ros2": "ros2"}


@dataclass(frozen=True, eq=False)
class TruthEvent:
    """One simulated collision as the events CSV states it, plus the hold's limits and the slide."""

    event: Event
    t_hold_start_ns: int
    t_hold_end_ns: int
    slide_mm: float


@dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated log and everything known about it.

    recording: what the log holds (noisy, offset). wrench_clean (T, 6): the exact wrench on the
    sensor at the F/T stamps (no noise, offset or drift); wrench_contact (T, 6): its contact part
    (p, c × p). ft_offset (6,) and ft_drift_per_s (6,): offset(t) = ft_offset + drift · (t - t0).
    q, qd, qdd (T, n): the exact joint state at the F/T stamps (closed loop: the integrated motion,
    q̈ from the equations of motion there). tau_current (Tc, n) N m: the exact motor torques at the
    current stamps. torque_constants: joint -> N m/A. Closed loop only (None in kinematic mode):
    tau_link, tau_motor (T, n) N m: link-side joint torque and commanded motor torque at the F/T
    stamps; effort_clean (Tj, n): the exact `/joint_states` effort at the joint stamps; closed:
    the integrator's full result (every stream, and the per-step record when asked for).
    """

    scenario: Scenario
    seed: int
    arm: Arm
    recording: Recording
    truth: tuple[TruthEvent, ...]
    wrench_clean: Array
    wrench_contact: Array
    ft_offset: Array
    ft_drift_per_s: Array
    q: Array
    qd: Array
    qdd: Array
    tau_current: Array
    torque_constants: dict[str, float] = field(default_factory=dict)
    tau_link: Array | None = None
    tau_motor: Array | None = None
    effort_clean: Array | None = None
    closed: ClosedLoopResult | None = None


def simulate(
    scenario: str = "static",
    *,
    urdf: str,
    sensor_link: str,
    seed: int = 0,
    duration_s: float | None = None,
    t0_ns: int = T0_NS,
    with_noise: bool = True,
    control: str | ControlSettings | None = None,
    record_grid: bool = False,
    sensors: dict[str, Any] | None = None,
    package_paths: tuple[str, ...] = (),
    urdf_path: str | None = None,
) -> Simulation:
    """Simulate the named scenario for the arm above `sensor_link` in the URDF text `urdf`.

    Every random draw comes from one generator seeded with `seed`, in a fixed order: same arguments,
    same arrays. `with_noise` False leaves out noise, offset and drift (for tests). `control`: a
    mode name ("servo", "impedance", "kinematic") replacing the scenario's own controller mode, or
    full ControlSettings; None keeps the scenario's (closed loop, servo, unless the scenario says
    otherwise). record_grid keeps the integrator's per-step record (closed loop; for tests).
    sensors: SensorModel fields replacing the scenario's (e.g. joint_latency, ft_extra_drift).
    Mesh collision geometry (package:// URIs) is resolved as `cs localize` does (io.meshes):
    package_paths (--package-path), ROS_PACKAGE_PATH, AMENT_PREFIX_PATH, then urdf_path's folder
    and its parents; the contacts are then sampled on the meshes (sim/geometry.py).
    """
    rng = np.random.default_rng(seed)
    model = load_urdf(urdf)
    if model.mesh_primitives():
        from ..io.meshes import PackageLookup, resolve_meshes

        lookup = PackageLookup.from_env(package_paths, (), urdf_path)
        model = resolve_meshes(model, lookup, origin=urdf_path or "URDF")
    arm = build_arm(model, sensor_link)
    if isinstance(control, str):
        mode = control
    elif control is not None:
        mode = control.mode
    else:
        mode = DEFAULT_MODE.get(scenario, "servo")
    closed = mode != "kinematic"
    scen0 = build_scenario(scenario, arm, ArmPhysics(arm, urdf), rng, duration_s, t0_ns, closed)
    if isinstance(control, str):
        scen0 = replace(scen0, control=scen0.control.with_mode(control))
    elif control is not None:
        scen0 = replace(scen0, control=control)
    if sensors:
        scen0 = replace(scen0, sensors=replace(scen0.sensors, **sensors))
    return run_scenario(
        scen0, arm, urdf, rng, seed=seed, with_noise=with_noise, record_grid=record_grid
    )


def run_scenario(
    scen: Scenario,
    arm: Arm,
    urdf: str,
    rng: np.random.Generator,
    *,
    seed: int = 0,
    with_noise: bool = True,
    record_grid: bool = False,
) -> Simulation:
    """Simulate a built scenario (see `simulate`)."""
    physics = ArmPhysics(arm, urdf, scen.gravity_root)
    sm = scen.sensors
    t_ft = sm.ft.stamps(scen.t0_ns, scen.duration_s, rng)
    t_j = sm.joints.stamps(scen.t0_ns, scen.duration_s, rng)
    t_c = sm.currents.stamps(scen.t0_ns, scen.duration_s, rng)

    def state(t_ns: Array) -> tuple[Array, Array, Array]:
        return scen.trajectory((t_ns - scen.t0_ns) * 1e-9)

    closed: ClosedLoopResult | None = None
    if scen.control.closed_loop:
        # The controller's feedback noise comes from its own generator (seeded from rng), so that
        # the draws below keep the kinematic mode's order.
        ctrl_rng = np.random.default_rng(int(rng.integers(2**63)))
        cl = ClosedLoop(arm, urdf, resolve(scen.control, arm), scen.gravity_root)
        closed = cl.run(
            scen.trajectory, scen.contacts, scen.t0_ns, t_ft, t_j, t_c, ctrl_rng, record_grid
        )
        q, qd, qdd = closed.ft.q, closed.ft.qd, closed.ft.qdd
        ft = PhysicsResult(
            closed.wrench, closed.ft.tau_motor, closed.points, closed.forces, closed.starts
        )
        contact_w = _contact_wrench(t_ft.shape[0], closed.points, closed.forces, closed.starts)
    else:
        q, qd, qdd = state(t_ft)
        free = physics.compute(q, qd, qdd)
        ft = physics.compute(q, qd, qdd, tuple(c.sampled(t_ft) for c in scen.contacts), free=free)
        contact_w = ft.wrench_on_sensor - free.wrench_on_sensor
    n = arm.n_joints
    kt_lo, kt_hi = sm.torque_constant_nm_per_a
    kt = rng.uniform(kt_lo, kt_hi, size=n)
    offset = np.concatenate(
        [signed_sizes(rng, sm.ft_offset_force_n, 3), signed_sizes(rng, sm.ft_offset_torque_nm, 3)]
    )
    drift = np.concatenate(
        [
            signed_sizes(rng, sm.ft_drift_force_n_per_s, 3),
            signed_sizes(rng, sm.ft_drift_torque_nm_per_s, 3),
        ]
    )
    ft_noise = rng.normal(size=(t_ft.shape[0], 6)) * sm.ft_sigma
    if closed is not None:
        qj, qdj = closed.joints.q, closed.joints.qd
    else:
        qj, qdj, _ = state(t_j)
    qj_noise = rng.normal(size=qj.shape) * sm.joint_position_sigma_rad
    qdj_noise = rng.normal(size=qj.shape) * sm.joint_velocity_sigma_rad_s
    if closed is not None:
        tau_c = closed.currents.tau_motor
    else:
        qc, qdc, qddc = state(t_c)
        tau_c = physics.compute(qc, qdc, qddc, tuple(c.sampled(t_c) for c in scen.contacts)).tau
    cur_noise = rng.normal(size=tau_c.shape) * sm.current_sigma_a
    effort_clean: Array | None = None
    effort: Array | None = None
    if closed is not None:
        side = scen.control.effort
        effort_clean = closed.joints.tau_link if side == "link" else closed.joints.tau_motor
        effort = effort_clean + rng.normal(size=qj.shape) * scen.control.effort_sigma_nm
        if not with_noise:
            effort = effort_clean.copy()
    if not with_noise:
        offset[:] = 0.0
        drift[:] = 0.0
        ft_noise[:] = 0.0
        qj_noise[:] = 0.0
        qdj_noise[:] = 0.0
        cur_noise[:] = 0.0
    elapsed = ((t_ft - scen.t0_ns) * 1e-9)[:, None]
    wrench = ft.wrench_on_sensor + offset + drift * elapsed + ft_noise
    if with_noise and sm.ft_extra_drift.active:
        wrench = wrench + sm.ft_extra_drift.wrench(elapsed[:, 0])
    position, velocity, current = qj + qj_noise, qdj + qdj_noise, tau_c / kt + cur_noise
    if with_noise:
        res = np.array([sm.ft_force_resolution_n] * 3 + [sm.ft_torque_resolution_nm] * 3)
        wrench = quantize(wrench, res)
        position = quantize(position, sm.joint_position_resolution_rad)
        velocity = quantize(velocity, sm.joint_velocity_resolution_rad_s)
        current = quantize(current, sm.current_resolution_a)
        if effort is not None:
            effort = quantize(effort, sm.current_resolution_a)
    rec = Recording(
        ft_t_ns=t_ft,
        wrench=wrench,
        ft_frame=arm.sensor_link,
        # stamps late by the streams' latencies (a generator of its own: other draws unchanged)
        joint_t_ns=sm.joint_latency.stamp(t_j, np.random.default_rng([seed, 15, 1])),
        joint_names=arm.joint_names,
        joint_position=position,
        joint_velocity=velocity,
        joint_effort=effort,
        current_t_ns=sm.current_latency.stamp(t_c, np.random.default_rng([seed, 15, 2])),
        current_names=arm.joint_names,
        current=current,
        urdf=urdf,
        source=f"cs simulate --scenario {scen.name} --seed {seed}"
        + ("" if closed is None else f" --control {scen.control.mode}"),
    )
    truth = _truth(scen, arm, physics, t_ft, q, ft)
    return Simulation(
        scenario=scen,
        seed=seed,
        arm=arm,
        recording=rec,
        truth=truth,
        wrench_clean=ft.wrench_on_sensor,
        wrench_contact=contact_w,
        ft_offset=offset,
        ft_drift_per_s=drift,
        q=q,
        qd=qd,
        qdd=qdd,
        tau_current=tau_c,
        torque_constants={name: float(k) for name, k in zip(arm.joint_names, kt, strict=True)},
        tau_link=None if closed is None else closed.ft.tau_link,
        tau_motor=None if closed is None else closed.ft.tau_motor,
        effort_clean=effort_clean,
        closed=closed,
    )


def _contact_wrench(
    n_t: int, points: tuple[Array, ...], forces: tuple[Array, ...], starts: tuple[int, ...]
) -> Array:
    """The contact wrench (p, c × p) summed over the contacts, (T, 6) in S."""
    out = np.zeros((n_t, 6))
    for c, f, i0 in zip(points, forces, starts, strict=True):
        out[i0 : i0 + len(c), :3] += f
        out[i0 : i0 + len(c), 3:] += np.cross(c, f)
    return out


def _truth(
    scen: Scenario, arm: Arm, physics: ArmPhysics, t_ft: Array, q: Array, ft: PhysicsResult
) -> tuple[TruthEvent, ...]:
    out = []
    links = contact_links(arm)
    for k, c in enumerate(scen.contacts):
        i0, i1 = c.window(t_ft)
        if i1 == i0:
            continue
        # The stamp nearest the middle of the hold (the first of two as near): by bisection, as
        # argmin |t - t_mid| over the whole log would cost O(T) per contact.
        j = int(np.searchsorted(t_ft, c.t_mid_hold_ns))
        lo = max(j - 1, 0)
        i_peak = lo + int(np.argmin(np.abs(t_ft[lo : j + 1] - c.t_mid_hold_ns)))
        point = ft.point_at(k, i_peak)
        force = ft.force_at(k, i_peak)
        R, p = physics.link_poses(q[i_peak][None], [c.link, *links])
        normal = R[0, 0] @ c.normal
        cands = [
            other
            for i, other in enumerate(links, start=1)
            if other != c.link and line_entries(arm, other, R[0, i], p[0, i], point, force)
        ]
        ev = Event(
            event=k + 1,
            log="",
            t_onset_ns=int(t_ft[i0]),
            t_end_ns=int(t_ft[i1 - 1]),
            t_peak_ns=int(t_ft[i_peak]),
            link=c.link,
            frame=arm.sensor_link,
            point=_tup(point),
            force=_tup(force),
            normal=_tup(normal),
            link_point=_tup(c.point(t_ft[i_peak : i_peak + 1])[0]),
            point_std_mm=0.0,
            ambiguous=bool(cands),
            direction_std_deg=0.0,
            candidates=tuple(cands),
        )
        out.append(TruthEvent(ev, c.t_hold_start_ns, c.t_hold_end_ns, c.slide_m * 1000.0))
    return tuple(out)


def _tup(v: Array) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _num(x: float) -> str:
    """Exact text of a float computed without transcendental functions (same on every CPU)."""
    return repr(float(x))


#: Significant digits of the physics values in the truth CSV: far beyond any estimate's accuracy,
#: and short enough that last-bit differences between CPUs' sin/cos/BLAS never show in the text.
TRUTH_DIGITS = 10


def _sig(x: float) -> str:
    text = f"{float(x):.{TRUTH_DIGITS}g}"
    return "0" if text == "-0" else text


def truth_csv_text(sim: Simulation, log_name: str) -> str:
    """The truth CSV: EVENT_COLUMNS then TRUTH_EXTRA_COLUMNS, one row per collision."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow((*EVENT_COLUMNS, *TRUTH_EXTRA_COLUMNS))
    for te in sim.truth:
        e = te.event
        w.writerow(
            (
                e.event,
                log_name,
                seconds_str(e.t_onset_ns),
                seconds_str(e.t_end_ns),
                seconds_str(e.t_peak_ns),
                e.link,
                e.frame,
                *map(_sig, e.point),
                *map(_sig, e.force),
                _sig(e.force_norm),
                *map(_sig, e.normal),
                *map(_sig, e.link_point),
                _sig(e.point_std_mm),
                "true" if e.ambiguous else "false",
                _sig(e.direction_std_deg),
                ";".join(e.candidates),
                seconds_str(te.t_hold_start_ns),
                seconds_str(te.t_hold_end_ns),
                _sig(te.slide_mm),
            )
        )
    return buf.getvalue()


def settings_toml_text(sim: Simulation, log_name: str) -> str:
    """The settings file for processing the log with cs (`--config`), plus what was simulated.

    [torque_constants] joint -> N m at the joint per A of motor current; [noise] 1-sigma levels;
    [simulation] is information only.
    """
    sm = sim.scenario.sensors
    lines = [
        f"# cs settings for {log_name}: written by `cs simulate` (scenario {sim.scenario.name}, "
        f"seed {sim.seed}).",
        "",
        "[torque_constants]  # joint -> N m at the joint per A of motor current",
        *(f'"{k}" = {_num(v)}' for k, v in sim.torque_constants.items()),
        "",
        "[noise]  # 1-sigma, per axis",
        f"ft_force_n = {_num(sm.ft_force_sigma_n)}",
        f"ft_torque_nm = {_num(sm.ft_torque_sigma_nm)}",
        f"current_a = {_num(sm.current_sigma_a)}",
        f"joint_position_rad = {_num(sm.joint_position_sigma_rad)}",
        f"joint_velocity_rad_s = {_num(sm.joint_velocity_sigma_rad_s)}",
        "",
        "[simulation]  # what the simulator did; information only",
        f'scenario = "{sim.scenario.name}"',
        f"seed = {sim.seed}",
        f'robot = "{sim.arm.model.name}"',
        f'sensor_link = "{sim.arm.sensor_link}"',
        f"duration_s = {_num(sim.scenario.duration_s)}",
        f"t0_ns = {sim.scenario.t0_ns}",
        f"ft_offset = [{', '.join(map(_num, sim.ft_offset))}]  # N, N m, on the sensor, at t0",
        f"ft_drift_per_s = [{', '.join(map(_num, sim.ft_drift_per_s))}]",
        f"gravity_root = [{', '.join(map(_num, sim.scenario.gravity_root))}]",
    ]
    lines.append(
        "resolution = [" + ", ".join(map(_num, (
            sm.ft_force_resolution_n, sm.ft_torque_resolution_nm, sm.joint_position_resolution_rad,
            sm.joint_velocity_resolution_rad_s, sm.current_resolution_a))) + "]  "
        "# logged values rounded to: F/T N, N m; joint rad, rad/s; current A"
    )  # fmt: skip
    for role, ch in (("ft", sm.ft), ("joints", sm.joints), ("currents", sm.currents)):
        lines.append(f"{role}_rate_hz = {_num(ch.rate_hz)}")
        lines.append(f"{role}_offset_s = {_num(ch.offset_s)}")
        lines.append(f"{role}_jitter_s = {_num(ch.jitter_s)}")
    for role, lat in (("joints", sm.joint_latency), ("currents", sm.current_latency)):
        if lat.latency_s or lat.jitter_s:  # stamps late against the F/T stamps
            lines.append(f"{role}_latency_s = {_num(lat.latency_s)}")
            lines.append(f"{role}_latency_jitter_s = {_num(lat.jitter_s)}")
    dr = sm.ft_extra_drift
    if dr.active:
        lines.append(
            f"ft_drift = {{ ramp_n_per_s = {_num(dr.ramp_n_per_s)}, sine_n = {_num(dr.sine_n)}, "
            f"sine_period_s = {_num(dr.sine_period_s)}, step_n = {_num(dr.step_n)}, "
            f"step_at_s = {_num(dr.step_at_s)} }}  # along (1, -1, 1)/sqrt(3) N, 0.03 of it N m"
        )
    cs = sim.scenario.control
    if cs.closed_loop:  # (kinematic mode: the file stays as it always was)
        drive = resolve(cs, sim.arm)

        def vec(a: Array) -> str:
            return "[" + ", ".join(map(_num, a)) + "]"

        lines += [
            f'control = "{cs.mode}"  # the arm reacts: {cs.mode} at '
            f"{_num(cs.controller_hz)} Hz, RK4 steps of {_num(cs.step_s * 1e3)} ms",
            f"servo_bandwidth_rad_s = {_num(cs.bandwidth_rad_s)}",
            f"impedance_stiffness = {vec(drive.stiffness)}  # N m/rad",
            f"impedance_damping = {vec(drive.damping)}  # N m s/rad",
            f"rotor_inertia = {vec(drive.rotor_inertia)}  # kg m², reflected: in currents, not F/T",
            f"friction_coulomb = {vec(drive.coulomb)}  # N m, tanh(q̇ / {_num(cs.stribeck_rad_s)})",
            f"friction_viscous = {vec(drive.viscous)}  # N m s/rad",
            f"friction_ripple = {vec(drive.ripple)}  # N m, sin({_num(cs.ripple_cycles)} q + phase)",
            f"friction_compensation = {_num(cs.friction_compensation)}",
            f"feedback_noise = [{_num(cs.feedback_position_sigma_rad)}, "
            f"{_num(cs.feedback_velocity_sigma_rad_s)}]  # rad, rad/s, in the controller",
            f'effort = "{cs.effort}"  # /joint_states effort: link- or motor-side torque',
            f"effort_sigma_nm = {_num(cs.effort_sigma_nm)}",
            "",
            "[joints]  # the logged /joint_states effort is this side's torque",
            f'effort = "{cs.effort}"',
        ]
    return "\n".join(lines) + "\n"


def state_path(out: Path) -> Path:
    """The true-state file beside a log: `<stem>.state.npz` (closed loop only)."""
    stem = out.name if out.suffix == "" else out.stem
    return out.with_name(f"{stem}.state.npz")


def state_arrays(sim: Simulation) -> dict[str, Array]:
    """The exact arm state at the F/T stamps (closed loop): t_ns, q, qd, qdd (the true q̈),
    tau_link, tau_motor (N m), wrench_contact (N, N m in S), and the joint stamps' true q, q̇,
    effort."""
    assert sim.closed is not None and sim.tau_link is not None and sim.tau_motor is not None
    r = sim.recording
    return {
        "t_ns": r.ft_t_ns,
        "q": sim.q,
        "qd": sim.qd,
        "qdd": sim.qdd,
        "tau_link": sim.tau_link,
        "tau_motor": sim.tau_motor,
        "wrench_clean": sim.wrench_clean,
        "wrench_contact": sim.wrench_contact,
        "joint_t_ns": r.joint_t_ns,
        "joint_q": sim.closed.joints.q,
        "joint_qd": sim.closed.joints.qd,
        "joint_effort": sim.effort_clean if sim.effort_clean is not None else np.zeros(0),
        "joint_names": np.array(sim.arm.joint_names),
    }


def companion_paths(out: Path) -> tuple[Path, Path]:
    """(truth CSV, settings TOML) beside a log `out`: `<stem>.truth.csv`, `<stem>.toml`."""
    stem = out.name if out.suffix == "" else out.stem
    return out.with_name(f"{stem}.truth.csv"), out.with_name(f"{stem}.toml")


def format_for(out: Path, fmt: str | None) -> str:
    """The io writer's format for a path: `fmt` if given, else from the suffix (.mcap, .bag; a
    suffix-less path is a ROS 2 bag directory)."""
    if fmt is not None:
        return FORMATS[fmt]
    if out.suffix == ".mcap":
        return "mcap"
    if out.suffix == ".bag":
        return "ros1"
    return "ros2"


def write_simulation(sim: Simulation, out: Path, fmt: str | None = None) -> tuple[Path, Path, Path]:
    """Write the log (MCAP, ROS 1 bag or ROS 2 bag directory), its truth CSV and its settings TOML.

    Returns (log, truth, settings) paths.
    """
    from ..io.atomic import write_bytes, write_text  # the writers live in io; sim only uses them
    from ..io.logwrite import write_log

    out = Path(out)
    fmt_io = format_for(out, fmt)
    truth_path, toml_path = companion_paths(out)
    r = sim.recording
    write_log(
        out,
        fmt_io,
        ft_t_ns=r.ft_t_ns,
        wrench=r.wrench,
        ft_frame=r.ft_frame,
        joint_t_ns=r.joint_t_ns,
        joint_names=r.joint_names,
        joint_position=r.joint_position,
        joint_velocity=r.joint_velocity,
        joint_effort=r.joint_effort,
        current_t_ns=r.current_t_ns,
        current_names=r.current_names,
        current=r.current,
        urdf=r.urdf,
    )
    write_text(truth_path, truth_csv_text(sim, out.name))
    write_text(toml_path, settings_toml_text(sim, out.name))
    if sim.closed is not None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **state_arrays(sim))  # type: ignore[arg-type]
        write_bytes(state_path(out), buf.getvalue())
    return out, truth_path, toml_path
