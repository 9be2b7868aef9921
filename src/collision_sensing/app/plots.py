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


def timeline_figure(res: Result, title: str) -> Any:
    """Raw and compensated force and torque norms, the detection statistic against its threshold
    (log scale), each event shaded and numbered; time in s from the first F/T sample."""
    fig = _figure(TIMELINE_SIZE_IN)
    t_ns = res.aligned.t_ns
    t0 = int(t_ns[0]) if t_ns.size else 0
    t = (t_ns - t0) * 1e-9
    axes = fig.subplots(3, 1, sharex=True)
    raw, ext = res.aligned.wrench, res.external
    series = [
        (axes[0], np.linalg.norm(raw[:, :3], axis=1), np.linalg.norm(ext[:, :3], axis=1),
         "|force| [N]"),
        (axes[1], np.linalg.norm(raw[:, 3:], axis=1), np.linalg.norm(ext[:, 3:], axis=1),
         "|torque| [N m]"),
    ]  # fmt: skip
    for ax, r, e, label in series:
        ax.plot(*envelope(t, r), color="0.6", lw=0.8, label="raw (sensor)")
        ax.plot(*envelope(t, e), color="tab:blue", lw=0.9, label="external (compensated)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncols=2)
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
    axes[2].set_xlabel(f"time [s] from the first F/T sample ({t0 * 1e-9:.3f} s)")
    axes[2].legend(loc="upper right", fontsize=8, ncols=2)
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
    n = len(res.events)
    fig.suptitle(f"{title}: {counted(n, 'collision')}", fontsize=11)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.09, hspace=0.12)
    return fig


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
    chain = forward_kinematics(arm, res.aligned.q[k][None, :]).p[0]
    ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], "o-", color="0.2", ms=3, lw=1.2)
    allp = np.vstack([np.atleast_2d(p) for p in pts])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    span = float(max(hi - lo))
    point = np.asarray(ev.point, dtype=float)
    force = np.asarray(ev.force, dtype=float)
    fn = float(np.linalg.norm(force))
    if np.isfinite(point).all():
        ax.scatter(*point, color="tab:red", s=40, depthshade=False, zorder=5)
        if fn > 0:
            d = force / fn * 0.35 * span
            tail = point - d
            ax.quiver(*tail, *d, color="tab:red", lw=2.0, arrow_length_ratio=0.2)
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
    t_rel = (ev.t_peak_ns - int(t_ns[0])) * 1e-9
    amb = " (ambiguous: " + ", ".join(ev.candidates) + ")" if ev.ambiguous else ""
    fig.suptitle(
        f"{title} event {ev.event}: {ev.link}{amb}\nt = {t_rel:.3f} s, |F| = {fn:.1f} N, "
        f"±{ev.point_std_mm:.2f} mm, frame {ev.frame}",
        fontsize=10,
    )
    fig.subplots_adjust(left=0.0, right=0.95, top=0.9, bottom=0.03)
    return fig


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
