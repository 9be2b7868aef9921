"""Many logs at once: find them, run `process` on each in worker processes or on a Dask cluster,
and write the per-log outputs, a combined events CSV and a summary CSV under one folder.

Each log is processed by `process_log` (picklable, never raises for a bad log); the parent only
dispatches, collects and writes the combined files, so a crash or a bad file costs one log, not
the batch. Every output is written atomically (temporary file + rename), and a log's events CSV
is written last: its presence marks the log as done, which is what `skip_existing` resumes from.
"""

from __future__ import annotations

import contextlib
import csv
import fnmatch
import glob
import io
import math
import multiprocessing as mp
import os
import re
import signal
import threading
import time
import uuid
import warnings
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import CollisionSensingError, OutputError
from ..io.atomic import TMP_SUFFIX, write_text

if TYPE_CHECKING:  # annotations only: importing the settings loads numpy (cs --help start-up)
    from .options import Options

#: Files a directory walk picks up when no --glob is given (ROS 2 bag directories always).
LOG_SUFFIXES: tuple[str, ...] = (".mcap", ".bag", ".db3")
#: Our own outputs (and `cs localize`'s), never taken as inputs by a directory walk.
OUTPUT_SUFFIX = ".annotated.mcap"
SUMMARY_COLUMNS: tuple[str, ...] = (
    "log", "format", "duration_s", "samples", "events", "status", "reason", "seconds", "name",
    "warnings",
    # the stream time offsets against the F/T stamps as applied (ms, positive = stamped late),
    # with their 1-sigma uncertainty (0 when set by the settings; empty when not estimated)
    "joint_offset_ms", "joint_offset_std_ms", "current_offset_ms", "current_offset_std_ms",
    # Options.digest() of the run that made the log's outputs (--skip-existing redoes a log
    # made with other settings)
    "settings_hash",
)  # fmt: skip
EVENTS_NAME = "events.csv"
SUMMARY_NAME = "summary.csv"


class BatchError(CollisionSensingError):
    """A batch cannot run at all (no logs found, no scheduler, output folder unusable)."""


# ---------------------------------------------------------------------------------------------
# Finding logs and naming their outputs


def is_bag_dir(p: Path) -> bool:
    """A ROS 2 bag directory: a folder with metadata.yaml."""
    return p.is_dir() and (p / "metadata.yaml").is_file()


def _selected(p: Path, root: Path, globs: Sequence[str]) -> bool:
    if not globs:
        return p.is_dir() or (
            p.suffix.lower() in LOG_SUFFIXES and not p.name.lower().endswith(OUTPUT_SUFFIX)
        )
    rel = p.relative_to(root).as_posix()
    return any(fnmatch.fnmatch(rel if "/" in g else p.name, g) for g in globs)


def _inside(p: Path, folders: Sequence[Path]) -> bool:
    r = p.resolve()
    return any(r == f or f in r.parents for f in folders)


def find_logs(
    inputs: Iterable[str | os.PathLike[str]],
    globs: Sequence[str] = (),
    exclude: Sequence[str | os.PathLike[str]] = (),
) -> list[Path]:
    """The logs named by files and folders, in order: each input in turn, a folder's logs sorted.

    A file is taken as it is (its format is found from its content when it is processed; a
    metadata.yaml stands for its bag directory). A folder with metadata.yaml is one ROS 2 bag; any
    other folder is walked: ROS 2 bag directories (not looked into), and files named *.mcap, *.bag,
    *.db3 (not *.annotated.mcap, not hidden) — or, with `globs`, the files and bag directories
    whose name (or path below the folder, for a pattern with '/') matches one of them. Folders in
    `exclude` (the output folder) are not walked. Each log appears once.
    """
    skip = [Path(e).resolve() for e in exclude]
    found: list[Path] = []
    seen: set[Path] = set()

    def add(p: Path) -> None:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            found.append(p)

    for inp in inputs:
        p = Path(inp)
        if not p.exists():
            raise BatchError(f"{p} does not exist; pass log files or folders holding logs.")
        if p.is_file():
            add(p.parent if p.name == "metadata.yaml" else p)
            continue
        if is_bag_dir(p):
            add(p)
            continue
        here: list[Path] = []
        for d, subdirs, files in os.walk(p):
            dp = Path(d)
            keep = []
            for s in subdirs:
                sp = dp / s
                if s.startswith(".") or _inside(sp, skip):
                    continue
                if is_bag_dir(sp):
                    if _selected(sp, p, globs):
                        here.append(sp)
                else:
                    keep.append(s)
            subdirs[:] = keep
            here.extend(
                dp / f for f in files if not f.startswith(".") and _selected(dp / f, p, globs)
            )
        for q in sorted(here, key=lambda x: x.relative_to(p).as_posix()):
            add(q)
    return found


