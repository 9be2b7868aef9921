"""MCAP at the record level: a writer that builds chunks from numpy blocks, and record codecs.

`McapWriter` takes whole arrays of messages per channel (fixed-size payload rows or a few bytes
objects), merges them by log time and lays out each chunk's records with numpy, so writing a
million messages costs no Python loop per message. It can also copy records and chunks of another
file verbatim (the annotated writer). Every file it writes has message indexes, chunk indexes,
statistics, repeated schemas/channels and summary offsets.
"""

from __future__ import annotations

import itertools
import struct
import threading
import zlib
from collections import defaultdict, deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import BinaryIO, cast

import numpy as np

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

#: write_messages joins prebuilt record runs when runs average at least this many messages.
RUN_MIN_MESSAGES = 32

#: opcode, length, channel_id, sequence, log_time, publish_time: the fixed part of a Message record.
MESSAGE_HEADER = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)
assert MESSAGE_HEADER.itemsize == 31


# --------------------------------------------------------------------------- encoders


def _str(s: str) -> bytes:
    raw = s.encode()
    return struct.pack("<I", len(raw)) + raw


def _map_str(m: Mapping[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in m.items())
    return struct.pack("<I", len(body)) + body


def record(op: int, body: bytes) -> bytes:
    """One record: opcode, uint64 length, body."""
    return struct.pack("<BQ", op, len(body)) + body


def schema_body(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return (
        struct.pack("<H", schema_id)
        + _str(name)
        + _str(encoding)
        + struct.pack("<I", len(data))
        + data
    )


def channel_body(
    channel_id: int, schema_id: int, topic: str, message_encoding: str, metadata: Mapping[str, str]
) -> bytes:
    return (
        struct.pack("<HH", channel_id, schema_id)
        + _str(topic)
        + _str(message_encoding)
        + _map_str(metadata)
    )


def attachment_body(
    log_time: int, create_time: int, name: str, media_type: str, data: bytes
) -> bytes:
    head = struct.pack("<QQ", log_time, create_time) + _str(name) + _str(media_type)
    rec = head + struct.pack("<Q", len(data)) + data
    return rec + struct.pack("<I", zlib.crc32(rec))


def metadata_body(name: str, metadata: Mapping[str, str]) -> bytes:
    return _str(name) + _map_str(metadata)


# --------------------------------------------------------------------------- decoders


class Cursor:
    """Reads MCAP primitives from a bytes-like body."""

    def __init__(self, data: bytes | memoryview, pos: int = 0) -> None:
        self.data = data
        self.pos = pos

    def _unpack(self, fmt: str) -> int:
        (v,) = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += struct.calcsize(fmt)
        return int(v)

    def u8(self) -> int:
        return self._unpack("<B")

    def u16(self) -> int:
        return self._unpack("<H")

    def u32(self) -> int:
        return self._unpack("<I")

    def u64(self) -> int:
        return self._unpack("<Q")

    def raw(self, n: int) -> bytes:
        out = bytes(self.data[self.pos : self.pos + n])
        if len(out) != n:
            raise ValueError("field runs past the end of its record")
        self.pos += n
        return out

    def string(self) -> str:
        return self.raw(self.u32()).decode()

    def bytes32(self) -> bytes:
        return self.raw(self.u32())

    def map_str(self) -> dict[str, str]:
        end = self.u32() + self.pos
        out: dict[str, str] = {}
        while self.pos < end:
            k = self.string()
            out[k] = self.string()
        return out


@dataclass(frozen=True)
class SchemaRec:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


def parse_schema(body: bytes | memoryview) -> SchemaRec:
    c = Cursor(body)
    return SchemaRec(c.u16(), c.string(), c.string(), c.bytes32())


def parse_channel(body: bytes | memoryview) -> ChannelRec:
    c = Cursor(body)
    return ChannelRec(c.u16(), c.u16(), c.string(), c.string(), c.map_str())


# --------------------------------------------------------------------------- writer


@dataclass
class Messages:
    """Messages of one channel: log_time (n,) int ns, publish_time (n,), and payloads.

    payload: an (n, size) uint8 block (fixed size), a sequence of n bytes objects, or
    (buf, starts, lengths): payload i is buf[starts[i] : starts[i] + lengths[i]].
    """

    channel_id: int
    log_time: np.ndarray
    payload: np.ndarray | Sequence[bytes] | tuple[np.ndarray, np.ndarray, np.ndarray]
    publish_time: np.ndarray | None = None
    sequence: np.ndarray | None = None
    #: (n, 31 + size) whole Message records from `message_records`, payload = records[:, 31:]:
    #: the writer then uses them as they are instead of assembling header + payload.
    records: np.ndarray | None = None


def message_records(
    channel_id: int,
    log_time: np.ndarray,
    size: int,
    publish_time: np.ndarray | None = None,
    sequence: np.ndarray | None = None,
) -> np.ndarray:
    """(n, 31 + size) uint8 Message records with their headers filled and room for fixed-size
    payloads in [:, 31:] (serialise into that view; pass both as Messages(payload=..., records=...)).
    log_time (n,) int ns; publish_time defaults to log_time, sequence to 0."""
    t = np.asarray(log_time, np.int64)
    n = t.shape[0]
    hsize = MESSAGE_HEADER.itemsize
    hdr = np.empty(n, MESSAGE_HEADER)
    hdr["op"] = OP_MESSAGE
    hdr["len"] = size + hsize - 9
    hdr["ch"] = channel_id
    hdr["seq"] = 0 if sequence is None else sequence
    hdr["log"] = t
    hdr["pub"] = t if publish_time is None else publish_time
    rec = np.empty((n, hsize + size), np.uint8)
    rec[:, :hsize] = hdr.view(np.uint8).reshape(n, hsize)
    return rec


def _fixed_rows(
    payload: np.ndarray | Sequence[bytes] | tuple[np.ndarray, np.ndarray, np.ndarray],
    rows: np.ndarray,
) -> np.ndarray | None:
    """The selected payloads as an (n, width) array when they all have one width, else None."""
    if isinstance(payload, np.ndarray):
        out: np.ndarray = payload[rows]
        return out
    if isinstance(payload, tuple):
        src_buf, starts, lens = payload
        sel = np.asarray(lens, np.int64)[rows]
        if len(sel) and np.all(sel == sel[0]):
            from .rosmsg import rows_view

            return rows_view(src_buf, np.asarray(starts, np.int64)[rows], int(sel[0]))
    return None


def _scatter_rows(buf: np.ndarray, starts: np.ndarray, rows: np.ndarray) -> None:
    """buf[starts[i] : starts[i] + width] = rows[i]; a strided view when evenly spaced."""
    n, width = rows.shape
    if n == 0:
        return
    if n > 1:
        step = int(starts[1] - starts[0])
        if step >= width and bool(np.all(np.diff(starts) == step)):
            view = np.lib.stride_tricks.as_strided(buf[int(starts[0]) :], (n, width), (step, 1))
            view[:] = rows
            return
    # Uneven spacing (other channels' messages in between): index a (len, width) window view by
    # row, so numpy copies whole rows; a per-byte index array is ~20x slower.
    win = np.lib.stride_tricks.as_strided(buf, (buf.shape[0] - width + 1, width), (1, 1))
    win[np.asarray(starts, np.int64)] = rows


def _compressor(compression: str, level: int | None = None):  # type: ignore[no-untyped-def]
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=3 if level is None else level).compress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if compression in ("", "none"):
        return None
    raise ValueError(f"unknown MCAP chunk compression {compression!r} (use zstd, lz4 or none)")


_LOCAL = threading.local()


def _pack(data: bytes | memoryview, compression: str, level: int | None) -> tuple[int, bytes]:
    """(CRC-32 of data, data compressed): one compressor per thread (they are not shareable)."""
    crc = zlib.crc32(data)
    key = (compression, level)
    cache: dict[tuple[str, int | None], Callable[[bytes | memoryview], bytes] | None]
    cache = _LOCAL.__dict__.setdefault("compressors", {})
    if key not in cache:
        cache[key] = _compressor(compression, level)
    fn = cache[key]
    return crc, bytes(data) if fn is None else fn(data)


class McapWriter:
    """Writes an indexed, chunked MCAP file to `stream` (a binary file opened for writing).

    level: the zstd level of the chunks it compresses (default 3; ignored for lz4). workers > 0:
    chunks built by `write_messages` are checksummed and compressed on that many helper threads
    (zstd and zlib release the GIL) while the caller goes on; records still reach the file in
    call order, and the bytes are the same as with workers=0. Call `finish` (or `close` when
    giving up) to stop the helpers.
    """

    def __init__(
        self,
        stream: BinaryIO,
        *,
        profile: str = "ros2",
        library: str = "collision-sensing",
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        level: int | None = None,
        workers: int = 0,
    ) -> None:
        self.f = stream
        self.chunk_size = int(chunk_size)
        self.compression = "" if compression == "none" else compression
        self.level = level
        _compressor(self.compression, level)  # an unknown compression fails here, not later
        self.workers = max(int(workers), 0)
        self._pool: ThreadPoolExecutor | None = None
        # Chunks being packed on the helpers, oldest first: (future, t_start, t_end, size, indexes)
        self._packing: deque[tuple[Future[tuple[int, bytes]], int, int, int, Mapping[int, bytes]]]
        self._packing = deque()
        # Summary registry (id -> record body), and the ids already written in the data section.
        self.schemas: dict[int, bytes] = {}
        self.channels: dict[int, bytes] = {}
        self._written: set[tuple[int, int]] = set()
        self._loose: list[tuple[int, int, int, int, bytes]] = []
        self.chunk_indexes: list[bytes] = []
        self.attachment_indexes: list[bytes] = []
        self.metadata_indexes: list[bytes] = []
        self.counts: dict[int, int] = defaultdict(int)
        self.n_messages = 0
        self.n_attachments = 0
        self.n_metadata = 0
        self.t_min: int | None = None
        self.t_max: int | None = None
        self.f.write(MAGIC)
        self.f.write(record(OP_HEADER, _str(profile) + _str(library)))

    # -- definitions
    def add_schema(
        self, name: str, encoding: str, data: bytes, schema_id: int | None = None
    ) -> int:
        sid = schema_id if schema_id is not None else max(self.schemas, default=0) + 1
        self.add_schema_body(schema_body(sid, name, encoding, data))
        return sid

    def add_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: Mapping[str, str] | None = None,
        channel_id: int | None = None,
    ) -> int:
        cid = channel_id if channel_id is not None else max(self.channels, default=0) + 1
        self.add_channel_body(channel_body(cid, schema_id, topic, message_encoding, metadata or {}))
        return cid

    def add_schema_body(self, body: bytes) -> None:
        """Copy a Schema record body verbatim (first definition of an id wins)."""
        sid = struct.unpack_from("<H", body)[0]
        self.schemas.setdefault(sid, bytes(body))
        if (OP_SCHEMA, sid) not in self._written:
            self._written.add((OP_SCHEMA, sid))
            self._drain(0)
            self.f.write(record(OP_SCHEMA, body))

    def add_channel_body(self, body: bytes) -> None:
        """Copy a Channel record body verbatim."""
        cid = struct.unpack_from("<H", body)[0]
        self.channels.setdefault(cid, bytes(body))
        if (OP_CHANNEL, cid) not in self._written:
            self._written.add((OP_CHANNEL, cid))
            self._drain(0)
            self.f.write(record(OP_CHANNEL, body))

    def note_schema_body(self, body: bytes | memoryview) -> None:
        """Register a Schema for the summary only (it is already inside a copied chunk)."""
        sid = struct.unpack_from("<H", body)[0]
        self.schemas.setdefault(sid, bytes(body))

    def note_channel_body(self, body: bytes | memoryview) -> None:
        """Register a Channel for the summary only (it is already inside a copied chunk)."""
        cid = struct.unpack_from("<H", body)[0]
        self.channels.setdefault(cid, bytes(body))

    # -- attachments and metadata
    def add_attachment_body(self, body: bytes) -> None:
        c = Cursor(body)
        log_time, create_time = c.u64(), c.u64()
        name, media_type = c.string(), c.string()
        size = c.u64()
        self._drain(0)
        offset = self.f.tell()
        rec = record(OP_ATTACHMENT, body)
        self.f.write(rec)
        self.attachment_indexes.append(
            struct.pack("<QQQQQ", offset, len(rec), log_time, create_time, size)
            + _str(name)
            + _str(media_type)
        )
        self.n_attachments += 1

    def add_metadata_body(self, body: bytes) -> None:
        name = Cursor(body).string()
        self._drain(0)
        offset = self.f.tell()
        rec = record(OP_METADATA, body)
        self.f.write(rec)
        self.metadata_indexes.append(struct.pack("<QQ", offset, len(rec)) + _str(name))
        self.n_metadata += 1

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self.add_metadata_body(_str(name) + _map_str(data))

    # -- messages
    def _note_times(self, log_time: np.ndarray, channel_ids: np.ndarray) -> None:
        if log_time.size == 0:
            return
        # MCAP times are uint64: a copied (possibly damaged) time past 2**63 must not go negative.
        lt = np.asarray(log_time).astype(np.int64, copy=False).view(np.uint64)
        lo, hi = int(lt.min()), int(lt.max())
        self.t_min = lo if self.t_min is None else min(self.t_min, lo)
        self.t_max = hi if self.t_max is None else max(self.t_max, hi)
        ids, n = np.unique(channel_ids, return_counts=True)
        for cid, k in zip(ids.tolist(), n.tolist(), strict=True):
            self.counts[int(cid)] += int(k)
        self.n_messages += int(log_time.size)

    def write_messages(
        self, groups: Sequence[Messages], order: Sequence[np.ndarray] | None = None
    ) -> None:
        """Write all messages of these channels in chunks, merged by log time (stable), or by
        `order` (one key array per group) to keep another order, e.g. a copied file's."""
        if order is not None:
            keys = [o for g, o in zip(groups, order, strict=True) if len(g.log_time)]
        groups = [g for g in groups if len(g.log_time)]
        if not groups:
            return
        sizes = []
        for g in groups:
            if isinstance(g.payload, np.ndarray):
                sizes.append(np.full(len(g.log_time), g.payload.shape[1], np.int64))
            elif isinstance(g.payload, tuple):
                sizes.append(np.asarray(g.payload[2], np.int64))
            else:
                sizes.append(np.fromiter((len(p) for p in g.payload), np.int64, len(g.payload)))
        src = np.concatenate([np.full(len(g.log_time), i, np.int32) for i, g in enumerate(groups)])
        row = np.concatenate([np.arange(len(g.log_time), dtype=np.int64) for g in groups])
        log = np.concatenate([np.asarray(g.log_time, np.int64) for g in groups])
        key = log if order is None else np.concatenate([np.asarray(k) for k in keys])
        perm = np.argsort(key, kind="stable")
        src, row, log = src[perm], row[perm], log[perm]
        size = np.concatenate(sizes)[perm] + MESSAGE_HEADER.itemsize
        ends = np.cumsum(size)
        # Chunk boundaries: close a chunk once it has passed chunk_size bytes.
        cuts = [0]
        while cuts[-1] < len(size):
            base = ends[cuts[-1] - 1] if cuts[-1] else 0
            nxt = int(np.searchsorted(ends, base + self.chunk_size, side="left")) + 1
            cuts.append(min(max(nxt, cuts[-1] + 1), len(size)))
        # Runs: stretches of consecutive rows of one group in file order. Few runs (channels in
        # long stretches, e.g. the wrench rows between events): join whole runs of prebuilt
        # records. Many: lay each chunk out with numpy.
        brk = np.nonzero((src[1:] != src[:-1]) | (row[1:] != row[:-1] + 1))[0] + 1
        if len(brk) * RUN_MIN_MESSAGES <= len(src) and not any(
            isinstance(g.payload, tuple) for g in groups
        ):
            self._write_runs(groups, src, row, log, size, cuts, brk)
            return
        for a, b in itertools.pairwise(cuts):
            self._write_chunk(groups, src[a:b], row[a:b], log[a:b], size[a:b])

    def _write_runs(
        self,
        groups: Sequence[Messages],
        src: np.ndarray,
        row: np.ndarray,
        log: np.ndarray,
        size: np.ndarray,
        cuts: list[int],
        brk: np.ndarray,
    ) -> None:
        """Chunks as joins of record runs: each group's records (header + payload) are built
        once for all its messages, then every chunk is one bytes.join of row slices."""
        hsize = MESSAGE_HEADER.itemsize
        recs: list[np.ndarray] = []  # (n, hsize + width) records, or (n, hsize) headers
        for g in groups:
            n = len(g.log_time)
            if g.records is not None:
                width = g.payload.shape[1] if isinstance(g.payload, np.ndarray) else -1
                if g.records.shape != (n, hsize + width):
                    raise ValueError("Messages.records does not match its payload")
                recs.append(g.records)
                continue
            hdr = np.empty(n, MESSAGE_HEADER)
            hdr["op"] = OP_MESSAGE
            hdr["ch"] = g.channel_id
            hdr["seq"] = 0 if g.sequence is None else g.sequence
            hdr["log"] = np.asarray(g.log_time, np.int64)
            hdr["pub"] = g.log_time if g.publish_time is None else g.publish_time
            hb = hdr.view(np.uint8).reshape(n, hsize)
            if isinstance(g.payload, np.ndarray):
                width = g.payload.shape[1]
                hdr["len"] = width + hsize - 9
                rec = np.empty((n, hsize + width), np.uint8)
                rec[:, :hsize] = hb
                rec[:, hsize:] = g.payload
                recs.append(rec)
            else:
                hdr["len"] = np.fromiter((len(p) for p in g.payload), np.int64, n) + hsize - 9
                recs.append(hb)
        chan = np.array([g.channel_id for g in groups], np.int64)
        cids = sorted(set(chan.tolist()))
        off = np.cumsum(size) - size  # record offsets from the first record of this call
        bounds = np.union1d(brk, np.asarray(cuts, np.int64)).tolist()
        cut_set = set(cuts)
        pieces: list[bytes | memoryview] = []
        first = 0
        for s_, e_ in itertools.pairwise(bounds):
            g = groups[int(src[s_])]
            rec = recs[int(src[s_])]
            r0 = int(row[s_])
            if isinstance(g.payload, np.ndarray) or g.records is not None:
                pieces.append(rec[r0 : r0 + e_ - s_].data.cast("B"))
            else:
                for r in range(r0, r0 + e_ - s_):
                    pieces.append(rec[r].data)
                    pieces.append(cast("bytes", g.payload[r]))  # a sequence of bytes here
            if e_ in cut_set:
                a, b = first, e_
                ch = chan[src[a:b]]
                indexes = {}
                for cid in cids:
                    sel = np.nonzero(ch == cid)[0] if len(cids) > 1 else np.arange(b - a)
                    if len(sel):
                        pairs = np.empty((len(sel), 2), "<u8")
                        pairs[:, 0] = log[a:b][sel]
                        pairs[:, 1] = off[a:b][sel] - off[a]
                        indexes[cid] = pairs.tobytes()
                lu = log[a:b].view(np.uint64)
                self._emit_chunk(b"".join(pieces), int(lu.min()), int(lu.max()), indexes)
                pieces, first = [], e_
        # Statistics once for the whole call.
        lu = log.view(np.uint64)
        lo, hi = int(lu.min()), int(lu.max())
        self.t_min = lo if self.t_min is None else min(self.t_min, lo)
        self.t_max = hi if self.t_max is None else max(self.t_max, hi)
        for g in groups:
            self.counts[int(g.channel_id)] += len(g.log_time)
        self.n_messages += len(log)

    def _write_chunk(
        self,
        groups: Sequence[Messages],
        src: np.ndarray,
        row: np.ndarray,
        log: np.ndarray,
        size: np.ndarray,
    ) -> None:
        n = len(src)
        off = np.zeros(n, np.int64)
        off[1:] = np.cumsum(size)[:-1]
        total = int(off[-1] + size[-1])
        buf = np.empty(total, np.uint8)
        channel_ids = np.empty(n, np.int64)
        hsize = MESSAGE_HEADER.itemsize
        for i, g in enumerate(groups):
            sel = np.nonzero(src == i)[0]
            if not len(sel):
                continue
            rows = row[sel]
            channel_ids[sel] = g.channel_id
            hdr = np.empty(len(sel), MESSAGE_HEADER)
            hdr["op"] = OP_MESSAGE
            hdr["len"] = size[sel] - 9
            hdr["ch"] = g.channel_id
            hdr["seq"] = 0 if g.sequence is None else g.sequence[rows]
            hdr["log"] = log[sel]
            hdr["pub"] = (g.publish_time if g.publish_time is not None else g.log_time)[rows]
            hbytes = hdr.view(np.uint8).reshape(len(sel), hsize)
            fixed = _fixed_rows(g.payload, rows)
            if fixed is not None:
                # Whole records of one width: one (strided, when evenly spaced) row copy.
                rec = np.empty((len(sel), hsize + fixed.shape[1]), np.uint8)
                rec[:, :hsize] = hbytes
                rec[:, hsize:] = fixed
                _scatter_rows(buf, off[sel], rec)
                continue
            _scatter_rows(buf, off[sel], hbytes)
            start = off[sel] + hsize
            if isinstance(g.payload, tuple):
                src_buf, src_starts, src_lens = g.payload
                lens = np.asarray(src_lens, np.int64)[rows]
                first = np.zeros(len(lens), np.int64)
                first[1:] = np.cumsum(lens)[:-1]
                within = np.arange(int(lens.sum()), dtype=np.int64) - np.repeat(first, lens)
                src_idx = np.repeat(np.asarray(src_starts, np.int64)[rows], lens) + within
                buf[np.repeat(start, lens) + within] = src_buf[src_idx]
            else:
                assert not isinstance(g.payload, np.ndarray)
                for s_, r in zip(start.tolist(), rows.tolist(), strict=True):
                    p = g.payload[r]
                    buf[s_ : s_ + len(p)] = np.frombuffer(p, np.uint8)
        indexes = {}
        for cid in np.unique(channel_ids).tolist():
            sel = channel_ids == cid
            pairs = np.empty((int(sel.sum()), 2), "<u8")
            pairs[:, 0] = log[sel]
            pairs[:, 1] = off[sel]
            indexes[int(cid)] = pairs.tobytes()
        self._note_times(log, channel_ids)
        lu = log.view(np.uint64)
        # buf is this chunk's own array: a view of it may go to the helper threads uncopied.
        self._emit_chunk(buf.data, int(lu.min()), int(lu.max()), indexes)

    def _emit_chunk(
        self, data: bytes | memoryview, t_start: int, t_end: int, indexes: Mapping[int, bytes]
    ) -> None:
        if self.workers:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="mcap-pack")
            fut = self._pool.submit(_pack, data, self.compression, self.level)
            self._packing.append((fut, t_start, t_end, len(data), indexes))
            self._drain(self.workers + 1)  # a few chunks in flight: bounded memory
            return
        self._write_packed(_pack(data, self.compression, self.level), t_start, t_end, len(data),
                           indexes)  # fmt: skip

    def _write_packed(
        self,
        crc_packed: tuple[int, bytes],
        t_start: int,
        t_end: int,
        size: int,
        indexes: Mapping[int, bytes],
    ) -> None:
        crc, packed = crc_packed
        body = (
            struct.pack("<QQQI", t_start, t_end, size, crc)
            + _str(self.compression)
            + struct.pack("<Q", len(packed))
        )
        self._chunk_record(body, packed, t_start, t_end, size, self.compression, indexes)

    def _drain(self, keep: int) -> None:
        """Write packed chunks, oldest first, until at most `keep` are in flight."""
        while len(self._packing) > keep:
            fut, t_start, t_end, size, indexes = self._packing.popleft()
            self._write_packed(fut.result(), t_start, t_end, size, indexes)

    def close(self) -> None:
        """Stop the helper threads (after `finish`, or to abandon the file)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._packing.clear()

    def copy_chunk(
        self,
        head: bytes,
        packed: bytes | memoryview,
        t_start: int,
        t_end: int,
        uncompressed_size: int,
        compression: str,
        indexes: Mapping[int, bytes],
    ) -> None:
        """Write a Chunk record (head = its fields up to the records length) and message indexes.

        indexes: channel id -> the (log_time, offset) uint64 pairs as bytes. Statistics of copied
        chunks are the caller's business (`count_copied`).
        """
        self._drain(0)
        self._chunk_record(head, packed, t_start, t_end, uncompressed_size, compression, indexes)

    def _chunk_record(
        self,
        head: bytes,
        packed: bytes | memoryview,
        t_start: int,
        t_end: int,
        uncompressed_size: int,
        compression: str,
        indexes: Mapping[int, bytes],
    ) -> None:
        start = self.f.tell()
        self.f.write(struct.pack("<BQ", OP_CHUNK, len(head) + len(packed)))
        self.f.write(head)
        self.f.write(packed)
        chunk_len = self.f.tell() - start
        mi_start = self.f.tell()
        offsets = []
        for cid, pairs in indexes.items():
            offsets.append(struct.pack("<HQ", cid, self.f.tell()))
            self.f.write(record(OP_MESSAGE_INDEX, struct.pack("<HI", cid, len(pairs)) + pairs))
        mi_len = self.f.tell() - mi_start
        offs = b"".join(offsets)
        self.chunk_indexes.append(
            struct.pack("<QQQQ", t_start, t_end, start, chunk_len)
            + struct.pack("<I", len(offs))
            + offs
            + struct.pack("<Q", mi_len)
            + _str(compression)
            + struct.pack("<QQ", len(packed), uncompressed_size)
        )

    def count_channel(self, channel_id: int, log_time: np.ndarray) -> None:
        """Account for copied messages of one channel, log_time (n,) uint64 ns."""
        if not len(log_time):
            return
        lt = np.asarray(log_time).view(np.uint64)
        lo, hi = int(lt.min()), int(lt.max())
        self.t_min = lo if self.t_min is None else min(self.t_min, lo)
        self.t_max = hi if self.t_max is None else max(self.t_max, hi)
        self.counts[int(channel_id)] += len(lt)
        self.n_messages += len(lt)

    def count_copied(self, log_time: np.ndarray, channel_ids: np.ndarray) -> None:
        """Account for copied messages in the statistics."""
        self._note_times(np.asarray(log_time, np.int64), np.asarray(channel_ids, np.int64))

    def copy_message_body(self, body: bytes) -> None:
        """Copy an unchunked Message (channel, sequence, times and data unchanged) into a chunk,
        so that indexed readers find it too."""
        self._loose.append((*struct.unpack_from("<HIQQ", body), bytes(body[22:])))
        if len(self._loose) >= 65536:
            self.flush_loose()

    def flush_loose(self) -> None:
        """Write buffered unchunked messages as chunked, indexed messages."""
        if not self._loose:
            return
        by: dict[int, list[tuple[int, int, int, int, bytes]]] = defaultdict(list)
        arrival: dict[int, list[int]] = defaultdict(list)
        for i, m in enumerate(self._loose):
            by[m[0]].append(m)
            arrival[m[0]].append(i)
        self._loose = []
        self.write_messages(
            [
                Messages(
                    cid,
                    np.array([m[2] for m in ms], np.int64),
                    [m[4] for m in ms],
                    publish_time=np.array([m[3] for m in ms], np.uint64),
                    sequence=np.array([m[1] for m in ms], np.uint32),
                )
                for cid, ms in by.items()
            ],
            order=[np.asarray(arrival[cid]) for cid in by],
        )

    # -- end
    def finish(self) -> None:
        """Data end, summary (schemas, channels, statistics, indexes), summary offsets, footer."""
        self.flush_loose()
        self._drain(0)
        self.close()
        self.f.write(record(OP_DATA_END, struct.pack("<I", 0)))
        summary_start = self.f.tell()
        summary = bytearray()
        groups: list[tuple[int, int, int]] = []

        def group(op: int, bodies: Sequence[bytes]) -> None:
            if not bodies:
                return
            start = summary_start + len(summary)
            for b in bodies:
                summary.extend(record(op, b))
            groups.append((op, start, summary_start + len(summary) - start))

        counts = dict(sorted(self.counts.items()))
        stats = struct.pack(
            "<QHIIIIQQ",
            self.n_messages,
            len(self.schemas),
            len(self.channels),
            self.n_attachments,
            self.n_metadata,
            len(self.chunk_indexes),
            self.t_min or 0,
            self.t_max or 0,
        )
        cm = b"".join(struct.pack("<HQ", k, v) for k, v in counts.items())
        stats += struct.pack("<I", len(cm)) + cm
        group(OP_SCHEMA, list(self.schemas.values()))
        group(OP_CHANNEL, list(self.channels.values()))
        group(OP_STATISTICS, [stats])
        group(OP_CHUNK_INDEX, self.chunk_indexes)
        group(OP_ATTACHMENT_INDEX, self.attachment_indexes)
        group(OP_METADATA_INDEX, self.metadata_indexes)
        offset_start = summary_start + len(summary)
        for op, start, length in groups:
            summary.extend(record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, length)))
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
        self.f.write(bytes(summary))
        self.f.write(footer_head + struct.pack("<I", crc))
        self.f.write(MAGIC)
