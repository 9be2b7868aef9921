"""`cs batch`: `localize` over many logs (worker processes or a Dask cluster), with one progress
bar, a combined events CSV and a summary CSV."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console, Group
from rich.live import Live
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)
from rich.text import Text

from ..app.batch import BatchError, LogResult, Observer
from ..app.options import counted
from .options import (
    AutoCalOpt,
    CalibrationOpt,
    ConfigOpt,
    CurrentOpt,
    FtOpt,
    GravityOpt,
    JointOpt,
    PackagePathOpt,
    QuietOpt,
    RobotOpt,
    SignOpt,
    SolverOpt,
    UrdfOpt,
    XacroArgOpt,
    build_options,
    text_console,
    value_not_option,
)


def _rate(task) -> float | None:  # type: ignore[no-untyped-def]
    """Logs finished per second in this run (the skipped ones left out), over the whole run:
    steadier than a sliding window when workers finish together."""
    done = task.completed - task.fields.get("skipped", 0)
    return done / task.elapsed if task.elapsed and done > 0 else None


class _Rate(ProgressColumn):
    """Logs per second (or seconds per log when slower than one a second)."""

    def render(self, task):  # type: ignore[no-untyped-def]
        speed = _rate(task)
        if not speed:
            return Text("", style="progress.data.speed")
        text = f"{speed:.1f} logs/s" if speed >= 1 else f"{1 / speed:.1f} s/log"
        return Text(text, style="progress.data.speed")


class _Eta(ProgressColumn):
    """Time left at the run's rate so far."""

    def render(self, task):  # type: ignore[no-untyped-def]
        speed = _rate(task)
        if not speed or task.total is None:
            return Text("eta -:--:--", style="progress.remaining")
        left = round((task.total - task.completed) / speed)
        return Text(
            f"eta {left // 3600}:{left // 60 % 60:02d}:{left % 60:02d}", style="progress.remaining"
        )


class _Live(Observer):
    """One bar for the batch and, below it, a line per running log naming its phase (terminal
    only)."""

    def __init__(self, console: Console, verbose: bool, scheduler: str | None = None) -> None:
        self.console = console
        self.verbose = verbose
        self.scheduler = scheduler
        self.bars = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            _Rate(), TimeElapsedColumn(), _Eta(), console=console,
        )  # fmt: skip
        self.phases = Progress(
            TextColumn("  {task.description}"), TimeElapsedColumn(), console=console
        )
        self.live = Live(
            Group(self.bars, self.phases), console=console, transient=True, refresh_per_second=8
        )
        self.bar: TaskID | None = None
        self.running: dict[str, TaskID] = {}

    def start(self, total: int, skipped: int, workers: int) -> None:
        self.live.start()
        where = counted(workers, "worker") if workers else "nothing to do"
        if workers and self.scheduler:
            where = f"Dask at {self.scheduler}"
        self.bar = self.bars.add_task(
            f"batch ({where})", total=total, completed=skipped, skipped=skipped
        )

    def phase(self, name: str, phase: str) -> None:
        if name not in self.running:
            self.running[name] = self.phases.add_task(f"{name}: {phase}", total=None)
        else:
            self.phases.update(self.running[name], description=f"{name}: {phase}")

    def done(self, result: LogResult) -> None:
        if result.name in self.running:
            self.phases.remove_task(self.running.pop(result.name))
        if self.bar is not None:
            self.bars.advance(self.bar)
        _print_result(self.console, result, self.verbose, show_failed=True)

    def stop(self) -> None:
        self.live.stop()


class _Plain(Observer):
    """No bars: a line per finished log with --verbose, failures and warnings otherwise."""

    def __init__(self, console: Console, verbose: bool, quiet: bool) -> None:
        self.console, self.verbose, self.quiet = console, verbose, quiet

    def done(self, result: LogResult) -> None:
        if not self.quiet:  # failures are listed at the end
            _print_result(self.console, result, self.verbose, show_failed=self.verbose)

    def stop(self) -> None:
        pass


def _print_result(console: Console, r: LogResult, verbose: bool, show_failed: bool) -> None:
    if r.status == "failed":
        if show_failed:
            console.print(f"[red]failed[/red] {escape(r.log)}: {escape(r.reason)}", highlight=False)
    elif verbose:
        console.print(
            f"[green]ok[/green]     {escape(r.log)}: {counted(r.events, 'event')}, {r.samples} samples, "
            f"{r.seconds:.1f} s",
            highlight=False,
        )
    for w in r.warnings:
        console.print(f"[yellow]warning:[/yellow] {escape(r.log)}: {escape(w)}", highlight=False)
    if verbose:
        for n in r.notes:
            console.print(f"note: {r.log}: {n}", markup=False, highlight=False)


