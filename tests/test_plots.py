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


# --- issue 19, item 11: legend over no data, zoom panels, one time base, links named, arrow scale,
# a sliding contact's track, the statistic's humps explained ---------------------------------------


def _render(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    return fig.canvas.get_renderer()


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def _stretched(res, factor: float):
    """The same analysis with time running `factor` times slower (a long log, same samples)."""
    from dataclasses import replace

    t0 = res.time_origin_ns

    def s(t):
        return t0 + np.round((np.asarray(t) - t0) * factor).astype(np.int64)

    events = [replace(e, t_onset_ns=int(s(e.t_onset_ns)), t_end_ns=int(s(e.t_end_ns)),
                      t_peak_ns=int(s(e.t_peak_ns))) for e in res.events]  # fmt: skip
    return replace(res, aligned=replace(res.aligned, t_ns=s(res.aligned.t_ns)), events=events)


@pytest.mark.parametrize("factor", [1.0, 5.0])
def test_timeline_legend_and_notes_hide_no_data(static_result, factor):
    res = _stretched(static_result, factor)
    fig = plots.timeline_figure(res, "x")
    r = _render(fig)
    boxes = [fig.legends[0].get_window_extent(r)] + [
        t.get_window_extent(r) for t in fig.texts if "Hatched" in t.get_text()
    ]
    assert len(boxes) == 2  # the legend and the humps' explanation
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"raw (sensor)", "external (compensated)", "threshold", "after a release"} <= set(labels)
    for ax in fig.axes:
        for box in boxes:
            assert not _overlaps(box, ax.get_window_extent(r)), (ax.get_gid(), box)
    assert not any(ax.get_legend() for ax in fig.axes)  # no legend inside an axes


def test_long_logs_get_a_zoom_panel_per_event_on_the_tables_time_base(static_result):
    short = plots.timeline_figure(static_result, "x")
    assert not [ax for ax in short.axes if (ax.get_gid() or "").startswith("zoom")]
    res = _stretched(static_result, 5.0)  # 30 s: the 0.2-0.3 s events become slivers
    assert (res.aligned.t_ns[-1] - res.aligned.t_ns[0]) * 1e-9 > plots.ZOOM_ABOVE_S
    fig = plots.timeline_figure(res, "x")
    zooms = {ax.get_gid(): ax for ax in fig.axes if (ax.get_gid() or "").startswith("zoom")}
    assert sorted(zooms) == [f"zoom{e.event}" for e in res.events]
    t0 = res.time_origin_ns
    overview = fig.axes[0]
    for ev in res.events:
        lo, hi = zooms[f"zoom{ev.event}"].get_xlim()
        assert lo == pytest.approx((ev.t_onset_ns - t0) * 1e-9 - 0.5, abs=1e-9)
        assert hi == pytest.approx((ev.t_end_ns - t0) * 1e-9 + 0.5, abs=1e-9)
        assert ev.link in zooms[f"zoom{ev.event}"].get_title()
    # beside the overview, not on it
    r = _render(fig)
    over = overview.get_window_extent(r)
    for ax in zooms.values():
        box = ax.get_window_extent(r)
        assert box.x0 > over.x1 and not _overlaps(box, over)


def test_plots_and_table_share_one_time_base(static_result):
    from collision_sensing.cli.localize import events_table

    res = static_result
    table = events_table(res, "t")
    onsets = [float(c) for c in table.columns[1]._cells]
    fig = plots.timeline_figure(res, "x")
    spans = sorted(
        {round(p.get_x(), 6) for p in fig.axes[0].patches if p.get_width() > 0}
    )  # the events' shading: x = onset on the plot's axis
    assert spans == pytest.approx(onsets, abs=1e-3)
    assert f"{res.time_origin_ns * 1e-9:.3f} s" in fig.axes[2].get_xlabel()
    ev = res.events[2]
    title = plots.event_figure(res, ev, "x")._suptitle.get_text()
    assert f"onset {(ev.t_onset_ns - res.time_origin_ns) * 1e-9:.3f} s" in title
    assert f"{onsets[2]:.3f}" in title


def test_the_statistics_humps_after_each_release_are_marked(static_result):
    res = static_result
    humps = plots.statistic_humps(res)
    assert [h[2] for h in humps] == [e.event for e in res.events]  # one after each event's end
    dt = 1e-9 * float(np.median(np.diff(res.aligned.t_ns)))
    for a, b, k in humps:
        ev = res.events[k - 1]
        assert abs(res.aligned.t_ns[a] - ev.t_end_ns) <= 2 * dt * 1e9
        assert 0.19 < (b - a) * dt < 0.22  # about one baseline window (0.2 s) + its gap
    fig = plots.timeline_figure(res, "x")
    text = " ".join(" ".join(t.get_text().split()) for t in fig.texts)
    assert "after each release" in text and "0.20 s" in text


def test_event_plots_name_the_links_and_state_the_arrow_scale(static_result):
    res = static_result
    ev = res.events[0]
    fig = plots.event_figure(res, ev, "x")
    ax = fig.axes[0]
    named = {t.get_gid(): t for t in ax.texts if (t.get_gid() or "").startswith("link:")}
    assert set(named) == {f"link:{n}" for n in res.arm.link_names[1:]}
    assert named[f"link:{ev.link}"].get_fontweight() == "bold"
    legend = " ".join(t.get_text() for t in fig.texts)
    m = __import__("re").search(r"scale 1 N = ([\d.]+) mm", legend)
    assert m
    scale = float(m.group(1)) * 1e-3
    # the arrow drawn is |F| times the scale stated, and it ends at the contact point
    (arrow,) = [c for c in ax.collections if c.get_gid() == "force"]
    shaft = np.asarray(arrow._segments3d[0])
    assert np.linalg.norm(shaft[1] - shaft[0]) == pytest.approx(ev.force_norm * scale, rel=1e-6)
    assert min(np.linalg.norm(shaft - np.asarray(ev.point), axis=1)) < 1e-9
    for f, L in ((41.2, 0.2), (88.8, 0.2), (3.0, 0.5), (1000.0, 0.1)):
        s = plots.arrow_scale(f, L)
        assert 0.4 * L < f * s <= L  # a round number that draws the force 40-100 % of L
        mant = s / 10 ** np.floor(np.log10(s))
        assert min(abs(mant - m) for m in (1, 2, 5)) < 1e-9


def test_a_sliding_contact_is_drawn_as_its_track():
    import csv

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = analyse(SAMPLES / "paper_sliding.mcap",
                      Options(config=str(SAMPLES / "paper_sliding.toml")))[1]  # fmt: skip
    with open(SAMPLES / "paper_sliding.truth.csv", newline="") as f:
        slide = {int(r["event"]): float(r["slide_mm"]) for r in csv.DictReader(f)}
    assert len(res.events) == len(slide) == 4
    for ev in res.events:
        track = plots.contact_track(res, ev)
        assert track.shape[0] > 20
        chord_mm = 1e3 * np.linalg.norm(track[-1] - track[0])
        assert chord_mm == pytest.approx(slide[ev.event], abs=2.5), ev.event  # the true slide
        fig = plots.event_figure(res, ev, "x")
        lines = [ln for ln in fig.axes[0].lines if ln.get_gid() == "track"]
        assert len(lines) == 1
        assert "contact's track" in " ".join(t.get_text() for t in fig.texts)


def test_a_contact_that_holds_still_has_a_short_track(static_result):
    for ev in static_result.events:  # the static log's contacts do not slide: a few mm at most
        track = plots.contact_track(static_result, ev)
        assert 1e3 * np.linalg.norm(track[-1] - track[0]) < 3.0
