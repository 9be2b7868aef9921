"""The events CSV and the per-sample CSV of CONTRACT.md: write atomically, read back exactly.

Times are written as seconds with nine decimals formatted from the integer nanoseconds, so a
stamp survives the round trip to the nanosecond; floats use the shortest repr that round-trips.
"""

from __future__ import annotations

import csv
import io
import math
import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from ..core.types import EVENT_COLUMNS, SAMPLE_COLUMNS, Event
from ..errors import DataError
from .atomic import atomic_write

#: Rows of the per-sample CSV formatted at a time (memory stays flat however long the log).
SAMPLE_ROWS_PER_PIECE = 50_000

#: Written after EVENT_COLUMNS (CONTRACT.md allows extra columns after them).
EVENT_EXTRA_COLUMNS: tuple[str, ...] = ("direction_std_deg", "candidates")


def seconds_str(t_ns: int) -> str:
    """int ns -> seconds with exactly nine decimals ("-0.000000001" for -1 ns)."""
    t = int(t_ns)
    sign = "-" if t < 0 else ""
    sec, nsec = divmod(abs(t), 1_000_000_000)
    return f"{sign}{sec}.{nsec:09d}"


def parse_seconds(text: str) -> int:
    """Seconds as written by `seconds_str` (or any decimal / float text) -> int ns, exactly for
    up to nine decimals."""
    s = text.strip()
    if not s:
        raise ValueError("empty time")
    if "e" in s.lower() or s.lower() in ("nan", "inf", "-inf"):
        return round(float(s) * 1e9)
    neg = s.startswith("-")
    s = s.lstrip("+-")
    whole, _, frac = s.partition(".")
    frac = (frac + "000000000")[:9] if len(frac) <= 9 else frac[:9]
    ns = int(whole or "0") * 1_000_000_000 + int(frac or "0")
    return -ns if neg else ns


def _num(x: float) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else repr(float(x))


def _atomic_write(path: Path, text: str | Iterable[str]) -> Path:
    """Write text (or its pieces, one after another) atomically (io.atomic); the path '-' is
    standard output."""
    if str(path) == "-":
        for piece in [text] if isinstance(text, str) else text:
            sys.stdout.write(piece)
        sys.stdout.flush()
        return path
    with atomic_write(path, "w") as f:
        for piece in [text] if isinstance(text, str) else text:
            f.write(piece)
    return path


def event_row(ev: Event) -> list[str]:
    """One events-CSV row (EVENT_COLUMNS then EVENT_EXTRA_COLUMNS) as strings."""
    return [
        str(int(ev.event)),
        ev.log,
        seconds_str(ev.t_onset_ns),
        seconds_str(ev.t_end_ns),
        seconds_str(ev.t_peak_ns),
        ev.link,
        ev.frame,
        *(_num(v) for v in ev.point),
        *(_num(v) for v in ev.force),
        _num(ev.force_norm),
        *(_num(v) for v in ev.normal),
        *(_num(v) for v in ev.link_point),
        _num(ev.point_std_mm),
        "true" if ev.ambiguous else "false",
        _num(ev.direction_std_deg),
        ";".join(ev.candidates),
    ]


def write_events_csv(path: str | os.PathLike[str], events: Iterable[Event]) -> Path:
    """Write the events CSV (header row; one row per event), atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*EVENT_COLUMNS, *EVENT_EXTRA_COLUMNS])
    for ev in events:
        w.writerow(event_row(ev))
    return _atomic_write(Path(path), buf.getvalue())


def _f(row: dict[str, str], key: str) -> float:
    v = (row.get(key) or "").strip()
    return float(v) if v else float("nan")


def read_events_csv(
    path: str | os.PathLike[str], required: tuple[str, ...] = EVENT_COLUMNS
) -> list[Event]:
    """Events from an events or truth CSV (the `required` columns at least, EVENT_COLUMNS by
    default; extra columns ignored). A column of EVENT_COLUMNS that is not required may be
    absent: its values are then NaN, "" or False (and `event` the row's number)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise DataError(f"Could not read {p}: {err.strerror or err}.") from err
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in required if c not in (reader.fieldnames or [])]
    if missing:
        raise DataError(f"{p} is not an events CSV: missing column(s) {', '.join(missing)}.")
    out = []
    for i, row in enumerate(reader, start=2):
        try:
            out.append(
                Event(
                    event=int(row["event"]) if row.get("event") else i - 1,
                    log=row.get("log") or "",
                    t_onset_ns=parse_seconds(row["t_onset"]),
                    t_end_ns=parse_seconds(row["t_end"]),
                    t_peak_ns=parse_seconds(row["t_peak"]),
                    link=row.get("link") or "",
                    frame=row.get("frame") or "",
                    point=(_f(row, "point_x"), _f(row, "point_y"), _f(row, "point_z")),
                    force=(_f(row, "force_x"), _f(row, "force_y"), _f(row, "force_z")),
                    normal=(_f(row, "normal_x"), _f(row, "normal_y"), _f(row, "normal_z")),
                    link_point=(
                        _f(row, "link_point_x"),
                        _f(row, "link_point_y"),
                        _f(row, "link_point_z"),
                    ),
                    point_std_mm=_f(row, "point_std_mm"),
                    ambiguous=(row.get("ambiguous") or "").strip().lower() in ("true", "1", "yes"),
                    direction_std_deg=_f(row, "direction_std_deg"),
                    candidates=tuple(c for c in (row.get("candidates") or "").split(";") if c),
                )
            )
        except (ValueError, KeyError, TypeError) as err:
            raise DataError(f"{p} line {i}: {err}.") from err
    return out


