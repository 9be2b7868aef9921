"""A log in time windows: bounded memory whatever its length, results identical to one window.

First pass: the pipeline on a probe stretch (the first `probe_s` of the log) measures what the
pipeline otherwise takes from the whole log: the stream offsets, the residual's noise
covariances, the joints' grid and noise, the current noise, the model-error inflation
(`pipeline.Globals`). Second pass: the pipeline on each window with those fixed. With them fixed,
every output sample depends only on samples within a few offset windows (derivative window,
low-pass context, detection baseline, the offset tracker's blocks on a fixed time grid), so each
window is read with `margin_s` of context on either side and only its core is kept. A contact
that runs past the end of a window's core moves that end past it (the window is read further
when needed): every contact, with its pre- and post-contact context, is processed by exactly one
window. A log processed with one window (window_s = inf) and the same probe gives the same bytes
out (tests/test_windows.py).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np

from .align import Aligned
from .detect import FOLLOW_WINDOW_S, Detection
from .model import Arm
from .pipeline import Globals, Progress, globals_of, run
from .settings import Settings
from .types import Array, Event, Recording, Result, SampleTrack

#: Reads the F/T samples stamped in [lo_ns, hi_ns) and the other streams' samples around them.
Reader = Callable[[int, int], Recording]

#: Context read beyond the F/T window for the joint and current streams (their stamps are
#: shifted by the stream offsets, at most this much), ns.
STREAM_SLACK_NS = 2_000_000_000


def margin_s(s: Settings) -> float:
    """Context on either side of a window's core: the offset tracker's first-pass blocks (the
    interpolation between two block centres reaches 1.5 blocks) and its second pass, with the
    detection baseline, derivative and low-pass windows and the derivative's FFT frames (four
    derivative windows long) within three seconds."""
    return 3.0 * s.offset_window_s + 2.0 * FOLLOW_WINDOW_S + 3.0


@dataclass(frozen=True, eq=False)
class Part:
    """One window's core: the result rows of the F/T samples it owns (t_ns, external), its
    contacts' spans as indices into them, and its events (numbered for the whole log).

    With `full`, aligned, model, detection and track hold every row; else aligned holds only
    the rows the annotated MCAP's /tf and markers use (`tftree.tf_samples` on the whole log's
    slots, and the events' onsets, peaks and ends), model and track are empty and detection
    holds the events only."""

    t_ns: np.ndarray
    external: Array
    aligned: Aligned
    model: Array
    detection: Detection
    events: list[Event]
    track: SampleTrack
    notes: tuple[str, ...]
    timings: dict[str, float]


class RowSpill:
    """Rows (n, 6) float64 appended to an unnamed temporary file as they are produced and read
    back by range: the external wrench of a log processed in windows, kept off the heap until
    the annotated MCAP is written (the file goes when this object does)."""

    def __init__(self) -> None:
        self._f = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the spill
        self.n = 0

    def append(self, x: Array) -> None:
        self._f.seek(0, 2)
        np.ascontiguousarray(x, dtype=np.float64).tofile(self._f)
        self.n += x.shape[0]

    def rows(self, a: int, b: int) -> Array:
        self._f.seek(a * 48)
        out: Array = np.fromfile(self._f, np.float64, (b - a) * 6).reshape(-1, 6)
        return out


def slice_recording(rec: Recording, lo_ns: int, hi_ns: int) -> Recording:
    """The F/T samples of rec stamped in [lo_ns, hi_ns) and the joint and current samples within
    STREAM_SLACK_NS of that (an in-memory Reader)."""
    lo2, hi2 = lo_ns - STREAM_SLACK_NS, hi_ns + STREAM_SLACK_NS

    def cut(t: np.ndarray | None, lo: int, hi: int) -> slice:
        if t is None:
            return slice(0, 0)
        return slice(int(np.searchsorted(t, lo)), int(np.searchsorted(t, hi)))

    f = cut(rec.ft_t_ns, lo_ns, hi_ns)
    j = cut(rec.joint_t_ns, lo2, hi2)
    c = cut(rec.current_t_ns, lo2, hi2)
    return replace(
        rec,
        ft_t_ns=rec.ft_t_ns[f],
        wrench=rec.wrench[f],
        joint_t_ns=rec.joint_t_ns[j],
        joint_position=rec.joint_position[j],
        joint_velocity=None if rec.joint_velocity is None else rec.joint_velocity[j],
        joint_effort=None if rec.joint_effort is None else rec.joint_effort[j],
        current_t_ns=None if rec.current_t_ns is None else rec.current_t_ns[c],
        current=None if rec.current is None else rec.current[c],
    )


def probe_globals(
    read: Reader, t_lo: int, t_hi: int, arm: Arm, s: Settings, probe_s: float
) -> Globals:
    """The first pass: the whole-log measurements from the first probe_s of the log."""
    hi = t_hi if probe_s * 1e9 >= t_hi - t_lo else t_lo + round(probe_s * 1e9)
    return globals_of(run(read(t_lo, hi), arm, s), s)


def windows(
    read: Reader,
    t_lo: int,
    t_hi: int,
    arm: Arm,
    s: Settings,
    *,
    window_s: float,
    probe_s: float | None = None,
    fixed: Globals | None = None,
    progress: Progress | None = None,
    track_samples: bool = False,
    full: bool = True,
    spill: RowSpill | None = None,
) -> Iterator[Part]:
    """The log's F/T samples stamped in [t_lo, t_hi] in windows of window_s (see the module
    docstring), one `Part` each, in time order; fixed: the first pass's measurements (else
    `probe_globals` over probe_s, default window_s); full: every row of every result (else what
    the annotated MCAP and the events CSV need, see `Part`); spill: the external wrench goes
    there instead of into the parts (Part.external empty)."""
    if fixed is None:
        fixed = probe_globals(read, t_lo, t_hi, arm, s, probe_s or window_s)
    m_ns = round(margin_s(s) * 1e9)
    w_ns = window_s * 1e9
    end = t_hi + 1
    c0 = t_lo
    lo = t_lo
    n_events = 0
    tf_origin: int | None = None
    while c0 < end:
        c1 = end if c0 + w_ns >= end - m_ns else c0 + round(w_ns)
        hi = min(end, c1 + m_ns)
        pad = round(_after_s(s) * 1e9)
        while True:
            res = run(
                read(lo, hi),
                arm,
                s,
                progress,
                track_samples=track_samples,
                fixed=fixed,
            )
            t, ev = res.aligned.t_ns, res.detection.events
            # Move the core's end past every contact that reaches it (see _after_s).
            while True:
                reach = (t[ev[:, 0]] < c1) & (t[np.maximum(ev[:, 1] - 1, 0)] + pad >= c1)
                g = min(end, max(c1, int(t[ev[reach, 1] - 1].max(initial=0)) + pad))
                if g == c1:
                    break
                c1 = g
            if c1 + m_ns <= hi or hi == end:
                break
            hi = min(end, c1 + m_ns + round(w_ns))
        if tf_origin is None:
            ok = np.flatnonzero(res.aligned.valid & np.isfinite(res.aligned.q).all(axis=1))
            tf_origin = int(res.aligned.t_ns[ok[0]]) if ok.size else t_lo
        part = _core(res, c0, c1, n_events, None if full else (tf_origin, s.tf_rate_hz))
        n_events += len(part.events)
        c0 = c1
        lo = _quiet_start(res, max(t_lo, c0 - m_ns), s)
        del res  # before the next window is read
        if spill is not None:
            spill.append(part.external)
            part = replace(part, external=part.external[:0])
        yield part


def _quiet_start(res: Result, lo: int, s: Settings) -> int:
    """The read start at or before lo that is clear of the contacts `res` found, with a
    detection baseline before each: the contact scan must start outside a contact (it follows
    one against the level before it)."""
    t, ev = res.aligned.t_ns, res.detection.events
    before = round((s.baseline_window_s + s.baseline_gap_s + s.onset_search_s) * 1e9)
    after = round(_after_s(s) * 1e9)
    for a, b in ev[::-1]:
        if t[a] - before <= lo <= t[b - 1] + after:
            lo = int(t[a]) - before
    return max(lo, int(t[0]))


def _after_s(s: Settings) -> float:
    """How far past a contact's end its window's core reaches: the next contact's baseline
    (with its gap), the release's quiet time and an onset search."""
    return s.baseline_window_s + s.baseline_gap_s + s.merge_gap_s + s.onset_search_s


