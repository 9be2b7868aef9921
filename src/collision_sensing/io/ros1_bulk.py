"""Fast ROS 1 bag (v2.0) reading: stream the records, decompress each chunk once, and locate the
message payloads of a chunk from the index-data records that follow it, as numpy offsets.

Like `mcap_bulk`, there is no Python loop per message when a chunk has its index records; a bag
cut off by a crash (no index section, a partial chunk) is read up to the damage with a note.
"""

from __future__ import annotations

import bz2
import os
import struct
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import LogReadError, brief
from .channels import ChannelInfo
from .ros1_write import MAGIC
from .rosmsg import gather
from .scan import DecoderFactory, Scan, Scanner, index_gaps, span_read

OP_MSG_DATA = 0x02
OP_BAG_HEADER = 0x03
OP_INDEX_DATA = 0x04
OP_CHUNK = 0x05
OP_CHUNK_INFO = 0x06
OP_CONNECTION = 0x07

#: on_messages(connection fields, conn id, buf, payload starts, lengths, t_ns) for each batch.
OnMessages = Callable[[dict[str, bytes], int, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]


def parse_fields(header: bytes | memoryview) -> dict[str, bytes]:
    """A ROS 1 record header (or connection header): name -> raw value bytes."""
    out: dict[str, bytes] = {}
    pos, n = 0, len(header)
    while pos + 4 <= n:
        (ln,) = struct.unpack_from("<I", header, pos)
        item = bytes(header[pos + 4 : pos + 4 + ln])
        if len(item) != ln:
            raise ValueError("header field runs past the header")
        name, sep, value = item.partition(b"=")
        if not sep:
            raise ValueError("header field without '='")
        out[name.decode()] = value
        pos += 4 + ln
    if pos != n:
        raise ValueError("trailing bytes in a record header")
    return out


def _u32(v: bytes) -> int:
    return int(struct.unpack("<I", v[:4])[0])


class _Scanner(Scanner):
    def __init__(
        self, path: str, make: DecoderFactory | None, on_messages: OnMessages | None
    ) -> None:
        super().__init__(path, make)
        self.on_messages = on_messages

    def connection(self, header: dict[str, bytes], data: bytes | memoryview) -> None:
        cid = _u32(header["conn"])
        if cid in self.out.channels:
            return
        fields = parse_fields(data)
        self.out.connections[cid] = fields
        topic = header.get("topic", fields.get("topic", b"")).decode()
        typ = fields.get("type", b"").decode()
        self.add_channel(cid, ChannelInfo(topic, typ, "ros1", "ros1msg", ids={cid}))

    def deliver(
        self, buf: np.ndarray, cid: int, starts: np.ndarray, lens: np.ndarray, t_ns: np.ndarray
    ) -> bool:
        if not super().deliver(buf, cid, starts, lens, t_ns):
            return False
        if self.on_messages is not None:
            self.on_messages(self.out.connections.get(cid, {}), cid, buf, starts, lens, t_ns)
        return True

    def walk(self, buf: np.ndarray, start: int, end: int) -> list[tuple[int, int, int, int]] | None:
        """Records in buf[start:end]: connections registered; messages as (conn, data start,
        data length, time ns). None when the bytes are not a sequence of records."""
        mv = memoryview(buf.data)
        msgs = []
        pos = start
        while pos + 4 <= end:
            (hl,) = struct.unpack_from("<I", mv, pos)
            if pos + 8 + hl > end:
                return None
            (dl,) = struct.unpack_from("<I", mv, pos + 4 + hl)
            if pos + 8 + hl + dl > end:
                return None
            try:
                header = parse_fields(mv[pos + 4 : pos + 4 + hl])
                op = header.get("op", b"\xff")[0]
                if op == OP_CONNECTION:
                    self.connection(header, mv[pos + 8 + hl : pos + 8 + hl + dl])
                elif op == OP_MSG_DATA:
                    sec, nsec = struct.unpack("<II", header["time"][:8])
                    msgs.append(
                        (_u32(header["conn"]), pos + 8 + hl, dl, sec * 1_000_000_000 + nsec)
                    )
            except (ValueError, KeyError, struct.error, UnicodeDecodeError):
                return None
            pos += 8 + hl + dl
        return msgs if pos == end else None

    def chunk(
        self, header: dict[str, bytes], data: bytes, index: list[tuple[int, np.ndarray]], at: int
    ) -> bool:
        if (
            self.make_decoder is None
            and self.on_messages is None
            and index
            and all(cid in self.out.channels for cid, _ in index)
        ):
            for cid, rows in index:  # listing only: the index says all we need
                self.count(cid, rows[:, 0].astype(np.int64) * 1_000_000_000 + rows[:, 1])
            return True
        comp = header.get("compression", b"none").decode(errors="replace")
        try:
            size = _u32(header["size"])
            if comp == "none":
                raw: bytes | memoryview = data
            elif comp == "bz2":
                raw = bz2.decompress(data)
            elif comp == "lz4":
                import lz4.frame

                raw = lz4.frame.decompress(data)
            else:
                self.out.notes.append(
                    f"{self.out.path}: chunk at byte {at} uses compression {comp!r}; skipped."
                )
                return True
        except Exception as err:  # bz2/lz4 errors on damaged data
            self.out.notes.append(
                f"{self.out.path}: chunk at byte {at} does not decompress ({brief(err)})."
            )
            return False
        if len(raw) != size:
            self.out.notes.append(f"{self.out.path}: chunk at byte {at} has the wrong size.")
            return False
        buf = np.frombuffer(raw, np.uint8)
        groups = self._from_index(buf, index) if index else None
        if groups is None:
            msgs = self.walk(buf, 0, len(buf))
            if msgs is None:
                self.out.notes.append(
                    f"{self.out.path}: records in chunk at byte {at} are damaged."
                )
                return False
            by_conn: dict[int, list[tuple[int, int, int]]] = {}
            for cid, s, ln, tt in msgs:
                by_conn.setdefault(cid, []).append((s, ln, tt))
            for cid, items in by_conn.items():
                arr = np.asarray(items, np.int64)
                self.deliver(buf, cid, arr[:, 0], arr[:, 1], arr[:, 2])
            return True
        for cid, starts, lens, t in groups:
            self.deliver(buf, cid, starts, lens, t)
        return True

    def _from_index(
        self, buf: np.ndarray, index: list[tuple[int, np.ndarray]]
    ) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] | None:
        n = len(buf)
        groups = []
        for cid, rows in index:
            if not len(rows):
                continue
            offs = rows[:, 2].astype(np.int64)
            t = rows[:, 0].astype(np.int64) * 1_000_000_000 + rows[:, 1].astype(np.int64)
            if offs.min() < 0 or offs.max() + 8 > n:
                return None
            hl = gather(buf, offs, 4).view("<u4")[:, 0].astype(np.int64)
            if np.any(offs + 8 + hl > n):
                return None
            dl = gather(buf, offs + 4 + hl, 4).view("<u4")[:, 0].astype(np.int64)
            if np.any(offs + 8 + hl + dl > n):
                return None
            groups.append((cid, offs, offs + 8 + hl, dl, t))
        if not groups:
            return None
        gaps = index_gaps(
            np.concatenate([g[1] for g in groups]), np.concatenate([g[2] + g[3] for g in groups]), n
        )
        if gaps is None:
            return None
        out = [(g[0], g[2], g[3], g[4]) for g in groups]
        for start, end in gaps:
            msgs = self.walk(buf, start, end)
            if msgs is None:
                return None
            for cid, s, ln, tt in msgs:  # messages the index left out (rare)
                out.append((cid, np.array([s]), np.array([ln]), np.array([tt])))
        return out


