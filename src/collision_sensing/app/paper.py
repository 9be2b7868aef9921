"""Reproduction of the paper's experiments 1 and 2 (METHOD.md section 7) for both solvers.

The synthetic data never pass through the solvers' code: a known contact (c, p) on the shipped paper
arm gives the wrench (p, c × p) and the joint torques z_kᵀ((c − o_k) × p) directly, plus seeded
Gaussian sensor noise; every estimate is from one noisy sample, and the errors are averaged over a
stated number of such trials. Plots use matplotlib, imported only when they are drawn.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.dynamics import contact_joint_torques
from ..core.kinematics import LinkPoses, forward_kinematics, joint_axes
from ..core.localize import localize
from ..core.metrics import errors
from ..core.model import Arm, build_arm
from ..core.types import Array
from ..core.urdf import load_urdf
from ..errors import OutputError
from ..io.atomic import atomic_write, write_text
from ..robots import builtin_sensor_link, builtin_urdf

#: The pose of both experiments, rad (METHOD.md section 7's reconstruction of the lost signs).
PAPER_Q = (math.pi / 6, -math.pi / 6, -math.pi / 4)
#: Paper-arm geometry (m): link radius, link 2 and 3 lengths.
R_LINK, L3, L4 = 0.04, 0.2, 0.2
#: Angle between each experiment force and the inward normal, deg (its azimuth is seeded).
INCIDENCE_DEG = 20.0
FORCE_N = 100.0
SWEEP_N = tuple(float(f) for f in range(10, 201, 10))
SOLVERS = ("wls", "paper")


def experiment_points() -> list[tuple[str, Array, Array]]:
    """The ten contact points of experiment 1: (link, point (3,) m, outward normal (3,)) in the
    link's frame, spread over link 1, link 2, link 3 and the tip (equations 29-32)."""
    r = R_LINK
    out: list[tuple[str, Array, Array]] = []
    for z, th in ((0.03, 40.0), (0.09, 200.0)):  # link 1: x² + y² = r², 0 < z <= l2 - r
        t = math.radians(th)
        n = np.array([math.cos(t), math.sin(t), 0.0])
        out.append(("link1", np.array([r * n[0], r * n[1], z]), n))
    for link, spots in (
        ("link2", ((0.05, 90.0), (0.10, -30.0), (0.15, 150.0))),
        ("link3", ((0.05, 60.0), (0.10, -120.0), (0.155, 10.0))),
    ):
        for x, ph in spots:  # y² + z² = r², r <= x <= l - r
            t = math.radians(ph)
            n = np.array([0.0, math.cos(t), math.sin(t)])
            out.append((link, np.array([x, r * n[1], r * n[2]]), n))
    for pol, az in ((50.0, 30.0), (15.0, 200.0)):  # the tip hemisphere about (l4, 0, 0), x > l4
        a, b = math.radians(pol), math.radians(az)
        n = np.array([math.cos(a), math.sin(a) * math.cos(b), math.sin(a) * math.sin(b)])
        out.append(("link3", np.array([L4, 0.0, 0.0]) + r * n, n))
    return out