def _core_events(res: Result, c0: int, c1: int) -> list[Event]:
    return [e for e in res.events if c0 <= e.t_onset_ns < c1]


def _tf_rows(al: Aligned, r0: int, r1: int, evs: list[Event], origin: int, rate: float) -> Array:
    """Rows r0..r1 of al that `tftree.annotation_tree` on the whole log could pick: the first
    usable sample of each 1/rate slot from `origin`, and the events' stamps."""
    from .tftree import tf_samples

    if np.isfinite(al.joint_rate_hz) and (rate <= 0 or al.joint_rate_hz <= rate):
        rate = al.joint_rate_hz
    t = al.t_ns[r0:r1]
    ok = al.valid[r0:r1] & np.isfinite(al.q[r0:r1]).all(axis=1)
    # a sample at the origin first, so that the slots are counted from it
    t2 = np.concatenate([[origin], t])
    ok2 = np.concatenate([[True], ok])
    keep = np.array([x for e in evs for x in (e.t_onset_ns, e.t_peak_ns, e.t_end_ns)], np.int64)
    idx = tf_samples(t2, ok2, rate, keep) - 1
    out: Array = idx[idx >= 0] + r0
    return out


def _core(
    res: Result, c0: int, c1: int, n_before: int, compact: tuple[int, float] | None = None
) -> Part:
    al, det = res.aligned, res.detection
    r0, r1 = int(np.searchsorted(al.t_ns, c0)), int(np.searchsorted(al.t_ns, c1))
    keep = (det.events[:, 0] >= r0) & (det.events[:, 0] < r1)
    evs = [replace(e, event=n_before + k + 1) for k, e in enumerate(_core_events(res, c0, c1))]
    t_ns, external = al.t_ns[r0:r1], res.external[r0:r1]
    rows: slice | Array = slice(r0, r1)
    if compact is not None:
        # what the /tf and markers use: stamps, q and valid (the rest empty columns)
        rows = _tf_rows(al, r0, r1, evs, *compact)
        tf_al = Aligned(
            np.array(al.t_ns[rows]),
            np.zeros((rows.size, 0)),
            np.array(al.q[rows]),
            np.zeros((rows.size, 0)),
            np.zeros((rows.size, 0)),
            np.array(al.valid[rows]),
            None,
            al.notes,
            al.joint_rate_hz,
        )
        empty = np.zeros(0, dtype=np.int64)
        tf_det = replace(
            det,
            events=np.zeros((0, 2), dtype=np.int64),
            trigger=empty,
            baseline=np.zeros((0, det.baseline.shape[1])),
            offset=np.zeros((0, det.offset.shape[1])),
            statistic=np.zeros(0),
            contact=np.zeros(0, dtype=bool),
        )
        return Part(
            t_ns.copy(),
            external.copy(),
            tf_al,
            np.zeros((0, 6)),
            tf_det,
            evs,
            SampleTrack(empty, np.zeros((0, 3)), np.zeros((0, 3))),
            res.notes,
            res.timings,
        )
    core_al = Aligned(
        np.array(al.t_ns[rows]),
        np.array(al.wrench[rows]),
        np.array(al.q[rows]),
        np.array(al.qd[rows]),
        np.array(al.qdd[rows]),
        np.array(al.valid[rows]),
        None if al.current is None else np.array(al.current[rows]),
        al.notes,
        al.joint_rate_hz,
    )
    core_det = replace(
        det,
        events=det.events[keep] - r0,
        trigger=det.trigger[keep] - r0,
        baseline=det.baseline[keep],
        offset=np.array(det.offset[rows]),
        statistic=np.array(det.statistic[rows]),
        contact=np.array(det.contact[rows]),
    )
    tr = res.track
    return Part(
        t_ns.copy(),
        external.copy(),
        core_al,
        np.array(res.model_wrench[rows]),
        core_det,
        evs,
        SampleTrack(np.array(tr.link[rows]), np.array(tr.point[rows]), np.array(tr.force[rows])),
        res.notes,
        res.timings,
    )


