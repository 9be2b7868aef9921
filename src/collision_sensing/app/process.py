"""One log through the whole tool: open it, pick the robot model and settings, run the pipeline,
write the annotated MCAP and the CSVs. The CLI commands and the batch runner call these."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core.model import Arm
from ..core.pipeline import Progress, run
from ..core.settings import Settings
from ..core.tftree import TfSource
from ..core.types import Recording, Result
from ..errors import ConfigError, DataError, MissingJointError, OutputError
from ..io.open import open_log
from ..io.tables import write_events_csv, write_samples
from ..io.writer import write_annotated
from .config import load_arm
from .options import Options


def read_log(
    path: str | os.PathLike[str], opts: Options, log_time: tuple[int, int] | None = None
) -> Recording:
    """The log's recording, with the topics the options name (log_time: a window of it)."""
    return open_log(
        path,
        ft_topic=opts.ft_topic,
        joint_topic=opts.joint_topic,
        current_topic=opts.current_topic,
        log_time=log_time,
    )


#: A window's chunks are read this much wider in log time than its F/T stamps (receipt delays,
#: the joint and current context), ns.
LOG_TIME_SLACK_NS = 4_000_000_000


def arm_of(path: str | os.PathLike[str], rec: Recording, opts: Options) -> Arm:
    """The arm above the sensor for this log: --urdf, --robot or its /robot_description."""
    return load_arm(
        urdf_path=opts.urdf,
        robot=opts.robot,
        urdf_text=rec.urdf,
        sensor_frame=rec.ft_frame,
        origin=str(path),
        **opts.model_options(),
    )


def check_model_fits(rec: Recording, arm: Arm, opts: Options) -> None:
    """The robot model and the settings against the log (the one place for these checks):
    MissingJointError when none of the model's joints has data in the log (another robot's
    model); ConfigError naming a [torque_constants] or [joints.fixed] joint the model lacks.
    (A moving model joint the log lacks is core.columns' error.)"""
    s = opts.settings()
    own = [n for k, n in enumerate(arm.joint_names) if arm.mimic_leader[k] < 0]
    have = set(rec.joint_names)
    if own and not (set(own) & have) and not all(n in s.joints_fixed for n in own):
        topic = rec.topics.get("joints", "joint channel")
        raise MissingJointError(
            f"{rec.source}: none of the robot model's joints ({', '.join(own)}) is in {topic} "
            f"(it has: {', '.join(rec.joint_names) or 'no joints'}); the model is of another "
            "robot: check --urdf / --robot."
        )
    where = opts.config or "settings"
    for table, names in (
        ("torque_constants", s.torque_constants),
        ("joints.fixed", s.joints_fixed),
    ):
        unknown = [n for n in names if n not in arm.joint_names]
        if unknown:
            raise ConfigError(
                f"{where}: [{table}] names joint(s) {', '.join(unknown)} that the robot model "
                f"'{arm.model.name}' lacks; its joints: {', '.join(arm.joint_names)}."
            )


def analyse(
    path: str | os.PathLike[str],
    opts: Options,
    progress: Progress | None = None,
    *,
    track_samples: bool = False,
    full: bool = False,
) -> tuple[Recording, Result]:
    """Read a log and run the pipeline on it (track_samples: localise every contact sample, for
    the per-sample CSV).

    A log longer than the window setting (window_s, plus the windows' margins) is read and
    processed in windows (core/windows.py) when it is an indexed MCAP and neither breakpoints
    nor auto-calibration are asked for; the Recording returned is then the first window's, and
    the Result holds in `aligned` only the rows the outputs need unless full or track_samples."""
    say = progress or (lambda _p: None)
    with compile_notices(say) as compiled:
        say("read")
        s = opts.settings()
        notes: list[str] = []
        span = _windowed(path, opts, s)
        if span is not None:
            rec, res = analyse_windowed(path, opts, progress, full=track_samples or full, span=span)
        else:
            rec = read_log(path, opts)
            arm = arm_of(path, rec, opts)
            check_model_fits(rec, arm, opts)
            if opts.calibration is not None:
                from ..io.calibration import load_calibration

                arm = load_calibration(opts.calibration, arm)
            elif opts.auto_calibrate:
                from ..core.calibration import auto_calibrate, auto_calibrate_message

                say("calibrate")
                arm, cal = auto_calibrate(rec, arm, s)
                notes.append(auto_calibrate_message(cal))
            res = run(rec, arm, s, say, track_samples=track_samples)
    if compiled:
        notes.append(compile_note(compiled))
    if notes:
        res = replace(res, notes=(*res.notes, *notes))
    return rec, res