def batch(
    logs: Annotated[
        list[Path],
        typer.Argument(
            help="Logs and folders of logs: .mcap, ROS 1 .bag, ROS 2 bag directories, bare .db3. "
            "Folders are searched recursively.",
            show_default=False,
        ),
    ],
    out_dir: Annotated[
        Path,
        typer.Option(
            "--out-dir",
            "-d",
            callback=value_not_option,
            help="Folder for the outputs (a missing folder is created): per log "
            "NAME.annotated.mcap and "
            "NAME.events.csv (NAME: the log's stem, made unique), then events.csv (all events, with "
            "the log column) and summary.csv (one row per log).",
            show_default=False,
        ),
    ],
    jobs: Annotated[
        int | None,
        typer.Option("--jobs", "-j", min=1, help="Worker processes.", show_default="the CPU count"),
    ] = None,
    glob: Annotated[
        list[str] | None,
        typer.Option(
            "--glob",
            help="In folders, take the files and bag directories whose name matches this "
            "pattern (repeatable; a pattern with '/' matches the path below the folder).",
            show_default="*.mcap, *.bag, *.db3 and every ROS 2 bag directory, not *.annotated.mcap",
        ),
    ] = None,
    skip_existing: Annotated[
        bool,
        typer.Option(
            "--skip-existing",
            help="Skip logs whose outputs are already in --out-dir (resume an interrupted batch).",
        ),
    ] = False,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Run on a Dask distributed cluster at this address "
            "(tcp://HOST:PORT; extra 'cluster'); its workers must see the same paths.",
            show_default="none: local worker processes",
        ),
    ] = None,
    plots: Annotated[
        Path | None,
        typer.Option(
            "--plots",
            callback=value_not_option,
            help="Also write NAME.timeline.png and NAME.event<k>.png per log into this folder "
            "(--out-dir itself is fine; extra 'plot').",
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
    quiet: QuietOpt = False,
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="A line per log, with the pipeline's notes.")
    ] = False,
) -> None:
    """Find, isolate and localise the collisions in many logs at once. Exit status 1 if any log
    failed (each is listed with its reason; the others are still processed); Ctrl-C stops cleanly
    (rerun with --skip-existing to finish)."""
    from ..app.batch import find_logs, run_batch

    if quiet and verbose:
        raise typer.BadParameter("give --quiet or --verbose, not both")
    opts = build_options(urdf=urdf, robot=robot, config=config, package_path=package_path,
                         xacro_arg=xacro_arg, ft_topic=ft_topic,
                         joint_topic=joint_topic, current_topic=current_topic, solver=solver,
                         wrench_sign=wrench_sign, gravity=gravity, calibration=calibration,
                         auto_calibrate=auto_calibrate)  # fmt: skip
    if plots is not None:
        from ..app.plots import require_matplotlib

        require_matplotlib()
    found = find_logs(logs, glob or (), exclude=[out_dir])
    if not found:
        raise BatchError(
            f"no logs found in {', '.join(map(str, logs))} (looked for "
            f"{', '.join(glob) if glob else '*.mcap, *.bag, *.db3, ROS 2 bag folders'})."
        )
    from ..app.process import ensure_folders

    created = ensure_folders(dirs=[out_dir, plots])
    err = Console(stderr=True, highlight=False, soft_wrap=not sys.stderr.isatty())
    for note in created if not quiet else ():
        err.print(f"note: {note}", markup=False)
    live = sys.stderr.isatty() and not quiet
    obs: _Live | _Plain = _Live(err, verbose, scheduler) if live else _Plain(err, verbose, quiet)
    t0 = time.perf_counter()
    try:
        report = run_batch(
            found,
            out_dir,
            opts,
            jobs=jobs,
            scheduler=scheduler,
            skip_existing=skip_existing,
            plots=False if plots is None else str(plots),
            observer=obs,
        )
    finally:
        obs.stop()
    out = text_console(width=160)
    n_ok = len(report.results) - len(report.failed) - len(report.skipped)
    if report.interrupted:
        err.print(
            f"interrupted: {len(report.results)} of {report.total} logs finished "
            f"({n_ok} ok, {len(report.failed)} failed); no partial outputs are left. "
            "Rerun with --skip-existing to finish.",
            markup=False,
        )
    elif not quiet:
        out.print(
            f"batch: {counted(report.total, 'log')}: {n_ok} ok, {len(report.failed)} failed, "
            f"{len(report.skipped)} skipped; {counted(report.events, 'event')}; "
            f"{time.perf_counter() - t0:.1f} s",
            markup=False,
        )
    if report.redone and not quiet:
        out.print(
            f"note: {len(report.redone)} log(s) redone: their outputs were made with other "
            f"settings ({', '.join(report.redone)})",
            markup=False,
        )
    if report.earlier and not quiet:
        out.print(
            f"note: {report.out_dir}'s events.csv and summary.csv also keep {len(report.earlier)} "
            f"log(s) of earlier runs there ({', '.join(r.name for r in report.earlier)})",
            markup=False,
        )
    if report.failed and not report.interrupted:
        err.print(
            f"{counted(len(report.failed), 'log')} failed:",
            markup=False,
        )
        for r in report.failed:
            err.print(f"  {r.log}: {r.reason}", markup=False)
    if not quiet:
        for p in report.written:
            out.print(f"wrote {p}", markup=False)
    if report.interrupted:
        raise typer.Exit(130)
    if report.failed:
        raise typer.Exit(1)