def assemble(parts: list[Part], arm: Arm, fixed: Globals) -> Result:
    """The parts as one Result for the whole log (as `run` on it would give; of `Part`s not
    `full`, what they hold, with Result.external_t_ns)."""

    def cat(get: Callable[[Part], Array]) -> Array:
        out: Array = np.concatenate([get(p) for p in parts])
        return out

    starts = np.cumsum([0] + [p.t_ns.size for p in parts[:-1]])
    cur = None if parts[0].aligned.current is None else cat(lambda p: p.aligned.current)  # type: ignore[arg-type,return-value]
    al = Aligned(
        cat(lambda p: p.aligned.t_ns),
        cat(lambda p: p.aligned.wrench),
        cat(lambda p: p.aligned.q),
        cat(lambda p: p.aligned.qd),
        cat(lambda p: p.aligned.qdd),
        cat(lambda p: p.aligned.valid),
        cur,
        parts[0].aligned.notes,
        parts[0].aligned.joint_rate_hz,
    )
    d0 = parts[0].detection
    det = replace(
        d0,
        events=np.concatenate(
            [p.detection.events + s0 for p, s0 in zip(parts, starts, strict=True)]
        ),
        trigger=np.concatenate(
            [p.detection.trigger + s0 for p, s0 in zip(parts, starts, strict=True)]
        ),
        baseline=cat(lambda p: p.detection.baseline),
        offset=cat(lambda p: p.detection.offset),
        statistic=cat(lambda p: p.detection.statistic),
        contact=cat(lambda p: p.detection.contact),
    )
    track = SampleTrack(
        cat(lambda p: p.track.link), cat(lambda p: p.track.point), cat(lambda p: p.track.force)
    )
    notes: list[str] = []
    for p in parts:
        notes += [n for n in p.notes if n not in notes]
    timings: dict[str, float] = {}
    for p in parts:
        for k, v in p.timings.items():
            timings[k] = timings.get(k, 0.0) + v
    return Result(
        arm,
        al,
        cat(lambda p: p.model),
        cat(lambda p: p.external),
        det,
        [e for p in parts for e in p.events],
        track,
        timings,
        tuple(notes),
        fixed.offsets,
        cat(lambda p: p.t_ns),
    )
