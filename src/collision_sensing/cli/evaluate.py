"""`cs evaluate`: detected events against a truth CSV, as a table and summary or as JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from .options import text_console


def _f(x: float, fmt: str = ".2f") -> str:
    return "-" if not math.isfinite(x) else format(x, fmt)


def evaluate(
    events: Annotated[Path, typer.Argument(help="Events CSV (from cs localize --csv).")],
    truth: Annotated[Path, typer.Option(help="Truth CSV (from cs simulate).")],
    as_json: Annotated[
        bool, typer.Option("--json", help="Print machine-readable JSON instead of tables.")
    ] = False,
    tolerance_ms: Annotated[
        float,
        typer.Option(help="Slack on the time-overlap test between events, ms.", min=0.0),
    ] = 50.0,
) -> None:
    """Score events against the truth: found, missed, invented, and each match's errors.

    Errors: size %, direction °, position % and mm, link right or wrong, onset error ms.
    """
    from ..app.evaluate import evaluate_files

    ev = evaluate_files(events, truth, tolerance_ms=tolerance_ms, strict=True)
    if as_json:
        typer.echo(json.dumps(ev.to_dict(), indent=2))
        return
    console = text_console(width=160)  # piped: no need to squeeze the table into 80 columns
    table = Table(title=f"{len(ev.matches)} matched events")
    for col in ("truth", "event", "true link", "link", "size %", "dir °", "pos %", "pos mm",
                "onset ms"):  # fmt: skip
        table.add_column(col, justify="left" if "link" in col else "right", no_wrap=True)
    for m in ev.matches:
        table.add_row(
            str(m.truth.event),
            str(m.found.event),
            m.truth.link,
            m.found.link if m.link_correct else f"{m.found.link} (wrong)",
            _f(m.size_pct),
            _f(m.direction_deg),
            _f(m.position_pct),
            _f(m.position_mm, ".1f"),
            _f(m.onset_ms, ".1f"),
        )
    console.print(table)
    for label, rows in (("missed", ev.missed), ("invented", ev.invented)):
        for r in rows:
            console.print(f"{label}: event {r.event} at {r.t_onset_ns * 1e-9:.3f} s ({r.link})")
    s = ev.summary()
    console.print(
        f"found {s['found']} of {s['truth']}, missed {s['missed']}, invented {s['invented']}; "
        f"link right {s['link_correct']} of {s['found']}"
    )
    for key, label in (
        ("size_pct", "|size| %"),
        ("direction_deg", "direction °"),
        ("position_pct", "position %"),
        ("position_mm", "position mm"),
        ("onset_ms", "|onset| ms"),
    ):
        console.print(
            f"{label:>12}: median {_f(s[key + '_median'])}, 95th percentile {_f(s[key + '_p95'])}"
        )
