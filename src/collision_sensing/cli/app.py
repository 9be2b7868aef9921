"""The `cs` Typer app: the commands registered on `app` explicitly, in --help order; `main` is the
console script and the error edge. The command modules know nothing of `app` (no import circle).

Domain errors (CollisionSensingError) become one clear line on stderr and exit status 1; bad usage is
exit 2 (Typer/Click); `--debug` shows the traceback instead.
"""

from __future__ import annotations

import sys
import warnings
from typing import Annotated, Any

import typer
from rich.console import Console
from typer.core import TyperCommand

from .. import __version__
from ..errors import CollisionSensingError
from . import batch, calibrate, evaluate, info, localize, paper, simulate

app = typer.Typer(
    name="cs",
    help="Collision sensing for robot arms from a base force/torque sensor: find, isolate and "
    "localise collisions in MCAP files and ROS 1 / ROS 2 bags.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

err_console = Console(stderr=True, highlight=False, soft_wrap=True)
STATE: dict[str, bool] = {"debug": False}


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cs (collision-sensing) {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
) -> None:
    STATE["debug"] = debug


def _show_warning(
    message: warnings.WarningMessage | Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: object = None,
    line: str | None = None,
) -> None:
    err_console.print(f"[yellow]warning:[/yellow] {message}", markup=True)


class Command(TyperCommand):
    """Every command's --help the same way: a flag shows no `<bool>` and says it is off by default
    (the other options declare the default they show in cli/options.py or beside them)."""

    def get_params(self, ctx: Any) -> list[Any]:
        params: list[Any] = super().get_params(ctx)
        for p in params:  # typer's options (its own click), duck-typed
            if getattr(p, "is_flag", False) and not getattr(p, "secondary_opts", ()):
                if p.metavar is None:
                    p.metavar = ""
                if p.show_default in (None, True) and not p.default:
                    p.show_default = "off"
        return params


for _command in (
    info.info,
    localize.localize,
    localize.export,
    simulate.simulate,
    evaluate.evaluate,
    paper.paper,
    calibrate.calibrate,
    batch.batch,
):
    app.command(cls=Command)(_command)
# The spelling the prose uses, accepted too (not listed twice in --help).
app.command("localise", hidden=True, cls=Command)(localize.localize)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: run the app, turning domain errors into one line and exit 1."""
    warnings.showwarning = _show_warning
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    try:
        app(args=argv, prog_name="cs", standalone_mode=True)
    except CollisionSensingError as err:
        if debug:
            raise
        err_console.print(f"error: {err}", markup=False)
        sys.exit(1)
    except KeyboardInterrupt:
        err_console.print("interrupted", markup=False)
        sys.exit(130)
    except Exception as err:  # a bug, not bad input: still one line, and how to learn more
        if debug:
            raise
        err_console.print(
            f"internal error: {type(err).__name__}: {err} (rerun with --debug for "
            "the traceback, and please report it)",
            markup=False,
        )
        sys.exit(1)
