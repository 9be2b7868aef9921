"""A recording to collision events: align, compensate, detect, isolate, localise, summarise.

This is the one composition of the core; `cs localize`, `cs export` and `cs batch` all call `run`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import PurePath
from typing import cast

import numpy as np

from ..errors import DataError
from ._detect_kernel import prefix as prefix_sums
from .align import Aligned, align, causal, rederive
from .columns import joint_columns, joint_positions, noise_cov, take_columns
from .detect import Detection, detect, rebase
from .dynamics import joint_torques, sensor_wrench
from .filters import butter2, filtfilt_spans, noise_gain
from .kinematics import LinkPoses, forward_kinematics
from .localize import Solver, localize
from .model import Arm
from .offsets import estimate_offsets
from .settings import Settings
from .stats import chi2_isf
from .surfaces import arm_surfaces, nearest_on_link
from .types import Array, ContactEstimate, Event, Recording, Result, SampleTrack, StreamOffset

#: A current jump counts when it exceeds this many noise sigmas (the scale-free rule).
JUMP_SIGMAS = 6.0
#: Relative spread of link-frame points (in their own sigmas) above which a contact is sliding.
SLIDE_SIGMAS = 6.0
#: Context filtered on each side of a contact, in time constants of the low-pass (1/(ζ ω_c) for
#: the Butterworth's ζ = 1/√2): its start-up transient is e^-22 ≈ 3e-10 of a step by the contact.
LOWPASS_CONTEXT = 22.0
#: Contact-free stretches used to measure how model error averages out.
INFLATION_ROWS = 4000
#: Half-width of the window around t_peak used for the force and for a sliding point, s.
PEAK_WINDOW_S = 0.005

Progress = Callable[[str], None]


def _lowpass(fc_hz: float, fs_hz: float) -> tuple[tuple[Array, Array] | None, float]:
    """The zero-phase Butterworth low-pass (b, a) (None when the cut-off is off or too close to
    Nyquist) and the factor by which it reduces white-noise variance."""
    if fc_hz <= 0 or fc_hz >= 0.45 * fs_hz:
        return None, 1.0
    ba = butter2(fc_hz, fs_hz)
    return ba, noise_gain(*ba)


@dataclass(frozen=True, eq=False)
class Globals:
    """What the pipeline measures on the whole log, fixed beforehand for windowed processing
    (core/windows.py): with these given, every output sample and event depends only on the
    samples within a few offset windows of it.

    offsets: the stream offsets as applied; cov, cov_jump (6, 6): the residual's per-sample noise
    covariance and the detection jump's; dt_s: the F/T sample period; origin_ns: the origin of
    the detection offset's block grid; grid_at (origin ns, step ns): the joints' uniform grid;
    joint_noise (σ_q, σ_q̇); current_sigma: per-joint current (or effort) noise; inflation (9,):
    model-error variance ratios at N = 4 .. 1024 samples (see `inflation_ratios`)."""

    offsets: tuple[StreamOffset, ...]
    cov: Array
    cov_jump: Array
    dt_s: float
    origin_ns: int
    grid_at: tuple[int, float]
    joint_noise: tuple[Array, Array]
    current_sigma: Array | None
    inflation: Array


def run(
    rec: Recording,
    arm: Arm,
    settings: Settings | None = None,
    progress: Progress | None = None,
    *,
    track_samples: bool = False,
    fixed: Globals | None = None,
) -> Result:
    """The whole pipeline on one recording (see the module docstring and METHOD.md section 5).

    track_samples: localise every contact sample for `Result.track` (the per-sample CSV); without
    it the track holds what the event summaries localised (block means, a few milliseconds apart,
    at each block's middle sample). fixed: the whole log's measurements when `rec` is a window
    of it (core/windows.py; the reaction-aware breakpoints are not supported then)."""
    s = settings or Settings()
    if fixed is not None and s.breakpoints:
        raise ValueError("windowed processing does not support [alignment] breakpoints")
    say = progress or (lambda _phase: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    notes: list[str] = list(rec.notes)

    say("align")
    qj, qdj, n1 = joint_positions(rec, arm, s)
    notes += n1
    if qdj is not None and not np.isfinite(qdj).all():
        qdj = None  # some messages lacked velocities: differentiate q instead
    cur = None
    kt = np.full(arm.n_joints, np.nan)
    ccols = np.full(arm.n_joints, -1)
    if rec.current is not None and rec.current_t_ns is not None:
        ccols, _ = joint_columns(arm, rec.current_names, "currents")
        cur = take_columns(rec.current, ccols)
        for k, name in enumerate(arm.joint_names):
            # a mimic joint has no motor of its own: its leader's current drives the pair
            kt[k] = np.nan if arm.mimic_leader[k] >= 0 else s.torque_constants.get(name, np.nan)
    timings["align"] = time.perf_counter() - t0
    say("offsets")
    t1 = time.perf_counter()
    try:
        offsets = stream_offsets(rec, arm, s, qj, qdj, cur) if fixed is None else fixed.offsets
    except DataError as err:
        raise DataError(_name_channels(rec, str(err))) from None
    notes += [o.text() for o in offsets]
    joint_t_ns = rec.joint_t_ns - np.int64(round(offsets[0].offset_s * 1e9))
    current_t_ns = rec.current_t_ns
    if current_t_ns is not None and len(offsets) > 1:
        current_t_ns = current_t_ns - np.int64(round(offsets[1].offset_s * 1e9))
    # /joint_states effort, the joint torque in N m, when logged: the joint-torque evidence of
    # isolation (in place of the currents; scale known). Link-side by default; motor-side effort
    # also holds the rotor inertia and friction, which are not removed (a least-squares fit of
    # them on contact-free motion was tried: on a static arm it fitted noise and picked a wrong
    # link), as with the currents.
    eff = None
    if rec.joint_effort is not None and s.joint_effort != "off":
        eff = take_columns(rec.joint_effort, joint_columns(arm, rec.joint_names, "joints")[0])
    if eff is not None and eff.size and np.isfinite(eff).mean() > 0.99:
        cur = np.where(np.isfinite(eff), eff, 0.0)
        current_t_ns = joint_t_ns
        kt = np.where(arm.mimic_leader >= 0, np.nan, 1.0)
        notes.append(
            f"joints: isolation from the logged effort ({s.joint_effort}-side, N m)"
            + (
                "; rotor inertia and friction in it are not removed"
                if s.joint_effort == "motor"
                else ""
            )
        )
    timings["offsets"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    try:
        al = align(
            rec.ft_t_ns,
            rec.wrench,
            joint_t_ns,
            qj,
            qd=qdj,
            current_t_ns=current_t_ns,
            current=cur,
            wrench_sign=s.wrench_sign,
            derivative_window_s=s.derivative_window_s,
            derivative_polyorder=s.derivative_polyorder,
            max_joint_gap_s=s.max_joint_gap_s,
            fuse_velocity=s.fuse_joint_velocity,
            grid_at=None if fixed is None else fixed.grid_at,
            joint_noise=None if fixed is None else fixed.joint_noise,
        )
    except DataError as err:  # name the channels the core only knows by role
        raise DataError(_name_channels(rec, str(err))) from None
    notes += al.notes
    timings["align"] += time.perf_counter() - t1

    say("compensate")
    t1 = time.perf_counter()
    g = np.asarray(s.gravity, dtype=float)
    model = sensor_wrench(arm, al.q, al.qd, al.qdd, g)
    residual = al.wrench - model
    timings["compensate"] = time.perf_counter() - t1

    say("detect")
    t1 = time.perf_counter()

    def detect_on(res: Array) -> Detection:
        return detect(
            al.t_ns,
            res,
            al.valid,
            noise_cov=noise_cov(s),
            detect_window_s=s.detect_window_s,
            baseline_window_s=s.baseline_window_s,
            baseline_gap_s=s.baseline_gap_s,
            false_alarm_per_sample=s.false_alarm_per_sample,
            release_probability=s.release_probability,
            min_duration_s=s.min_duration_s,
            merge_gap_s=s.merge_gap_s,
            onset_search_s=s.onset_search_s,
            offset_window_s=s.offset_window_s,
            fixed=None
            if fixed is None
            else (fixed.cov, fixed.cov_jump, fixed.dt_s, fixed.origin_ns),
        )

    # The arm reacts to a contact: q̈ bursts at its onset and end. A centred fit smears that burst
    # into the samples before the onset (the compensated wrench would rise early and the
    # detection lead its contact). So: detect on joints fitted causally (nothing from after a
    # sample: no detection can lead), then fit them again centred with breakpoints at the
    # contacts found (no fit crosses one) for the compensated wrench the contacts are localised
    # from, with offset, noise and pre-onset levels measured on it (METHOD.md section 5).
    if s.breakpoints and al.fit is not None:
        al_c = causal(al)
        model_c = sensor_wrench(arm, al_c.q, al_c.qd, al_c.qdd, g)
        det = detect_on(al.wrench - model_c)
        del model_c
        if det.events.shape[0]:
            al, changed = rederive(
                al,
                al.t_ns[det.events[:, 0]],
                al.t_ns[np.maximum(det.events[:, 1] - 1, 0)],
                min_half_s=s.derivative_min_half_s,
                growth=s.derivative_growth,
            )
            idx = np.flatnonzero(changed)
            if idx.size:
                model[idx] = sensor_wrench(arm, al.q[idx], al.qd[idx], al.qdd[idx], g)
            residual = al.wrench - model
            det = rebase(
                det,
                al.t_ns,
                residual,
                al.valid,
                noise_cov=noise_cov(s),
                baseline_window_s=s.baseline_window_s,
                baseline_gap_s=s.baseline_gap_s,
                offset_window_s=s.offset_window_s,
            )
    else:
        det = detect_on(residual)
    external = residual - det.offset
    warn = wrench_sign_note(al.wrench, model, det, al.valid, s.wrench_sign) or model_error_note(
        residual_to_noise(external, det, al.valid, al.wrench)
    )
    if warn:
        notes.append(warn)
    timings["detect"] = time.perf_counter() - t1

    say("localise")
    t1 = time.perf_counter()
    n = al.t_ns.size
    track = SampleTrack(
        -np.ones(n, dtype=np.int64), np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    )
    events: list[Event] = []
    dt_s = float(np.median(np.diff(al.t_ns))) * 1e-9 if fixed is None else fixed.dt_s
    lowpass, var_gain = _lowpass(s.contact_lowpass_hz, 1.0 / dt_s)
    step = _localise_step(s.contact_lowpass_hz if lowpass is not None else 0.0, dt_s)
    cur_sigma = (
        _current_sigma(al.current, det.contact & al.valid, s)
        if fixed is None
        else fixed.current_sigma
    )
    log_name = PurePath(rec.source).name if rec.source else ""
    # Zero-phase low-pass around the contacts (linear: filtering then taking each event's
    # pre-onset level off equals filtering each event's own wrench), with LOWPASS_CONTEXT time
    # constants of context each side: as if the whole log had been filtered.
    smooth = residual
    if lowpass is not None:
        context = round(LOWPASS_CONTEXT / (2 * np.pi * s.contact_lowpass_hz * dt_s) * np.sqrt(2))
        smooth = filtfilt_spans(*lowpass, residual, det.events, context)
    # The samples of all events in one vectorised localisation, then a summary each. The
    # summaries localise the means of blocks of `step` samples (1/(4 fc) of the low-pass):
    # averaging a nearly linear problem's data first loses nothing and costs 1/step; the
    # per-sample track (cs export) localises every sample besides.
    preps, blocks = _prepare(
        al, smooth, det, s, step, residual, None if fixed is None else fixed.origin_ns
    )
    if preps:
        W_b, gap_b = (
            max(5, round(s.baseline_window_s / dt_s)),
            max(1, round(s.baseline_gap_s / dt_s)),
        )
        ratios = (
            inflation_ratios(external, det, al.valid, W_b, gap_b)
            if fixed is None
            else fixed.inflation
        )
        inflation = _inflation_of(ratios)
        items = blocks + (
            [_Block(p.sub, p.w, p.fn, al.q[p.sub]) for p in preps] if track_samples else []
        )
        est, poses = _localise_all(
            arm,
            al,
            det,
            preps * (2 if track_samples else 1),
            items,
            step,
            var_gain,
            kt,
            cur_sigma,
            s,
        )
        bounds = np.concatenate([[0], np.cumsum([b.idx.size for b in items])])
        sums = []
        for k, (p, blk) in enumerate(zip(preps, blocks, strict=True)):
            sl = slice(int(bounds[k]), int(bounds[k + 1]))
            e_p = _rows(est, sl)
            if not track_samples:
                _fill_track(track, blk, e_p)
            sm = _summarise(
                arm,
                al,
                p,
                blk,
                e_p,
                LinkPoses(poses.R[sl], poses.p[sl]),
                var_gain,
                step,
                s,
                inflation,
                _local_excess(external, det, al.valid, p, W_b, gap_b),
            )
            if sm is not None:
                sums.append(sm)
        if track_samples:
            for k in range(len(preps), len(items)):
                _fill_track(track, items[k], _rows(est, slice(int(bounds[k]), int(bounds[k + 1]))))
        events = _finish(arm, al, sums, log_name)
    timings["localise"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    return Result(arm, al, model, external, det, events, track, timings, tuple(notes), offsets)


def stream_offsets(
    rec: Recording, arm: Arm, s: Settings, q: Array, qd: Array | None, current: Array | None
) -> tuple[StreamOffset, ...]:
    """The joint stream's offset against the F/T stamps, and the current stream's when the log
    has currents (core/offsets.py; settings [alignment] *_time_offset_s)."""
    j, c = estimate_offsets(
        arm,
        rec.ft_t_ns,
        s.wrench_sign * rec.wrench,
        rec.joint_t_ns,
        q,
        qd,
        rec.current_t_ns if current is not None else None,
        current,
        gravity=np.asarray(s.gravity, dtype=float),
        joint_setting=s.joint_time_offset_s,
        current_setting=s.current_time_offset_s,
        align_kw={
            "derivative_window_s": s.derivative_window_s,
            "derivative_polyorder": s.derivative_polyorder,
            "max_joint_gap_s": s.max_joint_gap_s,
            "fuse_velocity": s.fuse_joint_velocity,
        },
    )
    return (j,) if c is None else (j, c)


#: The contact-free stretch lengths (samples) at which the noise inflation is measured.
INFLATION_NS = 4 * 2 ** np.arange(9)


def _inflation_of(ratios: Array) -> Callable[[int], float]:
    """The noise inflation as a function of N, interpolated in log N (see `inflation_ratios`)."""
    logN = np.log(INFLATION_NS)
    return lambda N: float(np.interp(np.log(max(N, 1)), logN, ratios))


def inflation_ratios(ext: Array, det: Detection, valid: np.ndarray, W: int, gap: int) -> Array:
    """How much the mean of N contact-free samples, against the mean of the W samples ending
    `gap` before them, varies beyond what white noise of covariance det.cov allows (a variance
    ratio, at least 1), at N = INFLATION_NS; measured on up to INFLATION_ROWS evenly spread
    stretches of the log."""
    n = ext.shape[0]
    Ns = INFLATION_NS
    busy = ~valid | det.contact
    cb = np.concatenate([[0], np.cumsum(busy)])
    cs = np.empty((n + 1, ext.shape[1]))
    prefix_sums(np.ascontiguousarray(ext), cs)
    L_inv = np.linalg.inv(np.linalg.cholesky(det.cov))
    ratios = np.ones(Ns.size)
    for k, N in enumerate(Ns):
        t = np.arange(gap + W, n - N)
        if t.size == 0:
            break
        t = t[:: max(1, t.size // INFLATION_ROWS)]
        t = t[cb[t + N] - cb[t - gap - W] == 0]  # the whole stretch contact-free and analysable
        if t.size < 50:
            break
        d = (cs[t + N] - cs[t]) / N - (cs[t - gap] - cs[t - gap - W]) / W
        chi = ((d @ L_inv.T) ** 2).sum(axis=1) / (1.0 / N + 1.0 / W)
        # the median of a chi-square with C dof, for robustness to the odd blip
        ratios[k] = max(1.0, float(np.median(chi)) / chi2_isf(0.5, ext.shape[1]))
    return ratios


def globals_of(res: Result, s: Settings) -> Globals:
    """The whole-log measurements of a `run` on a log (or on a stretch of it long enough to stand
    for it), to process the log in windows with (core/windows.py)."""
    al, det = res.aligned, res.detection
    fit = al.fit
    if fit is None or det.cov_jump is None:
        raise ValueError("the run has no joint fit or jump covariance to take globals from")
    dt_s = float(np.median(np.diff(al.t_ns))) * 1e-9
    return Globals(
        offsets=res.offsets,
        cov=det.cov,
        cov_jump=det.cov_jump,
        dt_s=dt_s,
        origin_ns=int(al.t_ns[0]),
        grid_at=(int(fit.grid[0]), fit.h * 1e9),
        joint_noise=(fit.sigma_q, fit.sigma_qd),
        current_sigma=_current_sigma(al.current, det.contact & al.valid, s),
        inflation=inflation_ratios(
            res.external,
            det,
            al.valid,
            max(5, round(s.baseline_window_s / dt_s)),
            max(1, round(s.baseline_gap_s / dt_s)),
        ),
    )


#: A contact-free residual this many times the sensor noise (RMS, on some axis) is a model error
#: worth a warning (a correct model leaves ~1-3x: q̈ from encoders, a slowly drifting offset).
RESIDUAL_WARN_RATIO = 10.0


def residual_to_noise(residual: Array, det: Detection, valid: np.ndarray, wrench: Array) -> Array:
    """Per axis (C,), the contact-free residual's RMS about its median against the sensor's own
    noise, estimated from sample-to-sample differences of the measured wrench (white noise
    doubles their variance; the smooth motion and model error hardly change from one sample to
    the next). NaN with too few contact-free samples."""
    free = valid & ~det.contact
    pair = free[1:] & free[:-1]
    C = residual.shape[1]
    if pair.sum() < 20:
        return np.full(C, np.nan)
    d = np.diff(wrench, axis=0)[pair]
    noise = 1.4826 * np.median(np.abs(d - np.median(d, axis=0)), axis=0) / np.sqrt(2.0)
    r = residual[free]
    r = r - np.median(r, axis=0)
    rms = np.sqrt(np.mean(r**2, axis=0))
    out: Array = rms / np.maximum(noise, 1e-12)
    return out


def model_error_note(ratio: Array, noise_given: bool = False) -> str | None:
    """The one warning for a log whose contact-free residual is many times the noise, or None."""
    if not np.isfinite(ratio).any() or np.nanmax(ratio) < RESIDUAL_WARN_RATIO:
        return None
    k = int(np.nanargmax(ratio))
    axis = ("force x", "force y", "force z", "torque x", "torque y", "torque z")[k % 6]
    return (
        f"model error: the contact-free residual is {float(ratio[k]):.0f}x the sensor noise "
        f"({axis}), so the robot model does not explain the wrench; the uncertainties include "
        "it, but the positions are less accurate: run `cs calibrate` on contact-free motion, "
        "or check the URDF (masses, sensor frame) and --wrench-sign"
    )


def wrench_sign_note(
    wrench: Array, model: Array, det: Detection, valid: np.ndarray, sign: float
) -> str | None:
    """A warning when the contact-free data say the wrench has the other sign, else None.

    Two tests, either enough: the wrench's variation with the arm's motion against the model's
    (a least-squares slope near -1 instead of +1; needs the model's wrench to vary well beyond
    the noise), and, for an arm at rest, its mean force against the model's weight (the data
    read the weight pointing up: nearer to minus the model than to it, by far)."""
    free = valid & ~det.contact & np.isfinite(wrench).all(axis=1) & np.isfinite(model).all(axis=1)
    if free.sum() < 50:
        return None
    w, m = wrench[free], model[free]
    L_inv = np.linalg.inv(np.linalg.cholesky(det.cov))
    dw, dm = (w - w.mean(axis=0)) @ L_inv.T, (m - m.mean(axis=0)) @ L_inv.T
    flipped = False
    if float((dm**2).sum(axis=1).mean()) > 25.0:  # the model varies 5x the noise
        slope = float((dw * dm).sum() / (dm**2).sum())
        flipped = slope < -0.5
    else:
        fw, fm = w[:, :3].mean(axis=0), m[:, :3].mean(axis=0)
        weight = float(np.linalg.norm(fm))
        flipped = (
            weight > 1.0
            and float(np.linalg.norm(fw + fm)) < 0.25 * weight
            and float(np.linalg.norm(fw - fm)) > 1.5 * weight
        )
    if not flipped:
        return None
    other = -1 if sign > 0 else 1
    return (
        f"wrench sign: the contact-free wrench is minus what the robot model predicts (an arm at "
        f"rest reads its weight pointing up), so the sensor's sign is likely the other one: "
        f"run again with --wrench-sign {other} (or wrench_sign = {other} in the settings)"
    )


def _local_excess(
    ext: Array, det: Detection, valid: np.ndarray, p: _Prepared, W: int, gap: int
) -> Callable[[int], float]:
    """What the contact-free residual around one event reveals about model error that neither
    the baseline nor the sensor noise accounts for: as a function of N, the variance (in units
    of one raw sample's, whitened by det.cov) of a mean over N samples about its window's mean,
    beyond what white noise gives (1/N - 1/W), measured on the event's pre-onset window and on
    the window of the same length starting `gap` after its end (where a closed-loop arm settles
    back from its reaction), the larger of the two; 0 where neither window is contact-free.

    The contact's wrench is its residual against a level interpolated between these windows, so
    a fluctuation of the residual about its local level on a time scale of N samples adds to its
    error as a whole, without averaging out over the contact's N samples. (Tried and left out:
    the step of the residual over the joint fit's half-window next to the contact, for the
    reaction's smeared acceleration; on closed-loop simulations it stayed within the noise while
    the contacts' errors were 10-100 sigma, and it inflated clean logs' sigmas by half.)"""
    n = ext.shape[0]
    L_inv = np.linalg.inv(np.linalg.cholesky(det.cov))
    busy = ~valid | det.contact
    C = ext.shape[1]
    zs = []
    for lo, hi in ((p.base_lo, p.base_hi), (min(p.b + gap, n), min(p.b + gap + W, n))):
        if hi - lo >= max(5, W // 2) and not busy[lo:hi].any():
            z = ext[lo:hi] @ L_inv.T
            zs.append(z - z.mean(axis=0))

    def excess(N: int) -> float:
        out = 0.0
        for z in zs:
            m = z.shape[0]
            k = int(min(max(N, 1), m // 2))
            cs = np.concatenate([np.zeros((1, C)), np.cumsum(z, axis=0)])
            d = (cs[k:] - cs[:-k]) / k
            v = float((d**2).sum(axis=1).mean()) / C
            out = max(out, v - (1.0 / k - 1.0 / m))
        return max(0.0, out)

    return excess


def _current_sigma(current: Array | None, contact: np.ndarray, s: Settings) -> Array | None:
    """Per-joint current noise (A), from settings or from sample-to-sample differences."""
    if current is None:
        return None
    if s.noise_current_a is not None:
        return np.full(current.shape[1], s.noise_current_a)
    free = ~contact
    d = np.diff(current[free], axis=0) if free.sum() > 10 else np.diff(current, axis=0)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0) * 1.4826 / np.sqrt(2.0)
    return np.maximum(mad, 1e-9)


@dataclass(frozen=True, eq=False)
class _Prepared:
    """One event before localisation: its samples `sub` (m,) (at least min_force_n and a fifth of
    the peak force) with the contact's own wrench w (m, 6) (against the pre-onset level,
    low-passed) and force norms fn (m,); the pre-onset window [base_lo, base_hi)."""

    a: int
    b: int
    sub: np.ndarray
    w: Array
    fn: Array
    peak: float
    base_lo: int
    base_hi: int


def _localise_step(fc_hz: float, dt_s: float) -> int:
    """Samples from one localised sample to the next: 1/(4 fc) of the contact low-pass (or 1)."""
    if fc_hz <= 0:
        return 1
    return max(1, int(np.floor(1.0 / (4.0 * fc_hz * dt_s) + 1e-6)))


@dataclass(frozen=True, eq=False)
class _Block:
    """Samples to localise for one event: at samples idx (k,) (for joint torques), the wrenches
    w (k, 6), their force norms fn (k,) and the joint positions q (k, n) for the poses."""

    idx: np.ndarray
    w: Array
    fn: Array
    q: Array


def bias_under_contacts(
    al: Aligned,
    residual: Array,
    det: Detection,
    s: Settings,
    idx: np.ndarray,
    eid: np.ndarray,
    origin_ns: int | None = None,
) -> Array:
    """The residual's level without the contact at samples idx (K,) of events eid (K,), (K, C):
    the pre-onset level (det.baseline, the mean of the baseline window ending baseline_gap_s
    before the onset) and the residual's mean over the same window starting baseline_gap_s after
    the end,
    linearly interpolated in time between the two windows' middles. When the window after the
    contact is not contact-free and analysable (another contact, a gap, the log's end), the
    offset tracker's change over the contact (det.offset) stands in for it.

    origin_ns (windowed processing): times from that origin and each window's mean summed on its
    own, so that the result does not depend on where the arrays start."""
    ev = det.events
    n = al.t_ns.size
    i0, i1 = np.maximum(0, ev[:, 0] - 1), np.minimum(ev[:, 1], n - 1)
    dt_s = (al.t_ns[i1] - al.t_ns[i0]) * 1e-9 / np.maximum(1, i1 - i0)
    W = np.maximum(5, np.round(s.baseline_window_s / dt_s)).astype(np.int64)
    gap = np.maximum(1, np.round(s.baseline_gap_s / dt_s)).astype(np.int64)
    pre_lo, pre_hi = np.maximum(0, ev[:, 0] - gap - W), np.maximum(1, ev[:, 0] - gap)
    post_lo = np.minimum(ev[:, 1] + gap, n)
    post_hi = np.minimum(post_lo + W, n)
    busy = np.concatenate([[0], np.cumsum(~al.valid | det.contact)])
    ok = (post_hi - post_lo >= W) & (busy[post_hi] - busy[post_lo] == 0)
    finite = np.where(np.isfinite(residual), residual, 0.0)  # unanalysable samples may be NaN
    if origin_ns is None:
        cs = np.concatenate([np.zeros((1, residual.shape[1])), np.cumsum(finite, axis=0)])
        post = (cs[post_hi] - cs[post_lo]) / np.maximum(1, post_hi - post_lo)[:, None]
    else:
        post = np.stack(
            [finite[a:b].sum(axis=0) if b > a else np.zeros(finite.shape[1])
             for a, b in zip(post_lo, post_hi, strict=True)]
        ).reshape(-1, finite.shape[1]) / np.maximum(1, post_hi - post_lo)[:, None]  # fmt: skip
    t0 = al.t_ns[0] if origin_ns is None else origin_ns
    t = (al.t_ns - t0).astype(float) * 1e-9
    t_pre = 0.5 * (t[pre_lo] + t[pre_hi - 1])
    t_post = 0.5 * (t[np.maximum(post_lo, 0) % n] + t[np.maximum(post_hi - 1, 0) % n])
    drift = det.offset[np.maximum(ev[:, 1] - 1, 0)] - det.offset[ev[:, 0]]
    t_on, t_end = t[ev[:, 0]], t[np.maximum(ev[:, 1] - 1, 0)]
    pre = det.baseline
    post = np.where(ok[:, None], post, pre + drift)
    t_post = np.where(ok, t_post, t_end)
    t_pre = np.where(ok, t_pre, t_on)
    frac = (t[idx] - t_pre[eid]) / np.maximum(t_post - t_pre, 1e-9)[eid]
    return pre[eid] + frac[:, None] * (post - pre)[eid]


def _prepare(
    al: Aligned,
    smooth: Array,
    det: Detection,
    s: Settings,
    step: int,
    residual: Array,
    origin_ns: int | None = None,
) -> tuple[list[_Prepared], list[_Block]]:
    """The events worth localising (peak force at least min_force_n) and their blocks of `step`
    samples (means of the used ones, placed at their middle sample), all events at once."""
    ev = det.events
    n = al.t_ns.size
    if ev.shape[0] == 0:
        return [], []
    lens = ev[:, 1] - ev[:, 0]
    first = np.concatenate([[0], np.cumsum(lens)[:-1]])
    eid = np.repeat(np.arange(ev.shape[0]), lens)
    idx = np.arange(int(lens.sum())) - np.repeat(first - ev[:, 0], lens)
    # The contact's own wrench: the (low-passed) residual against the level just before it and
    # the level just after it, interpolated in time (a drifting sensor offset and slowly varying
    # model error are not frozen at their pre-onset value under a long contact).
    w = smooth[idx] - bias_under_contacts(al, residual, det, s, idx, eid, origin_ns)
    fn = np.linalg.norm(w[:, :3], axis=1)
    peak = np.maximum.reduceat(fn, first)
    use = (fn >= np.maximum(s.min_force_n, 0.2 * peak)[eid]) & (peak >= s.min_force_n)[eid]
    # The pre-onset window, at the event's own sample rate.
    i0, i1 = np.maximum(0, ev[:, 0] - 1), np.minimum(ev[:, 1], n - 1)
    dt_s = (al.t_ns[i1] - al.t_ns[i0]) * 1e-9 / np.maximum(1, i1 - i0)
    W = np.maximum(5, np.round(s.baseline_window_s / dt_s)).astype(np.int64)
    gap = np.maximum(1, np.round(s.baseline_gap_s / dt_s)).astype(np.int64)
    base_lo, base_hi = np.maximum(0, ev[:, 0] - gap - W), np.maximum(1, ev[:, 0] - gap)
    # Blocks of `step` samples on the sample grid (the used ones of them), never across events.
    idx, w, fn, eid = idx[use], w[use], fn[use], eid[use]
    e_first = np.searchsorted(eid, np.arange(ev.shape[0]))
    key = eid * (n + 1) + (idx - ev[eid, 0]) // step
    b_first = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))[: key.size]
    b_size = np.diff(np.append(b_first, eid.size))
    bw = np.add.reduceat(w, b_first, axis=0) / b_size[:, None] if b_first.size else w[:0]
    b_idx = idx[b_first + (b_size - 1) // 2]
    bfn = np.linalg.norm(bw[:, :3], axis=1)
    # The pose for a block's mean wrench: at its mean joint positions (both averaged alike, so
    # that interpolation error between joint samples averages out as the wrench noise does).
    qa = al.q[idx]
    bq = np.add.reduceat(qa, b_first, axis=0) / b_size[:, None] if b_first.size else qa[:0]
    b_cut = np.searchsorted(eid[b_first], np.arange(1, ev.shape[0]))
    s_cut = e_first[1:]
    preps, blocks = [], []
    for k, (sub, wk, fk, bi, bwk, bfk, bqk) in enumerate(
        zip(
            np.split(idx, s_cut),
            np.split(w, s_cut),
            np.split(fn, s_cut),
            np.split(b_idx, b_cut),
            np.split(bw, b_cut),
            np.split(bfn, b_cut),
            np.split(bq, b_cut),
            strict=True,
        )
    ):
        if peak[k] >= s.min_force_n and sub.size:
            preps.append(
                _Prepared(
                    int(ev[k, 0]),
                    int(ev[k, 1]),
                    sub,
                    wk,
                    fk,
                    float(peak[k]),
                    int(base_lo[k]),
                    int(base_hi[k]),
                )
            )
            blocks.append(_Block(bi, bwk, bfk, bqk))
    return preps, blocks


def _localise_all(
    arm: Arm,
    al: Aligned,
    det: Detection,
    preps: list[_Prepared],
    items: list[_Block],
    step: int,
    var_gain: float,
    kt: Array,
    cur_sigma: Array | None,
    s: Settings,
) -> tuple[ContactEstimate, LinkPoses]:
    """Localise the samples of items[i] (of event preps[i]) all at once, with the joint-torque (or
    current-jump) evidence of each event against its own pre-onset window (every `step`-th
    sample of it)."""
    sub = np.concatenate([b.idx for b in items])
    w = np.concatenate([b.w for b in items])
    counts = np.array([b.idx.size for b in items])
    poses = forward_kinematics(arm, np.concatenate([b.q for b in items]))
    jt, tcov, jumps = None, None, None
    if al.current is not None and cur_sigma is not None:
        base_rows = [np.arange(p.base_lo, p.base_hi, step) for p in preps]
        n_base = np.array([r.size for r in base_rows])
        starts = np.concatenate([[0], np.cumsum(n_base)[:-1]])
        base = np.concatenate(base_rows)
        if np.isfinite(kt).any():
            known = np.isfinite(kt)
            kk = np.where(known, kt, 0.0)
            both = np.concatenate([base, sub])
            tau_model = joint_torques(
                arm, al.q[both], al.qd[both], al.qdd[both], np.asarray(s.gravity, dtype=float)
            )
            rho = al.current[both] * kk - tau_model
            bias = np.add.reduceat(rho[: base.size], starts, axis=0) / n_base[:, None]
            jt = -(rho[base.size :] - np.repeat(bias, counts, axis=0))
            jt[:, ~known] = 0.0
            var = (cur_sigma * kk) ** 2 * (1.0 + 1.0 / max(1, int(n_base.min())))
            tcov = np.diag(np.where(known, np.maximum(var, 1e-12), 1e6))
        else:
            before = np.add.reduceat(al.current[base], starts, axis=0) / n_base[:, None]
            jumps = (
                np.abs(al.current[sub] - np.repeat(before, counts, axis=0))
                > JUMP_SIGMAS * cur_sigma
            )
    est = localize(
        arm,
        poses,
        w,
        cov=det.cov * var_gain,
        solver=cast(Solver, s.solver),
        joint_torque=jt,
        torque_cov=tcov,
        joint_jump=jumps,
    )
    if jt is None:  # the scores are chi-squares only with joint torques
        est = replace(est, candidate_score=None)
    return est, poses


def _rows(est: ContactEstimate, rows: slice | np.ndarray) -> ContactEstimate:
    """The estimates of some rows (every per-sample field indexed alike)."""
    vals = {
        f.name: (
            getattr(est, f.name)[rows]
            if isinstance(getattr(est, f.name), np.ndarray)
            else getattr(est, f.name)
        )
        for f in fields(est)
    }
    return ContactEstimate(**vals)


def _fill_track(track: SampleTrack, blk: _Block, est: ContactEstimate) -> None:
    v = np.asarray(est.valid, dtype=bool)
    idx = blk.idx[v]
    track.link[idx] = est.link[v]
    track.point[idx] = est.point[v]
    track.force[idx] = blk.w[v, :3]


@dataclass(frozen=True, eq=False)
class _Summary:
    """One event before its point is put back on the surface: the chosen link, the sample of
    t_peak, the link-frame point pt and normal nrm (3,), and the rest of it."""

    a: int
    b: int
    link: int
    ambiguous: bool
    candidates: tuple[str, ...]
    i_peak: int
    pt: Array
    nrm: Array
    force: Array
    point_std_mm: float
    direction_std_deg: float


def _summarise(
    arm: Arm,
    al: Aligned,
    p: _Prepared,
    blk: _Block,
    est: ContactEstimate,
    poses: LinkPoses,
    var_gain: float,
    step: int,
    s: Settings,
    inflation: Callable[[int], float],
    excess: Callable[[int], float] = lambda _n: 0.0,
) -> _Summary | None:
    """One event's summary from its blocks of `step` samples, their estimates and poses;
    inflation(N): how much more a mean over N samples varies than white noise would let it."""
    if not est.valid.any():
        return None
    fn, peak, sub = blk.fn, p.peak, blk.idx
    # The link: joint-torque evidence summed over the contact, else the per-sample majority.
    valid = np.asarray(est.valid, dtype=bool)
    central = fn >= s.central_fraction * peak
    votes = valid & central if (valid & central).any() else valid
    links = est.link[votes]
    ambiguous = bool(np.mean(est.ambiguous[votes]) > 0.5)
    candidates: tuple[str, ...] = ()
    if est.candidate_score is not None and np.isfinite(est.candidate_score[votes]).any():
        score = np.where(np.isfinite(est.candidate_score[votes]), est.candidate_score[votes], 0.0)
        seen = np.isfinite(est.candidate_score[votes]).all(axis=0)
        total = np.where(seen, score.sum(axis=0), np.inf)
        order = np.argsort(total)
        link = int(order[0])
        # Summed over blocks of `step` samples: the low-pass leaves neighbouring samples
        # correlated, so a sum at the full rate would count the same evidence several times.
        ambiguous = bool(
            len(order) > 1
            and np.isfinite(total[order[1]])
            and total[order[1]] - total[order[0]] < 9.0
        )
        if ambiguous:
            candidates = tuple(arm.link_names[i] for i in order[1:] if np.isfinite(total[i]))
    else:
        link = int(np.bincount(links).argmax())
        if ambiguous and est.candidate_point is not None:
            seen = np.isfinite(est.candidate_point[votes][:, :, 0]).any(axis=0)
            candidates = tuple(arm.link_names[i] for i in np.flatnonzero(seen) if i != link)

    on_link = est.valid & (est.link == link)
    if not on_link.any():
        on_link = est.valid
    # Points and normals in the link's own frame: constant for a contact that holds still.
    R_l = poses.R[:, link]
    p_l = poses.p[:, link]
    pt_l = np.einsum("tji,tj->ti", R_l, est.point - p_l)
    n_l = np.einsum("tji,tj->ti", R_l, est.normal)
    t_sub = al.t_ns[sub]
    cen = np.flatnonzero(central & on_link)
    if cen.size == 0:
        cen = np.flatnonzero(on_link)
    # t_peak at the full rate: the middle of a held contact's central part, else its maximum.
    cen_all = np.flatnonzero(p.fn >= s.central_fraction * peak)
    i_peak = int(
        p.sub[cen_all[(cen_all.size - 1) // 2]]
        if _is_plateau(p.fn[cen_all], peak)
        else p.sub[cen_all[np.argmax(p.fn[cen_all])]]
    )
    t_peak = int(al.t_ns[i_peak])
    std_mm = est.point_std_mm[cen]
    std_m = np.where(np.isfinite(std_mm), std_mm, 1.0) * 1e-3
    spread = np.linalg.norm(pt_l[cen] - _median(pt_l[cen]), axis=1)
    sliding = bool(_median(spread / np.maximum(std_m, 1e-6)) > SLIDE_SIGMAS)
    half_ns = PEAK_WINDOW_S * 1e9
    sel = np.abs(t_sub[cen] - t_peak) <= half_ns if sliding else np.ones(cen.size, dtype=bool)
    if not sel.any():  # a sliding contact's blocks near t_peak are not central: the nearest one
        sel[np.argmin(np.abs(t_sub[cen] - t_peak))] = True
    near = cen[sel]
    wts = 1.0 / np.maximum(std_m[sel], 1e-6) ** 2
    pt = (pt_l[near] * wts[:, None]).sum(axis=0) / wts.sum()
    nrm = n_l[near].mean(axis=0)
    nrm /= max(float(np.linalg.norm(nrm)), 1e-12)
    # The force from every sample of the contact near t_peak (no localisation needed for it).
    win = np.abs(al.t_ns[p.sub] - t_peak) <= half_ns
    force_S = p.w[win, :3].mean(axis=0)
    # The per-sample sigmas are those of one low-passed sample (variance var_gain of a raw one).
    # A mean over N raw samples (each block holds `step`) against a pre-onset level from n_b
    # samples has variance (1/N + 1/n_b) of a raw sample's: the level's own noise is common to
    # the whole contact and does not average out. Never better than one low-passed sample.
    # Model error (q̈ from encoders, inertials) is coloured and averages out more slowly than
    # white noise: `inflation` measures by how much on the log's contact-free stretches.
    n_b = max(1, p.base_hi - p.base_lo)
    n_pt, n_dir = max(1, near.size * step), max(1, int(win.sum()))
    # Model error the log reveals around the event (`excess`, a variance in raw samples' units)
    # adds to it whole: it does not average out over the contact.
    gain_pt = np.sqrt(
        min(1.0, (1.0 / n_pt + 1.0 / n_b) / var_gain) * inflation(n_pt) + excess(n_pt) / var_gain
    )
    gain_dir = np.sqrt(
        min(1.0, (1.0 / n_dir + 1.0 / n_b) / var_gain) * inflation(n_dir) + excess(n_dir) / var_gain
    )
    point_std = float(_nanmedian(est.point_std_mm[near]) * gain_pt)
    dir_std = float(_nanmedian(est.direction_std_deg[near]) * gain_dir)
    # Where the arm reacts, the joint fits are short and their q̈ noisy: that error is not in
    # the sensor-noise sigmas, so the spread of the blocks' own points about their mean bounds
    # the point's uncertainty from below (the standard error of a weighted mean).
    if near.size > 2:
        w1 = wts / wts.sum()
        e2 = ((pt_l[near] - pt) ** 2).sum(axis=1) / 3.0 * 1e6
        point_std = max(point_std, float(np.sqrt((w1**2 * e2).sum() * near.size / (near.size - 1))))
    return _Summary(
        p.a, p.b, link, ambiguous, candidates, i_peak, pt, nrm, force_S, point_std, dir_std
    )


def _finish(arm: Arm, al: Aligned, sums: list[_Summary], log_name: str) -> list[Event]:
    """Events from summaries: each point back in S at its t_peak and onto the link's surface (one
    vectorised projection for all events)."""
    if not sums:
        return []
    e = np.arange(len(sums))
    link = np.array([x.link for x in sums], dtype=np.int64)
    pose_pk = forward_kinematics(arm, al.q[[x.i_peak for x in sums]])
    R_l, p_l = pose_pk.R[e, link], pose_pk.p[e, link]
    point_S = np.einsum("eij,ej->ei", R_l, np.stack([x.pt for x in sums])) + p_l
    proj, _ = nearest_on_link(arm_surfaces(arm), pose_pk, point_S, link)
    ok = np.isfinite(proj).all(axis=1)
    point_S[ok] = proj[ok]
    pt = np.einsum("eji,ej->ei", R_l, point_S - p_l)
    normal_S = np.einsum("eij,ej->ei", R_l, np.stack([x.nrm for x in sums]))
    return [
        Event(
            event=k + 1,
            log=log_name,
            t_onset_ns=int(al.t_ns[x.a]),
            t_end_ns=int(al.t_ns[x.b - 1]),
            t_peak_ns=int(al.t_ns[x.i_peak]),
            link=arm.link_names[x.link],
            frame=arm.sensor_link,
            point=_tup(point_S[k]),
            force=_tup(x.force),
            normal=_tup(normal_S[k]),
            link_point=_tup(pt[k]),
            point_std_mm=x.point_std_mm,
            ambiguous=x.ambiguous,
            direction_std_deg=x.direction_std_deg,
            candidates=x.candidates,
        )
        for k, x in enumerate(sums)
    ]


def _median(x: Array) -> Array:
    """np.median along axis 0, without its overhead on the small arrays of one event."""
    srt = np.sort(x, axis=0)
    n = srt.shape[0]
    out: Array = 0.5 * (srt[(n - 1) // 2] + srt[n // 2])
    return out


def _nanmedian(x: Array) -> float:
    """Median of the finite values of x (NaN when there are none)."""
    v = x[np.isfinite(x)]
    return float(_median(v)) if v.size else float("nan")


def _is_plateau(f: Array, peak: float) -> bool:
    """A held contact (most of the central part within 5 % of the peak) has its peak in the middle."""
    return bool(f.size and np.mean(f >= 0.95 * peak) > 0.5)


def _tup(v: Array) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _name_channels(rec: Recording, msg: str) -> str:
    """A core message on 'the joint channel' / 'the F/T channel' with the log's topics named."""
    for role, label in (("joints", "joint"), ("ft", "F/T")):
        topic = rec.topics.get(role)
        if topic:
            msg = msg.replace(f"the {label} channel", f"the {label} channel {topic}")
    return f"{rec.source}: {msg}" if rec.source and not msg.startswith(rec.source) else msg


def check_recording(rec: Recording) -> None:
    """Shape checks on a recording before the pipeline; DataError naming the array."""
    if rec.wrench.ndim != 2 or rec.wrench.shape[1] != 6 or rec.wrench.shape[0] != rec.ft_t_ns.size:
        raise DataError(
            f"{rec.source}: F/T wrench has shape {rec.wrench.shape}, expected "
            f"({rec.ft_t_ns.size}, 6)."
        )
    if rec.joint_position.shape[0] != rec.joint_t_ns.size:
        raise DataError(f"{rec.source}: joint positions and stamps differ in length.")