def log_stem(p: Path) -> str:
    """The name a log's outputs start with: the file's stem, or the bag directory's name."""
    return p.name if p.is_dir() else p.stem


def output_names(logs: Sequence[Path]) -> list[str]:
    """One output name per log, unique in the batch (case-insensitively) and stable between runs.

    The stem where it is unique; where stems collide, the path below the logs' common folder
    joined with '__' (dir1__run), then the suffix too (run_mcap, run_bag); a last resort numbers
    them in input order (run-2).
    """
    stems = [log_stem(p) for p in logs]
    names = list(stems)
    counts = Counter(s.casefold() for s in stems)
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(stems):
        if counts[s.casefold()] > 1:
            groups.setdefault(s.casefold(), []).append(i)
    for idx in groups.values():
        absolute = [logs[i].absolute() for i in idx]
        common = Path(os.path.commonpath([a.parent for a in absolute]))
        longer = [
            "__".join((*a.parent.relative_to(common).parts, stems[i]))
            for i, a in zip(idx, absolute, strict=True)
        ]
        again = Counter(n.casefold() for n in longer)
        for i, n in zip(idx, longer, strict=True):
            suffix = logs[i].suffix.lstrip(".")
            names[i] = f"{n}_{suffix}" if again[n.casefold()] > 1 and suffix else n
    used: set[str] = set()
    for i, n in enumerate(names):
        k, cand = 1, n
        while cand.casefold() in used:
            k += 1
            cand = f"{n}-{k}"
        used.add(cand.casefold())
        names[i] = cand
    return names


@dataclass(frozen=True)
class LogOutputs:
    """Where one log's outputs go: annotated MCAP, events CSV, timeline PNG (with plots)."""

    mcap: Path
    events_csv: Path
    timeline_png: Path | None

    def done(self) -> bool:
        """All present: the events CSV is written last, so this means the log was finished."""
        return all(p.is_file() for p in (self.mcap, self.events_csv, self.timeline_png) if p)


#: `plots` of the batch: False (none), True (into the output folder) or the pictures' folder.
Plots = bool | str


def plots_folder(out_dir: Path, plots: Plots) -> Path | None:
    """Where the pictures go: None (no plots), out_dir (plots=True) or the folder given."""
    if plots is False or plots == "":
        return None
    return Path(out_dir) if plots is True else Path(plots)


def outputs_for(out_dir: Path, name: str, plots: Plots) -> LogOutputs:
    """DIR/NAME.annotated.mcap, DIR/NAME.events.csv and (plots) PLOTS/NAME.timeline.png."""
    pics = plots_folder(out_dir, plots)
    return LogOutputs(
        out_dir / f"{name}.annotated.mcap",
        out_dir / f"{name}.events.csv",
        pics / f"{name}.timeline.png" if pics is not None else None,
    )


# ---------------------------------------------------------------------------------------------
# One log in a worker


