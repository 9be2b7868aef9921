"""`cs localize` and `cs export`: one log through the pipeline, events as a table, outputs written."""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from ..core.types import Event, Result
from ..errors import ConfigError
from ..robots import BUILTIN
from .app import app

LogArg = Annotated[Path, typer.Argument(help="Log: .mcap, ROS 1 .bag, ROS 2 bag directory or .db3.")]
UrdfOpt = Annotated[Path | None, typer.Option("--urdf", help="Robot model (URDF file); default: "
                                              "the log's /robot_description.")]
RobotOpt = Annotated[str | None, typer.Option("--robot", help="A built-in robot model: "
                                              + ", ".join(BUILTIN) + ".")]
ConfigOpt = Annotated[Path | None, typer.Option(
    "--config", help="Settings file (TOML): torque constants, noise levels, filters, thresholds, "
    "gravity, wrench sign. See the README's 'Settings' section for a documented example.")]
FtOpt = Annotated[str | None, typer.Option("--ft-topic", help="F/T topic (WrenchStamped).")]
JointOpt = Annotated[str | None, typer.Option("--joint-topic", help="Joint-state topic.")]
CurrentOpt = Annotated[str | None, typer.Option(
    "--current-topic", help="Motor-current topic (JointState, current in effort).")]
SolverOpt = Annotated[str | None, typer.Option(
    "--solver", help="Localisation solver: wls (weighted least squares, default) or paper (the "
    "paper's compatibility solution).")]
SignOpt = Annotated[float | None, typer.Option(
    "--wrench-sign", help="-1 for sensors that publish the wrench on the robot instead of on the "
    "sensor.")]
CalibrationOpt = Annotated[Path | None, typer.Option(
    "--calibration", help="Inertial calibration from `cs calibrate` (refused for another URDF).")]
AutoCalOpt = Annotated[bool, typer.Option(
    "--auto-calibrate", help="Fit the arm's inertial parameters on this log's contact-free "
    "samples first, when they excite the arm enough (says so when they do not).")]
GravityOpt = Annotated[str | None, typer.Option(
    "--gravity", help="Gravity in the URDF root frame, m/s², as 'x,y,z' (default 0,0,-9.81).")]


def _options(urdf: Path | None, robot: str | None, config: Path | None, ft_topic: str | None,
             joint_topic: str | None, current_topic: str | None, solver: str | None,
             wrench_sign: float | None, gravity: str | None):  # type: ignore[no-untyped-def]
    from ..app.process import Options

    if urdf is not None and robot is not None:
        raise typer.BadParameter("give --urdf or --robot, not both")
    if solver is not None and solver not in ("wls", "paper"):
        raise typer.BadParameter(f"--solver must be wls or paper, not '{solver}'")
    g = None
    if gravity is not None:
        try:
            g = tuple(float(v) for v in gravity.split(","))
        except ValueError:
            g = ()
        if len(g) != 3:
            raise ConfigError(f"--gravity '{gravity}' needs three numbers 'x,y,z' in m/s².")
    return Options(urdf=None if urdf is None else str(urdf), robot=robot,
                   config=None if config is None else str(config), ft_topic=ft_topic,
                   joint_topic=joint_topic, current_topic=current_topic, solver=solver,
                   wrench_sign=wrench_sign, gravity=g)  # type: ignore[arg-type]


@contextmanager
def phase_progress(label: str, quiet: bool = False) -> Iterator:  # type: ignore[type-arg]
    """A spinner naming the current phase, on a terminal only."""
    if quiet or not sys.stderr.isatty():
        yield lambda _phase: None
        return
    with Progress(SpinnerColumn(), TextColumn("[bold]{task.description}"), TimeElapsedColumn(),
                  console=Console(stderr=True), transient=True) as prog:
        task = prog.add_task(label, total=None)
        yield lambda phase: prog.update(task, description=f"{label}: {phase}")


#: Events printed by default: a table of hundreds scrolls past unread (and Rich takes seconds to
#: lay it out); the CSV and the annotated MCAP hold them all.
MAX_ROWS = 50


def events_table(res: Result | Sequence[Event], title: str, max_rows: int = 0) -> Table:
    """The events (of a Result, or as they are) as a Rich table (the first max_rows; 0: all)."""
    events = res.events if isinstance(res, Result) else list(res)
    t = Table(title=title, title_justify="left")
    for col, just in (("#", "right"), ("onset [s]", "right"), ("dur [ms]", "right"),
                      ("link", "left"), ("point in sensor frame [mm]", "right"),
                      ("force [N]", "right"), ("|F| [N]", "right"), ("±mm", "right"),
                      ("ambiguous", "left")):
        t.add_column(col, justify=just)  # type: ignore[arg-type]
    for e in events[: max_rows or None]:
        t.add_row(str(e.event), f"{e.t_onset_ns * 1e-9:.3f}",
                  f"{(e.t_end_ns - e.t_onset_ns) * 1e-6:.0f}", e.link,
                  " ".join(f"{v * 1e3:7.1f}" for v in e.point),
                  " ".join(f"{v:6.1f}" for v in e.force), f"{e.force_norm:.1f}",
                  f"{e.point_std_mm:.2f}",
                  ("yes: " + ", ".join(e.candidates)) if e.ambiguous else "no")
    return t


