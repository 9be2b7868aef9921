"""`cs calibrate LOGS... -o CALIB.toml`: identify the arm's inertial parameters and the sensor
offsets from the contact-free motion in logs; print them before and after, write the file."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from .options import (
    ConfigOpt,
    FtOpt,
    GravityOpt,
    JointOpt,
    PackagePathOpt,
    RobotOpt,
    SignOpt,
    UrdfOpt,
    XacroArgOpt,
    build_options,
    text_console,
    value_not_option,
)

_AXES = ("fx N", "fy N", "fz N", "tx N m", "ty N m", "tz N m")


def _g(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.5g}"


def calibrate(
    logs: Annotated[
        list[Path],
        typer.Argument(help="Logs with contact-free motion of every joint (MCAP, ROS 1, ROS 2)."),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            callback=value_not_option,
            help="Calibration file to write (TOML; a missing folder is created); required.",
            show_default=False,
        ),
    ] = None,
    out_old: Annotated[
        Path | None, typer.Option("--out", callback=value_not_option, hidden=True)
    ] = None,  # the earlier spelling, still accepted
    urdf: UrdfOpt = None,
    robot: RobotOpt = None,
    config: ConfigOpt = None,
    package_path: PackagePathOpt = None,
    xacro_arg: XacroArgOpt = None,
    derivative_window: Annotated[
        float,
        typer.Option(
            help="Savitzky-Golay window for joint velocities and accelerations, s: long windows "
            "keep acceleration noise out of the fit; shorten it for fast motion.",
            min=0.005,
        ),
    ] = 0.5,
    ft_topic: FtOpt = None,
    joint_topic: JointOpt = None,
    wrench_sign: SignOpt = None,
    gravity: GravityOpt = None,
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
    from ..app.calibrate import calibrate_logs
    from ..core.calibration import parameter_rows

    if out is not None and out_old is not None:
        raise typer.BadParameter("give -o/--output once (--out is its old spelling).")
    out = out or out_old
    if out is None:
        raise typer.BadParameter("missing the calibration file to write: -o/--output CALIB.toml.")
    if show not in ("moved", "all"):
        raise typer.BadParameter("--show must be 'moved' or 'all'.")
    opts = build_options(urdf=urdf, robot=robot, config=config, package_path=package_path,
                         xacro_arg=xacro_arg, ft_topic=ft_topic,
                         joint_topic=joint_topic, wrench_sign=wrench_sign,
                         gravity=gravity)  # fmt: skip
    from ..app.process import ensure_folders

    con = text_console()
    created = ensure_folders([out])
    with con.status("reading logs") as spinner:
        cal = calibrate_logs(
            logs, opts, out, derivative_window_s=derivative_window, progress=spinner.update
        )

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
    for note in [*created, *cal.notes]:
        con.print(f"note: {note}")
    if not all(cal.consistent):
        con.print("[yellow]warning:[/yellow] some bodies are not physically consistent (see notes)")
    con.print(f"wrote {out}")
