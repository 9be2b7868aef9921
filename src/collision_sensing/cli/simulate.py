"""`cs simulate`: a synthetic log with known collisions, its truth CSV and its settings file."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from ..errors import ModelError


class _Scenario(str, Enum):
    static = "static"
    moving = "moving"
    async_ = "async"
    no_collision = "no-collision"
    ambiguous = "ambiguous"
    sliding = "sliding"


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
            "no-collision: motion only (30 s); ambiguous: lines of action entering two links; "
            "sliding: contacts sliding along a link."
        ),
    ] = _Scenario.static,
    robot: Annotated[
        str, typer.Option(help="Built-in robot model (ignored with --urdf).")
    ] = "paper-arm",
    urdf: Annotated[
        Path | None,
        typer.Option(help="URDF file of the robot to simulate.", exists=True, dir_okay=False),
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
            "--format", help="Log format (default: from OUT's suffix; no suffix: ROS 2 bag)."
        ),
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option(
            help="Length of the log, s (default per scenario: 6-8 s, no-collision 30 s).", min=1.0
        ),
    ] = None,
) -> None:
    """Simulate a log with known collisions: writes OUT, <stem>.truth.csv and <stem>.toml.

    Truth: the events CSV columns, as simulated. TOML: torque constants and noise (`--config`).
    """
    from ..robots import BUILTIN, builtin_sensor_link, builtin_urdf
    from ..sim import simulate as run
    from ..sim import write_simulation

    if urdf is not None:
        if sensor_link is None:
            raise typer.BadParameter("--sensor-link is required with --urdf.")
        try:
            text = urdf.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ModelError(f"{urdf}: cannot read URDF: {err}.") from None
        link = sensor_link
    else:
        if robot not in BUILTIN:
            raise typer.BadParameter(f"unknown robot '{robot}'; built-in: {', '.join(BUILTIN)}.")
        text, link = builtin_urdf(robot), sensor_link or builtin_sensor_link(robot)
    sim = run(scenario.value, urdf=text, sensor_link=link, seed=seed, duration_s=duration)
    log, truth, toml = write_simulation(sim, out, None if fmt is None else fmt.value)
    typer.echo(
        f"wrote {log} ({sim.scenario.name}, {sim.scenario.duration_s:g} s, "
        f"{len(sim.truth)} collisions, seed {seed})"
    )
    typer.echo(f"wrote {truth}")
    typer.echo(f"wrote {toml}")
