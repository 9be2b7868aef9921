"""The per-event messages of the annotated MCAP (CollisionEvent, MarkerArray) as CDR or ROS 1
bytes, serialised by hand: no rosbags typestore (building one costs ~0.3 s per process).

The field order and values follow `writer.event_message` / `writer.marker_message` (built with
rosbags); a test checks that both give the same bytes. CDR here is little-endian XCDR1 as ROS 2
writes it: each primitive aligned to its size, counted from the end of the 4-byte encapsulation
header; strings carry their NUL. ROS 1: no alignment, strings without NUL.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from ..core.types import Event
from .rosmsg import CDR_LE_HEADER

#: Marker sizes: sphere diameter [m]; arrow length per newton [m/N], clipped to [min, max] m.
SPHERE_DIAMETER_M = 0.03
ARROW_M_PER_N = 0.01
ARROW_LENGTH_M = (0.05, 0.5)
ARROW_SCALE_M = (0.01, 0.02, 0.03)  # shaft diameter, head diameter, head length

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")  # builtin_interfaces Time / Duration: int32 sec, uint32 nanosec


def split_ns(t_ns: int) -> tuple[int, int]:
    """int ns -> (sec, nanosec), 0 <= nanosec < 1e9."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return sec, nsec


def arrow_geometry(ev: Event) -> tuple[np.ndarray, np.ndarray, int]:
    """(point (3,) m, arrow tail (3,) m, marker lifetime ns) of an event's markers, in its
    sensor frame: the arrow ends at the contact point, along the force (it acts on the robot)."""
    p = np.asarray(ev.point, float)
    f = np.asarray(ev.force, float)
    norm = float(np.linalg.norm(f))
    length = min(max(norm * ARROW_M_PER_N, ARROW_LENGTH_M[0]), ARROW_LENGTH_M[1])  # NaN stays
    tail = p - (f / norm) * length if norm > 0 and bool(np.isfinite(f).all()) else p
    life = max(int(ev.t_end_ns) - int(ev.t_peak_ns), 0) + 1_000_000_000
    return p, tail, life


class _Out:
    """A growing payload; `align` pads CDR to a multiple of k past the encapsulation header."""

    __slots__ = ("b", "cdr", "marks")

    def __init__(self, encoding: str) -> None:
        self.cdr = encoding == "cdr"
        self.b = bytearray(CDR_LE_HEADER if self.cdr else b"")
        self.marks: dict[str, list[int]] = {}

    def here(self, name: str, k: int) -> None:
        """Align to k and note this offset as where field `name` starts."""
        self.align(k)
        self.marks.setdefault(name, []).append(len(self.b))

    def align(self, k: int) -> None:
        if self.cdr:
            pad = -(len(self.b) - 4) % k
            if pad:
                self.b += bytes(pad)

    def u32(self, v: int) -> None:
        self.align(4)
        self.b += _U32.pack(v)

    def i32s(self, *v: int) -> None:
        self.align(4)
        self.b += struct.pack(f"<{len(v)}i", *v)

    def time(self, sec_nsec: tuple[int, int]) -> None:
        self.align(4)
        self.b += _TIME.pack(*sec_nsec)

    def f64s(self, *v: float) -> None:
        self.align(8)
        self.b += struct.pack(f"<{len(v)}d", *v)

    def f32s(self, *v: float) -> None:
        self.align(4)
        self.b += struct.pack(f"<{len(v)}f", *v)

    def bool(self, v: bool) -> None:
        self.b.append(1 if v else 0)

    def string(self, s: str) -> None:
        raw = s.encode()
        if self.cdr:
            self.u32(len(raw) + 1)
            self.b += raw
            self.b.append(0)
        else:
            self.u32(len(raw))
            self.b += raw

    def header(self, stamp: tuple[int, int], frame_id: str) -> None:
        if not self.cdr:
            self.u32(0)  # seq
        self.time(stamp)
        self.string(frame_id)