def inward_direction(
    n: Array, rng: np.random.Generator, incidence_deg: float = INCIDENCE_DEG
) -> Array:
    """A unit force direction at `incidence_deg` from the inward normal −n, seeded azimuth."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    az = rng.uniform(0.0, 2.0 * math.pi)
    a = math.radians(incidence_deg)
    return np.asarray(-math.cos(a) * n + math.sin(a) * (math.cos(az) * t1 + math.sin(az) * t2))


@dataclass
class Contact:
    """One true contact of an experiment, in S: link name, index, point c (3,) m, force p (3,) N."""

    label: str
    link: str
    link_index: int
    point: Array
    force: Array


@dataclass
class Trials:
    """Results of one contact under K noisy single-sample trials, for one solver."""

    contact: Contact
    solver: str
    wrench: Array  # (K, 6) the detected (noisy) wrenches
    point: Array  # (K, 3)
    force: Array  # (K, 3)
    link_ok: Array  # (K,) bool
    size_pct: Array
    direction_deg: Array
    position_pct: Array
    position_mm: Array
    point_std_mm: Array

    @property
    def distance_mm(self) -> float:
        """Distance of the true point from the sensor origin, mm."""
        return float(np.linalg.norm(self.contact.point) * 1000.0)


@dataclass
class PaperResult:
    """Both experiments for both solvers, and the settings that produced them."""

    noise_force_n: float
    noise_torque_nm: float
    noise_joint_nm: float
    seed: int
    samples: int
    exp1: dict[str, list[Trials]] = field(default_factory=dict)
    exp2: dict[str, list[Trials]] = field(default_factory=dict)


def paper_arm() -> Arm:
    """The shipped paper arm above its F/T sensor."""
    return build_arm(
        load_urdf(builtin_urdf("paper-arm"), origin="paper-arm"), builtin_sensor_link("paper-arm")
    )


def _true_joint_torques(arm: Arm, poses: LinkPoses, c: Array, p: Array, link: int) -> Array:
    """External joint torques (n,) of a contact (c, p) on link `link`, from the joint axes alone."""
    z, o = joint_axes(arm, poses)
    return np.asarray(contact_joint_torques(arm, z, o, np.array([link]), c[None], p[None])[0])


def run_trials(
    arm: Arm,
    poses1: LinkPoses,
    contact: Contact,
    rng: np.random.Generator,
    samples: int,
    sigma_f: float,
    sigma_t: float,
    sigma_q: float,
) -> dict[str, Trials]:
    """K noisy single-sample trials of one contact, localised by both solvers on the same data."""
    c, p = contact.point, contact.force
    w_true = np.concatenate([p, np.cross(c, p)])
    sig = np.array([sigma_f] * 3 + [sigma_t] * 3)
    w = w_true + rng.standard_normal((samples, 6)) * sig
    tq_true = _true_joint_torques(arm, poses1, c, p, contact.link_index)
    tq = tq_true + rng.standard_normal((samples, arm.n_joints)) * sigma_q
    poses = LinkPoses(np.repeat(poses1.R, samples, axis=0), np.repeat(poses1.p, samples, axis=0))
    cov = np.diag(np.maximum(sig, 1e-12) ** 2)
    tcov = np.eye(arm.n_joints) * max(sigma_q, 1e-9) ** 2
    out: dict[str, Trials] = {}
    for solver in SOLVERS:
        est = localize(
            arm,
            poses,
            w,
            cov=cov,
            solver=solver,  # type: ignore[arg-type]
            joint_torque=tq,
            torque_cov=tcov,
        )
        e = errors(
            est.force,
            np.broadcast_to(p, est.force.shape),
            est.point,
            np.broadcast_to(c, est.point.shape),
        )
        out[solver] = Trials(
            contact,
            solver,
            w,
            est.point,
            est.force,
            est.link == contact.link_index,
            e.size_pct,
            e.direction_deg,
            e.position_pct,
            e.position_mm,
            est.point_std_mm,
        )
    return out


def run_paper(
    noise_force_n: float = 0.05,
    noise_torque_nm: float = 0.002,
    seed: int = 0,
    samples: int = 200,
    noise_joint_nm: float = 0.05,
) -> PaperResult:
    """Experiments 1 (ten points, 100 N) and 2 (one point, 10-200 N) on the paper arm."""
    arm = paper_arm()
    poses1 = forward_kinematics(arm, np.array([PAPER_Q]))
    rng = np.random.default_rng(seed)
    res = PaperResult(
        noise_force_n,
        noise_torque_nm,
        noise_joint_nm,
        seed,
        samples,
        {s: [] for s in SOLVERS},
        {s: [] for s in SOLVERS},
    )
    contacts: list[Contact] = []
    for i, (link, x, n) in enumerate(experiment_points()):
        li = arm.link_index(link)
        R, o = poses1.R[0, li], poses1.p[0, li]
        c = R @ x + o
        d = R @ inward_direction(n, rng)
        contacts.append(Contact(f"P{i + 1}", link, li, c, FORCE_N * d))
    contacts.sort(key=lambda ct: float(np.linalg.norm(ct.point)))
    for i, ct in enumerate(contacts):
        ct.label = f"P{i + 1}"
        for solver, tr in run_trials(
            arm, poses1, ct, rng, samples, noise_force_n, noise_torque_nm, noise_joint_nm
        ).items():
            res.exp1[solver].append(tr)
    # Experiment 2 at the point farthest from the sensor, the force swept.
    far = contacts[-1]
    unit = far.force / np.linalg.norm(far.force)
    for fsize in SWEEP_N:
        ct = Contact(f"{fsize:g} N", far.link, far.link_index, far.point, fsize * unit)
        for solver, tr in run_trials(
            arm, poses1, ct, rng, samples, noise_force_n, noise_torque_nm, noise_joint_nm
        ).items():
            res.exp2[solver].append(tr)
    return res


def spearman(x: Array, y: Array) -> float:
    """Spearman rank correlation of two (N,) arrays (no ties expected)."""
    rx = np.argsort(np.argsort(x)).astype(float)
    ry = np.argsort(np.argsort(y)).astype(float)
    return float(np.corrcoef(rx, ry)[0, 1])


def summary(trials: list[Trials]) -> dict[str, Array]:
    """Per-contact means over the trials: |size| %, direction °, position %, mm, link correct %."""
    return {
        "size_pct": np.array([np.mean(np.abs(t.size_pct)) for t in trials]),
        "direction_deg": np.array([np.mean(t.direction_deg) for t in trials]),
        "position_pct": np.array([np.mean(t.position_pct) for t in trials]),
        "position_mm": np.array([np.mean(t.position_mm) for t in trials]),
        "link_ok_pct": np.array([100.0 * np.mean(t.link_ok) for t in trials]),
        "point_std_mm": np.array(
            [
                np.mean(t.point_std_mm) if np.isfinite(t.point_std_mm).all() else np.nan
                for t in trials
            ]
        ),
    }


# --- outputs -------------------------------------------------------------------------------------

_CSV_HEAD = [
    "solver",
    "label",
    "link",
    "distance_mm",
    "true_x",
    "true_y",
    "true_z",
    "true_fx",
    "true_fy",
    "true_fz",
    "meas_fx",
    "meas_fy",
    "meas_fz",
    "meas_tx",
    "meas_ty",
    "meas_tz",
    "calc_x",
    "calc_y",
    "calc_z",
    "calc_fx",
    "calc_fy",
    "calc_fz",
    "size_err_pct",
    "direction_err_deg",
    "position_err_pct",
    "position_err_mm",
    "trials",
    "mean_abs_size_err_pct",
    "mean_direction_err_deg",
    "mean_position_err_pct",
    "mean_position_err_mm",
    "link_correct_pct",
    "mean_point_std_mm",
]


def _write_csv(path: Path, tables: dict[str, list[Trials]]) -> None:
    with atomic_write(path, "w") as fh:
        wr = csv.writer(fh)
        wr.writerow(_CSV_HEAD)
        for solver, trials in tables.items():
            sm = summary(trials)
            for i, t in enumerate(trials):
                ct = t.contact
                row: list[object] = [solver, ct.label, ct.link, f"{t.distance_mm:.3f}"]
                row += [f"{v:.6f}" for v in ct.point] + [f"{v:.6f}" for v in ct.force]
                row += [f"{v:.6f}" for v in t.wrench[0]]
                row += [f"{v:.6f}" for v in t.point[0]] + [f"{v:.6f}" for v in t.force[0]]
                row += [
                    f"{t.size_pct[0]:.6g}",
                    f"{t.direction_deg[0]:.6g}",
                    f"{t.position_pct[0]:.6g}",
                    f"{t.position_mm[0]:.6g}",
                    len(t.size_pct),
                ]
                row += [
                    f"{sm[k][i]:.6g}"
                    for k in (
                        "size_pct",
                        "direction_deg",
                        "position_pct",
                        "position_mm",
                        "link_ok_pct",
                        "point_std_mm",
                    )
                ]
                wr.writerow(row)


def _plot(
    path: Path, x: dict[str, Array], tables: dict[str, list[Trials]], xlabel: str, title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    panels = (
        ("size_pct", "size error |ΔS| (%)"),
        ("direction_deg", "direction error Δθ (°)"),
        ("position_pct", "position error ΔP (%)"),
        ("position_mm", "position error (mm)"),
    )
    for ax, (key, label) in zip(axes.ravel(), panels, strict=True):
        for solver, trials in tables.items():
            ax.plot(x[solver], summary(trials)[key], marker="o", label=solver)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    try:
        with atomic_write(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=110)
    finally:
        plt.close(fig)


def trend_report(res: PaperResult) -> list[str]:
    """One sentence per trend of the paper's Figures 8 and 9, with the rank correlations."""
    lines = []
    for solver in SOLVERS:
        t1 = res.exp1[solver]
        dist = np.array([t.distance_mm for t in t1])
        sm = summary(t1)
        rho = {
            k: spearman(dist, sm[k])
            for k in ("size_pct", "direction_deg", "position_pct", "position_mm")
        }
        grows = [k for k, v in rho.items() if v >= 0.5]
        lines.append(
            f"- Figure 8, `{solver}`: Spearman ρ(distance, error) = size {rho['size_pct']:+.2f}, "
            f"direction {rho['direction_deg']:+.2f}, position % {rho['position_pct']:+.2f}, "
            f"position mm {rho['position_mm']:+.2f}. The paper's 'errors grow with distance' "
            + (
                "holds for "
                + ", ".join(grows)
                + (" and not for the others." if len(grows) < 4 else ".")
                if grows
                else "does not hold here."
            )
        )
    lines.append(
        "- Why only partly: with a base sensor the force is measured directly, so its size and "
        "direction errors are set by σ_f/|f| wherever the contact is; the point, found from "
        "τ = c × p, inherits the force noise times the lever arm |c|, so its error in mm grows "
        "with the distance while the relative error ΔP = |Δc|/|c| stays roughly level."
    )
    for solver in SOLVERS:
        t2 = res.exp2[solver]
        fs = np.array([float(np.linalg.norm(t.contact.force)) for t in t2])
        s2 = summary(t2)
        r2 = {
            k: spearman(fs, s2[k])
            for k in ("size_pct", "direction_deg", "position_pct", "position_mm")
        }
        fall = r2["direction_deg"] <= -0.8 and r2["position_pct"] <= -0.8
        lines.append(
            f"- Figure 9, `{solver}`: ρ(force, error) = size {r2['size_pct']:+.2f}, direction "
            f"{r2['direction_deg']:+.2f}, position {r2['position_pct']:+.2f}; direction error "
            f"{s2['direction_deg'][0]:.3g}° at {fs[0]:g} N → {s2['direction_deg'][-1]:.3g}° at "
            f"{fs[-1]:g} N, position {s2['position_mm'][0]:.3g} → {s2['position_mm'][-1]:.3g} mm. "
            + (
                "The paper's trend (direction and position errors fall as the force grows) holds."
                if fall
                else "The paper's trend does not hold cleanly."
            )
        )
    return lines


