"""`cs localize` and `cs export`: one log through the pipeline, events as a table, outputs written."""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

if TYPE_CHECKING:  # numpy and the core load when a command runs, not for `cs --help`
    from ..core.types import Event, Result
from .options import (
    AutoCalOpt,
    CalibrationOpt,
    ConfigOpt,
    CurrentOpt,
    FtOpt,
    GravityOpt,
    JointOpt,
    LogArg,
    PackagePathOpt,
    QuietOpt,
    RobotOpt,
    SignOpt,
    SolverOpt,
    UrdfOpt,
    XacroArgOpt,
    build_options,
    is_stdout,
    text_console,
    value_not_option,
    value_or_stdout,
)


class _TableFormat(str, Enum):
    csv = "csv"
    parquet = "parquet"


@contextmanager
def phase_progress(label: str, quiet: bool = False) -> Iterator:  # type: ignore[type-arg]
    """A spinner naming the current phase, on a terminal only; off a terminal, only the lines
    saying that numeric kernels are being compiled (the first run after an install), on stderr."""
    if quiet or not sys.stderr.isatty():
        from ..app.process import COMPILING

        def plain(phase: str) -> None:
            if not quiet and phase.startswith(COMPILING):
                print(f"{label}: {phase}", file=sys.stderr, flush=True)

        yield plain
        return
    with Progress(
        SpinnerColumn(),
        TextColumn("[bold]{task.description}"),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as prog:
        task = prog.add_task(label, total=None)
        yield lambda phase: prog.update(task, description=f"{label}: {phase}")


#: Events printed by default: a table of hundreds scrolls past unread (and Rich takes seconds to
#: lay it out); the CSV and the annotated MCAP hold them all.
MAX_ROWS = 50


def events_table(res: Result | Sequence[Event], title: str, max_rows: int = 0,
                 t0_ns: int | None = None) -> Table:  # fmt: skip
    """The events (of a Result, or as they are) as a Rich table (the first max_rows; 0: all).

    Onsets are in seconds from t0_ns (for a Result: its first F/T sample, the plots' origin too);
    with no t0_ns, the absolute stamps. The CSV keeps the absolute stamps either way.
    """
    from ..core.types import Result

    events = res.events if isinstance(res, Result) else list(res)
    if t0_ns is None and isinstance(res, Result):
        t0_ns = res.time_origin_ns  # the plots' origin too
    t = Table(title=title, title_justify="left")
    for col, just in (
        ("#", "right"),
        ("onset [s]", "right"),
        ("dur [ms]", "right"),
        ("link", "left"),
        ("point in sensor frame [mm]", "right"),
        ("force [N]", "right"),
        ("|F| [N]", "right"),
        ("±mm", "right"),
        ("ambiguous", "left"),
    ):
        # escaped: '[s]' and '[mm]' are units, not Rich markup (which hid them)
        t.add_column(escape(col), justify=just)  # type: ignore[arg-type]
    for e in events[: max_rows or None]:
        t.add_row(
            str(e.event),
            f"{(e.t_onset_ns - (t0_ns or 0)) * 1e-9:.3f}",
            f"{(e.t_end_ns - e.t_onset_ns) * 1e-6:.0f}",
            e.link,
            " ".join(f"{v * 1e3:7.1f}" for v in e.point),
            " ".join(f"{v:6.1f}" for v in e.force),
            f"{e.force_norm:.1f}",
            f"{e.point_std_mm:.2f}",
            _ambiguous(e),
        )
    return t


def _ambiguous(e: Event) -> str:
    if not e.ambiguous:
        return "no"
    return "yes: " + ", ".join(e.candidates) if e.candidates else "yes"


def localize(
    log: LogArg,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            callback=value_not_option,
            help="Annotated MCAP to write (a missing folder is created).",
            show_default="LOG_STEM.annotated.mcap beside LOG (beside a ROS 2 bag's folder)",
        ),
    ] = None,
    csv: Annotated[
        Path | None,
        typer.Option(
            "--csv",
            callback=value_or_stdout,
            help="Also write the events CSV here ('-': standard output; the table then goes to "
            "standard error).",
            show_default="none",
        ),
    ] = None,
    urdf: UrdfOpt = None,
    robot: RobotOpt = None,
    config: ConfigOpt = None,
    package_path: PackagePathOpt = None,
    xacro_arg: XacroArgOpt = None,
    ft_topic: FtOpt = None,
    joint_topic: JointOpt = None,
    current_topic: CurrentOpt = None,
    solver: SolverOpt = None,
    wrench_sign: SignOpt = None,
    gravity: GravityOpt = None,
    calibration: CalibrationOpt = None,
    auto_calibrate: AutoCalOpt = False,
    no_mcap: Annotated[
        bool, typer.Option("--no-mcap", help="Do not write the annotated MCAP.")
    ] = False,
    quiet: QuietOpt = False,
    verbose: Annotated[
        bool,
        typer.Option(
            "--verbose",
            "-v",
            help="Also print the time taken "
            "by each phase, and notes on samples every log loses "
            "(the derivative window's ends).",
        ),
    ] = False,
    plots: Annotated[
        Path | None,
        typer.Option(
            "--plots",
            callback=value_not_option,
            help="Write pictures into this folder: LOG_STEM.timeline.png and "
            "LOG_STEM.event<k>.png per event (needs matplotlib, extra 'plot').",
            show_default="none",
        ),
    ] = None,
    rows: Annotated[
        int,
        typer.Option(
            "--rows",
            min=0,
            help="Print at most this many events (0: all); the CSV and the MCAP hold them all.",
        ),
    ] = MAX_ROWS,
) -> None:
    """Find, isolate and localise the collisions in LOG; print them, write the annotated MCAP
    (and the events CSV with --csv)."""
    from ..app.process import (
        analyse,
        default_output,
        ensure_folders,
        notes_for_user,
        write_outputs,
    )

    if plots is not None:
        from ..app.plots import require_matplotlib

        require_matplotlib()

    opts = build_options(urdf=urdf, robot=robot, config=config, package_path=package_path,
                         xacro_arg=xacro_arg, ft_topic=ft_topic,
                         joint_topic=joint_topic, current_topic=current_topic, solver=solver,
                         wrench_sign=wrench_sign, gravity=gravity, calibration=calibration,
                         auto_calibrate=auto_calibrate)  # fmt: skip
    out = output or default_output(log)
    with phase_progress(f"{log.name}", quiet) as say:
        rec, res = analyse(log, opts, say, full=plots is not None)
        say("write")
        created = ensure_folders([None if no_mcap else out, csv], [plots])
        written = write_outputs(log, res, out=out, events_csv=csv, annotate=not no_mcap, opts=opts)
        if plots is not None:
            from ..app.batch import log_stem
            from ..app.plots import write_plots

            say("plot")
            written += write_plots(res, plots, log_stem(log))
    if quiet:
        return
    console = text_console(stderr=is_stdout(csv))
    for note in [*created, *notes_for_user(rec, res, verbose)]:
        console.print(f"note: {note}", markup=False)
    n = len(res.events)
    t = res.ft_t_ns
    from ..app.options import counted

    console.print(events_table(res, f"{log.name}: {counted(n, 'collision')} "
                               f"({t.size} F/T samples, {(t[-1] - t[0]) * 1e-9:.1f} s from "
                               f"t = {t[0] * 1e-9:.3f} s)", rows))  # fmt: skip
    if rows and n > rows:
        console.print(
            f"... and {n - rows} more (--rows 0 prints them all; every event is in "
            f"{'the --csv file and ' if csv else ''}the annotated MCAP"
            f"{'' if not no_mcap else ' (not written: --no-mcap)'}).",
            markup=False,
        )
    if verbose:
        console.print(
            "time: " + ", ".join(f"{k} {v:.2f} s" for k, v in res.timings.items()), markup=False
        )
    for p in written:
        if not is_stdout(p):
            console.print(f"wrote {p}", markup=False)