@dataclass(frozen=True)
class LogResult:
    """What happened to one log (a row of summary.csv).

    status: "ok", "failed" or "skipped" (done by an earlier run; with skip_existing); reason: the
    one-line error when failed; seconds: wall time spent on it; warnings: damage or oddities found
    while reading/writing (one line each); notes: the pipeline's notes for the user.
    """

    log: str
    name: str
    format: str = ""
    duration_s: float = math.nan
    samples: int = -1
    events: int = 0
    status: str = "ok"
    reason: str = ""
    seconds: float = 0.0
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    #: per stream ("joints", "currents"): (offset ms, std ms), NaN when not estimated
    offsets_ms: tuple[tuple[str, float, float], ...] = ()
    #: Options.digest() of the settings the outputs were made with ("" unknown)
    settings_hash: str = ""

    @property
    def ok(self) -> bool:
        return self.status != "failed"


def one_line(text: str) -> str:
    """Collapse a message onto one line."""
    return " ".join(str(text).split())


_PHASES: Any = None  # the worker's queue of (name, phase) messages to the parent, if any


def _init_worker(phases: Any, threads: int) -> None:
    """Worker process set-up: the parent alone handles Ctrl-C; share the cores between workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    global _PHASES
    _PHASES = phases
    try:
        import numba

        numba.set_num_threads(max(1, min(threads, getattr(numba.config, "NUMBA_NUM_THREADS", 1))))
    except ImportError:  # pragma: no cover - numba is a dependency; the numpy path needs nothing
        pass


def _say(name: str, phase: str) -> None:
    if _PHASES is not None:
        with contextlib.suppress(Exception):  # progress is best effort, never a log's failure
            _PHASES.put((name, phase))


def process_log(
    path: str, name: str, out_dir: str, opts: Options, plots: Plots = False, log: str | None = None
) -> LogResult:
    """Analyse one log and write its outputs under out_dir; every error becomes a failed result.

    Runs in a worker process (local pool or Dask worker). On failure, outputs written by this
    attempt are removed, so a log is either complete (events CSV present) or absent.
    """
    from ..io.open import detect
    from .process import analyse, write_outputs

    t0 = time.perf_counter()
    shown = log if log is not None else path
    outs = outputs_for(Path(out_dir), name, plots)
    fmt = ""
    written: list[Path] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            _say(name, "read")
            fmt = detect(path)[0]
            _rec, res = analyse(path, opts, lambda phase: _say(name, phase))
            _say(name, "write")
            written += write_outputs(path, res, out=outs.mcap, opts=opts)
            pics = plots_folder(Path(out_dir), plots)
            if pics is not None:
                from .plots import write_plots

                _say(name, "plot")
                written += write_plots(res, pics, name)
            written += write_outputs(
                path, res, out=None, events_csv=outs.events_csv, annotate=False
            )
        except Exception as err:  # the log fails, the batch goes on
            for p in written:
                p.unlink(missing_ok=True)
            reason = (
                str(err)
                if isinstance(err, CollisionSensingError)
                else (f"internal error: {type(err).__name__}: {err} (please report it)")
            )
            return LogResult(
                shown,
                name,
                fmt,
                status="failed",
                reason=one_line(reason),
                seconds=time.perf_counter() - t0,
                warnings=_unique(one_line(str(w.message)) for w in caught),
            )
    t = res.aligned.t_ns
    return LogResult(
        shown,
        name,
        fmt,
        duration_s=float(t[-1] - t[0]) * 1e-9 if t.size else 0.0,
        samples=int(t.size),
        events=len(res.events),
        status="ok",
        seconds=time.perf_counter() - t0,
        warnings=_unique(one_line(str(w.message)) for w in caught),
        notes=tuple(res.notes),
        offsets_ms=tuple(
            (
                o.stream,
                o.offset_s * 1e3 if o.how in ("estimated", "settings") else math.nan,
                o.std_s * 1e3 if o.how in ("estimated", "settings") else math.nan,
            )
            for o in res.offsets
        ),
    )


def _unique(items: Iterable[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(items))


# ---------------------------------------------------------------------------------------------
# The batch


class Observer:
    """Hooks the CLI uses to show progress; every method is optional (the defaults do nothing)."""

    def start(self, total: int, skipped: int, workers: int) -> None:
        """The batch begins: `total` logs, `skipped` of them done before, on `workers` workers."""

    def phase(self, name: str, phase: str) -> None:
        """A worker reports the phase it is in for log `name` ("read" first)."""

    def done(self, result: LogResult) -> None:
        """A log finished (ok or failed)."""


@dataclass
class BatchReport:
    """The outcome: one result per log in input order (only the finished ones when interrupted)."""

    results: list[LogResult]
    total: int
    out_dir: Path
    interrupted: bool = False
    written: list[Path] = field(default_factory=list)
    #: logs of earlier runs into the same folder, kept in events.csv and summary.csv
    earlier: list[LogResult] = field(default_factory=list)
    #: logs whose outputs existed but were made with other settings, so were redone
    redone: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[LogResult]:
        return [r for r in self.results if r.status == "failed"]

    @property
    def skipped(self) -> list[LogResult]:
        return [r for r in self.results if r.status == "skipped"]

    @property
    def events(self) -> int:
        return sum(r.events for r in self.results if r.ok)


@dataclass(frozen=True)
class _Item:
    path: Path
    name: str
    log: str


def default_jobs() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_batch(
    logs: Sequence[Path],
    out_dir: Path,
    opts: Options,
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    skip_existing: bool = False,
    plots: Plots = False,
    observer: Observer | None = None,
) -> BatchReport:
    """Process every log; write DIR/<name>.* per log, then DIR/events.csv and DIR/summary.csv.

    Local worker processes (`jobs`, default the CPU count) unless `scheduler` gives the address of
    a Dask distributed scheduler (the workers must see the same file paths). With skip_existing,
    logs whose outputs are all present are not redone. On KeyboardInterrupt the workers are
    stopped, temporary files and this run's outputs of unfinished logs removed, summary.csv lists
    the finished logs, events.csv is not written, and the report says interrupted.
    """
    obs = observer or Observer()
    out_dir = Path(out_dir)
    from .process import ensure_folder

    ensure_folder(out_dir)
    pics = plots_folder(out_dir, plots)
    if pics is not None:
        ensure_folder(pics)
    items = [_Item(p, n, str(p)) for p, n in zip(logs, output_names(logs), strict=True)]
    previous = read_summary(out_dir / SUMMARY_NAME)
    digest = opts.digest()
    results: dict[str, LogResult] = {}
    todo: list[_Item] = []
    redone: list[str] = []
    for it in items:
        outs = outputs_for(out_dir, it.name, plots)
        prev = previous.get(it.name)
        if skip_existing and outs.done():
            if prev is not None and prev.get("settings_hash") == digest:
                results[it.name] = _skipped(it, outs, prev, digest)
                continue
            redone.append(it.name)
        todo.append(it)
    # An earlier run's logs that this one does not redo stay in the combined CSVs (merged).
    names = {it.name for it in items}
    earlier = [
        _earlier(row)
        for name, row in previous.items()
        if name not in names
        and row.get("status") in ("ok", "skipped")
        and outputs_for(out_dir, name, False).events_csv.is_file()
    ]
    workers = 0 if not todo else (1 if scheduler else min(jobs or default_jobs(), len(todo)))
    obs.start(len(items), len(results), workers)
    t_start = time.time()
    interrupted = False
    restore = _term_as_interrupt()
    try:
        if todo and scheduler:
            _run_dask(todo, out_dir, opts, plots, scheduler, results, obs)
        elif todo:
            _run_local(todo, out_dir, opts, plots, workers, results, obs)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        restore()
    ordered = [
        replace(results[it.name], settings_hash=results[it.name].settings_hash or digest)
        for it in items
        if it.name in results
    ]
    report = BatchReport(ordered, len(items), out_dir, interrupted, earlier=earlier, redone=redone)
    if interrupted:
        with _no_interrupts():
            unfinished = [it for it in todo if it.name not in results]
            _remove_partial(out_dir, unfinished, t_start)
            report.written.append(write_summary(out_dir / SUMMARY_NAME, earlier + ordered))
        return report
    for r in report.failed:  # an earlier run's outputs of a log that fails now are stale
        _remove(log_files(out_dir, r.name))
    report.written.append(write_combined_events(out_dir / EVENTS_NAME, earlier + ordered, out_dir))
    report.written.append(write_summary(out_dir / SUMMARY_NAME, earlier + ordered))
    return report


def _earlier(row: dict[str, str]) -> LogResult:
    """An earlier run's row of summary.csv, carried into this run's combined CSVs."""

    def num(key: str) -> float:
        try:
            return float(row.get(key) or "nan")
        except ValueError:
            return math.nan

    offs = tuple(
        (stream, num(f"{key}_offset_ms"), num(f"{key}_offset_std_ms"))
        for stream, key in (("joints", "joint"), ("currents", "current"))
        if row.get(f"{key}_offset_ms")
    )
    samples = num("samples")
    return LogResult(
        row.get("log", ""),
        row["name"],
        row.get("format", ""),
        duration_s=num("duration_s"),
        samples=int(samples) if math.isfinite(samples) else -1,
        events=int(num("events")) if math.isfinite(num("events")) else 0,
        status=row.get("status", "ok"),
        reason=row.get("reason", ""),
        seconds=num("seconds"),
        warnings=tuple(w for w in (row.get("warnings") or "").split("; ") if w),
        offsets_ms=offs,
        settings_hash=row.get("settings_hash", ""),
    )


def _term_as_interrupt() -> Any:
    """SIGTERM (a job scheduler stopping the batch) stops it as Ctrl-C does; returns the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def _raise(_sig: int, _frame: object) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, _raise)
    return lambda: signal.signal(signal.SIGTERM, old)


