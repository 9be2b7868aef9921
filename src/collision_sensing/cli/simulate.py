"""`cs simulate`: a synthetic log with known collisions, its truth CSV and its settings file."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from ..errors import ModelError
from .options import PackagePathOpt


class _Scenario(str, Enum):
    static = "static"
    moving = "moving"
    async_ = "async"
    no_collision = "no-collision"
    ambiguous = "ambiguous"
    ambiguous_moving = "ambiguous-moving"
    sliding = "sliding"
    impedance = "impedance"
    friction = "friction"
    late_joints = "late-joints"
    field = "field"


class _Control(str, Enum):
    servo = "servo"
    impedance = "impedance"
    kinematic = "kinematic"


class _Format(str, Enum):
    mcap = "mcap"
    bag = "bag"
    ros2 = "ros2"


def simulate(
    out: Annotated[
        Path,
        typer.Argument(
            help="Log to write: NAME.mcap, NAME.bag (ROS 1) or a "
            "ROS 2 bag directory NAME (format from the suffix or "
            "--format)."
        ),
    ],
    scenario: Annotated[
        _Scenario,
        typer.Option(
            help="static: at rest, hits on each link; moving: smooth motion <= 0.5 rad/s; async: "
            "moving, joints 125 Hz and currents 200 Hz offset and jittered, F/T drift; "
            "no-collision: motion only (30 s); ambiguous: lines of action entering two links "
            "(ambiguous-moving: while moving); sliding: contacts sliding along a link; impedance: "
            "moving under joint impedance control (e.g. --robot panda); friction: moving with "
            "strong uncompensated joint friction, motor-side effort; late-joints: moving, joint "
            "stamps 8 ms late and currents 3 ms (0.2 ms jitter); field: moving, joint stamps 8 ms "
            "late and the F/T offset drifting 3 N/30 s plus a 1 N 12 s sinusoid (20 s each)."
        ),
    ] = _Scenario.static,
    robot: Annotated[
        str,
        typer.Option(
            help="Built-in robot model: paper-arm, ur5e-like, panda (ignored with --urdf)."
        ),
    ] = "paper-arm",
    urdf: Annotated[
        Path | None,
        typer.Option(
            help="URDF file of the robot to simulate.",
            exists=True,
            dir_okay=False,
            show_default="none: the built-in --robot",
        ),
    ] = None,
    sensor_link: Annotated[
        str | None,
        typer.Option(
            help="URDF link of the F/T sensor's measuring frame (default: the built-in robot's; "
            "required with --urdf)."
        ),
    ] = None,
    seed: Annotated[
        int, typer.Option(help="Random seed: the same seed writes the same bytes.")
    ] = 0,
    fmt: Annotated[
        _Format | None,
        typer.Option(
            "--format",
            help="Log format.",
            show_default="from OUT's suffix; no suffix: ROS 2 bag",
        ),
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option(
            help="Length of the log, s.",
            min=1.0,
            show_default="the scenario's: 6-8 s, no-collision 30 s",
        ),
    ] = None,
    control: Annotated[
        _Control | None,
        typer.Option(
            help="How the arm is driven: servo (a stiff computed-torque position servo, the "
            "default), impedance (joint impedance with gravity and Coriolis compensation), or "
            "kinematic (the arm follows its trajectory whatever the contacts do). Closed loop, a "
            "contact moves the arm and the controller pushes back.",
            show_default="the scenario's",
        ),
    ] = None,
    joint_latency_ms: Annotated[
        float | None,
        typer.Option(
            help="Joint states stamped this late against the F/T stamps, ms (receipt "
            "stamping; negative: early).",
            show_default="the scenario's (0)",
        ),
    ] = None,
    joint_jitter_ms: Annotated[
        float, typer.Option(help="1-sigma jitter of the joint stamps' latency, ms.", min=0.0)
    ] = 0.0,
    current_latency_ms: Annotated[
        float | None,
        typer.Option(
            help="Motor currents stamped this late against the F/T stamps, ms.",
            show_default="the scenario's (0)",
        ),
    ] = None,
    current_jitter_ms: Annotated[
        float, typer.Option(help="1-sigma jitter of the current stamps' latency, ms.", min=0.0)
    ] = 0.0,
    drift_ramp: Annotated[
        float | None,
        typer.Option(
            help="F/T offset ramp, N/s (along (1,-1,1)/sqrt 3).", show_default="the scenario's (0)"
        ),
    ] = None,
    drift_sine: Annotated[
        float, typer.Option(help="F/T offset sinusoid amplitude, N (with --drift-period).")
    ] = 0.0,
    drift_period: Annotated[
        float, typer.Option(help="Period of the F/T offset sinusoid, s.", min=0.01)
    ] = 12.0,
    drift_step: Annotated[
        float, typer.Option(help="F/T offset step, N (at --drift-step-at).")
    ] = 0.0,
    drift_step_at: Annotated[
        float, typer.Option(help="When the F/T offset step happens, s after the start.")
    ] = 0.0,
    package_path: PackagePathOpt = None,
) -> None:
    """Simulate a log with known collisions: writes OUT, <stem>.truth.csv and <stem>.toml.

    Truth: the events CSV columns, as simulated. TOML: torque constants and noise (`--config`).
    A URDF with mesh collision geometry (package:// URIs) has its meshes resolved as `cs localize`
    does; the collisions are then drawn on the mesh surfaces.
    """
    from ..robots import BUILTIN, builtin_sensor_link, builtin_urdf
    from ..sim import simulate as run
    from ..sim import write_simulation
    from ..sim.simulate import state_path

    if urdf is not None:
        if sensor_link is None:
            raise typer.BadParameter("--sensor-link is required with --urdf.")
        try:
            text = urdf.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ModelError(f"{urdf}: cannot read URDF: {err}.") from None
        link = sensor_link
        urdf_path: str | None = str(urdf)
    else:
        if robot not in BUILTIN:
            raise typer.BadParameter(f"unknown robot '{robot}'; built-in: {', '.join(BUILTIN)}.")
        text, link = builtin_urdf(robot), sensor_link or builtin_sensor_link(robot)
        urdf_path = None
    sim = run(
        scenario.value,
        urdf=text,
        sensor_link=link,
        seed=seed,
        duration_s=duration,
        control=None if control is None else control.value,
        sensors=_sensor_options(
            joint_latency_ms,
            joint_jitter_ms,
            current_latency_ms,
            current_jitter_ms,
            drift_ramp,
            drift_sine,
            drift_period,
            drift_step,
            drift_step_at,
        ),
        package_paths=tuple(str(p) for p in package_path or ()),
        urdf_path=urdf_path,
    )
    from ..app.options import counted
    from ..app.process import ensure_folders

    for note in ensure_folders([out]):
        typer.echo(f"note: {note}")
    log, truth, toml = write_simulation(sim, out, None if fmt is None else fmt.value)
    n = len(sim.truth)
    typer.echo(
        f"wrote {log} ({sim.scenario.name}, {sim.scenario.duration_s:g} s, "
        f"{counted(n, 'collision')}, seed {seed})"
    )
    typer.echo(f"wrote {truth}")
    typer.echo(f"wrote {toml}")
    state = state_path(log)
    if state.exists():
        typer.echo(f"wrote {state}")


def _sensor_options(
    j_ms: float | None,
    j_jit: float,
    c_ms: float | None,
    c_jit: float,
    ramp: float | None,
    sine: float,
    period: float,
    step: float,
    step_at: float,
) -> dict[str, object]:
    """SensorModel fields from the latency and drift options (only those given)."""
    from ..sim.sensors import FtDrift, StreamLatency

    out: dict[str, object] = {}
    if j_ms is not None or j_jit:
        out["joint_latency"] = StreamLatency((j_ms or 0.0) * 1e-3, j_jit * 1e-3)
    if c_ms is not None or c_jit:
        out["current_latency"] = StreamLatency((c_ms or 0.0) * 1e-3, c_jit * 1e-3)
    if ramp is not None or sine or step:
        out["ft_extra_drift"] = FtDrift(ramp or 0.0, sine, period, step, step_at)
    return out
