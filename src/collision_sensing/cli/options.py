"""The command-line options shared by several commands, declared once, and the one function that
turns them into the application's `Options` (whose `validate` holds every rule between them)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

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


LogArg = Annotated[
    Path, typer.Argument(help="Log: .mcap, ROS 1 .bag, ROS 2 bag directory or .db3.")
]
UrdfOpt = Annotated[
    Path | None,
    typer.Option(
        "--urdf",
        callback=value_not_option,
        help="Robot model (URDF file); default: the log's /robot_description.",
    ),
]
RobotOpt = Annotated[
    str | None,
    typer.Option(
        "--robot",
        callback=value_not_option,
        help="A built-in robot model: " + ", ".join(BUILTIN) + ".",
    ),
]
ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        callback=value_not_option,
        help="Settings file (TOML): torque constants, noise levels, filters, thresholds, "
        "gravity, wrench sign. See the README's 'Settings' section for a documented example.",
    ),
]
FtOpt = Annotated[
    str | None,
    typer.Option(
        "--ft-topic",
        callback=value_not_option,
        help="Topic of the F/T sensor (WrenchStamped); default: found in the log (see cs info).",
    ),
]
JointOpt = Annotated[
    str | None,
    typer.Option(
        "--joint-topic",
        callback=value_not_option,
        help="Topic of the joint states (JointState); default: found in the log.",
    ),
]
CurrentOpt = Annotated[
    str | None,
    typer.Option(
        "--current-topic",
        callback=value_not_option,
        help="Topic of the motor currents (JointState, A in effort); default: found in the log.",
    ),
]
SolverOpt = Annotated[
    str | None,
    typer.Option(
        "--solver",
        callback=value_not_option,
        help="Localisation solver: wls (weighted least squares, default) or paper (the "
        "paper's compatibility solution).",
    ),
]
SignOpt = Annotated[
    float | None,
    typer.Option(
        "--wrench-sign",
        help="-1 for sensors that publish the wrench on the robot instead of on the sensor.",
    ),
]
CalibrationOpt = Annotated[
    Path | None,
    typer.Option(
        "--calibration",
        callback=value_not_option,
        help="Inertial calibration from `cs calibrate` (refused for another URDF).",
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
        "--gravity", help="Gravity in the URDF root frame, m/s², as 'x,y,z' (default 0,0,-9.81)."
    ),
]
PackagePathOpt = Annotated[
    list[Path] | None,
    typer.Option(
        "--package-path",
        help="Folder where package://NAME/... mesh URIs are looked for (holding the folder NAME, "
        "or the package itself); repeatable; searched before the settings' [robot] package_path, "
        "ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and the URDF's folder.",
    ),
]
XacroArgOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--xacro-arg", help="An argument for a .xacro --urdf, as name:=value; repeatable."
    ),
]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Print only errors.")]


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
