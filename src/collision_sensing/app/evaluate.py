"""Score detected events against the truth (METHOD.md section 6): match by time, per-event errors
(size %, direction °, position % and mm, link, onset ms) and a summary with medians and 95th
percentiles. Both inputs are events CSVs (CONTRACT.md), read by `io.tables.read_events_csv`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..core.metrics import errors
from ..core.types import Event
from ..errors import DataError
from ..io.tables import read_events_csv

#: Default slack on the time-overlap test, ms.
TOLERANCE_MS = 50.0


@dataclass(frozen=True, eq=False)
class Match:
    """A detected event paired with a true one, and its errors (NaN when not computable)."""

    truth: Event
    found: Event
    size_pct: float
    direction_deg: float
    position_pct: float
    position_mm: float
    onset_ms: float
    end_ms: float
    peak_ms: float

    @property
    def link_correct(self) -> bool:
        """The detected link is the true one."""
        return self.found.link == self.truth.link


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Matches, missed true events and invented detections, with the tolerance used (ms)."""

    matches: tuple[Match, ...]
    missed: tuple[Event, ...]
    invented: tuple[Event, ...]
    tolerance_ms: float

    def summary(self) -> dict[str, Any]:
        """Counts, rates and the median and 95th percentile of each |error|."""
        n_truth = len(self.matches) + len(self.missed)
        n_found = len(self.matches) + len(self.invented)
        out: dict[str, Any] = {
            "truth": n_truth,
            "detected": n_found,
            "found": len(self.matches),
            "missed": len(self.missed),
            "invented": len(self.invented),
            "recall": _ratio(len(self.matches), n_truth),
            "precision": _ratio(len(self.matches), n_found),
            "link_correct": sum(m.link_correct for m in self.matches),
            "link_accuracy": _ratio(sum(m.link_correct for m in self.matches), len(self.matches)),
        }
        for key in ("size_pct", "direction_deg", "position_pct", "position_mm", "onset_ms"):
            vals = np.abs(np.array([getattr(m, key) for m in self.matches], dtype=float))
            vals = vals[np.isfinite(vals)]
            out[f"{key}_median"] = float(np.median(vals)) if vals.size else math.nan
            out[f"{key}_p95"] = float(np.percentile(vals, 95)) if vals.size else math.nan
        return out

    def to_dict(self) -> dict[str, Any]:
        """Everything, JSON-ready (NaN as None)."""
        matches = [
            {
                "log": m.truth.log,
                "truth_event": m.truth.event,
                "event": m.found.event,
                "link_truth": m.truth.link,
                "link": m.found.link,
                "link_correct": m.link_correct,
                "size_pct": m.size_pct,
                "direction_deg": m.direction_deg,
                "position_pct": m.position_pct,
                "position_mm": m.position_mm,
                "onset_ms": m.onset_ms,
                "end_ms": m.end_ms,
                "peak_ms": m.peak_ms,
                "ambiguous_truth": m.truth.ambiguous,
                "ambiguous": m.found.ambiguous,
            }
            for m in self.matches
        ]
        out: dict[str, Any] = _jsonable(
            {
                "tolerance_ms": self.tolerance_ms,
                "summary": self.summary(),
                "matches": matches,
                "missed": [_brief(r) for r in self.missed],
                "invented": [_brief(r) for r in self.invented],
            }
        )
        return out


def _ratio(a: int, b: int) -> float:
    return a / b if b else math.nan


def _brief(r: Event) -> dict[str, Any]:
    """A missed or invented event, for the JSON."""
    return {"log": r.log, "event": r.event, "t_onset": r.t_onset_ns * 1e-9, "link": r.link}


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _log_key(log: str) -> str:
    return Path(log.rstrip("/\\")).name


def _match_group(
    truth: list[Event], found: list[Event], tol_ns: int
) -> tuple[list[tuple[Event, Event]], list[Event], list[Event]]:
    """One-to-one matching of intervals that overlap (within tol), closest onsets first."""
    if not truth or not found:
        return [], list(truth), list(found)
    big = 1e30
    cost = np.full((len(truth), len(found)), big)
    for i, t in enumerate(truth):
        for j, f in enumerate(found):
            if f.t_onset_ns <= t.t_end_ns + tol_ns and f.t_end_ns >= t.t_onset_ns - tol_ns:
                cost[i, j] = abs(f.t_onset_ns - t.t_onset_ns) * 1e-9
    rows, cols = linear_sum_assignment(cost)
    pairs = [(truth[i], found[j]) for i, j in zip(rows, cols, strict=True) if cost[i, j] < big]
    used_t = {id(t) for t, _ in pairs}
    used_f = {id(f) for _, f in pairs}
    return (
        pairs,
        [t for t in truth if id(t) not in used_t],
        [f for f in found if id(f) not in used_f],
    )