def write_samples_csv(
    path: str | os.PathLike[str],
    *,
    t_ns: np.ndarray,
    wrench: np.ndarray,
    ext_wrench: np.ndarray,
    contact: np.ndarray,
    link: Sequence[str] | np.ndarray,
    point: np.ndarray,
    force: np.ndarray,
) -> Path:
    """Write the per-sample CSV (SAMPLE_COLUMNS), one row per F/T sample, atomically.

    t_ns (T,) int ns; wrench, ext_wrench (T, 6) N, N m; contact (T,) bool; link (T,) link names
    ("" when none); point (T, 3) m and force (T, 3) N in the sensor frame, NaN when not in contact
    (written as empty fields).
    """
    t = np.asarray(t_ns, np.int64).reshape(-1)
    n = len(t)
    wr = np.asarray(wrench, float).reshape(n, 6)
    ex = np.asarray(ext_wrench, float).reshape(n, 6)
    on = np.asarray(contact, bool).reshape(n)
    pt = np.asarray(point, float).reshape(n, 3)
    fo = np.asarray(force, float).reshape(n, 3)
    links = [str(x) for x in link]
    if len(links) != n:
        raise DataError(f"link has {len(links)} entries for {n} samples.")
    # One %-format per row (floats through %r: the shortest repr that round-trips, done in C);
    # rows with NaN or a negative stamp take the slow path that writes empty fields. In pieces
    # of SAMPLE_ROWS_PER_PIECE rows, so that memory does not grow with the log.
    num = np.concatenate([wr, ex], axis=1)
    loc = np.concatenate([pt, fo], axis=1)
    slow = (t < 0) | np.isnan(num).any(axis=1) | (on & np.isnan(loc).any(axis=1))
    sec, nsec = np.divmod(np.abs(t), 1_000_000_000)
    fmt_off = "%d.%09d," + ",".join(["%r"] * 12) + ",%d" + "," * 7
    fmt_on = "%d.%09d," + ",".join(["%r"] * 12) + ",%d,%s," + ",".join(["%r"] * 6)

    def pieces() -> Iterator[str]:
        yield ",".join(SAMPLE_COLUMNS) + "\n"
        for a in range(0, n, SAMPLE_ROWS_PER_PIECE):
            b = min(n, a + SAMPLE_ROWS_PER_PIECE)
            cols = [
                sec[a:b].tolist(),
                nsec[a:b].tolist(),
                *num[a:b].T.tolist(),
                on[a:b].astype(int).tolist(),
                links[a:b],
                *loc[a:b].T.tolist(),
            ]
            lines = [
                (fmt_on % row if row[14] else fmt_off % row[:15]) for row in zip(*cols, strict=True)
            ]
            for i in (np.nonzero(slow[a:b])[0] + a).tolist():
                parts = [seconds_str(int(t[i])), *(_num(v) for v in num[i]), "1" if on[i] else "0"]
                if on[i]:
                    parts.append(links[i])
                    parts.extend(_num(v) for v in loc[i])
                else:
                    parts.extend([""] * 7)
                lines[i - a] = ",".join(parts)
            yield "\n".join(lines) + "\n"

    return _atomic_write(Path(path), pieces())


def read_samples_csv(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """The per-sample CSV as arrays: t_ns (T,) int64, the numeric columns as float (NaN for empty
    fields), contact bool, link as an object array of str."""
    p = Path(path)
    try:
        rows = list(csv.reader(io.StringIO(p.read_text(encoding="utf-8"))))
    except OSError as err:
        raise DataError(f"Could not read {p}: {err.strerror or err}.") from err
    if not rows or tuple(rows[0][: len(SAMPLE_COLUMNS)]) != SAMPLE_COLUMNS:
        raise DataError(
            f"{p} is not a per-sample CSV (its header differs from {','.join(SAMPLE_COLUMNS)})."
        )
    body = rows[1:]
    out: dict[str, np.ndarray] = {"t_ns": np.array([parse_seconds(r[0]) for r in body], np.int64)}
    for j, col in enumerate(SAMPLE_COLUMNS[1:], start=1):
        vals = [r[j] if j < len(r) else "" for r in body]
        if col == "link":
            out[col] = np.array(vals, dtype=object)
        elif col == "contact":
            out[col] = np.array([v.strip() == "1" for v in vals], bool)
        else:
            out[col] = np.array([float(v) if v.strip() else np.nan for v in vals], float)
    return out
