"""Fixed-layout ROS messages in bulk: WrenchStamped, JointState and String as CDR or ROS 1 bytes.

A `Layout` is the byte map of one message shape (frame id, joint names and array lengths fixed):
serialising stamps a template into an (n, size) uint8 block; decoding checks that every constant
byte of a payload matches the template and reads the variable fields as numpy columns. Payloads
that do not fit a layout go to the generic rosbags deserialiser one by one (`generic_*`).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

WRENCH = "geometry_msgs/msg/WrenchStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"

#: The 4-byte CDR encapsulation header of a little-endian (XCDR1) payload.
CDR_LE_HEADER = b"\x00\x01\x00\x00"


def normalize_msgtype(name: str) -> str:
    """`pkg/Name` (ROS 1) or `pkg/msg/Name` -> `pkg/msg/Name`."""
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


@dataclass
class Layout:
    """Byte map of one message shape.

    template (size,) uint8 with the constant bytes set; fixed: positions that must equal template;
    fields: name -> (offset, numpy dtype string, count) of the variable parts.
    """

    encoding: str
    template: np.ndarray
    fixed: np.ndarray
    fields: dict[str, tuple[int, str, int]]
    frame_id: str = ""
    names: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return int(self.template.shape[0])


class _Builder:
    """Lays out a message byte by byte; CDR alignment counts from the end of the 4-byte header."""

    def __init__(self, encoding: str) -> None:
        self.encoding = encoding
        self.buf = bytearray()
        self.fixed: list[int] = []
        self.fields: dict[str, tuple[int, str, int]] = {}
        if encoding == "cdr":
            self._const(CDR_LE_HEADER)

    def _const(self, data: bytes) -> None:
        start = len(self.buf)
        self.buf += data
        self.fixed.extend(range(start, len(self.buf)))

    def align(self, k: int) -> None:
        if self.encoding != "cdr":
            return
        pad = (-(len(self.buf) - 4)) % k
        self.buf += b"\x00" * pad

    def u32(self, value: int) -> None:
        self.align(4)
        self._const(struct.pack("<I", value))

    def string(self, text: str) -> None:
        raw = text.encode()
        if self.encoding == "cdr":
            self.u32(len(raw) + 1)
            self._const(raw + b"\x00")
        else:
            self.u32(len(raw))
            self._const(raw)

    def var(self, name: str, dtype: str, count: int) -> None:
        itemsize = np.dtype(dtype).itemsize
        if count:
            self.align(itemsize)
        self.fields[name] = (len(self.buf), dtype, count)
        self.buf += b"\x00" * (itemsize * count)

    def f64_seq(self, name: str, count: int) -> None:
        self.u32(count)
        self.var(name, "<f8", count)

    def header(self, frame_id: str) -> None:
        if self.encoding == "ros1":
            self.var("seq", "<u4", 1)
            self.var("sec", "<u4", 1)
        else:
            self.var("sec", "<i4", 1)
        self.var("nsec", "<u4", 1)
        self.string(frame_id)

    def finish(self, **kw: Any) -> Layout:
        return Layout(
            self.encoding,
            np.frombuffer(bytes(self.buf), np.uint8).copy(),
            np.asarray(self.fixed, np.int64),
            self.fields,
            **kw,
        )


@lru_cache(maxsize=256)
def wrench_layout(frame_id: str, encoding: str) -> Layout:
    """Layout of a WrenchStamped with this frame id, in "cdr" or "ros1"."""
    b = _Builder(encoding)
    b.header(frame_id)
    b.var("wrench", "<f8", 6)
    return b.finish(frame_id=frame_id)


@lru_cache(maxsize=256)
def joint_layout(
    frame_id: str, names: tuple[str, ...], n_pos: int, n_vel: int, n_eff: int, encoding: str
) -> Layout:
    """Layout of a JointState with these names and array lengths, in "cdr" or "ros1"."""
    b = _Builder(encoding)
    b.header(frame_id)
    b.u32(len(names))
    for name in names:
        b.string(name)
    b.f64_seq("position", n_pos)
    b.f64_seq("velocity", n_vel)
    b.f64_seq("effort", n_eff)
    return b.finish(frame_id=frame_id, names=names, extra={"counts": (n_pos, n_vel, n_eff)})


# --------------------------------------------------------------------------- serialise


def split_stamps(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """int64 ns -> (sec, nanosec) with 0 <= nanosec < 1e9 (floor division for negative times)."""
    t = np.asarray(t_ns, np.int64)
    return t // 1_000_000_000, t % 1_000_000_000


def _put(block: np.ndarray, layout: Layout, name: str, values: np.ndarray) -> None:
    off, dtype, count = layout.fields[name]
    width = np.dtype(dtype).itemsize * count
    col = np.ascontiguousarray(values, dtype=dtype).reshape(block.shape[0], count)
    block[:, off : off + width] = col.view(np.uint8).reshape(block.shape[0], width)


def _stamped_block(layout: Layout, t_ns: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    n = int(np.asarray(t_ns).shape[0])
    if out is not None and out.shape != (n, layout.size):
        raise ValueError(f"out has shape {out.shape}, expected {(n, layout.size)}")
    block = np.empty((n, layout.size), np.uint8) if out is None else out
    block[:] = layout.template
    sec, nsec = split_stamps(t_ns)
    _put(block, layout, "sec", sec)
    _put(block, layout, "nsec", nsec)
    if "seq" in layout.fields:
        _put(block, layout, "seq", np.arange(n, dtype=np.int64) & 0xFFFFFFFF)
    return block


def serialize_wrench(
    t_ns: np.ndarray,
    wrench: np.ndarray,
    frame_id: str,
    encoding: str,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """(n,) ns + (n, 6) wrench -> (n, size) uint8 WrenchStamped payloads (written into `out`,
    an (n, size) uint8 array or view, when given; size = wrench_layout(...).size)."""
    layout = wrench_layout(frame_id, encoding)
    block = _stamped_block(layout, t_ns, out)
    _put(block, layout, "wrench", np.asarray(wrench, np.float64).reshape(-1, 6))
    return block


def serialize_joint_state(
    t_ns: np.ndarray,
    names: Sequence[str],
    position: np.ndarray | None,
    velocity: np.ndarray | None,
    effort: np.ndarray | None,
    encoding: str,
    frame_id: str = "",
) -> np.ndarray:
    """(n,) ns + (n, j) arrays (any may be None: an empty array) -> (n, size) uint8 payloads."""
    j = len(names)
    layout = joint_layout(
        frame_id,
        tuple(names),
        0 if position is None else j,
        0 if velocity is None else j,
        0 if effort is None else j,
        encoding,
    )
    block = _stamped_block(layout, t_ns)
    for key, arr in (("position", position), ("velocity", velocity), ("effort", effort)):
        if arr is not None and j:
            _put(block, layout, key, np.asarray(arr, np.float64).reshape(-1, j))
    return block


def serialize_string(text: str, encoding: str) -> bytes:
    """A std_msgs/String payload."""
    raw = text.encode()
    if encoding == "cdr":
        body = struct.pack("<I", len(raw) + 1) + raw + b"\x00"
        return CDR_LE_HEADER + body
    return struct.pack("<I", len(raw)) + raw


def parse_string(payload: bytes, encoding: str) -> str | None:
    """The text of a std_msgs/String payload, or None when it is not a plain little-endian one
    (the caller then tries the generic deserialiser)."""
    try:
        if encoding == "cdr":
            if payload[:4] != CDR_LE_HEADER:
                return None
            (n,) = struct.unpack_from("<I", payload, 4)
            raw = payload[8 : 8 + n]
            if n < 1 or len(raw) != n or raw[-1:] != b"\x00" or len(payload) - 8 - n >= 4:
                return None
            return raw[:-1].decode()
        (n,) = struct.unpack_from("<I", payload, 0)
        raw = payload[4 : 4 + n]
        if len(raw) != n or len(payload) != 4 + n:
            return None
        return raw.decode()
    except (struct.error, UnicodeDecodeError):
        return None


# --------------------------------------------------------------------------- parse templates


class _Cursor:
    def __init__(self, data: bytes, encoding: str) -> None:
        self.data = data
        self.encoding = encoding
        self.pos = 4 if encoding == "cdr" else 0

    def align(self, k: int) -> None:
        if self.encoding == "cdr":
            self.pos += (-(self.pos - 4)) % k

    def u32(self) -> int:
        self.align(4)
        (v,) = struct.unpack_from("<I", self.data, self.pos)
        self.pos += 4
        return int(v)

    def string(self) -> str:
        n = self.u32()
        raw = self.data[self.pos : self.pos + n]
        if len(raw) != n:
            raise ValueError("string runs past the payload")
        self.pos += n
        if self.encoding == "cdr":
            if not raw.endswith(b"\x00"):
                raise ValueError("CDR string without terminator")
            raw = raw[:-1]
        return raw.decode()

    def skip_header(self) -> str:
        self.pos += 12 if self.encoding == "ros1" else 8
        return self.string()

    def f64_seq(self) -> int:
        n = self.u32()
        if n:
            self.align(8)
        self.pos += 8 * n
        if self.pos > len(self.data):  # a damaged count: do not build a layout of that size
            raise ValueError("sequence runs past the payload")
        return n


def layout_of(payload: bytes, msgtype: str, encoding: str) -> Layout | None:
    """The layout `payload` follows, or None when it is not one we decode in bulk."""
    try:
        if encoding == "cdr" and payload[:4] != CDR_LE_HEADER:
            return None  # big-endian or XCDR2: leave to the generic deserialiser
        cur = _Cursor(payload, encoding)
        frame = cur.skip_header()
        if msgtype == WRENCH:
            layout = wrench_layout(frame, encoding)
        elif msgtype == JOINT_STATE:
            n = cur.u32()
            if n > 10_000:
                return None
            names = tuple(cur.string() for _ in range(n))
            counts = (cur.f64_seq(), cur.f64_seq(), cur.f64_seq())
            layout = joint_layout(frame, names, *counts, encoding)
        else:
            return None
    except (ValueError, struct.error, UnicodeDecodeError):
        return None
    # A payload may carry up to 7 bytes of trailing padding; more means a different type.
    if not 0 <= len(payload) - layout.size < 8:
        return None
    return layout


# --------------------------------------------------------------------------- bulk decode


def gather(buf: np.ndarray, starts: np.ndarray, width: int, offset: int = 0) -> np.ndarray:
    """Rows buf[starts[i] + offset : ... + width] as a contiguous (n, width) uint8 array.

    Indexes a strided (len, width) window view by row, so numpy copies whole rows instead of
    building an index per byte. Every row must lie inside buf.
    """
    buf = np.asarray(buf, np.uint8).reshape(-1)
    rows = max(buf.shape[0] - width + 1, 0)
    idx = np.asarray(starts, np.int64) + offset
    if width == 0 or rows == 0:
        win = np.lib.stride_tricks.as_strided(buf, (rows, width), (1, 1), writeable=False)
        return win[idx]
    # Rows as single `width`-byte void items: numpy copies each with one memcpy, about twice as
    # fast as a (rows, width) uint8 window, which copies byte by byte.
    items = np.ndarray((rows,), np.dtype((np.void, width)), buffer=buf, strides=(1,))
    out: np.ndarray = items[idx].view(np.uint8).reshape(len(idx), width)
    return out


def rows_view(buf: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """Like `gather`, but a read-only view without copying when the rows are evenly spaced
    (channels interleaved in a fixed pattern, the common case); a gathered copy otherwise."""
    starts = np.asarray(starts, np.int64)
    n = len(starts)
    if n > 1:
        step = int(starts[1] - starts[0])
        if step >= width and bool(np.all(np.diff(starts) == step)):
            base = np.asarray(buf, np.uint8).reshape(-1)[int(starts[0]) :]
            return np.lib.stride_tricks.as_strided(base, (n, width), (step, 1), writeable=False)
    return gather(buf, starts, width)


def _checks(layout: Layout) -> list[tuple[int, int, str, Any]]:
    """The constant bytes as (start, end, dtype, expected) words: runs split into 8/4/2/1-byte
    pieces so that checking a block touches few, wide elements."""
    checks = layout.extra.get("_checks")
    if checks is not None:
        return checks
    runs: list[list[int]] = []
    for i in layout.fixed.tolist():
        if runs and runs[-1][1] == i:
            runs[-1][1] = i + 1
        else:
            runs.append([i, i + 1])
    checks = []
    t = layout.template
    for a, b in runs:
        pos = a
        for width, dt in ((8, "<u8"), (4, "<u4"), (2, "<u2"), (1, "u1")):
            k = (b - pos) // width
            if k:
                end = pos + k * width
                checks.append((pos, end, dt, t[pos:end].copy().view(dt)))
                pos = end
    layout.extra["_checks"] = checks
    return checks


def block_matches(block: np.ndarray, layout: Layout) -> np.ndarray:
    """(n,) bool: each row of an (n, size) payload block has the layout's constant bytes."""
    ok = np.ones(block.shape[0], bool)
    for a, b, dt, expect in _checks(layout):
        words = block[:, a:b].view(dt)
        if words.shape[1] == 1:
            ok &= words[:, 0] == expect[0]
        else:
            ok &= (words == expect).all(axis=1)
    return ok