def _skipped(it: _Item, outs: LogOutputs, prev: dict[str, str] | None, digest: str) -> LogResult:
    with outs.events_csv.open(encoding="utf-8") as f:
        n_events = max(0, sum(1 for _ in csv.reader(f)) - 1)
    dur, samples, fmt = math.nan, -1, ""
    offs: list[tuple[str, float, float]] = []
    if prev is not None:
        try:
            dur = float(prev.get("duration_s") or "nan")
            samples = int(prev.get("samples") or -1)
            for stream, key in (("joints", "joint"), ("currents", "current")):
                if prev.get(f"{key}_offset_ms"):  # an earlier run's estimate, carried over
                    offs.append(
                        (
                            stream,
                            float(prev[f"{key}_offset_ms"]),
                            float(prev.get(f"{key}_offset_std_ms") or "nan"),
                        )
                    )
        except ValueError:
            pass
        fmt = prev.get("format", "")
    return LogResult(
        it.log,
        it.name,
        fmt,
        duration_s=dur,
        samples=samples,
        events=n_events,
        status="skipped",
        reason="outputs exist (--skip-existing)",
        offsets_ms=tuple(offs),
        settings_hash=digest,
    )


def _mp_context() -> Any:
    # forkserver: workers start from a clean single-threaded server process (forking the parent
    # would copy its progress-bar thread's locks); spawn where forkserver does not exist.
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
    if "forkserver" in methods:
        ctx.set_forkserver_preload(["collision_sensing.app.process"])
    return ctx


