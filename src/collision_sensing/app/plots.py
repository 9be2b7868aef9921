"""Pictures of one analysed log: a timeline (wrench norms, detection statistic, events) and, per
event, the arm at the peak drawn from its URDF collision geometry (primitives, meshes decimated)
with the contact and the force.

matplotlib is an optional extra (`plot`), imported only here and only when a figure is made; the
figures are built on `matplotlib.figure.Figure` directly (no pyplot state), so worker processes
and threads can draw at once.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..core.kinematics import forward_kinematics
from ..core.model import Arm, Primitive
from ..core.types import Event, Result
from ..errors import CollisionSensingError
from ..io.atomic import atomic_write
from .options import counted

#: Timeline figure: inches and dots per inch (1000 x 640 px).
TIMELINE_SIZE_IN = (10.0, 6.4)
#: Event figure: 640 x 640 px.
EVENT_SIZE_IN = (6.4, 6.4)
DPI = 100
#: Lines are reduced to min/max pairs over this many bins: peaks stay, the PNG stays small.
MAX_BINS = 2000


def require_matplotlib() -> None:
    """An error saying how to install matplotlib when it is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as err:
        raise CollisionSensingError(
            "plots need matplotlib: pip install 'collision-sensing[plot]'."
        ) from err


def _figure(size_in: tuple[float, float]) -> Any:
    require_matplotlib()
    from matplotlib.figure import Figure

    return Figure(figsize=size_in, dpi=DPI)


