"""The annotated MCAP's /collision/markers: per event a sphere at the contact, an arrow for the
force and a text label, in the contact link's own frame (frame_locked, so they move with the arm),
added at onset and deleted after the event's end plus `HOLD_NS`.

`marker_specs` gives each marker's fields as nested dicts (the form `writer.build` turns into a
rosbags message, the reference a test compares with); `marker_array_bytes` serialises them by
hand (CDR or ROS 1) for the writer.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache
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


def _string(o: _Out, name: str, raw: bytes) -> None:
    """A string, noting where its bytes start as `name`."""
    o.u32(len(raw) + 1 if o.cdr else len(raw))
    o.marks.setdefault(name, []).append(len(o.b))
    o.b += raw
    if o.cdr:
        o.b.append(0)


def _marker(o: _Out, frame: bytes, ns: bytes, text: bytes, n_points: int) -> None:
    """One visualization_msgs/Marker (ROS 2 Humble or ROS 1 Noetic fields) with these strings
    and zeros where the numbers go, noting where each goes."""
    if not o.cdr:
        o.u32(0)  # header.seq
    o.here("stamp", 4)
    o.time((0, 0))
    _string(o, "frame", frame)
    _string(o, "ns", ns)
    o.here("ids", 4)
    o.i32s(0, 0, 0)  # id, type, action
    o.here("pose", 8)
    o.f64s(*([0.0] * 10))  # pose.position, pose.orientation, scale
    o.here("color", 4)
    o.f32s(0.0, 0.0, 0.0, 0.0)
    o.here("lifetime", 4)
    o.time((0, 0))
    o.marks.setdefault("locked", []).append(len(o.b))
    o.bool(False)  # frame_locked
    o.u32(n_points)
    o.here("points", 8)  # n_points x 3 float64, contiguous
    for _ in range(n_points):
        o.f64s(0.0, 0.0, 0.0)
    o.u32(0)  # colors
    if o.cdr:  # ROS 2 only: texture_resource, texture (CompressedImage), uv_coordinates
        o.string("")
        o.header((0, 0), "")
        o.string("")
        o.u32(0)
        o.u32(0)
    _string(o, "text", text)
    o.string("")  # mesh_resource
    if o.cdr:  # ROS 2 only: mesh_file (MeshFile)
        o.string("")
        o.u32(0)
    o.bool(False)  # mesh_use_embedded_materials


@lru_cache(maxsize=4096)
def _layout(
    shape: tuple[tuple[bytes, bytes, int, int], ...], encoding: str
) -> tuple[bytes, dict[str, list[int]]]:
    """A MarkerArray template for markers of these (frame, ns, text length, point count), the
    strings in place: its bytes, and per field the offsets (one per marker) of the values."""
    o = _Out(encoding)
    o.u32(len(shape))
    for frame, ns, lt, n_points in shape:
        _marker(o, frame, ns, b"x" * lt, n_points)
    return bytes(o.b), o.marks


_TIME = struct.Struct("<iI")
_I3 = struct.Struct("<3i")
_F10 = struct.Struct("<10d")
_F4 = struct.Struct("<4f")

#: One marker's values for `_fill`: frame, ns, text (bytes), stamp (sec, nsec), (id, type,
#: action), pose and scale (10 floats), colour (4), lifetime (sec, nsec), frame_locked, points
#: (a flat tuple of 3 per point).
Flat = tuple[
    bytes, bytes, bytes, tuple[int, int], tuple[int, int, int], tuple[float, ...],
    tuple[float, float, float, float], tuple[int, int], bool, tuple[float, ...],
]  # fmt: skip


def _fill(markers: Sequence[Flat], encoding: str) -> bytes:
    """A MarkerArray of these markers: its template (by shape), patched with their values."""
    shape = tuple((m[0], m[1], len(m[2]), len(m[9]) // 3) for m in markers)
    template, at = _layout(shape, encoding)
    out = bytearray(template)
    for k, (_fr, _ns, text, stamp, ids, pose, col, life, locked, pts) in enumerate(markers):
        _TIME.pack_into(out, at["stamp"][k], *stamp)
        if text:
            out[at["text"][k] : at["text"][k] + len(text)] = text
        _I3.pack_into(out, at["ids"][k], *ids)
        _F10.pack_into(out, at["pose"][k], *pose)
        _F4.pack_into(out, at["color"][k], *col)
        _TIME.pack_into(out, at["lifetime"][k], *life)
        out[at["locked"][k]] = 1 if locked else 0
        if pts:
            struct.pack_into(f"<{len(pts)}d", out, at["points"][k], *pts)
    return bytes(out)


def _flat(m: dict[str, Any]) -> Flat:
    pos, ori, sc, c = m["pose"]["position"], m["pose"]["orientation"], m["scale"], m["color"]
    st, lt = m["header"]["stamp"], m["lifetime"]
    return (
        m["header"]["frame_id"].encode(), m["ns"].encode(), m["text"].encode(),
        (st["sec"], st["nanosec"]), (m["id"], m["type"], m["action"]),
        (pos["x"], pos["y"], pos["z"], ori.get("x", 0.0), ori.get("y", 0.0), ori.get("z", 0.0),
         ori.get("w", 0.0), sc["x"], sc["y"], sc["z"]),
        (c["r"], c["g"], c["b"], c["a"]), (lt["sec"], lt["nanosec"]), bool(m["frame_locked"]),
        tuple(v for p in m["points"] for v in (p["x"], p["y"], p["z"])),
    )  # fmt: skip


def marker_array_bytes(specs: Sequence[dict[str, Any]], encoding: str) -> bytes:
    """visualization_msgs/msg/MarkerArray of these markers (`marker_specs`), "cdr" or "ros1"."""
    return _fill([_flat(m) for m in specs], encoding)


_NS = (NS_CONTACT.encode(), NS_FORCE.encode(), NS_LABEL.encode())


def event_markers(
    ev: Event, frame: str, point: np.ndarray, force: np.ndarray, encoding: str
) -> tuple[tuple[int, bytes], tuple[int, bytes]]:
    """(stamp ns, MarkerArray bytes) of the event's ADD at onset and its DELETE after the hold:
    `marker_specs` (a test checks the bytes agree), without building the dicts."""
    px, py, pz = (float(v) for v in point)
    tx, ty, tz = (float(v) for v in arrow_tail(np.asarray(point, float), np.asarray(force, float)))
    life = max(int(ev.t_end_ns) - int(ev.t_onset_ns), 0) + HOLD_NS
    t0 = int(ev.t_onset_ns)
    on, off, lt = split_ns(t0), split_ns(t0 + life), split_ns(life)
    r, g, b = color(ev.event)
    fr, i = frame.encode(), int(ev.event)
    d = SPHERE_DIAMETER_M
    a, h, l_ = ARROW_SCALE_M
    text = label(ev).encode()
    add: list[Flat] = [
        (fr, _NS[0], b"", on, (i, SPHERE, ADD), (px, py, pz, 0.0, 0.0, 0.0, 1.0, d, d, d),
         (r, g, b, 0.9), lt, True, ()),
        (fr, _NS[1], b"", on, (i, ARROW, ADD), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, a, h, l_),
         (r, g, b, 0.9), lt, True, (tx, ty, tz, px, py, pz)),
        (fr, _NS[2], text, on, (i, TEXT_VIEW_FACING, ADD),
         (tx, ty, tz, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, TEXT_HEIGHT_M), (r, g, b, 1.0), lt, True, ()),
    ]  # fmt: skip
    rm: list[Flat] = [
        (fr, _NS[0], b"", off, (i, SPHERE, DELETE), (px, py, pz, 0.0, 0.0, 0.0, 1.0, d, d, d),
         (r, g, b, 0.9), (0, 0), True, ()),
        (fr, _NS[1], b"", off, (i, ARROW, DELETE), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, a, h, l_),
         (r, g, b, 0.9), (0, 0), True, ()),
        (fr, _NS[2], b"", off, (i, TEXT_VIEW_FACING, DELETE),
         (tx, ty, tz, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, TEXT_HEIGHT_M), (r, g, b, 1.0), (0, 0), True,
         ()),
    ]  # fmt: skip
    return (t0, _fill(add, encoding)), (t0 + life, _fill(rm, encoding))
