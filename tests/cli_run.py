"""Run `cs` in-process through its real entry point (the error edge included)."""

from __future__ import annotations

import contextlib
import io
import os

from collision_sensing.cli.app import main


def cs(*args: str) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of `cs ARGS...`, with a fixed terminal width."""
    out, err = io.StringIO(), io.StringIO()
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "160"
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            from collision_sensing.cli import app as app_mod

            app_mod.err_console.file = err
            try:
                main(list(args))
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        from collision_sensing.cli import app as app_mod

        app_mod.err_console.file = None  # back to sys.stderr
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    return code, out.getvalue(), err.getvalue()