def envelope(t: np.ndarray, y: np.ndarray, bins: int = MAX_BINS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to each bin's minimum and maximum in time order, for drawing (T,) -> (<=2B,)."""
    n = t.size
    if n <= 2 * bins:
        return t, y
    per = n // bins
    m = per * bins
    tb = t[:m].reshape(bins, per)
    yb = np.where(np.isfinite(y[:m]), y[:m], np.nan).reshape(bins, per)
    ok = np.asarray(np.isfinite(yb).any(axis=1))
    imin = np.nanargmin(np.where(ok[:, None], yb, 0.0), axis=1)
    imax = np.nanargmax(np.where(ok[:, None], yb, 0.0), axis=1)
    first = np.minimum(imin, imax)
    second = np.maximum(imin, imax)
    rows = np.arange(bins)
    tt = np.stack([tb[rows, first], tb[rows, second]], axis=1).reshape(-1)
    yy = np.stack([yb[rows, first], yb[rows, second]], axis=1).reshape(-1)
    yy[np.repeat(~ok, 2)] = np.nan
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


#: Logs longer than this get a zoom column beside the timeline: one panel per event (the first
#: MAX_ZOOMS), ZOOM_PAD_S before its onset to ZOOM_PAD_S after its end.
ZOOM_ABOVE_S = 20.0
ZOOM_PAD_S = 0.5
MAX_ZOOMS = 6
#: Legends sit outside the axes, in a right-hand margin this wide (figure fraction): they hide
#: no data.
LEGEND_MARGIN = 0.2


def statistic_humps(res: Result) -> list[tuple[int, int, int]]:
    """Runs [a, b) of samples where the plotted statistic is above the threshold outside every
    contact, each with the event it follows (0 if none): right after a release the statistic's
    local baseline (the window just before each sample) still holds the contact, so it stays high
    for about one baseline window; the detector leaves the contact's samples out of its own
    baseline, so no contact is declared there."""
    d = res.detection
    stat = np.nan_to_num(np.asarray(d.statistic, dtype=float), nan=0.0)
    above = (stat > d.threshold) & ~np.asarray(d.contact, dtype=bool)
    edges = np.flatnonzero(np.diff(np.r_[0, above.astype(np.int8), 0]))
    ends = np.asarray([e.t_end_ns for e in res.events], dtype=np.int64)
    t_ns = res.aligned.t_ns
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        k = int(np.searchsorted(ends, t_ns[a], side="right"))  # events ending at or before a
        after = 0
        if k and t_ns[a] - ends[k - 1] <= 2 * _dt_ns(t_ns):
            after = res.events[k - 1].event
        out.append((int(a), int(b), after))
    return out


def _dt_ns(t_ns: np.ndarray) -> int:
    return int(np.median(np.diff(t_ns))) if t_ns.size > 1 else 1


def timeline_figure(res: Result, title: str) -> Any:
    """Raw and compensated force and torque norms, the detection statistic against its threshold
    (log scale), each event shaded and numbered; time in s from the first F/T sample, as in the
    events table. The statistic's humps above the threshold outside the events are marked and
    explained; legends sit outside the axes; a log longer than ZOOM_ABOVE_S gets a column of
    per-event zoom panels (±ZOOM_PAD_S) beside the overview."""
    fig = _figure(TIMELINE_SIZE_IN)
    t_ns = res.aligned.t_ns
    t0 = res.time_origin_ns
    t = (t_ns - t0) * 1e-9
    span_s = float(t[-1] - t[0]) if t.size else 0.0
    zooms = res.events[:MAX_ZOOMS] if span_s > ZOOM_ABOVE_S else []
    right = 1.0 - LEGEND_MARGIN
    if zooms:
        grid = fig.add_gridspec(3, 2, width_ratios=(3.0, 1.0), wspace=0.25)
        axes = [fig.add_subplot(grid[0, 0])]
        axes += [fig.add_subplot(grid[k, 0], sharex=axes[0]) for k in (1, 2)]
    else:
        axes = list(fig.subplots(3, 1, sharex=True))
    raw, ext = res.aligned.wrench, res.external
    f_raw, f_ext = np.linalg.norm(raw[:, :3], axis=1), np.linalg.norm(ext[:, :3], axis=1)
    series = [
        (axes[0], f_raw, f_ext, "|force| [N]"),
        (axes[1], np.linalg.norm(raw[:, 3:], axis=1), np.linalg.norm(ext[:, 3:], axis=1),
         "|torque| [N m]"),
    ]  # fmt: skip
    for ax, r, e, label in series:
        ax.plot(*envelope(t, r), color="0.6", lw=0.8, label="raw (sensor)")
        ax.plot(*envelope(t, e), color="tab:blue", lw=0.9, label="external (compensated)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    stat = np.asarray(res.detection.statistic, dtype=float)
    floor = max(float(res.detection.threshold) * 1e-3, 1e-6)
    axes[2].plot(
        *envelope(t, np.clip(np.nan_to_num(stat, nan=floor), floor, None)),
        color="tab:purple",
        lw=0.8,
        label="detection statistic",
    )
    axes[2].axhline(res.detection.threshold, color="tab:red", ls="--", lw=1.0, label="threshold")
    axes[2].set_yscale("log")
    axes[2].set_ylabel("chi-square")
    axes[2].set_xlabel(
        f"time [s] from the first F/T sample (t = {t0 * 1e-9:.3f} s), as in the table"
    )
    axes[2].grid(True, alpha=0.3, which="both")
    for ev in res.events:
        a, b = (ev.t_onset_ns - t0) * 1e-9, (ev.t_end_ns - t0) * 1e-9
        for ax in axes:
            ax.axvspan(a, b, color="tab:orange", alpha=0.25, lw=0)
        axes[0].annotate(
            f"{ev.event}: {ev.link}",
            ((a + b) / 2, 1.0),
            xycoords=("data", "axes fraction"),
            ha="center",
            va="bottom",
            fontsize=7,
        )
    axes[0].axvspan(0, 0, color="tab:orange", alpha=0.25, lw=0, label="event (onset to end)")
    humps = statistic_humps(res)
    after = [h for h in humps if h[2]]
    other = [h for h in humps if not h[2]]
    for k, (a, b, _ev) in enumerate(after):
        axes[2].axvspan(t[a], t[min(b, t.size - 1)], facecolor="none", edgecolor="0.45",
                        hatch="////", lw=0, label="after a release" if k == 0 else None)  # fmt: skip
    for k, (a, b, _ev) in enumerate(other):
        axes[2].axvspan(t[a], t[min(b, t.size - 1)], facecolor="none", edgecolor="tab:green",
                        hatch="\\\\", lw=0, label="above, not a contact" if k == 0 else None)  # fmt: skip
    handles, labels = [], []  # one legend, in the right margin: over no data
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="upper left", bbox_to_anchor=(right + 0.005, 0.9),
               fontsize=7, frameon=False)  # fmt: skip
    notes = []
    if after:
        dur = np.median([t[min(b, t.size - 1)] - t[a] for a, b, _ in after])
        notes.append(
            f"Hatched: the statistic stays above the threshold for about {dur:.2f} s after each "
            "release: its baseline (the window just before each sample) still holds the contact. "
            "The detector leaves the contact out of its own baseline: no new onset there."
        )
    if other:
        notes.append(
            "Green hatch: above the threshold outside any event, but not kept: shorter than "
            "[detection] min_duration_s, or back in the noise before the onset search."
        )
    if notes:
        fig.text(right + 0.01, 0.09, "\n\n".join(_wrap(n, 36) for n in notes), fontsize=6.5,
                 va="bottom", ha="left", color="0.25")  # fmt: skip
    n = len(res.events)
    fig.suptitle(f"{title}: {counted(n, 'collision')}", fontsize=11)
    if zooms:
        _zoom_column(fig, grid, res, zooms, t0, f_raw, f_ext, t)
        fig.subplots_adjust(left=0.07, right=right - 0.02, top=0.9, bottom=0.09, hspace=0.12)
    else:
        fig.subplots_adjust(left=0.08, right=right, top=0.9, bottom=0.09, hspace=0.12)
    return fig


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))