def evaluate(
    found: list[Event], truth: list[Event], *, tolerance_ms: float = TOLERANCE_MS
) -> Evaluation:
    """Match detections to the truth by time and compute each match's errors.

    A detection and a true event can match when their [t_onset, t_end] intervals overlap, widened
    by `tolerance_ms`; among those, one-to-one pairs minimising the onset differences are kept.
    When each file names one log (or none), logs are not compared; otherwise matching is per log
    (by file name, so a path and a bare name agree).
    """
    tol_ns = round(tolerance_ms * 1e6)
    logs_t = {_log_key(r.log) for r in truth}
    logs_f = {_log_key(r.log) for r in found}
    if len(logs_t) <= 1 and len(logs_f) <= 1:
        groups = {"": (truth, found)}
    else:
        groups = {
            k: (
                [r for r in truth if _log_key(r.log) == k],
                [r for r in found if _log_key(r.log) == k],
            )
            for k in sorted(logs_t | logs_f)
        }
    pairs: list[tuple[Event, Event]] = []
    missed: list[Event] = []
    invented: list[Event] = []
    for t_rows, f_rows in groups.values():
        p, m, i = _match_group(t_rows, f_rows, tol_ns)
        pairs += p
        missed += m
        invented += i
    pairs.sort(key=lambda tf: (tf[0].log, tf[0].t_onset_ns))
    matches: list[Match] = []
    if pairs:
        with np.errstate(invalid="ignore", divide="ignore"):
            e = errors(
                np.array([f.force for _, f in pairs], dtype=float),
                np.array([t.force for t, _ in pairs], dtype=float),
                np.array([f.point for _, f in pairs], dtype=float),
                np.array([t.point for t, _ in pairs], dtype=float),
            )
        for k, (t, f) in enumerate(pairs):
            matches.append(
                Match(
                    truth=t,
                    found=f,
                    size_pct=float(e.size_pct[k]),
                    direction_deg=float(e.direction_deg[k]),
                    position_pct=float(e.position_pct[k]),
                    position_mm=float(e.position_mm[k]),
                    onset_ms=(f.t_onset_ns - t.t_onset_ns) * 1e-6,
                    end_ms=(f.t_end_ns - t.t_end_ns) * 1e-6,
                    peak_ms=(f.t_peak_ns - t.t_peak_ns) * 1e-6,
                )
            )
    return Evaluation(tuple(matches), tuple(missed), tuple(invented), float(tolerance_ms))


#: The columns `cs evaluate` scores (the others of an events CSV may be absent).
SCORED_COLUMNS: tuple[str, ...] = (
    "t_onset", "t_end", "t_peak", "link",
    "point_x", "point_y", "point_z", "force_x", "force_y", "force_z",
)  # fmt: skip


def evaluate_files(
    events_csv: str | Path,
    truth_csv: str | Path,
    *,
    tolerance_ms: float = TOLERANCE_MS,
    strict: bool = False,
) -> Evaluation:
    """`evaluate` on two CSV files (each needs only SCORED_COLUMNS). strict (`cs evaluate`):
    DataError when the two are not from the same log(s) (log names, time spans) or nothing
    matches."""
    found = read_events_csv(events_csv, SCORED_COLUMNS)
    truth = read_events_csv(truth_csv, SCORED_COLUMNS)
    ev = evaluate(found, truth, tolerance_ms=tolerance_ms)
    if strict:
        check_comparable(ev, found, truth, events_csv, truth_csv)
    return ev


def check_comparable(
    ev: Evaluation, found: list[Event], truth: list[Event], events_csv: Any, truth_csv: Any
) -> None:
    """DataError when the events and the truth are evidently not from the same log(s): no log
    name in common (when both name logs), time spans that do not overlap, or no match at all."""
    if not found or not truth:
        return
    logs_f = {_log_key(r.log) for r in found} - {""}
    logs_t = {_log_key(r.log) for r in truth} - {""}
    if logs_f and logs_t and not logs_f & logs_t:
        raise DataError(
            f"the events in {events_csv} are of log(s) {', '.join(sorted(logs_f))} and the "
            f"truth in {truth_csv} of {', '.join(sorted(logs_t))}: not the same log; pass the "
            "truth of the log the events were found in."
        )
    tol = ev.tolerance_ms * 1e6
    f0, f1 = min(r.t_onset_ns for r in found), max(r.t_end_ns for r in found)
    t0, t1 = min(r.t_onset_ns for r in truth), max(r.t_end_ns for r in truth)
    if f0 > t1 + tol or f1 < t0 - tol:
        raise DataError(
            f"the events in {events_csv} span {f0 * 1e-9:.3f}-{f1 * 1e-9:.3f} s and the truth in "
            f"{truth_csv} {t0 * 1e-9:.3f}-{t1 * 1e-9:.3f} s: they do not overlap, so they are not "
            "from the same log."
        )
    if not ev.matches:
        raise DataError(
            f"none of the {len(found)} events in {events_csv} matches any of the {len(truth)} "
            f"true events in {truth_csv} within {ev.tolerance_ms:g} ms; check that both are of "
            "the same log, or raise --tolerance-ms."
        )