def _table(trials: list[Trials], first: str) -> list[str]:
    sm = summary(trials)
    out = [
        f"| {first} | link | distance (mm) | mean abs ΔS (%) | Δθ (°) | ΔP (%) | ΔP (mm) | "
        "reported σ (mm) | right link (%) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for i, t in enumerate(trials):
        out.append(
            f"| {t.contact.label} | {t.contact.link} | {t.distance_mm:.1f} | "
            f"{sm['size_pct'][i]:.4f} "
            f"| {sm['direction_deg'][i]:.4f} | {sm['position_pct'][i]:.4f} | "
            f"{sm['position_mm'][i]:.4f} | {sm['point_std_mm'][i]:.4f} | "
            f"{sm['link_ok_pct'][i]:.1f} |"
        )
    return out


def write_report(res: PaperResult, out_dir: Path) -> str:
    """report.md: the noise model, both experiments' tables, the trends and wls against paper."""
    m_wls = float(np.mean(summary(res.exp1["wls"])["position_mm"]))
    m_pap = float(np.mean(summary(res.exp1["paper"])["position_mm"]))
    d_wls = float(np.mean(summary(res.exp1["wls"])["direction_deg"]))
    d_pap = float(np.mean(summary(res.exp1["paper"])["direction_deg"]))
    lines = [
        "# Reproduction of Leng et al. (2016), experiments 1 and 2",
        "",
        "The shipped paper arm (`robots/paper_arm.urdf`), pose q = (π/6, −π/6, −π/4). Synthetic "
        "data "
        "computed independently of the solvers: w = (p, c × p) from the known contact, joint "
        "torques τ_k = z_kᵀ((c − o_k) × p) for the joints supporting the link.",
        "",
        "## Noise model",
        "",
        f"Independent zero-mean Gaussian noise per axis: σ_f = {res.noise_force_n:g} N, "
        f"σ_τ = {res.noise_torque_nm:g} N m on the wrench, σ_q = {res.noise_joint_nm:g} N m on "
        f"each joint torque (the current-mutation constraint). Every estimate uses one noisy "
        f"sample; each row averages {res.samples} trials (seed {res.seed}). Force directions "
        f"are {INCIDENCE_DEG:g}° from the inward normal at a seeded random azimuth; experiment 2 "
        "uses the point farthest from the sensor.",
        "",
        "## Experiment 1: ten points, 100 N",
        "",
    ]
    for solver in SOLVERS:
        lines += [f"### `{solver}`", "", *_table(res.exp1[solver], "point"), ""]
    lines += ["## Experiment 2: force swept at the farthest point", ""]
    for solver in SOLVERS:
        lines += [f"### `{solver}`", "", *_table(res.exp2[solver], "force"), ""]
    sm_w = summary(res.exp1["wls"])
    far = res.exp1["wls"][-1]
    lever = far.distance_mm / 1000.0 * res.noise_force_n / FORCE_N * 1000.0
    lines += [
        "## What the noise allows",
        "",
        "The wls covariance predicts an equivalent 1-sigma of "
        f"{sm_w['point_std_mm'].mean():.3f} mm "
        f"on average over experiment 1 (the circle of radius 2σ holds the truth with 95.45 %), "
        f"and the observed mean error is {sm_w['position_mm'].mean():.3f} mm. The dominant term "
        "is the force noise acting at the lever arm of the contact: at the farthest point "
        f"|c|·σ_f/|f| = {lever:.3f} mm, against σ_τ/|f| = "
        f"{res.noise_torque_nm / FORCE_N * 1000.0:.3f} mm from the torque noise, which is why "
        "the error in millimetres grows with the distance from the sensor.",
        "",
        "## Trends",
        "",
        *trend_report(res),
        "",
        "## wls against paper",
        "",
        f"Experiment 1, mean position error: wls {m_wls:.4f} mm, paper {m_pap:.4f} mm "
        f"(wls {100 * (1 - m_wls / m_pap):+.1f} % smaller; paper/wls = {m_pap / m_wls:.2f}); "
        f"mean direction error: wls {d_wls:.4f}°, paper {d_pap:.4f}° "
        f"(paper/wls = {d_pap / d_wls:.2f}).",
        "",
    ]
    text = "\n".join(lines)
    write_text(out_dir / "report.md", text)
    return text


def write_paper(res: PaperResult, out_dir: str | Path, *, plots: bool = True) -> list[Path]:
    """Write experiment1.csv, experiment2.csv, figure8.png, figure9.png and report.md."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        _write_csv(out / "experiment1.csv", res.exp1)
        _write_csv(out / "experiment2.csv", res.exp2)
        write_report(res, out)
        files = [out / "experiment1.csv", out / "experiment2.csv", out / "report.md"]
        if plots:
            x1 = {s: np.array([t.distance_mm for t in res.exp1[s]]) for s in SOLVERS}
            x2 = {
                s: np.array([float(np.linalg.norm(t.contact.force)) for t in res.exp2[s]])
                for s in SOLVERS
            }
            _plot(
                out / "figure8.png",
                x1,
                res.exp1,
                "distance of the point from the sensor (mm)",
                "Figure 8: errors against the distance of the contact (100 N)",
            )
            _plot(
                out / "figure9.png",
                x2,
                res.exp2,
                "force (N)",
                "Figure 9: errors against the force, at the farthest point",
            )
            files += [out / "figure8.png", out / "figure9.png"]
    except OSError as err:
        raise OutputError(f"cannot write the paper reproduction to {out}: {err}.") from err
    return files


__all__ = [
    "PAPER_Q",
    "Contact",
    "PaperResult",
    "Trials",
    "experiment_points",
    "inward_direction",
    "paper_arm",
    "run_paper",
    "run_trials",
    "spearman",
    "summary",
    "trend_report",
    "write_paper",
    "write_report",
]