def _zoom_column(fig: Any, grid: Any, res: Result, zooms: list[Event], t0: int,
                 f_raw: np.ndarray, f_ext: np.ndarray, t: np.ndarray) -> None:  # fmt: skip
    """One small panel per event: |force| from ZOOM_PAD_S before the onset to ZOOM_PAD_S after
    the end, on the overview's time base."""
    sub = grid[:, 1].subgridspec(len(zooms), 1, hspace=0.6)
    for k, ev in enumerate(zooms):
        ax = fig.add_subplot(sub[k, 0])
        a = (ev.t_onset_ns - t0) * 1e-9 - ZOOM_PAD_S
        b = (ev.t_end_ns - t0) * 1e-9 + ZOOM_PAD_S
        i, j = np.searchsorted(t, [a, b])
        ax.plot(t[i:j], f_raw[i:j], color="0.6", lw=0.7)
        ax.plot(t[i:j], f_ext[i:j], color="tab:blue", lw=0.8)
        ax.axvspan((ev.t_onset_ns - t0) * 1e-9, (ev.t_end_ns - t0) * 1e-9, color="tab:orange",
                   alpha=0.25, lw=0)  # fmt: skip
        ax.set_xlim(a, b)
        ax.set_title(f"{ev.event}: {ev.link}, ±{ZOOM_PAD_S:g} s", fontsize=7, pad=2)
        ax.tick_params(labelsize=6)
        ax.grid(True, alpha=0.3)
        ax.set_gid(f"zoom{ev.event}")
    if len(res.events) > len(zooms):
        fig.text(0.99, 0.01, f"zoom: events 1-{len(zooms)} of {len(res.events)} (each has its "
                 "event<k>.png)", fontsize=6, ha="right", va="bottom")  # fmt: skip


def _primitive_mesh(
    prim: Primitive, n: int = 20
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Surface patches (X, Y, Z) in the primitive's own frame, m."""
    if prim.kind == "sphere":
        top = np.pi / 2 if prim.hemisphere else np.pi
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, top, n // 2))
        r = prim.radius
        return [(r * np.cos(u) * np.sin(v), r * np.sin(u) * np.sin(v), r * np.cos(v))]
    if prim.kind == "cylinder":
        u, z = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.array([-0.5, 0.5]) * prim.length)
        r = prim.radius
        side = (r * np.cos(u), r * np.sin(u), z)
        rr, uu = np.meshgrid(np.array([0.0, r]), np.linspace(0, 2 * np.pi, n))
        caps = [
            (rr * np.cos(uu), rr * np.sin(uu), np.full_like(rr, h))
            for h in (-prim.length / 2, prim.length / 2)
        ]
        return [side, *caps]
    hx, hy, hz = np.asarray(prim.size, dtype=float) / 2
    a, b = np.meshgrid([-1.0, 1.0], [-1.0, 1.0])
    faces = []
    for s in (-1.0, 1.0):
        faces += [
            (np.full_like(a, s * hx), a * hy, b * hz),
            (a * hx, np.full_like(a, s * hy), b * hz),
            (a * hx, b * hy, np.full_like(a, s * hz)),
        ]
    return faces


#: Most triangles drawn per mesh (the largest ones): a picture, not the collision model.
MAX_DRAWN_TRIANGLES = 1500


def decimate(vertices: np.ndarray, faces: np.ndarray, max_triangles: int) -> np.ndarray:
    """The corners (m, 3, 3) of at most max_triangles of the mesh's largest triangles."""
    tri = vertices[faces]
    if faces.shape[0] > max_triangles:
        area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        tri = tri[np.argsort(area)[::-1][:max_triangles]]
    return np.asarray(tri)