def _windowed(path: str | os.PathLike[str], opts: Options, s: Settings) -> tuple[int, int] | None:
    """The log time span of a log to process in windows, else None."""
    from ..core.windows import margin_s
    from ..io.open import log_span

    if not s.window_s > 0 or s.breakpoints or opts.auto_calibrate:
        return None
    span = log_span(path, max_gap_s=margin_s(s))  # a clock jump or pause: read whole
    if span is None or (span[1] - span[0]) * 1e-9 <= s.window_s + 2 * margin_s(s):
        return None
    return span


def analyse_windowed(
    path: str | os.PathLike[str],
    opts: Options,
    progress: Progress | None = None,
    *,
    full: bool = False,
    window_s: float | None = None,
    span: tuple[int, int] | None = None,
) -> tuple[Recording, Result]:
    """`analyse` in windows (see there) of an indexed MCAP, whatever its length: the first pass
    over the first window_s setting's seconds, then windows of window_s (default the setting;
    inf: one window with the same first pass, the reference the windows must equal)."""
    from ..core.pipeline import globals_of
    from ..core.windows import RowSpill, assemble, slice_recording, windows
    from ..io.open import log_span

    s = opts.settings()
    if s.breakpoints:
        raise ValueError("windowed processing does not support [alignment] breakpoints")
    span = span or log_span(path)
    if span is None:
        raise ValueError(f"{path}: not an indexed MCAP; it cannot be read by window")
    say = progress or (lambda _p: None)
    probe_hi = span[0] + round(s.window_s * 1e9)
    first = read_log(path, opts, (span[0], probe_hi + LOG_TIME_SLACK_NS))
    if first.n_ft < 2:
        raise DataError(f"{path}: no F/T samples in the first {s.window_s:g} s of the log.")
    # F/T stamps against log time (receipt delays, another clock): the windows are in stamps
    d = int(first.ft_t_ns[0]) - span[0]
    arm = arm_of(path, first, opts)
    check_model_fits(first, arm, opts)
    if opts.calibration is not None:
        from ..io.calibration import load_calibration

        arm = load_calibration(opts.calibration, arm)
    t_lo = int(first.ft_t_ns[0])
    probe = slice_recording(first, t_lo, t_lo + round(s.window_s * 1e9))
    say("probe")
    fixed = globals_of(run(probe, arm, s), s)
    del probe

    def read(lo: int, hi: int) -> Recording:
        win = (lo - d - LOG_TIME_SLACK_NS, hi - d + LOG_TIME_SLACK_NS)
        return slice_recording(read_log(path, opts, win), lo, hi)

    spill = None if full else RowSpill()
    parts = list(
        windows(read, t_lo, span[1] + d, arm, s, window_s=window_s or s.window_s, fixed=fixed,
                progress=progress, track_samples=full, full=full, spill=spill)
    )  # fmt: skip
    res = assemble(parts, arm, fixed)
    if spill is not None:
        res = replace(res, external_rows=spill.rows)
    return replace(first, notes=tuple(n for n in res.notes if n in first.notes)), res


#: The phase-name prefix of the compile progress lines (the CLI shows these even off a terminal).
COMPILING = "compiling"


def compile_note(compiled: dict[str, float]) -> str:
    """The note after a run that had to compile kernels (the first after an install)."""
    return (
        f"compiled {len(compiled)} numeric kernel(s) in {sum(compiled.values()):.1f} s: the "
        "first run after an install (or after the package changed) compiles them; later runs "
        "load them from numba's cache"
    )


