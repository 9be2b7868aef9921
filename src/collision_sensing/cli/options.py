"""The command-line options shared by several commands, declared once, and the one function that
turns them into the application's `Options` (whose `validate` holds every rule between them)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console

from ..errors import ConfigError
from ..robots import BUILTIN

if TYPE_CHECKING:  # loaded when a command runs: `cs --help` must not import numpy and the core
    from ..app.options import Options


def value_not_option(value: Any) -> Any:
    """Refuse a value that looks like an option (`--plots -q` would make a folder named '-q',
    `--csv -` a file named '-')."""
    text = str(value) if isinstance(value, str | Path) else ""
    if text == "-":
        raise typer.BadParameter("'-' (standard output) is not supported here; give a file name.")
    if text.startswith("-"):
        raise typer.BadParameter(
            f"'{text}' looks like an option, not a value (a file named so: give it with its "
            f"folder, e.g. ./{text} as {Path.cwd() / text})."
        )
    return value


def value_or_stdout(value: Any) -> Any:
    """As value_not_option, but '-' is taken: standard output (for outputs that make sense
    there: the events CSV, the per-sample CSV)."""
    if isinstance(value, str | Path) and str(value) == "-":
        return value
    return value_not_option(value)


def is_stdout(path: Path | None) -> bool:
    """Whether an output option says '-' (standard output)."""
    return path is not None and str(path) == "-"


LogArg = Annotated[
    Path, typer.Argument(help="Log: .mcap, ROS 1 .bag, ROS 2 bag directory or .db3.")
]
UrdfOpt = Annotated[
    Path | None,
    typer.Option(
        "--urdf",
        callback=value_not_option,
        help="Robot model (URDF or .xacro file).",
        show_default="the log's /robot_description",
    ),
]
RobotOpt = Annotated[
    str | None,
    typer.Option(
        "--robot",
        callback=value_not_option,
        help="A built-in robot model: " + ", ".join(BUILTIN) + ".",
        show_default="none",
    ),
]
ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        callback=value_not_option,
        help="Settings file (TOML): torque constants, noise levels, filters, thresholds, "
        "gravity, wrench sign. See the README's 'Settings' section for a documented example.",
        show_default="none: every setting at its default",
    ),
]
FtOpt = Annotated[
    str | None,
    typer.Option(
        "--ft-topic",
        callback=value_not_option,
        help="Topic of the F/T sensor (WrenchStamped).",
        show_default="/ft_sensor, else the only WrenchStamped topic",
    ),
]
JointOpt = Annotated[
    str | None,
    typer.Option(
        "--joint-topic",
        callback=value_not_option,
        help="Topic of the joint states (JointState).",
        show_default="/joint_states, else the only JointState topic",
    ),
]
CurrentOpt = Annotated[
    str | None,
    typer.Option(
        "--current-topic",
        callback=value_not_option,
        help="Topic of the motor currents (JointState, A in effort).",
        show_default="/motor_currents, else the only JointState topic named *current*",
    ),
]
SolverOpt = Annotated[
    str | None,
    typer.Option(
        "--solver",
        callback=value_not_option,
        help="Localisation solver: wls (weighted least squares) or paper (the paper's "
        "compatibility solution).",
        show_default="wls, or the settings' solver",
    ),
]
SignOpt = Annotated[
    float | None,
    typer.Option(
        "--wrench-sign",
        help="-1 for sensors that publish the wrench on the robot instead of on the sensor.",
        show_default="1, or the settings' wrench_sign",
    ),
]
CalibrationOpt = Annotated[
    Path | None,
    typer.Option(
        "--calibration",
        callback=value_not_option,
        help="Inertial calibration from `cs calibrate` (refused for another URDF).",
        show_default="none: the URDF's inertias",
    ),
]
AutoCalOpt = Annotated[
    bool,
    typer.Option(
        "--auto-calibrate",
        help="Fit the arm's inertial parameters on this log's contact-free samples first, when "
        "they excite the arm enough (says so when they do not).",
    ),
]
GravityOpt = Annotated[
    str | None,
    typer.Option(
        "--gravity",
        help="Gravity in the URDF root frame, m/s², as 'x,y,z'.",
        show_default="0,0,-9.81, or the settings' gravity",
    ),
]
PackagePathOpt = Annotated[
    list[Path] | None,
    typer.Option(
        "--package-path",
        help="Folder where package://NAME/... mesh URIs are looked for (holding the folder NAME, "
        "or the package itself); repeatable; searched before the settings' [robot] package_path, "
        "ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and the URDF's folder.",
        metavar="DIR",
        show_default="none",
    ),
]
XacroArgOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--xacro-arg",
        help="An argument for a .xacro --urdf, as name:=value; repeatable.",
        metavar="NAME:=VALUE",
        show_default="none",
    ),
]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Print only errors.")]


class _TextConsole(Console):
    """Soft-wrapped text (when so made), tables still laid out to the width."""

    def print(self, *objects: Any, **kwargs: Any) -> None:
        if "soft_wrap" not in kwargs and any(not isinstance(o, str) for o in objects):
            kwargs["soft_wrap"] = False
        super().print(*objects, **kwargs)


def text_console(stderr: bool = False, width: int = 140) -> Console:
    """A console for the notes and the table: on a terminal, its width; otherwise (piped) no
    hard wrapping of a line of text (a note stays one line for grep and for the reader's own
    terminal to wrap), and tables laid out `width` columns wide."""
    stream = sys.stderr if stderr else sys.stdout
    tty = stream.isatty()
    return _TextConsole(
        highlight=False, stderr=stderr, width=None if tty else width, soft_wrap=not tty
    )


def _s(p: Path | None) -> str | None:
    return None if p is None else str(p)


def build_options(
    *,
    urdf: Path | None = None,
    robot: str | None = None,
    config: Path | None = None,
    ft_topic: str | None = None,
    joint_topic: str | None = None,
    current_topic: str | None = None,
    solver: str | None = None,
    wrench_sign: float | None = None,
    gravity: str | None = None,
    calibration: Path | None = None,
    auto_calibrate: bool = False,
    package_path: list[Path] | None = None,
    xacro_arg: list[str] | None = None,
) -> Options:
    """The command's flags as validated Options: a rule broken is bad usage (exit 2), as Typer's
    own checks are; a malformed --gravity is a ConfigError (exit 1)."""
    from ..app.options import Options, parse_gravity

    opts = Options(
        urdf=_s(urdf),
        robot=robot,
        config=_s(config),
        ft_topic=ft_topic,
        joint_topic=joint_topic,
        current_topic=current_topic,
        solver=solver,
        wrench_sign=wrench_sign,
        gravity=parse_gravity(gravity),
        calibration=_s(calibration),
        auto_calibrate=auto_calibrate,
        package_path=tuple(str(p) for p in package_path or ()),
        xacro_args=tuple(xacro_arg or ()),
    )
    try:
        return opts.validate()
    except ConfigError as err:
        raise typer.BadParameter(str(err)) from None
