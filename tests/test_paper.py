"""The paper's experiments: accuracy with the default sensor noise, the trends of Figures 8 and 9,
and `cs paper`'s outputs."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.app.paper import (
    PAPER_Q,
    experiment_points,
    paper_arm,
    run_paper,
    spearman,
    summary,
)


@pytest.fixture(scope="module")
def result():
    return run_paper(samples=300, seed=1)


def test_experiment_points_cover_every_surface() -> None:
    pts = experiment_points()
    assert len(pts) == 10
    links = [p[0] for p in pts]
    assert links.count("link1") >= 2
    assert links.count("link2") >= 3
    tips = [x for lk, x, _ in pts if lk == "link3" and x[0] > 0.2]
    assert len(tips) >= 2  # on the hemisphere x > l4
    for lk, x, n in pts:  # on the paper's surfaces (eqs. 29-32), unit outward normals
        assert np.linalg.norm(n) == pytest.approx(1.0)
        if lk == "link1":
            assert np.hypot(x[0], x[1]) == pytest.approx(0.04)
            assert 0 < x[2] <= 0.11
        elif x[0] > 0.2:
            assert np.linalg.norm(x - [0.2, 0, 0]) == pytest.approx(0.04)
        else:
            assert np.hypot(x[1], x[2]) == pytest.approx(0.04)
            assert 0.04 <= x[0] <= 0.16


def test_synthetic_wrench_is_independent_truth(result) -> None:
    """The detected wrenches scatter about (p, c × p) with the stated noise."""
    for t in result.exp1["wls"]:
        c, p = t.contact.point, t.contact.force
        truth = np.concatenate([p, np.cross(c, p)])
        dev = t.wrench - truth
        assert np.abs(dev.mean(axis=0)).max() < 4 * 0.05 / np.sqrt(300)
        np.testing.assert_allclose(dev.std(axis=0), [0.05] * 3 + [0.002] * 3, rtol=0.15)
    # the same noisy data feed both solvers
    np.testing.assert_array_equal(result.exp1["wls"][0].wrench, result.exp1["paper"][0].wrench)


def test_default_noise_accuracy_and_wls_beats_paper(result) -> None:
    wls, pap = summary(result.exp1["wls"]), summary(result.exp1["paper"])
    assert (wls["link_ok_pct"] == 100).all()
    assert (pap["link_ok_pct"] == 100).all()
    assert wls["position_mm"].mean() <= 0.2
    assert wls["position_mm"].mean() <= pap["position_mm"].mean()
    assert wls["direction_deg"].mean() <= pap["direction_deg"].mean()
    # the reported uncertainty matches the observed scatter (mean error of a 2-D Gaussian is
    # about 0.8 of the equivalent sigma)
    ratio = wls["position_mm"] / wls["point_std_mm"]
    assert (ratio > 0.55).all()
    assert (ratio < 1.05).all()


def test_figure8_error_grows_with_distance(result) -> None:
    dist = np.array([t.distance_mm for t in result.exp1["wls"]])
    assert np.all(np.diff(dist) > 0)
    for solver in ("wls", "paper"):
        mm = summary(result.exp1[solver])["position_mm"]
        assert spearman(dist, mm) >= 0.7, solver
        assert mm[-3:].mean() > 1.5 * mm[:3].mean()


def test_figure9_errors_fall_as_force_grows(result) -> None:
    for solver in ("wls", "paper"):
        trials = result.exp2[solver]
        f = np.array([np.linalg.norm(t.contact.force) for t in trials])
        s = summary(trials)
        assert spearman(f, s["direction_deg"]) <= -0.9
        assert spearman(f, s["position_pct"]) <= -0.9
        assert s["direction_deg"][0] > 8 * s["direction_deg"][-1]  # ~1/|f| from 10 N to 200 N
        assert s["position_mm"][0] > 8 * s["position_mm"][-1]


def test_paper_pose() -> None:
    arm = paper_arm()
    assert arm.joint_names == ("joint1", "joint2", "joint3")
    assert pytest.approx((np.pi / 6, -np.pi / 6, -np.pi / 4)) == PAPER_Q


def test_cs_paper_writes_everything(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from collision_sensing.cli import app as app_mod

    out = tmp_path / "paper"
    res = CliRunner().invoke(
        app_mod.app,
        ["paper", "--out-dir", str(out), "--samples", "20", "--seed", "3", "--noise-force", "0.1"],
    )
    assert res.exit_code == 0, res.output
    for name in ("experiment1.csv", "experiment2.csv", "figure8.png", "figure9.png", "report.md"):
        assert (out / name).stat().st_size > 0
    rows = list(csv.DictReader((out / "experiment1.csv").read_text().splitlines()))
    assert len(rows) == 20
    assert {r["solver"] for r in rows} == {"wls", "paper"}
    assert {r["link"] for r in rows} == {"link1", "link2", "link3"}
    rows2 = list(csv.DictReader((out / "experiment2.csv").read_text().splitlines()))
    assert len(rows2) == 40
    report = (out / "report.md").read_text()
    assert "σ_f = 0.1 N" in report
    assert "20 trials" in report
    assert report.count("Figure 8") == 2
    assert report.count("Figure 9") == 2
    assert "wls against paper" in report
    assert (out / "figure8.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    helptext = CliRunner().invoke(app_mod.app, ["paper", "--help"], terminal_width=100).output
    for opt in ("--out-dir", "--noise-force", "--noise-torque", "--seed", "--samples"):
        assert opt in helptext
