"""`cs calibrate LOGS... -o CALIB.toml`: identify the arm's inertial parameters and the sensor
offsets from the contact-free motion in logs; print them before and after, write the file."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from .app import app

_AXES = ("fx N", "fy N", "fz N", "tx N m", "ty N m", "tz N m")


def _g(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.5g}"


@app.command()
def calibrate(
    logs: Annotated[
        list[Path],
        typer.Argument(help="Logs with contact-free motion of every joint (MCAP, ROS 1, ROS 2)."),
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="Calibration file to write (TOML).")],
    urdf: Annotated[
        Path | None,
        typer.Option(
            help="URDF of the robot (default: --robot, else the log's /robot_description)."
        ),
    ] = None,
    robot: Annotated[
        str | None, typer.Option(help="Built-in robot model, e.g. paper-arm (ignored with --urdf).")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="Settings file (TOML): gravity, wrench sign, detection.")
    ] = None,
    derivative_window: Annotated[
        float,
        typer.Option(
            help="Savitzky-Golay window for joint velocities and accelerations, s: long windows "
            "keep acceleration noise out of the fit; shorten it for fast motion.",
            min=0.005,
        ),
    ] = 0.5,
    ft_topic: Annotated[
        str | None, typer.Option("--ft-topic", help="Topic of the F/T sensor (WrenchStamped).")
    ] = None,
    joint_topic: Annotated[
        str | None, typer.Option("--joint-topic", help="Topic of the joint states (JointState).")
    ] = None,
    wrench_sign: Annotated[
        float | None,
        typer.Option(help="-1 for a sensor that publishes the opposite sign (overrides --config)."),
    ] = None,
    show: Annotated[
        str,
        typer.Option(
            help="Parameter rows to print: 'moved' (identified or in a combination) or 'all'."
        ),
    ] = "moved",
) -> None:
    """Calibrate the arm on the contact-free parts of LOGS and write CALIB.toml.

    Fits every body's mass, first moments and inertia (towards the URDF's values: only the
    combinations the motion determines move) and one sensor offset per log, leaving detected
    contacts out and weighting down any it misses. The file records the URDF it was made for; use
    it with `cs localize --calibration CALIB.toml`.
    """
    from ..app.calibrate import calibrate as run
    from ..app.calibrate import parameter_rows, write_calibration
    from ..app.config import load_arm, settings_from_toml
    from ..core.settings import Settings
    from ..io.open import open_log

    if show not in ("moved", "all"):
        raise typer.BadParameter("--show must be 'moved' or 'all'.")
    settings = settings_from_toml(config) if config is not None else Settings()
    if wrench_sign is not None:
        if wrench_sign not in (1.0, -1.0):
            raise typer.BadParameter("--wrench-sign must be 1 or -1.")
        settings = settings.with_values({"wrench_sign": wrench_sign})
    con = Console(highlight=False)
    # The sign is applied once, in alignment (as cs localize does), so the logs are read as logged.
    with con.status("reading logs"):
        recs = [open_log(p, ft_topic=ft_topic, joint_topic=joint_topic) for p in logs]
    arm = load_arm(
        urdf_path=None if urdf is None else str(urdf),
        robot=robot,
        urdf_text=recs[0].urdf,
        sensor_frame=recs[0].ft_frame,
        origin=str(logs[0]),
    )
    for p, rec in zip(logs, recs, strict=True):
        if rec.ft_frame and rec.ft_frame != arm.sensor_link and rec.ft_frame in arm.model.links:
            raise typer.BadParameter(
                f"{p}: the F/T frame '{rec.ft_frame}' differs from the first log's "
                f"'{arm.sensor_link}'; calibrate logs of one sensor together."
            )
    with con.status("calibrating: detecting contacts and fitting"):
        cal = run(recs, arm, settings, derivative_window_s=derivative_window)
    write_calibration(out, cal)

    t = Table(title=f"Inertial parameters of '{cal.robot}' above '{cal.sensor_link}'")
    for col in ("body", "parameter", "unit", "URDF", "calibrated", "±1σ", "status"):
        t.add_column(col, justify="right" if col in ("URDF", "calibrated", "±1σ") else "left")
    for link, name, unit, before, after, std, status in parameter_rows(cal):
        if show == "moved" and status == "not identified":
            continue
        t.add_row(link, name, unit, _g(before), _g(after),
                  "-" if status == "not identified" else _g(std), status)  # fmt: skip
    con.print(t)
    r = Table(title="Contact-free residual RMS (fitted samples)")
    for col in ("axis", "URDF model", "calibrated", "noise σ"):
        r.add_column(col, justify="left" if col == "axis" else "right")
    for k, ax in enumerate(_AXES):
        r.add_row(ax, _g(cal.residual_rms_before[k]), _g(cal.residual_rms_after[k]),
                  _g(cal.noise_rms[k]))  # fmt: skip
    con.print(r)
    for name, off in cal.offsets:
        con.print(f"offset {name}: " + ", ".join(f"{v:.4g}" for v in off) + " (N, N m)")
    con.print(
        f"{cal.n_samples} samples; {cal.n_identified} of {cal.n_structural} identifiable "
        f"combinations determined; condition number {cal.condition:.3g}"
    )
    if cal.combinations:
        con.print("combinations the data determine:")
        for c in cal.combinations:
            con.print(f"  {c}")
    for note in cal.notes:
        con.print(f"note: {note}")
    if not all(cal.consistent):
        con.print("[yellow]warning:[/yellow] some bodies are not physically consistent (see notes)")
    con.print(f"wrote {out}")
