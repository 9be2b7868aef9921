"""Calibration from recordings: identify the arm's inertial parameters and the sensor offset on the
contact-free parts of one or more recordings (the fit; its file format is `io.calibration`, the
command's orchestration `app.calibrate`).

The fit alternates with detection: compensate with the current model, detect contacts, fit on what
is left (robustly, so a contact the detector misses gets no weight), and again with the new model
until the contact mask settles. A calibration records the robot model it applies to as the sha256
of a canonical form of the URDF's content, and `check_applies` refuses it for any other model.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError, DataError
from .align import Aligned, align
from .columns import joint_positions, noise_cov
from .detect import detect
from .dynamics import sensor_wrench
from .model import Arm, RobotModel
from .regressor import (
    N_PARAM,
    PARAM_NAMES,
    PARAM_SHARE,
    PARAM_UNITS,
    Identification,
    Segment,
    arm_with_pi,
    identify,
    regressor,
    structural_basis,
)
from .settings import Settings
from .types import Array, Recording

#: Samples this close to a detected contact are left out of the fit too, s.
CONTACT_PAD_S = 0.05
#: Largest condition number (scaled, whitened regressor on the identifiable subspace) at which a
#: log counts as exciting the arm enough for `auto_calibrate`.
MAX_CONDITION = 1e4
#: Savitzky-Golay window for q̇, q̈ in calibration, s: far longer than the pipeline's, since the
#: fit needs q̈ noise well below the F/T noise (inertia times q̈ noise shows in the torques) and
#: calibration motion is slow; at 0.5 s a cubic's bias stays negligible for periods above ~2 s.
DERIVATIVE_WINDOW_S = 0.5
#: ... and the order of the fit that window was chosen for when the logged q̇ are differentiated
#: alone: a cubic (the pipeline's quintic would add q̈ noise here). See `polyorder` for q.
DERIVATIVE_POLYORDER = 3
#: The order of the polynomial through q when q and the logged q̇ are fitted together (its q̇ a
#: quintic). A cubic in q, as before issue 14, made q̈ at a window's centre the slope of a line
#: through q̇: over 0.5 s it attenuated q̈ by 1-3.5 % on calibration motion and biased identified
#: parameters by up to 120 sigma. Measured against the simulator's true q̈ on 60 s of calibration
#: motion (2e-5 rad, 2e-3 rad/s noise, 0.5 s): order 4 gives error RMS 0.00045 rad/s² and a gain
#: 3e-4 low, order 6 0.00095 rad/s² and 4e-6 (q̇ alone, cubic: 0.0023 and 5e-4). Noise averages
#: out over a calibration log, a bias does not: order 6.
FUSED_POLYORDER = 6


def polyorder(fuse_velocity: bool, has_velocity: bool) -> int:
    """The order of calibration's joint fit for `align`: DERIVATIVE_POLYORDER through logged q̇
    differentiated alone, FUSED_POLYORDER through q and q̇ together, and through q alone one more
    than through q̇ (a cubic in q has q̈ attenuated as above)."""
    if not has_velocity:
        return DERIVATIVE_POLYORDER + 1
    return FUSED_POLYORDER if fuse_velocity else DERIVATIVE_POLYORDER


#: Detect-and-fit rounds at most.
ROUNDS = 4


def model_sha256(model: RobotModel) -> str:
    """sha256 (hex) of a canonical text of the robot model: links with inertials and collisions,
    joints with type, frames, axes and limits, every float as its exact repr. Comments, formatting
    and element order do not change it; any change of the robot does."""
    lines = [f"robot {model.name} root {model.root}"]

    def nums(a: Any) -> str:
        return " ".join(repr(float(v)) for v in np.asarray(a, dtype=float).reshape(-1))

    for name in sorted(model.links):
        link = model.links[name]
        lines.append(f"link {name}")
        if link.inertial is not None:
            i = link.inertial
            lines.append(f" inertial {nums([i.mass])} {nums(i.com)} {nums(i.inertia)}")
        for p in link.collisions:
            lines.append(
                f" collision {p.name} {p.kind} {nums(p.T_link_prim)} {nums([p.radius, p.length])}"
                f" {nums(p.size)} {p.caps} {p.hemisphere}"
            )
    for j in sorted(model.joints, key=lambda j: j.name):
        lines.append(
            f"joint {j.name} {j.type} {j.parent} {j.child} {nums(j.T_parent_joint)} "
            f"{nums(j.axis)} {nums([j.lower, j.upper])}"
        )
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()


@dataclass(frozen=True, eq=False)
class Prepared:
    """One recording aligned for calibration: `aligned` on the F/T stamps, its name."""

    aligned: Aligned
    name: str


def prepare(
    rec: Recording, arm: Arm, settings: Settings, derivative_window_s: float = DERIVATIVE_WINDOW_S
) -> Prepared:
    """Align a recording's joints onto its F/T stamps as the pipeline does, differentiating over
    `derivative_window_s` (at least the settings' window)."""
    qj, qdj, _ = joint_positions(rec, arm, settings)
    if qdj is not None and not np.isfinite(qdj).all():
        qdj = None
    s = settings
    al = align(
        rec.ft_t_ns, rec.wrench, rec.joint_t_ns, qj, qd=qdj, wrench_sign=s.wrench_sign,
        derivative_window_s=max(derivative_window_s, s.derivative_window_s),
        derivative_polyorder=polyorder(s.fuse_joint_velocity, qdj is not None),
        max_joint_gap_s=s.max_joint_gap_s,
        fuse_velocity=s.fuse_joint_velocity,
    )  # fmt: skip
    return Prepared(al, rec.source or "log")


@dataclass(frozen=True, eq=False)
class Calibration:
    """Identified inertial parameters of an arm (B bodies) and the sensor offsets of its logs.

    pi, pi_prior, pi_std, prior_std, share_unidentified: (10 B,) as in `Identification` (per body:
    m kg, m c kg m, inertia about the body frame origin kg m², in the frame of link
    ``body_links[b]``). offsets: per log (name, (6,) N, N m). residual_rms_before / _after (6,): RMS
    of the contact-free residual over the fitted samples with the URDF's model (and the best constant
    offset per log) and with the calibrated one; noise_rms (6,) the residual's robust per-axis
    sigma after the fit. condition, n_identified, n_structural: see `excites_enough`.
    """

    model_sha256: str
    robot: str
    sensor_link: str
    body_links: tuple[str, ...]
    body_members: tuple[tuple[str, ...], ...]
    pi: Array
    pi_prior: Array
    pi_std: Array
    prior_std: Array
    share_unidentified: Array
    consistent: np.ndarray
    offsets: tuple[tuple[str, Array], ...]
    residual_rms_before: Array
    residual_rms_after: Array
    noise_rms: Array
    condition: float
    n_identified: int
    n_structural: int
    n_samples: int
    logs: tuple[str, ...]
    notes: tuple[str, ...] = ()
    combinations: tuple[str, ...] = ()
    identification: Identification | None = field(default=None, repr=False)

    @property
    def excites_enough(self) -> bool:
        """Whether the data determined every combination any motion could (the structurally
        identifiable ones) with a condition number at most MAX_CONDITION."""
        return self.n_identified >= self.n_structural and self.condition <= MAX_CONDITION

    def status(self) -> list[str]:
        """Per parameter: 'identified', 'combination' (only with others) or 'not identified'."""
        out = []
        for s in self.share_unidentified:
            out.append(
                "identified"
                if s <= PARAM_SHARE
                else "not identified"
                if s >= 1.0 - PARAM_SHARE
                else "combination"
            )
        return out

    def apply(self, arm: Arm) -> Arm:
        """`arm` with the calibrated bodies; ConfigError when the arm is of another model."""
        check_applies(self, arm, "calibration")
        try:
            return arm_with_pi(arm, self.pi)
        except ValueError as err:
            raise ConfigError(
                f"calibration: {err}; the identified parameters are not a physical body. "
                "Calibrate on logs with more motion."
            ) from None


def check_applies(cal: Calibration, arm: Arm, origin: str) -> None:
    """ConfigError unless `cal` was made for this arm's URDF and sensor link."""
    sha = model_sha256(arm.model)
    if sha != cal.model_sha256:
        raise ConfigError(
            f"{origin}: made for another robot model (URDF '{cal.robot}', model sha256 "
            f"{cal.model_sha256[:12]}…) than the one in use ('{arm.model.name}', {sha[:12]}…); "
            "recalibrate with `cs calibrate` for this URDF."
        )
    if cal.sensor_link != arm.sensor_link or cal.body_links != tuple(
        arm.link_names[i] for i in arm.body_link
    ):
        raise ConfigError(
            f"{origin}: made for the sensor link '{cal.sensor_link}', not '{arm.sensor_link}'; "
            "recalibrate with `cs calibrate`."
        )


def _segment(p: Prepared, contact: np.ndarray) -> Segment:
    al = p.aligned
    dt = float(np.median(np.diff(al.t_ns))) * 1e-9 if al.t_ns.size > 1 else 1e-3
    pad = max(1, round(CONTACT_PAD_S / dt))
    near = np.convolve(contact.astype(float), np.ones(2 * pad + 1), mode="same") > 0
    return Segment(al.q, al.qd, al.qdd, al.wrench, al.valid & ~near, p.name)


def _detect(p: Prepared, arm: Arm, settings: Settings) -> np.ndarray:
    al = p.aligned
    s = settings
    model_w = sensor_wrench(arm, al.q, al.qd, al.qdd, np.asarray(s.gravity, float))
    det = detect(
        al.t_ns, al.wrench - model_w, al.valid, noise_cov=noise_cov(s),
        detect_window_s=s.detect_window_s, baseline_window_s=s.baseline_window_s,
        baseline_gap_s=s.baseline_gap_s, false_alarm_per_sample=s.false_alarm_per_sample,
        release_probability=s.release_probability, min_duration_s=s.min_duration_s,
        merge_gap_s=s.merge_gap_s, onset_search_s=s.onset_search_s,
        offset_window_s=s.offset_window_s,
    )  # fmt: skip
    contact: np.ndarray = det.contact
    return contact


def calibrate_prepared(
    prepared: list[Prepared], arm: Arm, settings: Settings | None = None, *, robust: bool = True
) -> Calibration:
    """Fit on aligned recordings: detect contacts, fit on the rest, repeat until the mask settles."""
    s = settings or Settings()
    if not prepared:
        raise DataError("calibration needs at least one log.")
    g = np.asarray(s.gravity, float)
    current = arm
    masks: list[np.ndarray] | None = None
    ident: Identification | None = None
    notes: list[str] = []
    segs: list[Segment] = []
    # Round 0 fits on every valid sample (the robust weights keep contacts out); later rounds
    # leave out what the detector finds with the model of the round before.
    for rnd in range(ROUNDS):
        if rnd == 0:
            new = [np.zeros(p.aligned.t_ns.size, dtype=bool) for p in prepared]
        else:
            new = [_detect(p, current, s) for p in prepared]
            if masks is not None and all(
                np.array_equal(a, b) for a, b in zip(masks, new, strict=True)
            ):
                break
        masks = new
        segs = [_segment(p, c) for p, c in zip(prepared, new, strict=True)]
        if sum(int(sg.use.sum()) for sg in segs) < 100:
            raise DataError(
                "calibration: fewer than 100 contact-free samples in "
                f"{', '.join(p.name for p in prepared)}; record motion with nothing touching the "
                "arm."
            )
        ident = identify(arm, segs, gravity_root=g, robust=robust)
        current = _apply_or_keep(arm, ident.pi, notes)
    assert ident is not None and masks is not None
    n_contacts = sum(int(np.count_nonzero(np.diff(m.astype(int)) == 1)) for m in masks)
    if n_contacts:
        notes.append(f"{n_contacts} detected contact(s) left out of the fit")
    for k, held in enumerate(ident.held_joints):
        if held:
            notes.append(
                f"{segs[k].name}: joint(s) {', '.join(arm.joint_names[j] for j in held)} did not "
                "move; the parameters only their motion shows stay at the URDF's values"
            )
    # Residuals before (URDF model, best constant offset per log) and after, on the fitted samples.
    before, after = [], []
    for p, sg, off in zip(prepared, segs, ident.offset, strict=True):
        al = p.aligned
        u = sg.use
        r0 = al.wrench[u] - sensor_wrench(arm, al.q[u], al.qd[u], al.qdd[u], g)
        before.append(r0 - np.median(r0, axis=0))
        after.append(
            al.wrench[u] - _model_wrench(arm, ident.pi, al.q[u], al.qd[u], al.qdd[u], g) - off
        )
    rb = np.concatenate(before)
    ra = np.concatenate(after)
    B = structural_basis(arm, ident.prior_std, g)
    if not all(ident.consistent):
        bad = [arm.link_names[arm.body_link[b]] for b in np.flatnonzero(~ident.consistent)]
        notes.append(
            f"body/bodies {', '.join(bad)}: identified parameters are not physically "
            "consistent (mass > 0, inertia positive definite, triangle inequality)"
        )
    members = _body_members(arm)
    body_links = tuple(arm.link_names[i] for i in arm.body_link)
    return Calibration(
        model_sha256=model_sha256(arm.model),
        robot=arm.model.name,
        sensor_link=arm.sensor_link,
        body_links=body_links,
        body_members=members,
        pi=ident.pi,
        pi_prior=ident.pi_prior,
        pi_std=ident.pi_std,
        prior_std=ident.prior_std,
        share_unidentified=ident.share_unidentified,
        consistent=ident.consistent,
        offsets=tuple((p.name, off) for p, off in zip(prepared, ident.offset, strict=True)),
        residual_rms_before=np.sqrt((rb**2).mean(axis=0)),
        residual_rms_after=np.sqrt((ra**2).mean(axis=0)),
        noise_rms=np.sqrt(np.diag(ident.noise_cov)),
        condition=math.inf if ident.condition is None else ident.condition,
        n_identified=ident.n_identified,
        n_structural=int(B.shape[1]),
        n_samples=ident.n_samples,
        logs=tuple(p.name for p in prepared),
        notes=tuple(notes),
        combinations=identified_combinations(ident, body_links),
        identification=ident,
    )


#: Terms whose coefficient is below this (the pivot's is 1) are left out of a combination's text.
COMBINATION_TERM = 1e-3


def identified_combinations(ident: Identification, body_links: tuple[str, ...]) -> tuple[str, ...]:
    """The identified subspace as base parameters: one combination per identified direction,
    ``π_p + Σ_j c_j π_j`` with a different leading parameter π_p each, its value and 1-sigma.

    Leading parameters are taken greedily in file order (bodies from the sensor out), so a
    combination is written on its most proximal parameter, as base parameters usually are, and
    no leading parameter appears in another combination."""
    Vi = ident.directions[:, ident.identified]
    r = Vi.shape[1]
    if r == 0:
        return ()
    s = ident.prior_std
    M = Vi.T  # r x P, acting on scaled parameters z = δπ / s
    lead_l: list[int] = []
    Q = np.zeros((r, 0))
    for j in range(M.shape[1]):
        v = M[:, j] - Q @ (Q.T @ M[:, j])
        if np.linalg.norm(v) > 1e-6:
            Q = np.column_stack([Q, v / np.linalg.norm(v)])
            lead_l.append(j)
            if len(lead_l) == r:
                break
    lead = np.array(lead_l)
    E = np.linalg.solve(M[:, lead], M)  # identity on the leading columns
    out = []
    for i, p in enumerate(lead_l):
        c = E[i] * s[p] / s  # in physical units, coefficient 1 on π_p
        c[np.abs(c) < COMBINATION_TERM] = 0.0
        terms = [f"{body_links[p // N_PARAM]}.{PARAM_NAMES[p % N_PARAM]}"]
        for j in map(int, np.flatnonzero(c)):
            if j != p:
                name = f"{body_links[j // N_PARAM]}.{PARAM_NAMES[j % N_PARAM]}"
                terms.append(f"{'+' if c[j] > 0 else '-'} {abs(c[j]):.4g} {name}")
        value = float(c @ ident.pi)
        std = float(np.sqrt(max(c @ ident.pi_cov @ c, 0.0)))
        out.append(f"{' '.join(terms)} = {value:.6g} ± {std:.2g}")
    return tuple(out)


def _model_wrench(arm: Arm, pi: Array, q: Array, qd: Array, qdd: Array, g: Array) -> Array:
    """Y π (T, 6): through the compiled compensation when π is a body the Arm can hold."""
    try:
        return sensor_wrench(arm_with_pi(arm, pi), q, qd, qdd, g)
    except ValueError:  # a non-positive mass: only the regressor can evaluate it
        chunks = [
            regressor(arm, q[a : a + 4096], qd[a : a + 4096], qdd[a : a + 4096], g) @ pi
            for a in range(0, q.shape[0], 4096)
        ]
        return np.concatenate(chunks) if chunks else np.zeros((0, 6))


def _apply_or_keep(arm: Arm, pi: Array, notes: list[str]) -> Arm:
    try:
        return arm_with_pi(arm, pi)
    except ValueError as err:
        notes.append(f"{err}: kept the URDF's model for detection")
        return arm


def _body_members(arm: Arm) -> tuple[tuple[str, ...], ...]:
    """The links merged into each body (its own link first)."""
    out = []
    for i in arm.body_link:
        group = [arm.link_names[i]]
        for k in range(1, len(arm.link_names)):
            if k != i and arm.joint_index[k] < 0:
                a = k
                while a > 0 and arm.joint_index[a] < 0 and a != i:
                    a = arm.parent[a]
                if a == i:
                    group.append(arm.link_names[k])
        out.append(tuple(group))
    return tuple(out)


def calibrate(
    recordings: list[Recording],
    arm: Arm,
    settings: Settings | None = None,
    *,
    robust: bool = True,
    derivative_window_s: float = DERIVATIVE_WINDOW_S,
) -> Calibration:
    """Calibrate the arm on the contact-free parts of recordings (see the module docstring)."""
    s = settings or Settings()
    prepared = [prepare(r, arm, s, derivative_window_s) for r in recordings]
    return calibrate_prepared(prepared, arm, s, robust=robust)


def auto_calibrate(
    recording: Recording, arm: Arm, settings: Settings | None = None
) -> tuple[Arm, Calibration]:
    """Calibrate on the log's own contact-free samples when they excite the arm enough.

    Returns the calibrated arm, or `arm` unchanged when the excitation is too poor (then
    ``not calibration.excites_enough`` and `auto_calibrate_message` says why).
    """
    cal = calibrate([recording], arm, settings)
    if not cal.excites_enough:
        return arm, cal
    return cal.apply(arm), cal


def auto_calibrate_message(cal: Calibration) -> str:
    """One line for the user on what `auto_calibrate` did."""
    rb, ra = cal.residual_rms_before, cal.residual_rms_after
    if cal.excites_enough:
        return (
            f"auto-calibrated on {cal.n_samples} contact-free samples ({cal.n_identified} parameter "
            f"combinations, condition {cal.condition:.3g}): residual RMS force "
            f"{np.linalg.norm(rb[:3]):.3g} -> {np.linalg.norm(ra[:3]):.3g} N, torque "
            f"{np.linalg.norm(rb[3:]):.3g} -> {np.linalg.norm(ra[3:]):.3g} N m"
        )
    return (
        f"not auto-calibrated: the log's contact-free motion determines {cal.n_identified} of "
        f"{cal.n_structural} identifiable parameter combinations (condition {cal.condition:.3g}, "
        f"needs <= {MAX_CONDITION:.0e}); the URDF's model was used. Record motion of every joint "
        "and use `cs calibrate`."
    )


def parameter_rows(cal: Calibration) -> list[tuple[str, str, str, float, float, float, str]]:
    """Per parameter (body link, name, unit, URDF value, calibrated value, 1-sigma, status)."""
    status = cal.status()
    rows = []
    for b, link in enumerate(cal.body_links):
        for k in range(N_PARAM):
            j = N_PARAM * b + k
            rows.append(
                (
                    link,
                    PARAM_NAMES[k],
                    PARAM_UNITS[k],
                    float(cal.pi_prior[j]),
                    float(cal.pi[j]),
                    float(cal.pi_std[j]),
                    status[j],
                )
            )
    return rows


__all__ = [
    "MAX_CONDITION",
    "Calibration",
    "Prepared",
    "auto_calibrate",
    "auto_calibrate_message",
    "calibrate",
    "calibrate_prepared",
    "check_applies",
    "model_sha256",
    "parameter_rows",
    "prepare",
]
