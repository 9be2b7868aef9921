"""The annotated MCAP's /collision/markers: per event a sphere at the contact, an arrow for the
force and a text label, in the contact link's own frame (frame_locked, so they move with the arm),
added at onset and deleted after the event's end plus `HOLD_NS`.

`marker_specs` gives each marker's fields as nested dicts (the form `writer.build` turns into a
rosbags message, the reference a test compares with); `marker_array_bytes` serialises them by
hand (CDR or ROS 1) for the writer.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.types import Event
from .eventmsg import _Out, split_ns

#: Sphere diameter [m]. Arrow: 1 cm per newton of |F|, clipped to 5..50 cm; shaft diameter, head
#: diameter, head length [m]. Label height [m].
SPHERE_DIAMETER_M = 0.03
ARROW_M_PER_N = 0.01
ARROW_LENGTH_M = (0.05, 0.5)
ARROW_SCALE_M = (0.01, 0.02, 0.03)
TEXT_HEIGHT_M = 0.03
#: How long the markers stay after the event's end, ns.
HOLD_NS = 1_000_000_000
#: Namespaces (the marker id is the event number in each).
NS_CONTACT, NS_FORCE, NS_LABEL = "collision/contact", "collision/force", "collision/label"
#: Marker types and actions of visualization_msgs/Marker.
ARROW, SPHERE, TEXT_VIEW_FACING = 0, 2, 9
ADD, DELETE = 0, 2
#: Event colours, cycled by event number (matplotlib's tab10).
PALETTE = (
    (0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133), (0.090, 0.745, 0.812),
)  # fmt: skip


def color(event: int) -> tuple[float, float, float]:
    """The colour of an event's markers (and of its plots)."""
    return PALETTE[(int(event) - 1) % len(PALETTE)]


def arrow_tail(point: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Where the force arrow starts: it ends at the contact point along the force (the force acts
    on the robot there), ARROW_M_PER_N long per newton within ARROW_LENGTH_M."""
    norm = float(np.linalg.norm(force))
    length = min(max(norm * ARROW_M_PER_N, ARROW_LENGTH_M[0]), ARROW_LENGTH_M[1])
    if norm > 0 and bool(np.isfinite(force).all()):
        out: np.ndarray = point - (force / norm) * length
        return out
    return point


def label(ev: Event) -> str:
    """The text beside an event: number, link, |F| and the 1-sigma position uncertainty."""
    amb = " (ambiguous)" if ev.ambiguous else ""
    return f"#{ev.event} {ev.link}{amb}\n|F| {ev.force_norm:.1f} N  ±{ev.point_std_mm:.1f} mm"


def _t(t_ns: int) -> dict[str, int]:
    sec, nsec = split_ns(t_ns)
    return {"sec": sec, "nanosec": nsec}


def _xyz(v: Sequence[float] | np.ndarray) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def marker_specs(
    ev: Event, frame: str, point: np.ndarray, force: np.ndarray, *, delete: bool = False
) -> list[dict[str, Any]]:
    """The event's three markers in `frame` (point, force (3,) in it), stamped at onset with a
    lifetime of the event's duration plus HOLD_NS; with delete, the DELETE of the same three at
    the end of that."""
    life = max(int(ev.t_end_ns) - int(ev.t_onset_ns), 0) + HOLD_NS
    stamp = int(ev.t_onset_ns) + (life if delete else 0)
    p = np.asarray(point, float)
    tail = arrow_tail(p, np.asarray(force, float))
    r, g, b = color(ev.event)
    common = {
        "header": {"stamp": _t(stamp), "frame_id": frame},
        "id": int(ev.event),
        "action": DELETE if delete else ADD,
        "pose": {"position": _xyz((0.0, 0.0, 0.0)), "orientation": {"w": 1.0}},
        "color": {"r": r, "g": g, "b": b, "a": 0.9},
        "lifetime": _t(0 if delete else life),
        "frame_locked": True,
        "points": [],
        "text": "",
    }
    d = SPHERE_DIAMETER_M
    sphere = {**common, "ns": NS_CONTACT, "type": SPHERE, "scale": _xyz((d, d, d)),
              "pose": {"position": _xyz(p), "orientation": {"w": 1.0}}}  # fmt: skip
    arrow = {**common, "ns": NS_FORCE, "type": ARROW, "scale": _xyz(ARROW_SCALE_M),
             "points": [] if delete else [_xyz(tail), _xyz(p)]}  # fmt: skip
    text = {**common, "ns": NS_LABEL, "type": TEXT_VIEW_FACING,
            "scale": _xyz((0.0, 0.0, TEXT_HEIGHT_M)),
            "pose": {"position": _xyz(tail), "orientation": {"w": 1.0}},
            "color": {"r": r, "g": g, "b": b, "a": 1.0},
            "text": "" if delete else label(ev)}  # fmt: skip
    return [sphere, arrow, text]


def _marker(o: _Out, m: dict[str, Any]) -> None:
    """One visualization_msgs/Marker (ROS 2 Humble or ROS 1 Noetic fields) from its spec."""
    h = m["header"]
    o.header((h["stamp"]["sec"], h["stamp"]["nanosec"]), h["frame_id"])
    o.string(m["ns"])
    o.i32s(m["id"], m["type"], m["action"])
    pos, ori, sc = m["pose"]["position"], m["pose"]["orientation"], m["scale"]
    o.f64s(
        pos["x"], pos["y"], pos["z"],
        ori.get("x", 0.0), ori.get("y", 0.0), ori.get("z", 0.0), ori.get("w", 0.0),
        sc["x"], sc["y"], sc["z"],
    )  # fmt: skip
    c = m["color"]
    o.f32s(c["r"], c["g"], c["b"], c["a"])
    o.time((m["lifetime"]["sec"], m["lifetime"]["nanosec"]))
    o.bool(m["frame_locked"])
    o.u32(len(m["points"]))
    for p in m["points"]:
        o.f64s(p["x"], p["y"], p["z"])
    o.u32(0)  # colors
    if o.cdr:  # ROS 2 only: texture_resource, texture (CompressedImage), uv_coordinates
        o.string("")
        o.header((0, 0), "")
        o.string("")
        o.u32(0)
        o.u32(0)
    o.string(m["text"])
    o.string("")  # mesh_resource
    if o.cdr:  # ROS 2 only: mesh_file (MeshFile)
        o.string("")
        o.u32(0)
    o.bool(False)  # mesh_use_embedded_materials


def marker_array_bytes(specs: Sequence[dict[str, Any]], encoding: str) -> bytes:
    """visualization_msgs/msg/MarkerArray of these markers, "cdr" or "ros1"."""
    o = _Out(encoding)
    o.u32(len(specs))
    for m in specs:
        _marker(o, m)
    return bytes(o.b)


def event_markers(
    ev: Event, frame: str, point: np.ndarray, force: np.ndarray, encoding: str
) -> tuple[tuple[int, bytes], tuple[int, bytes]]:
    """(stamp ns, MarkerArray bytes) of the event's ADD at onset and its DELETE after the hold."""
    add = marker_specs(ev, frame, point, force)
    rm = marker_specs(ev, frame, point, force, delete=True)
    life = max(int(ev.t_end_ns) - int(ev.t_onset_ns), 0) + HOLD_NS
    t0 = int(ev.t_onset_ns)
    return (t0, marker_array_bytes(add, encoding)), (t0 + life, marker_array_bytes(rm, encoding))
