"""Draws docs/foxglove-layout.json's three panels from an annotated MCAP with matplotlib (Foxglove
itself cannot run here): the 3D panel (the tree of /tf_static and /tf at an event's peak, each
link frame's origin joined to its parent's, and /collision/markers carried into the URDF root
through that tree), the plot of the external force and torque norms with the events marked,
and /collision/events as the raw-message panel shows it.

Run: PYTHONPATH=src python docs/draw_foxglove_view.py sample_logs/paper_static.annotated.mcap \
         docs/img/paper_static.foxglove.png [--event 3]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation


def _read(path: Path) -> dict[str, Any]:
    from mcap.reader import make_reader

    from collision_sensing.io.writer import _store

    out: dict[str, Any] = {"static": {}, "tf": {}, "markers": [], "events": [], "wrench": []}
    with open(path, "rb") as f:
        for sch, ch, m in make_reader(f).iter_messages(
            topics=[
                "/tf",
                "/tf_static",
                "/collision/markers",
                "/collision/events",
                "/collision/external_wrench",
            ]
        ):
            enc = "ros1" if ch.message_encoding == "ros1" else "cdr"
            name = sch.name if "/msg/" in sch.name else sch.name.replace("/", "/msg/")
            st = _store(enc)
            msg = (st.deserialize_ros1 if enc == "ros1" else st.deserialize_cdr)(m.data, name)
            if ch.topic in ("/tf", "/tf_static"):
                for tr in msg.transforms:
                    t, r = tr.transform.translation, tr.transform.rotation
                    T = np.eye(4)
                    T[:3, :3] = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()
                    T[:3, 3] = [t.x, t.y, t.z]
                    stamp = tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec
                    key = "static" if ch.topic == "/tf_static" else "tf"
                    out[key].setdefault(tr.child_frame_id, (tr.header.frame_id, []))[1].append(
                        (stamp, T)
                    )
            elif ch.topic == "/collision/markers":
                out["markers"] += [(m.log_time, mk) for mk in msg.markers]
            elif ch.topic == "/collision/events":
                out["events"].append(msg)
            else:
                w = msg.wrench
                out["wrench"].append(
                    (m.log_time, np.hypot.reduce([w.force.x, w.force.y, w.force.z]),
                     np.hypot.reduce([w.torque.x, w.torque.y, w.torque.z]))
                )  # fmt: skip
    return out


def _to_root(d: dict[str, Any], frame: str, t_ns: int) -> tuple[str, np.ndarray]:
    T = np.eye(4)
    while True:
        if frame in d["static"]:
            parent, items = d["static"][frame]
            step = items[0][1]
        elif frame in d["tf"]:
            parent, items = d["tf"][frame]
            stamps = np.array([s for s, _ in items])
            step = items[int(np.argmin(np.abs(stamps - t_ns)))][1]  # the nearest (exact at peaks)
        else:
            return frame, T
        T = step @ T
        frame = parent


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("mcap", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--event", type=int, default=3)
    args = ap.parse_args()
    d = _read(args.mcap)
    ev = next(e for e in d["events"] if e.event == args.event)
    t_peak = ev.t_peak.sec * 10**9 + ev.t_peak.nanosec

    fig = plt.figure(figsize=(13, 6.5))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.25, 1], height_ratios=[1, 1])
    ax = fig.add_subplot(gs[:, 0], projection="3d")
    frames = set(d["static"]) | set(d["tf"])
    pose = {f: _to_root(d, f, t_peak)[1] for f in frames}
    root = _to_root(d, next(iter(frames)), t_peak)[0]
    pose[root] = np.eye(4)
    for child in frames:
        parent = (d["static"].get(child) or d["tf"][child])[0]
        a, b = pose[parent][:3, 3], pose[child][:3, 3]
        ax.plot(*zip(a, b, strict=True), color="0.35", lw=5, solid_capstyle="round")
    for f, T in pose.items():
        for k, c in enumerate(("r", "g", "b")):
            tip = T[:3, 3] + 0.05 * T[:3, k]
            ax.plot(*zip(T[:3, 3], tip, strict=True), color=c, lw=1)
        ax.text(*(T[:3, 3] + 0.01), f, fontsize=7, color="0.3")
    # The markers visible at t_peak (added at onset, not yet deleted), in the root frame.
    shown = {}
    for t, mk in sorted(d["markers"], key=lambda x: x[0]):
        if t > t_peak:
            break
        shown[(mk.ns, mk.id)] = mk if mk.action == 0 else None
    for mk in (m for m in shown.values() if m is not None):
        T = pose[mk.header.frame_id]
        col = (mk.color.r, mk.color.g, mk.color.b)
        if mk.type == 2:
            p = T[:3, :3] @ [mk.pose.position.x, mk.pose.position.y, mk.pose.position.z]
            p = p + T[:3, 3]
            ax.scatter(*p, s=120, color=col, depthshade=False)
        elif mk.type == 0:
            a, b = ([q.x, q.y, q.z] for q in mk.points)
            a, b = T[:3, :3] @ a + T[:3, 3], T[:3, :3] @ b + T[:3, 3]
            ax.quiver(*a, *(b - a), color=col, lw=2.5, arrow_length_ratio=0.2)
        elif mk.type == 9:
            p = T[:3, :3] @ [mk.pose.position.x, mk.pose.position.y, mk.pose.position.z]
            ax.text(*(p + T[:3, 3]), mk.text, color=col, fontsize=8)
    lim = 0.45
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(0, 2 * lim), xlabel="x [m]",
           ylabel="y [m]", zlabel="z [m]")  # fmt: skip
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(f"3D, following '{root}' at event {ev.event}'s peak (t = {t_peak * 1e-9:.3f} s)",
                 fontsize=10)  # fmt: skip

    wr = np.array(d["wrench"])
    t0 = wr[0, 0]
    pl = fig.add_subplot(gs[0, 1])
    pl.plot((wr[:, 0] - t0) * 1e-9, wr[:, 1], lw=0.8, label="|F| N")
    pl.plot((wr[:, 0] - t0) * 1e-9, wr[:, 2], lw=0.8, label="|τ| N m")
    et = [(e.t_peak.sec * 10**9 + e.t_peak.nanosec - t0) * 1e-9 for e in d["events"]]
    pl.plot(et, [e.force_norm for e in d["events"]], "o", color="k", ms=4,
            label="event |F| at t_peak")  # fmt: skip
    pl.axvline((t_peak - t0) * 1e-9, color="0.5", ls=":")
    pl.set(xlabel="time since the first sample [s]", title="Plot: /collision/external_wrench")
    pl.legend(fontsize=8, loc="upper right")

    raw = fig.add_subplot(gs[1, 1])
    raw.axis("off")
    lines = [
        f"event: {ev.event}", f"log: {ev.log}", f"link: {ev.link}", f"frame: {ev.frame}",
        f"t_peak: {{sec: {ev.t_peak.sec}, nanosec: {ev.t_peak.nanosec}}}",
        "point: " + ", ".join(f"{v:.4f}" for v in (ev.point.x, ev.point.y, ev.point.z)),
        "force: " + ", ".join(f"{v:.2f}" for v in (ev.force.x, ev.force.y, ev.force.z)),
        f"force_norm: {ev.force_norm:.2f}",
        "link_point: "
        + ", ".join(f"{v:.4f}" for v in (ev.link_point.x, ev.link_point.y, ev.link_point.z)),
        f"point_std_mm: {ev.point_std_mm:.3f}", f"ambiguous: {str(ev.ambiguous).lower()}",
    ]  # fmt: skip
    raw.text(0.0, 1.0, "Raw Messages: /collision/events\n\n" + "\n".join(lines),
             va="top", family="monospace", fontsize=9)  # fmt: skip
    fig.suptitle(f"{args.mcap.name} in docs/foxglove-layout.json's panels, drawn with matplotlib "
                 "from the same messages", fontsize=10)  # fmt: skip
    fig.tight_layout()
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=90)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