@contextmanager
def compile_notices(say: Progress) -> Iterator[dict[str, float]]:
    """While inside, every numba kernel that has to be compiled (not found in numba's cache)
    says so through `say` before it starts, and its compile time goes into the yielded dict."""
    from ..core import _jit

    compiled: dict[str, float] = {}
    before = (_jit.on_compile_start, _jit.on_compile)
    first = [True]

    def start(name: str) -> None:
        extra = " (the first run after an install compiles them all, once)" if first[0] else ""
        first[0] = False
        say(f"{COMPILING} numeric kernel {name}{extra}")

    def done(name: str, seconds: float) -> None:
        compiled[name] = compiled.get(name, 0.0) + seconds

    _jit.on_compile_start, _jit.on_compile = start, done
    try:
        yield compiled
    finally:
        _jit.on_compile_start, _jit.on_compile = before


#: Name of the annotated MCAP's Metadata record with the stream time offsets.
OFFSETS_METADATA = "collision_sensing/stream_offsets"


def offsets_metadata(res: Result) -> dict[str, dict[str, str]]:
    """The annotated MCAP's Metadata record of the stream offsets: per stream `<stream>_offset_s`,
    `<stream>_offset_std_s` (repr floats) and `<stream>_offset_how`; seconds, positive = the
    stream's stamps late against the F/T stamps."""
    data: dict[str, str] = {}
    for o in res.offsets:
        data[f"{o.stream}_offset_s"] = repr(float(o.offset_s))
        data[f"{o.stream}_offset_std_s"] = repr(float(o.std_s))
        data[f"{o.stream}_offset_how"] = o.how if not o.note else f"{o.how}: {o.note}"
    return {OFFSETS_METADATA: data} if data else {}


def stream_offsets_of(path: str | os.PathLike[str], opts: Options):  # type: ignore[no-untyped-def]
    """The joint (and current) stream offsets of a log as `cs localize` would estimate them
    (for `cs info --check`): (offsets, None) or ((), why) when they cannot be estimated."""
    from .. import errors
    from ..core.columns import joint_columns, joint_positions, take_columns
    from ..core.pipeline import stream_offsets

    s = opts.settings()
    rec = read_log(path, opts)
    try:
        arm = arm_of(path, rec, opts)
    except errors.ModelError as err:
        return (), str(err)
    check_model_fits(rec, arm, opts)
    q, qd, _ = joint_positions(rec, arm, s)
    if qd is not None and not np.isfinite(qd).all():
        qd = None
    cur = None
    if rec.current is not None and rec.current_t_ns is not None:
        cur = take_columns(rec.current, joint_columns(arm, rec.current_names, "currents")[0])
    return stream_offsets(rec, arm, s, q, qd, cur), None


def default_output(path: str | os.PathLike[str]) -> Path:
    """LOG_STEM.annotated.mcap beside the input: for a bag directory, or a file inside one (its
    .db3 or .mcap beside a metadata.yaml), beside the directory, never inside the bag."""
    p = Path(path).resolve()
    if p.is_dir():
        return p.parent / f"{p.name}.annotated.mcap"
    if (p.parent / "metadata.yaml").is_file():
        return p.parent.parent / f"{p.parent.name}.annotated.mcap"
    return p.parent / f"{p.stem}.annotated.mcap"


def ensure_folder(folder: str | os.PathLike[str]) -> str | None:
    """Create an output folder (and its parents) that does not exist yet: the one rule of every
    command. A note saying it was created, or None when it was there; OutputError if it cannot
    be made."""
    d = Path(folder)
    if d.is_dir():
        return None
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(
            f"Could not create the output folder {d}: {err.strerror or err}."
        ) from err
    return f"created the folder {d} (it did not exist)"


def ensure_folders(
    files: Sequence[Path | None] = (), dirs: Sequence[Path | None] = ()
) -> list[str]:
    """ensure_folder for the folders of output files and for output folders ('-', standard
    output, has none); the notes."""
    want = [Path(f).parent for f in files if f is not None and str(f) != "-"]
    want += [Path(d) for d in dirs if d is not None]
    notes: list[str] = []
    for d in dict.fromkeys(want):
        note = ensure_folder(d)
        if note:
            notes.append(note)
    return notes


def check_output(out: Path, inputs: list[Path]) -> None:
    """Refuse to write over an input, or inside an input bag folder."""
    o = out.resolve()
    for i in inputs:
        r = i.resolve()
        if o == r or (r.is_dir() and r in o.parents):
            raise OutputError(
                f"refusing to write {out}: it is (inside) the input {i}; "
                "choose another output path."
            )


