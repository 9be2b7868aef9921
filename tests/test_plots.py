"""The plots render (PNG size, colours where the events and the contact are), the arm is drawn where
the simulator put the contacts, and the min/max envelope keeps every extreme."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.app.options import Options
from collision_sensing.app.process import analyse
from collision_sensing.io.tables import read_events_csv

from .cli_run import cs

mpimg = pytest.importorskip("matplotlib.image")
plots = pytest.importorskip("collision_sensing.app.plots")

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def static_result():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return analyse(
            SAMPLES / "paper_static.mcap", Options(config=str(SAMPLES / "paper_static.toml"))
        )[1]


def _share(img: np.ndarray, rgb: tuple[float, float, float], tol: float = 0.08) -> float:
    return float((np.abs(img[..., :3] - np.asarray(rgb)).max(axis=-1) < tol).mean())


def test_timeline_and_event_pngs_render_at_their_size(static_result, tmp_path):
    written = plots.write_plots(static_result, tmp_path, "paper_static")
    names = [p.name for p in written]
    assert names == ["paper_static.timeline.png"] + [
        f"paper_static.event{k}.png" for k in range(1, 5)
    ]
    tl = mpimg.imread(tmp_path / "paper_static.timeline.png")
    w, h = (round(v * plots.DPI) for v in plots.TIMELINE_SIZE_IN)
    assert tl.shape == (h, w, 4)
    assert tl[..., :3].std() > 0.05  # not blank
    # the event shading (tab:orange at alpha 0.25 on white) covers about the events' share of time
    res = static_result
    frac_time = sum(e.t_end_ns - e.t_onset_ns for e in res.events) / (
        res.aligned.t_ns[-1] - res.aligned.t_ns[0]
    )
    shade = (1 - 0.25) * np.ones(3) + 0.25 * np.array([1.0, 0.498, 0.055])
    cover = _share(tl, tuple(shade), 0.03)
    assert 0.3 * frac_time * 0.75 < cover < frac_time  # three axes fill ~3/4 of the figure
    for p in written[1:]:
        img = mpimg.imread(p)
        w, h = (round(v * plots.DPI) for v in plots.EVENT_SIZE_IN)
        assert img.shape == (h, w, 4)
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        assert ((r > 0.6) & (g < 0.35) & (b < 0.35)).mean() > 2e-4  # the red contact and arrow
        orange = (r - b > 0.25) & (g > b + 0.05) & (r > g + 0.1)
        assert orange.mean() > 2e-3  # the contacted link, shaded orange
        assert p.stat().st_size < 150_000
    assert not list(tmp_path.glob(".*.tmp"))


def test_arm_primitives_carry_the_simulated_contacts(static_result):
    """Each true contact point lies on the surface of a primitive of its link, as drawn."""
    res = static_result
    truth = read_events_csv(SAMPLES / "paper_static.truth.csv")
    assert len(truth) == 4
    for ev in truth:
        k = int(np.searchsorted(res.aligned.t_ns, ev.t_peak_ns))
        best = np.inf
        for link, prim, T in plots.arm_at(res.arm, res.aligned.q[k]):
            if link != ev.link:
                continue
            x = np.linalg.solve(T, np.r_[ev.point, 1.0])[:3]
            if prim.kind == "cylinder":
                d = abs(np.hypot(x[0], x[1]) - prim.radius) + max(0.0, abs(x[2]) - prim.length / 2)
            elif prim.kind == "sphere":
                d = abs(np.linalg.norm(x) - prim.radius)
            else:
                d = np.abs(np.abs(x) - np.asarray(prim.size) / 2).min()
            best = min(best, d)
        assert best < 1e-6, (ev.event, ev.link, best)


def test_envelope_keeps_every_extreme_in_time_order():
    rng = np.random.default_rng(3)
    t = np.arange(100_003, dtype=float)
    y = rng.standard_normal(t.size)
    y[50_000] = 40.0
    y[70_001] = -40.0
    te, ye = plots.envelope(t, y, bins=500)
    assert te.size <= 2 * 500 + 3
    assert ye.max() == 40.0 and ye.min() == -40.0
    assert (np.diff(te) >= 0).all()
    per = t.size // 500
    for b in (0, 137, 499):
        seg = y[b * per : (b + 1) * per]
        assert {seg.min(), seg.max()} == set(ye[2 * b : 2 * b + 2])
    small_t, small_y = plots.envelope(t[:100], y[:100], bins=500)
    assert np.array_equal(small_t, t[:100]) and np.array_equal(small_y, y[:100])


def test_localize_plots_option_and_readme_embeds_one_of_each(tmp_path):
    code, so, se = cs(
        "localize",
        str(SAMPLES / "paper_static.mcap"),
        "-o",
        str(tmp_path / "a.mcap"),
        "--plots",
        str(tmp_path / "plots"),
        "--config",
        str(SAMPLES / "paper_static.toml"),
    )
    assert code == 0, so + se
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert pngs == [
        "paper_static.event1.png",
        "paper_static.event2.png",
        "paper_static.event3.png",
        "paper_static.event4.png",
        "paper_static.timeline.png",
    ]
    assert "wrote" in so and "paper_static.timeline.png" in so
    text = README.read_text()
    root = README.parent
    embedded = [
        line.split("](", 1)[1].split(")", 1)[0]
        for line in text.splitlines()
        if line.startswith("![")
    ]
    timeline = [p for p in embedded if p.endswith(".timeline.png")]
    event = [p for p in embedded if ".event" in p and p.endswith(".png")]
    assert timeline and event
    for rel in (timeline[0], event[0]):
        p = root / rel
        assert p.is_file() and 10_000 < p.stat().st_size <= 150_000
        assert mpimg.imread(p).shape[2] == 4


def test_plots_and_batch_import_matplotlib_and_dask_only_when_used():
    import subprocess
    import sys

    code = (
        "import sys, collision_sensing.app.plots, collision_sensing.app.batch, collision_sensing.cli.batch; "
        "print(','.join(m for m in ('matplotlib', 'dask', 'distributed') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