@app.command()
def localize(
    log: LogArg,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Annotated MCAP to write "
                                                "(default: LOG_STEM.annotated.mcap beside LOG).")] = None,
    csv: Annotated[Path | None, typer.Option("--csv", help="Also write the events CSV here.")] = None,
    urdf: UrdfOpt = None,
    robot: RobotOpt = None,
    config: ConfigOpt = None,
    ft_topic: FtOpt = None,
    joint_topic: JointOpt = None,
    current_topic: CurrentOpt = None,
    solver: SolverOpt = None,
    wrench_sign: SignOpt = None,
    gravity: GravityOpt = None,
    calibration: CalibrationOpt = None,
    auto_calibrate: AutoCalOpt = False,
    no_mcap: Annotated[bool, typer.Option("--no-mcap", help="Do not write the annotated MCAP.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only errors.")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Also print the time taken "
                                          "by each phase.")] = False,
    plots: Annotated[Path | None, typer.Option(
        "--plots", help="Write pictures into this folder: LOG_STEM.timeline.png and "
        "LOG_STEM.event<k>.png per event (needs matplotlib, extra 'plot').")] = None,
    rows: Annotated[int, typer.Option("--rows", min=0, help="Print at most this many events "
                                      "(0: all); the CSV and the MCAP hold them all.")] = MAX_ROWS,
) -> None:
    """Find, isolate and localise the collisions in LOG; print them, write the annotated MCAP
    (and the events CSV with --csv)."""
    from ..app.process import analyse, default_output, write_outputs

    if plots is not None:
        from ..app.plots import require_matplotlib

        require_matplotlib()

    opts = _options(urdf, robot, config, ft_topic, joint_topic, current_topic, solver,
                    wrench_sign, gravity)
    if calibration is not None and auto_calibrate:
        raise typer.BadParameter("give --calibration or --auto-calibrate, not both")
    opts = replace(opts, calibration=None if calibration is None else str(calibration),
                   auto_calibrate=auto_calibrate)
    out = output or default_output(log)
    with phase_progress(f"{log.name}", quiet) as say:
        rec, res = analyse(log, opts, say)
        say("write")
        written = write_outputs(log, res, out=out, events_csv=csv, annotate=not no_mcap,
                                opts=opts)
        if plots is not None:
            from ..app.batch import log_stem
            from ..app.plots import write_plots

            say("plot")
            written += write_plots(res, plots, log_stem(log))
    if quiet:
        return
    console = Console(highlight=False, width=None if sys.stdout.isatty() else 140)
    for note in res.notes:
        if note not in rec.notes:  # the reader's notes were already shown as warnings
            console.print(f"note: {note}", markup=False)
    n = len(res.events)
    console.print(events_table(res, f"{log.name}: {n} collision{'s' if n != 1 else ''} "
                               f"({res.aligned.t_ns.size} F/T samples, "
                               f"{(res.aligned.t_ns[-1] - res.aligned.t_ns[0]) * 1e-9:.1f} s)",
                               rows))
    if rows and n > rows:
        console.print(f"... and {n - rows} more (--rows 0 prints them all; every event is in "
                      f"{'the --csv file and ' if csv else ''}the annotated MCAP"
                      f"{'' if not no_mcap else ' (not written: --no-mcap)'}).", markup=False)
    if verbose:
        console.print("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in res.timings.items()),
                      markup=False)
    for p in written:
        console.print(f"wrote {p}", markup=False)


@app.command()
def export(
    log: LogArg,
    csv: Annotated[Path, typer.Option("--csv", help="Per-sample CSV to write.")],
    urdf: UrdfOpt = None,
    robot: RobotOpt = None,
    config: ConfigOpt = None,
    ft_topic: FtOpt = None,
    joint_topic: JointOpt = None,
    current_topic: CurrentOpt = None,
    solver: SolverOpt = None,
    wrench_sign: SignOpt = None,
    gravity: GravityOpt = None,
) -> None:
    """Write the per-sample time series of LOG (raw and compensated wrench, contact flag,
    localisation) as CSV."""
    from ..app.process import analyse, write_outputs

    opts = _options(urdf, robot, config, ft_topic, joint_topic, current_topic, solver,
                    wrench_sign, gravity)
    with phase_progress(f"{log.name}") as say:
        _, res = analyse(log, opts, say, track_samples=True)
        say("write")
        written = write_outputs(log, res, out=None, samples_csv=csv, annotate=False, opts=opts)
    for p in written:
        typer.echo(f"wrote {p} ({res.aligned.t_ns.size} rows)")