def _struct(layout: Layout) -> np.dtype:
    dt = layout.extra.get("_dtype")
    if dt is None:
        names = list(layout.fields)
        dt = np.dtype(
            {
                "names": names,
                "formats": [(layout.fields[k][1], (layout.fields[k][2],)) for k in names],
                "offsets": [layout.fields[k][0] for k in names],
                "itemsize": layout.size,
            }
        )
        layout.extra["_dtype"] = dt
    return dt


def block_field(block: np.ndarray, layout: Layout, name: str) -> np.ndarray:
    """(n, count) values of field `name` from a C-contiguous (n, size) block (a strided view)."""
    rec = block.view(_struct(layout))[:, 0]
    return rec[name]


def block_stamps(block: np.ndarray, layout: Layout) -> np.ndarray:
    """(n,) int64 ns from header.stamp of an (n, size) payload block."""
    sec = block_field(block, layout, "sec")[:, 0].astype(np.int64)
    nsec = block_field(block, layout, "nsec")[:, 0].astype(np.int64)
    return sec * 1_000_000_000 + nsec


# --------------------------------------------------------------------------- generic fallback


@lru_cache(maxsize=4)
def typestore(encoding: str) -> Any:
    """The rosbags typestore used for generic (de)serialisation of the standard types."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if encoding == "ros1" else Stores.ROS2_HUMBLE)


def generic_decode(payload: bytes, msgtype: str, encoding: str) -> Any:
    """One message through rosbags (raises whatever rosbags raises; callers wrap it)."""
    store = typestore(encoding)
    if encoding == "ros1":
        return store.deserialize_ros1(payload, msgtype)
    return store.deserialize_cdr(payload, msgtype)


def stamp_ns(msg: Any) -> int:
    """header.stamp of a deserialised message as int ns (ROS 1 `nsec` or ROS 2 `nanosec`)."""
    stamp = msg.header.stamp
    nsec = getattr(stamp, "nanosec", None)
    if nsec is None:
        nsec = stamp.nsec
    return int(stamp.sec) * 1_000_000_000 + int(nsec)