def export(
    log: LogArg,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            callback=value_or_stdout,
            help="Per-sample table to write: CSV ('-': standard output), or Parquet "
            "(--table-format parquet, or a .parquet name); required.",
            show_default=False,
        ),
    ] = None,
    csv: Annotated[
        Path | None, typer.Option("--csv", callback=value_or_stdout, hidden=True)
    ] = None,  # CONTRACT.md's spelling, still accepted
    fmt: Annotated[
        _TableFormat | None,
        typer.Option(
            "--table-format",
            "--format",
            help="csv or parquet (typed columns; needs pyarrow, extra 'parquet'). --format is "
            "the same option (the issue's spelling; cs simulate's --format is a log format).",
            show_default="from the name: parquet for .parquet or .pq, else csv",
        ),
    ] = None,
    urdf: UrdfOpt = None,
    robot: RobotOpt = None,
    config: ConfigOpt = None,
    package_path: PackagePathOpt = None,
    xacro_arg: XacroArgOpt = None,
    ft_topic: FtOpt = None,
    joint_topic: JointOpt = None,
    current_topic: CurrentOpt = None,
    solver: SolverOpt = None,
    wrench_sign: SignOpt = None,
    gravity: GravityOpt = None,
) -> None:
    """Write the per-sample time series of LOG (raw and compensated wrench, contact flag,
    localisation) as CSV or Parquet."""
    from ..app.process import analyse, ensure_folders, write_outputs
    from ..io.tables import require_pyarrow, samples_format

    if output is not None and csv is not None:
        raise typer.BadParameter("give -o/--output once (--csv is its old spelling).")
    target = output or csv
    if target is None:
        raise typer.BadParameter("missing the per-sample CSV to write: -o/--output SAMPLES.csv.")
    kind = samples_format(target, None if fmt is None else fmt.value)
    if kind == "parquet":
        if is_stdout(target):
            raise typer.BadParameter("Parquet cannot go to standard output; give a file name.")
        require_pyarrow()  # before the pipeline runs, not after
    opts = build_options(urdf=urdf, robot=robot, config=config, package_path=package_path,
                         xacro_arg=xacro_arg, ft_topic=ft_topic,
                         joint_topic=joint_topic, current_topic=current_topic, solver=solver,
                         wrench_sign=wrench_sign, gravity=gravity)  # fmt: skip
    with phase_progress(f"{log.name}") as say:
        _, res = analyse(log, opts, say, track_samples=True)
        say("write")
        created = ensure_folders([target])
        written = write_outputs(log, res, out=None, samples_csv=target, annotate=False, opts=opts,
                                samples_format=kind)  # fmt: skip
    for note in created:
        typer.echo(f"note: {note}", err=True)
    rows = res.aligned.t_ns.size
    for p in written:  # to standard error when the CSV went to standard output
        if is_stdout(p):
            typer.echo(f"wrote {rows} rows to standard output", err=True)
        else:
            typer.echo(f"wrote {p} ({rows} rows)")