def _read_index_section(f: Any, index_pos: int, size: int, sc: _Scanner) -> dict[int, int]:
    """Connections and per-connection counts from the index section (empty on any damage)."""
    counts: dict[int, int] = {}
    f.seek(index_pos)
    data = f.read(size - index_pos)
    pos = 0
    try:
        while pos + 4 <= len(data):
            (hl,) = struct.unpack_from("<I", data, pos)
            header = parse_fields(memoryview(data)[pos + 4 : pos + 4 + hl])
            (dl,) = struct.unpack_from("<I", data, pos + 4 + hl)
            body = memoryview(data)[pos + 8 + hl : pos + 8 + hl + dl]
            if len(body) != dl:
                break
            op = header["op"][0]
            if op == OP_CONNECTION:
                sc.connection(header, body)
            elif op == OP_CHUNK_INFO:
                for k in range(_u32(header["count"])):
                    cid, c = struct.unpack_from("<II", body, 8 * k)
                    counts[cid] = counts.get(cid, 0) + c
            pos += 8 + hl + dl
    except (ValueError, KeyError, struct.error, IndexError, UnicodeDecodeError):
        return {}
    return counts


def scan_ros1(
    path: str | os.PathLike[str],
    make_decoder: DecoderFactory | None = None,
    on_messages: OnMessages | None = None,
) -> Scan:
    """Stream a ROS 1 bag once; the scan holds each connection's header fields too.

    make_decoder(info) gives the decoder of a connection (None: count only); on_messages(conn,
    buf, starts, lengths, t_ns) sees every located batch of payloads (the annotated writer).
    """
    p = os.fspath(path)
    sc = _Scanner(p, make_decoder, on_messages)
    try:
        f = open(p, "rb")  # noqa: SIM115 - closed below
    except OSError as err:
        raise LogReadError(f"Could not open {p}: {err.strerror or err}.") from err
    with f:
        size = os.fstat(f.fileno()).st_size
        if f.read(len(MAGIC)) != MAGIC:
            raise LogReadError(
                f"{p} is not a ROS 1 bag v2.0 (no '#ROSBAG V2.0' line at its start)."
            )
        pos = len(MAGIC)
        index_pos = 0
        pending: tuple[dict[str, bytes], bytes, int] | None = None
        index: list[tuple[int, np.ndarray]] = []
        damaged = cut = False

        def flush() -> bool:
            nonlocal pending, index
            if pending is None:
                return True
            ok = sc.chunk(pending[0], pending[1], index, pending[2])
            if ok:
                sc.out.n_chunks += 1
            pending, index = None, []
            return ok

        while True:
            if index_pos and pos >= index_pos:
                sc.out.complete = True
                break
            head = f.read(4)
            if len(head) < 4:
                cut = bool(head)
                break
            (hl,) = struct.unpack("<I", head)
            if pos + 8 + hl > size:
                cut = True
                break
            hbytes = f.read(hl)
            (dl,) = struct.unpack("<I", f.read(4))
            if pos + 8 + hl + dl > size:
                cut = True
                break
            try:
                header = parse_fields(hbytes)
                op = header["op"][0]
            except (ValueError, KeyError, IndexError):
                damaged = True
                break
            if op == OP_INDEX_DATA and pending is not None:
                body = f.read(dl)
                try:
                    cid, count = _u32(header["conn"]), _u32(header["count"])
                    rows = np.frombuffer(body, "<u4", count=3 * count).reshape(-1, 3)
                    index.append((cid, rows))
                except (KeyError, ValueError):
                    index = []
                pos += 8 + hl + dl
                continue
            if not flush():
                damaged = True
                break
            if op == OP_BAG_HEADER:
                index_pos = int(struct.unpack("<Q", header["index_pos"][:8])[0])
                if 0 < index_pos < size:
                    here = f.tell()
                    counts = _read_index_section(f, index_pos, size, sc)
                    for cid, dec in sc.out.decoders.items():
                        dec.expected = max(dec.expected, counts.get(cid, 0))
                    f.seek(here)
                elif index_pos >= size:
                    index_pos = 0  # the index was never written, or cut off: stream to the end
                f.seek(dl, os.SEEK_CUR)
            elif op == OP_CHUNK:
                pending = (header, f.read(dl), pos)
            elif op == OP_CONNECTION:
                sc.connection(header, f.read(dl))
            elif op == OP_MSG_DATA:
                body = f.read(dl)
                buf = np.frombuffer(body, np.uint8)
                sec, nsec = struct.unpack("<II", header["time"][:8])
                sc.deliver(buf, _u32(header["conn"]), np.array([0]), np.array([dl]),
                           np.array([sec * 1_000_000_000 + nsec]))  # fmt: skip
            else:
                f.seek(dl, os.SEEK_CUR)
            pos += 8 + hl + dl
        if pending is not None and not flush():
            damaged = True
        if not sc.out.complete and not damaged and not cut and index_pos == 0 and pos == size:
            sc.out.notes.append(
                f"{p} has no index section (cut off, or never closed): read "
                f"{sc.out.n_chunks} chunk(s), {sc.out.n_messages} message(s)."
            )
        elif not sc.out.complete and (damaged or cut):
            why = "is damaged" if damaged else "is cut off"
            sc.out.notes.append(
                f"{p} {why} after byte {pos} of {size}: read {sc.out.n_chunks} complete chunk(s) "
                f"and {sc.out.n_messages} message(s){span_read(sc.out)}; the rest was dropped."
            )
        if not sc.out.complete and index_pos == 0:
            sc.out.complete = not (damaged or cut)
    return sc.out