def _xyz(v: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def event_bytes(ev: Event, frame: str, encoding: str) -> bytes:
    """collision_sensing/msg/CollisionEvent of one event ("cdr" or "ros1"); header.stamp =
    t_peak, header.frame_id = the event's frame (else `frame`)."""
    fr = ev.frame or frame
    o = _Out(encoding)
    peak = split_ns(ev.t_peak_ns)
    o.header(peak, fr)
    o.u32(int(ev.event))
    o.string(ev.log)
    o.time(split_ns(ev.t_onset_ns))
    o.time(split_ns(ev.t_end_ns))
    o.time(peak)
    o.string(ev.link)
    o.string(fr)
    o.f64s(
        *_xyz(ev.point),
        *_xyz(ev.force),
        float(ev.force_norm),
        *_xyz(ev.normal),
        *_xyz(ev.link_point),
        float(ev.point_std_mm),
    )
    o.bool(bool(ev.ambiguous))
    o.f64s(float(ev.direction_std_deg))
    o.u32(len(ev.candidates))
    for c in ev.candidates:
        o.string(c)
    return bytes(o.b)


def _marker(
    o: _Out, frame: str, kind: int, scale: tuple[float, float, float], n_points: int
) -> None:
    """One visualization_msgs/Marker (ROS 2 Humble or ROS 1 Noetic fields), action ADD, with
    zeros where `_MARKER_FIELDS` go."""
    if not o.cdr:
        o.u32(0)  # header.seq
    o.here("stamp", 4)
    o.time((0, 0))
    o.string(frame)
    o.string("collision")  # ns
    o.here("id", 4)
    o.i32s(0, kind, 0)  # id, type, action
    o.here("position", 8)
    o.f64s(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, *scale)  # pose.position, .orientation, scale
    o.f32s(1.0)  # color r
    o.here("green", 4)
    o.f32s(0.0, 0.1, 0.9)  # color g, b, a
    o.here("lifetime", 4)
    o.time((0, 0))
    o.bool(False)  # frame_locked
    o.u32(n_points)
    for _ in range(n_points):
        o.here("points", 8)
        o.f64s(0.0, 0.0, 0.0)
    o.u32(0)  # colors
    if o.cdr:  # ROS 2 only: texture_resource, texture (CompressedImage), uv_coordinates
        o.string("")
        o.header((0, 0), "")
        o.string("")
        o.u32(0)
        o.u32(0)
    o.string("")  # text
    o.string("")  # mesh_resource
    if o.cdr:  # ROS 2 only: mesh_file (MeshFile)
        o.string("")
        o.u32(0)
    o.bool(False)  # mesh_use_embedded_materials


@lru_cache(maxsize=64)
def _marker_template(frame: str, encoding: str) -> tuple[bytes, dict[str, list[int]]]:
    """A MarkerArray [sphere, arrow] in `frame` with zeros where each event's numbers go, and
    where they go: name -> byte offsets (per marker; "points": the arrow's two points)."""
    o = _Out(encoding)
    o.u32(2)
    d = SPHERE_DIAMETER_M
    _marker(o, frame, 2, (d, d, d), 0)
    _marker(o, frame, 0, ARROW_SCALE_M, 2)
    return bytes(o.b), o.marks


_F3 = struct.Struct("<3d")
_F32 = struct.Struct("<f")
_I32 = struct.Struct("<i")


def marker_bytes(ev: Event, frame: str, encoding: str) -> bytes:
    """visualization_msgs/msg/MarkerArray of one event: a sphere at the contact point (id
    2·event) and an arrow for the force ending there (id 2·event + 1), orange when ambiguous.
    The layout depends only on the frame, so one template per frame is patched."""
    template, at = _marker_template(ev.frame or frame, encoding)
    p, tail, life_ns = arrow_geometry(ev)
    out = bytearray(template)
    stamp = split_ns(ev.t_peak_ns)
    life = split_ns(life_ns)
    green = 0.55 if ev.ambiguous else 0.1
    n = 2 * int(ev.event)
    for k in range(2):
        _TIME.pack_into(out, at["stamp"][k], *stamp)
        _I32.pack_into(out, at["id"][k], n + k)
        _F32.pack_into(out, at["green"][k], green)
        _TIME.pack_into(out, at["lifetime"][k], *life)
    _F3.pack_into(out, at["position"][0], *_xyz(p))
    _F3.pack_into(out, at["points"][0], *_xyz(tail))
    _F3.pack_into(out, at["points"][1], *_xyz(p))
    return bytes(out)