def _draw_mesh(ax: Any, prim: Primitive, T: np.ndarray, hit: bool) -> np.ndarray:
    """A mesh collision element (decimated) at pose T; returns its drawn corners (k, 3)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    assert prim.mesh is not None
    tri = decimate(prim.mesh.vertices, prim.mesh.faces, MAX_DRAWN_TRIANGLES)
    tri = tri @ T[:3, :3].T + T[:3, 3]
    ax.add_collection3d(
        Poly3DCollection(
            list(tri),
            facecolor="tab:orange" if hit else "0.7",
            alpha=0.45 if hit else 0.25,
            edgecolor="0.35" if hit else "none",
            linewidth=0.1,
        )
    )
    return np.asarray(tri.reshape(-1, 3))


def _transform(
    T: np.ndarray, X: np.ndarray, Y: np.ndarray, Z: np.ndarray
) -> tuple[np.ndarray, ...]:
    P = np.stack([X, Y, Z], axis=-1) @ T[:3, :3].T + T[:3, 3]
    return P[..., 0], P[..., 1], P[..., 2]


def arm_at(arm: Arm, q: np.ndarray) -> list[tuple[str, Primitive, np.ndarray]]:
    """Every collision primitive of the arm (sensor link included) with its pose in S (4, 4) at
    joint positions q (n,) rad."""
    poses = forward_kinematics(arm, np.asarray(q, dtype=float)[None, :])
    out = []
    for i, name in enumerate(arm.link_names):
        T_S_link = poses.T(i)[0]
        for prim in arm.model.links[name].collisions:
            out.append((name, prim, T_S_link @ prim.T_link_prim))
    return out


def event_figure(res: Result, ev: Event, title: str) -> Any:
    """The arm at the event's peak (collision primitives; the contacted link in orange), the
    contact point and the force on the robot as an arrow ending at it, in the sensor frame."""
    fig = _figure(EVENT_SIZE_IN)
    ax = fig.add_subplot(projection="3d")
    t_ns = res.aligned.t_ns
    k = int(np.clip(np.searchsorted(t_ns, ev.t_peak_ns), 0, t_ns.size - 1))
    arm = res.arm
    pts = [np.zeros(3)]
    for link, prim, T in arm_at(arm, res.aligned.q[k]):
        hit = link == ev.link
        if prim.kind == "mesh":
            pts.append(_draw_mesh(ax, prim, T, hit))
            continue
        for X, Y, Z in _primitive_mesh(prim):
            x, y, z = _transform(T, X, Y, Z)
            ax.plot_surface(
                x,
                y,
                z,
                color="tab:orange" if hit else "0.7",
                alpha=0.45 if hit else 0.25,
                linewidth=0.3,
                edgecolor="0.35",
                shade=True,
            )
            pts.append(np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1))
    poses = forward_kinematics(arm, res.aligned.q[k][None, :])
    chain = poses.p[0]
    ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], "o-", color="0.2", ms=3, lw=1.2)
    centres: dict[str, list[np.ndarray]] = {}
    for link, _prim, T in arm_at(arm, res.aligned.q[k]):
        centres.setdefault(link, []).append(T[:3, 3])
    for i, name in enumerate(arm.link_names):  # every link named, at its geometry's centre
        if i == 0:
            continue  # the sensor link: its frame's axes are drawn at the origin
        at = np.mean(centres[name], axis=0) if name in centres else chain[i]
        hit = name == ev.link
        ax.text(*at, f"  {name}", fontsize=7, color="tab:red" if hit else "0.2",
                fontweight="bold" if hit else "normal", gid=f"link:{name}")  # fmt: skip
    allp = np.vstack([np.atleast_2d(p) for p in pts])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    span = float(max(hi - lo))
    point = np.asarray(ev.point, dtype=float)
    force = np.asarray(ev.force, dtype=float)
    fn = float(np.linalg.norm(force))
    track = contact_track(res, ev)
    if track.shape[0] >= 2:
        ax.plot(track[:, 0], track[:, 1], track[:, 2], "-", color="darkred", lw=2.5, zorder=6,
                gid="track")  # fmt: skip
        ax.scatter(*track[0], color="darkred", marker="^", s=24, depthshade=False, zorder=6)
        pts.append(track)
    scale = 0.0
    if np.isfinite(point).all():
        ax.scatter(*point, color="tab:red", s=40, depthshade=False, zorder=5)
        if fn > 0:
            scale = arrow_scale(fn, 0.35 * span)
            d = force * scale
            tail = point - d
            ax.quiver(*tail, *d, color="tab:red", lw=2.0, arrow_length_ratio=0.2, gid="force")
            pts.append(tail)
    # sensor frame S at the origin
    for axis, col in zip(np.eye(3), ("tab:red", "tab:green", "tab:blue"), strict=True):
        ax.quiver(0, 0, 0, *(axis * 0.12 * span), color=col, lw=1.0, arrow_length_ratio=0.15)
    allp = np.vstack([np.atleast_2d(p) for p in pts])
    c = (allp.min(axis=0) + allp.max(axis=0)) / 2
    h = float(max(allp.max(axis=0) - allp.min(axis=0))) / 2 * 1.05
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=22, azim=-60)
    t0 = res.time_origin_ns
    onset, peak = (ev.t_onset_ns - t0) * 1e-9, (ev.t_peak_ns - t0) * 1e-9
    amb = " (ambiguous: " + ", ".join(ev.candidates) + ")" if ev.ambiguous else ""
    fig.suptitle(
        f"{title} event {ev.event}: {ev.link}{amb}\nonset {onset:.3f} s, peak {peak:.3f} s "
        f"(as in the table), |F| = {fn:.1f} N, ±{ev.point_std_mm:.2f} mm, frame {ev.frame}",
        fontsize=9,
    )
    legend = [f"arrow: the force on the robot, scale 1 N = {scale * 1e3:.3g} mm"] if scale else []
    if track.shape[0] >= 2:
        legend.append(
            f"dark red line: the contact's track, {track.shape[0]} points from the onset (triangle) "
            f"to the end, {1e3 * _path_length(track):.0f} mm long"
        )
    legend.append("arm drawn at the peak; the axes at the origin: the sensor frame")
    fig.text(0.02, 0.02, "\n".join(legend), fontsize=7, ha="left", va="bottom", color="0.2")
    fig.subplots_adjust(left=0.0, right=0.95, top=0.9, bottom=0.08)
    return fig


def arrow_scale(force_n: float, length_m: float) -> float:
    """Metres per newton for the force arrow: a 1-2-5 step that draws force_n at most length_m
    long (and at least 40 % of it)."""
    raw = length_m / force_n
    step = 10.0 ** np.floor(np.log10(raw))
    for m in (5.0, 2.0, 1.0):
        if m * step <= raw:
            return float(m * step)
    return float(step)  # pragma: no cover - m = 1 always fits


def contact_track(res: Result, ev: Event) -> np.ndarray:
    """The contact point over the event (k, 3) m, in the sensor frame at the arm's peak pose:
    each localised sample of the event's link carried in that link's frame from its own time to
    the peak (a sliding contact draws its path along the link, a moving arm does not smear it)."""
    tr = res.track
    t_ns = res.aligned.t_ns
    a, b = np.searchsorted(t_ns, [ev.t_onset_ns, ev.t_end_ns])
    if ev.link not in res.arm.link_names:
        return np.zeros((0, 3))
    li = res.arm.link_names.index(ev.link)
    idx = np.arange(a, b)
    idx = idx[(tr.link[idx] == li) & np.isfinite(tr.point[idx]).all(axis=1)]
    if idx.size < 2:
        return np.zeros((0, 3))
    k = int(np.clip(np.searchsorted(t_ns, ev.t_peak_ns), 0, t_ns.size - 1))
    poses = forward_kinematics(res.arm, res.aligned.q[np.r_[idx, k]])
    R, p = poses.R[:, li], poses.p[:, li]
    local = np.einsum("kji,kj->ki", R[:-1], tr.point[idx] - p[:-1])  # R^T (x - p): link frame
    out: np.ndarray = local @ R[-1].T + p[-1]
    return out


def _path_length(track: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(track, axis=0), axis=1).sum())


def save_png(fig: Any, path: Path) -> Path:
    """Save a figure as PNG atomically (io.atomic)."""
    path = Path(path)
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=DPI, metadata={"Software": None})
    return path


def write_plots(res: Result, out_dir: Path, stem: str, title: str | None = None) -> list[Path]:
    """DIR/STEM.timeline.png and DIR/STEM.event<k>.png per event; returns the paths written."""
    out_dir = Path(out_dir)
    label = title or stem
    written = []
    written.append(save_png(timeline_figure(res, label), out_dir / f"{stem}.timeline.png"))
    for ev in res.events:
        written.append(
            save_png(event_figure(res, ev, label), out_dir / f"{stem}.event{ev.event}.png")
        )
    return written