def _run_local(
    todo: list[_Item],
    out_dir: Path,
    opts: Options,
    plots: Plots,
    workers: int,
    results: dict[str, LogResult],
    obs: Observer,
    task: Any = None,
) -> None:
    """Run the logs in a process pool; when a worker dies (a crash in native code), the logs that
    were running become suspects and are rerun one at a time, so the crash is pinned on one log,
    which is reported failed, and every other log still gets its result."""
    task = task or process_log  # tests pass a stand-in that crashes its worker
    ctx = _mp_context()
    # SimpleQueue: a put is written to the pipe at once, so a log's "read" message survives its
    # worker's crash (that is how a crash is pinned on the logs that were running).
    phases = ctx.SimpleQueue()
    suspects: set[str] = set()
    try:
        while True:
            remaining = [it for it in todo if it.name not in results]
            if not remaining:
                return
            alone = [it for it in remaining if it.name in suspects]
            batch = alone or remaining
            n = 1 if alone else min(workers, len(remaining))
            threads = max(1, default_jobs() // n)
            broken, started = _pool_round(
                ctx, phases, batch, n, threads, task, out_dir, opts, plots, results, obs
            )
            if not broken:
                continue
            running = [it for it in batch if it.name not in results and it.name in started]
            if alone:  # one worker: the log it was on is the one that kills it
                culprit = (
                    running[0] if running else next(it for it in batch if it.name not in results)
                )
                r = LogResult(
                    culprit.log,
                    culprit.name,
                    status="failed",
                    reason="the worker process died while processing it (a crash "
                    "in a native library?)",
                )
                results[culprit.name] = r
                obs.done(r)
            else:
                suspects |= {it.name for it in (running or batch) if it.name not in results}
    finally:
        phases.close()


def _pool_round(
    ctx: Any,
    phases: Any,
    batch: list[_Item],
    n: int,
    threads: int,
    task: Any,
    out_dir: Path,
    opts: Options,
    plots: Plots,
    results: dict[str, LogResult],
    obs: Observer,
) -> tuple[bool, set[str]]:
    """One process pool over `batch`: (whether a worker died, the logs that started)."""
    started: set[str] = set()
    ex = ProcessPoolExecutor(
        max_workers=n, mp_context=ctx, initializer=_init_worker, initargs=(phases, threads)
    )
    futs: dict[Future[LogResult], _Item] = {}
    broken = False
    try:
        for it in batch:
            futs[ex.submit(task, str(it.path), it.name, str(out_dir), opts, plots, it.log)] = it
        pending = set(futs)
        while pending:
            done, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            _drain(phases, obs, started)
            for f in done:
                try:
                    r = f.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                results[futs[f].name] = r
                obs.done(r)
    except BaseException:
        with _no_interrupts():
            _stop_pool(ex)
        raise
    ex.shutdown(wait=True)
    _drain(phases, obs, started)
    return broken, started


def _drain(phases: Any, obs: Observer, started: set[str]) -> None:
    try:
        while not phases.empty():
            name, phase = phases.get()
            started.add(name)
            obs.phase(name, phase)
    except (OSError, EOFError, ValueError):  # progress is best effort
        return


@contextlib.contextmanager
def _no_interrupts() -> Iterator[None]:
    """Hold off a second Ctrl-C while the first one is being cleaned up after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _stop_pool(ex: ProcessPoolExecutor) -> None:
    """Stop the workers now (Ctrl-C): nothing queued starts, nothing running finishes."""
    terminate = getattr(ex, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    procs = list((getattr(ex, "_processes", None) or {}).values())
    for p in procs:
        p.terminate()
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(timeout=10)


def _run_dask(
    todo: list[_Item],
    out_dir: Path,
    opts: Options,
    plots: Plots,
    scheduler: str,
    results: dict[str, LogResult],
    obs: Observer,
) -> None:
    try:
        import dask.distributed
    except ImportError as err:
        raise BatchError(
            "--scheduler needs Dask distributed: pip install 'collision-sensing[cluster]'."
        ) from err
    try:
        dd: Any = dask.distributed  # untyped: keep mypy's strictness to our own code
        client = dd.Client(scheduler, timeout=30, set_as_default=False)
    except (OSError, TimeoutError) as err:
        raise BatchError(
            f"Could not connect to the Dask scheduler at {scheduler}: {err}; check "
            "the address (tcp://HOST:PORT) and that the scheduler runs."
        ) from err
    # Paths go to other machines as they are written here, made absolute (not resolved: the
    # events' `log` column is the name the user sees, symlinks included).
    run_id = uuid.uuid4().hex[:8]
    futs: list[Any] = []
    try:
        by_key = {}
        for it in todo:
            f = client.submit(
                process_log,
                str(it.path.absolute()),
                it.name,
                str(out_dir.absolute()),
                opts,
                plots,
                it.log,
                key=f"cs-batch-{run_id}-{it.name}",
                pure=False,
            )
            by_key[f.key] = it
            futs.append(f)
        for f in dd.as_completed(futs, loop=client.loop):
            it = by_key[f.key]
            try:
                r = f.result()
            except Exception as err:  # the worker died or the task was lost
                r = LogResult(
                    it.log,
                    it.name,
                    status="failed",
                    reason=one_line(f"Dask worker error: {type(err).__name__}: {err}"),
                )
            results[it.name] = r
            obs.done(r)
    except BaseException:
        if futs:
            client.cancel(futs)
        raise
    finally:
        client.close()


def log_files(out_dir: Path, name: str) -> list[Path]:
    """Every output of the log `name` present in out_dir (MCAP, events CSV, PNGs)."""
    outs = outputs_for(out_dir, name, True)
    event_png = re.compile(rf"{re.escape(name)}\.event\d+\.png")
    pngs = [
        p for p in out_dir.glob(f"{glob.escape(name)}.event*.png") if event_png.fullmatch(p.name)
    ]
    return [p for p in (outs.mcap, outs.events_csv, outs.timeline_png) if p and p.is_file()] + pngs


def _remove(paths: Iterable[Path], since: float = -math.inf) -> None:
    for p in paths:
        with contextlib.suppress(OSError):
            if p.stat().st_mtime >= since:
                p.unlink()


def _remove_partial(out_dir: Path, unfinished: list[_Item], since: float) -> None:
    """After an interrupt: the outputs this run wrote for unfinished logs, and their temporary
    files left by terminated workers (only those: another run may be writing into out_dir)."""
    for it in unfinished:
        _remove(log_files(out_dir, it.name), since)
        _remove(out_dir.glob(f".{glob.escape(it.name)}.*{TMP_SUFFIX}"), since)


# ---------------------------------------------------------------------------------------------
# The combined files


def write_combined_events(path: Path, results: Sequence[LogResult], out_dir: Path) -> Path:
    """The per-log events CSVs one after the other (one header), in input order."""
    from ..core.types import EVENT_COLUMNS
    from ..io.tables import EVENT_EXTRA_COLUMNS

    parts = [",".join((*EVENT_COLUMNS, *EVENT_EXTRA_COLUMNS)) + "\n"]
    for r in results:
        if not r.ok:
            continue
        src = outputs_for(out_dir, r.name, False).events_csv
        try:
            text = src.read_text(encoding="utf-8")
        except OSError as err:
            raise OutputError(f"Could not read {src} for {path}: {err.strerror or err}.") from err
        body = text.split("\n", 1)[1] if "\n" in text else ""
        parts.append(body)
    return write_text(path, "".join(parts))


def _fmt(x: float, digits: int) -> str:
    return "" if x is None or math.isnan(x) else f"{x:.{digits}f}"


def _offset_cells(r: LogResult) -> list[str]:
    """joint_offset_ms, joint_offset_std_ms, current_offset_ms, current_offset_std_ms."""
    by = {name: (v, sd) for name, v, sd in r.offsets_ms}
    out: list[str] = []
    for stream in ("joints", "currents"):
        v, sd = by.get(stream, (math.nan, math.nan))
        out += [_fmt(v, 4), _fmt(sd, 4)]
    return out


def write_summary(path: Path, results: Sequence[LogResult]) -> Path:
    """summary.csv: one row per log (SUMMARY_COLUMNS)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_COLUMNS)
    for r in results:
        w.writerow(
            [
                r.log,
                r.format,
                _fmt(r.duration_s, 3),
                "" if r.samples < 0 else r.samples,
                r.events if r.ok else "",
                r.status,
                r.reason,
                _fmt(r.seconds, 3),
                r.name,
                "; ".join(r.warnings),
                *_offset_cells(r),
                r.settings_hash,
            ]
        )
    return write_text(path, buf.getvalue())


def read_summary(path: Path) -> dict[str, dict[str, str]]:
    """An earlier summary.csv by output name ({} when there is none or it is unreadable)."""
    try:
        with path.open(encoding="utf-8", newline="") as f:
            return {row["name"]: row for row in csv.DictReader(f) if row.get("name")}
    except (OSError, csv.Error, KeyError):
        return {}
