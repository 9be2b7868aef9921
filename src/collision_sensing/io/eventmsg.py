"""The per-event messages of the annotated MCAP (CollisionEvent here, MarkerArray in `markers`)
as CDR or ROS 1 bytes, serialised by hand: no rosbags typestore (it costs ~0.3 s per process).

The field order and values follow `writer.event_message` (built with rosbags); a test checks
that both give the same bytes. CDR here is little-endian XCDR1 as ROS 2 writes it: each
primitive aligned to its size, counted from the end of the 4-byte encapsulation header; strings
carry their NUL. ROS 1: no alignment, strings without NUL.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from ..core.types import Event
from .rosmsg import CDR_LE_HEADER

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")  # builtin_interfaces Time / Duration: int32 sec, uint32 nanosec


def split_ns(t_ns: int) -> tuple[int, int]:
    """int ns -> (sec, nanosec), 0 <= nanosec < 1e9."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return sec, nsec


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