def write_outputs(
    path: str | os.PathLike[str],
    res: Result,
    *,
    out: Path | None,
    events_csv: Path | None = None,
    samples_csv: Path | None = None,
    annotate: bool = True,
    opts: Options | None = None,
    samples_format: str | None = None,
) -> list[Path]:
    """Write the annotated MCAP (unless annotate is False) and the requested CSVs, atomically.

    Every output is refused if it is an input (the log, and the --urdf and --config files in
    opts) or another output. If one fails (or is interrupted), those already written go too: no
    partial set of outputs is left.
    """
    extra = () if opts is None else (opts.urdf, opts.config)
    inputs = [Path(path)] + [Path(p) for p in extra if p]
    if (Path(path).parent / "metadata.yaml").is_file():  # a file of a ROS 2 bag: the bag too
        inputs.append(Path(path).parent)
    targets = [t for t in (out if annotate else None, events_csv, samples_csv) if t is not None]
    targets = [t for t in targets if str(t) != "-"]  # standard output
    for k, t in enumerate(targets):
        check_output(t, inputs)
        if any(t.resolve() == u.resolve() for u in targets[:k]):
            raise OutputError(f"{t} is given for two outputs; choose a path for each.")
    written: list[Path] = []
    tf_rate = (opts or Options()).settings().tf_rate_hz
    try:
        _write_all(path, res, written, out if annotate else None, events_csv, samples_csv, tf_rate,
                   samples_format)  # fmt: skip
    except BaseException:
        for p in written:
            if str(p) != "-":
                p.unlink(missing_ok=True)
        raise
    return written


def _write_all(
    path: str | os.PathLike[str],
    res: Result,
    written: list[Path],
    out: Path | None,
    events_csv: Path | None,
    samples_csv: Path | None,
    tf_rate_hz: float = 100.0,
    samples_format: str | None = None,
) -> None:
    if out is not None:
        tf = TfSource(res.arm, res.aligned, tuple(res.events), tf_rate_hz)
        written.append(
            write_annotated(
                path,
                out,
                ext_t_ns=res.ft_t_ns,
                ext_wrench=None if res.external_rows is not None else res.external,
                ext_rows=res.external_rows,
                frame=res.arm.sensor_link,
                events=res.events,
                tf=tf,
                metadata=offsets_metadata(res),
            )
        )
    if events_csv is not None:
        written.append(write_events_csv(events_csv, res.events))
    if samples_csv is not None:
        names = [res.arm.link_names[i] if i >= 0 else "" for i in res.track.link]
        written.append(
            write_samples(
                samples_csv,
                samples_format,
                t_ns=res.aligned.t_ns,
                wrench=res.aligned.wrench,
                ext_wrench=res.external,
                contact=res.detection.contact,
                link=names,
                point=res.track.point,
                force=res.track.force,
            )
        )


#: How core.align words the note on F/T samples outside the joint data's span (the derivative
#: window's ends included); tests/test_cli_localize.py pins the wording.
_EDGE_NOTE = "F/T samples lie outside the joint data's time span"


def notes_for_user(rec: Recording, res: Result, verbose: bool = False) -> list[str]:
    """The pipeline's notes worth printing (the reader's own were shown as warnings already).

    The note on unanalysed samples at the ends is only printed with `verbose` when the joint
    data span the F/T data to within a joint period: then it names just the derivative window's
    ends, which every log loses; when the joint data start late or end early, it matters and is
    always printed.
    """
    out = []
    for note in res.notes:
        if note in rec.notes:
            continue
        if _EDGE_NOTE in note and not verbose and _joints_span_ft(rec):
            continue
        out.append(note)
    return out


def _joints_span_ft(rec: Recording) -> bool:
    tj, tf = np.asarray(rec.joint_t_ns), np.asarray(rec.ft_t_ns)
    if tj.size < 2 or tf.size == 0:
        return False
    period = float(np.median(np.diff(np.sort(tj))))
    return bool(tj.min() <= tf.min() + period and tj.max() >= tf.max() - period)
