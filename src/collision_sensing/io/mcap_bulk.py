"""Fast MCAP reading: stream the file record by record, decompress each chunk once, and hand each
channel's payloads to its decoder as (buffer, starts, lengths) found from the message indexes.

No Python loop runs per message when a chunk has message indexes (the common case): record
offsets come from the index as a numpy array, are checked against the chunk bytes, and the gaps
between indexed messages are walked for Schema/Channel records. Without indexes a chunk is walked
record by record. A file cut off or damaged part-way is read up to the damage, with a note.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, BinaryIO

import numpy as np

from ..errors import LogReadError, brief
from . import mcap_raw as raw
from .channels import ChannelInfo
from .rosmsg import gather, rows_view
from .scan import DecoderFactory, Scan, Scanner, index_gaps, span_read

#: Check each chunk's CRC (when the writer stored one): catches damage the layout checks miss.
VERIFY_CRC = True
#: Chunks decompressed ahead on a helper thread (0: none, all on the calling thread).
PREFETCH = 2
#: Unchunked messages are decoded in batches of this many.
TOP_LEVEL_BATCH = 4096

#: What unpacking a chunk gives: (records or None, note, fatal).
Unpacked = tuple["bytes | memoryview | None", str, bool]


@dataclass
class ChunkIndex:
    """One Chunk Index record: the chunk's log-time range, where it is, and where the message
    index of each channel it holds is."""

    t_start: int
    t_end: int
    offset: int
    length: int
    index_offsets: dict[int, int]


def _chunk_index(body: memoryview) -> ChunkIndex:
    t0, t1, offset, length = struct.unpack_from("<QQQQ", body)
    (n,) = struct.unpack_from("<I", body, 32)
    pairs = body[36 : 36 + n]
    if len(pairs) != n or n % 10:
        raise ValueError("malformed chunk index")
    offsets = {int(cid): int(off) for cid, off in struct.iter_unpack("<HQ", pairs.tobytes())}
    return ChunkIndex(t0, t1, offset, length, offsets)


@dataclass
class McapSummary:
    """The summary section: schemas, channels, the Statistics record's message counts (total
    and per channel) and the Chunk Index records (the one parser of it: the bulk reader and the
    index listing, io/mcap_index.py, both read it)."""

    schemas: dict[int, raw.SchemaRec]
    channels: dict[int, raw.ChannelRec]
    counts: dict[int, int]
    #: the chunk indexes (K, 3) int64: message start and end log time (ns), chunk offset
    chunks: np.ndarray | None = None
    #: whether a Statistics record was there, and its total message count
    statistics: bool = False
    message_count: int = 0
    #: every Chunk Index record in full (with each channel's message index offset); complete
    #: only when indexes_ok (a malformed record still gives its times and offset to `chunks`)
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    indexes_ok: bool = True

    def log_span(self) -> tuple[int, int] | None:
        """The first and last message log time (ns) from the chunk indexes, if any."""
        if self.chunks is None or not self.chunks.shape[0]:
            return None
        return int(self.chunks[:, 0].min()), int(self.chunks[:, 1].max())

    def coarsest_ns(self) -> int:
        """The longest stretch of log time the chunk index cannot resolve, ns: the longest
        chunk (a clock jump inside it, or a low-rate log) or the longest stretch no chunk
        covers (a jump or a pause between chunks); 0 without chunk indexes."""
        if self.chunks is None or not self.chunks.shape[0]:
            return 0
        c = self.chunks[np.argsort(self.chunks[:, 0], kind="stable")]
        longest = int((c[:, 1] - c[:, 0]).max())
        if c.shape[0] < 2:
            return longest
        covered = np.maximum.accumulate(c[:, 1])
        return max(longest, int((c[1:, 0] - covered[:-1]).max()))


def read_summary(f: BinaryIO, size: int) -> McapSummary | None:
    """Schemas, channels and message counts from the summary section, or None if there is none."""
    tail = 8 + 29
    if size < 8 + tail:
        return None
    f.seek(size - tail)
    foot = f.read(tail)
    if foot[-8:] != raw.MAGIC or foot[0] != raw.OP_FOOTER:
        return None
    _op, _ln, summary_start, _ofs, _crc = struct.unpack_from("<BQQQI", foot)
    if summary_start == 0 or summary_start >= size - tail:
        return None
    f.seek(summary_start)
    data = f.read(size - tail - summary_start)
    out = McapSummary({}, {}, {})
    pos = 0
    chunks: list[tuple[int, int, int]] = []
    try:
        while pos + 9 <= len(data):
            op, ln = struct.unpack_from("<BQ", data, pos)
            body = memoryview(data)[pos + 9 : pos + 9 + ln]
            if len(body) != ln:
                return None
            if op == raw.OP_SCHEMA:
                s = raw.parse_schema(body)
                out.schemas.setdefault(s.id, s)
            elif op == raw.OP_CHANNEL:
                c = raw.parse_channel(body)
                out.channels.setdefault(c.id, c)
            elif op == raw.OP_STATISTICS:
                (out.message_count,) = struct.unpack_from("<Q", body)
                out.statistics = True
                cur = raw.Cursor(body, 8 + 2 + 4 * 4 + 8 + 8)
                end = cur.u32() + cur.pos
                while cur.pos < end:
                    cid = cur.u16()
                    out.counts[cid] = cur.u64()
            elif op == raw.OP_CHUNK_INDEX:
                chunks.append(struct.unpack_from("<QQQ", body))
                try:
                    out.chunk_indexes.append(_chunk_index(body))
                except (ValueError, struct.error):
                    out.indexes_ok = False
            pos += 9 + ln
    except (ValueError, struct.error, UnicodeDecodeError):
        return None
    if chunks:
        out.chunks = np.array(sorted(chunks, key=lambda c: c[2]), dtype=np.int64).reshape(-1, 3)
    return out


def channel_info(ch: raw.ChannelRec, schema: raw.SchemaRec | None) -> ChannelInfo:
    return ChannelInfo(
        topic=ch.topic,
        msgtype=schema.name if schema else "",
        encoding=ch.message_encoding,
        schema_encoding=schema.encoding if schema else "",
        ids={ch.id},
    )


class _Scanner(Scanner):
    def __init__(self, path: str, make_decoder: DecoderFactory | None, decode: bool) -> None:
        super().__init__(path, make_decoder)
        self.decode = decode
        self.schemas: dict[int, raw.SchemaRec] = {}
        self.top: dict[int, list[tuple[int, bytes]]] = {}
        self._zstd: Any = None

    # -- definitions
    def on_schema(self, body: bytes | memoryview) -> None:
        s = raw.parse_schema(body)
        self.schemas.setdefault(s.id, s)

    def on_channel(self, body: bytes | memoryview) -> None:
        c = raw.parse_channel(body)
        if c.id in self.out.channels:
            return
        self.add_channel(c.id, channel_info(c, self.schemas.get(c.schema_id)))

    def on_definition(self, op: int, body: bytes | memoryview) -> None:
        try:
            if op == raw.OP_SCHEMA:
                self.on_schema(body)
            elif op == raw.OP_CHANNEL:
                self.on_channel(body)
        except (ValueError, struct.error, UnicodeDecodeError) as err:
            self.out.notes.append(f"{self.path}: skipped a malformed record ({brief(err)}).")

    # -- chunks
    def decompress(self, compression: str, data: memoryview, size: int) -> bytes | memoryview:
        if compression == "":
            return data
        if compression == "zstd":
            if self._zstd is None:
                import zstandard

                self._zstd = zstandard.ZstdDecompressor()
            out: bytes = self._zstd.decompress(data, max_output_size=size)
            return out
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.decompress(data)
        raise ValueError(f"unsupported chunk compression {compression!r}")

    def counted_from_index(self, indexes: list[tuple[int, np.ndarray]]) -> bool:
        """Listing only: count a chunk from its message indexes without decompressing it."""
        if self.decode or not indexes or not all(cid in self.out.channels for cid, _ in indexes):
            return False
        for cid, pairs in indexes:
            self.count(cid, pairs[:, 0])
        return True

    def unpack(self, body: bytes, at: int) -> Unpacked:
        """(records, note, fatal) of a Chunk record: decompressed and checked. Runs on the
        prefetch thread, so it touches no shared state but its own decompressor."""
        mv = memoryview(body)
        try:
            _t0, _t1, usize, crc = struct.unpack_from("<QQQI", mv)
            cur = raw.Cursor(mv, 28)
            compression = cur.string()
            rlen = cur.u64()
            packed = mv[cur.pos : cur.pos + rlen]
            if len(packed) != rlen:
                raise ValueError("records run past the chunk")
        except (ValueError, struct.error, UnicodeDecodeError) as err:
            return None, f"{self.path}: chunk at byte {at} is malformed ({brief(err)}).", True
        try:
            data = self.decompress(compression, packed, usize)
        except ValueError as err:
            if "unsupported" in str(err):
                return None, f"{self.path}: chunk at byte {at} skipped: {brief(err)}.", False
            return (
                None,
                f"{self.path}: chunk at byte {at} does not decompress ({brief(err)}).",
                True,
            )
        except Exception as err:  # zstandard.ZstdError, lz4's RuntimeError: damaged data
            return (
                None,
                f"{self.path}: chunk at byte {at} does not decompress ({brief(err)}).",
                True,
            )
        if len(data) != usize or (VERIFY_CRC and crc and zlib.crc32(data) != crc):
            return None, f"{self.path}: chunk at byte {at} fails its size/CRC check.", True
        return data, "", False

    def chunk(self, body: bytes, indexes: list[tuple[int, np.ndarray]], at: int) -> bool:
        """Process one chunk; False when it is damaged (reading stops there)."""
        if self.counted_from_index(indexes):
            return True
        data, note, fatal = self.unpack(body, at)
        return self.consume(data, note, fatal, indexes, at)

    def consume(
        self,
        data: bytes | memoryview | None,
        note: str,
        fatal: bool,
        indexes: list[tuple[int, np.ndarray]],
        at: int,
    ) -> bool:
        """Decode an unpacked chunk's messages; False when it is damaged."""
        if data is None:
            self.out.notes.append(note)
            return not fatal
        buf = np.frombuffer(data, np.uint8)
        groups = self._from_indexes(buf, indexes) if indexes else None
        if groups is None:
            found = self._walk(buf, 0, len(buf))
            if found is None:
                self.out.notes.append(
                    f"{self.path}: records inside chunk at byte {at} are damaged."
                )
                return False
            groups = _by_channel(buf, *found)
        hsize = raw.MESSAGE_HEADER.itemsize
        for cid, offs, lens, log in groups:
            self.deliver(buf, cid, offs + hsize, lens - 22, log)
        return True

    def _from_indexes(
        self, buf: np.ndarray, indexes: list[tuple[int, np.ndarray]]
    ) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] | None:
        """Per channel (id, record offsets, record lengths, log times), checked against the
        chunk bytes; None when the indexes do not describe this chunk."""
        n = len(buf)
        groups = []
        for cid, pairs in indexes:
            if not len(pairs):
                continue
            offs = pairs[:, 1].astype(np.int64)
            if offs.min() < 0 or offs.max() + raw.MESSAGE_HEADER.itemsize > n:
                return None
            head = rows_view(buf, offs, raw.MESSAGE_HEADER.itemsize).view(raw.MESSAGE_HEADER)[:, 0]
            lens = head["len"].astype(np.int64)
            if (
                np.any(head["op"] != raw.OP_MESSAGE)
                or np.any(head["ch"] != cid)
                or np.any(lens < 22)
            ):
                return None
            groups.append((cid, offs, lens, pairs[:, 0].astype(np.int64)))
        if not groups:
            return None
        gaps = index_gaps(
            np.concatenate([g[1] for g in groups]),
            np.concatenate([g[1] + 9 + g[2] for g in groups]),
            n,
        )
        if gaps is None:
            return None
        # Walk what lies between indexed messages: Schema/Channel records, unindexed messages.
        for start, end in gaps:
            found = self._walk(buf, start, end)
            if found is None:
                return None
            if len(found[0]):
                groups.extend(_by_channel(buf, *found))
        return groups

    def _walk(
        self, buf: np.ndarray, start: int, end: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        mv = memoryview(buf.data)
        offs: list[int] = []
        chans: list[int] = []
        lens: list[int] = []
        pos = start
        unpack = struct.unpack_from
        while pos + 9 <= end:
            op, ln = unpack("<BQ", mv, pos)
            if pos + 9 + ln > end:
                return None
            if op == raw.OP_MESSAGE:
                if ln < 22:
                    return None
                offs.append(pos)
                chans.append(unpack("<H", mv, pos + 9)[0])
                lens.append(ln)
            elif op in (raw.OP_SCHEMA, raw.OP_CHANNEL):
                self.on_definition(op, mv[pos + 9 : pos + 9 + ln])
            pos += 9 + ln
        if pos != end:
            return None
        return np.asarray(offs, np.int64), np.asarray(chans, np.int64), np.asarray(lens, np.int64)

    # -- unchunked messages
    def message(self, body: bytes) -> None:
        cid, _seq, log = struct.unpack_from("<HIQ", body)
        info = self.out.channels.get(cid)
        self.out.n_messages += 1
        if info is None:
            return
        info.note_times(1, log, log)
        if cid in self.out.decoders:
            batch = self.top.setdefault(cid, [])
            batch.append((log, body[22:]))
            if len(batch) >= TOP_LEVEL_BATCH:
                self.flush_top(cid)

    def flush_top(self, cid: int | None = None) -> None:
        for c in [cid] if cid is not None else list(self.top):
            batch = self.top.pop(c, [])
            if not batch:
                continue
            payloads = [p for _, p in batch]
            lens = np.fromiter((len(p) for p in payloads), np.int64, len(payloads))
            starts = np.zeros(len(lens), np.int64)
            starts[1:] = np.cumsum(lens)[:-1]
            buf = np.frombuffer(b"".join(payloads), np.uint8)
            self.out.decoders[c].add(buf, starts, lens)


def _by_channel(
    buf: np.ndarray, offs: np.ndarray, chans: np.ndarray, lens: np.ndarray
) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    if not len(offs):
        return []
    log = _u64(buf, offs + 15)
    return [
        (int(c), offs[sel], lens[sel], log[sel])
        for c in np.unique(chans).tolist()
        for sel in [chans == c]
    ]


def _done(
    value: Unpacked,
) -> Future[Unpacked]:
    fut: Future[Unpacked] = Future()
    fut.set_result(value)
    return fut


def _u64(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    return gather(buf, at, 8).view("<u8").reshape(-1).astype(np.int64)


def scan_mcap(
    path: str | os.PathLike[str],
    make_decoder: DecoderFactory | None = None,
    *,
    decode: bool = True,
    preload: McapSummary | None = None,
    log_time: tuple[int, int] | None = None,
) -> Scan:
    """Stream an MCAP file once.

    make_decoder(info) gives the decoder for a channel (None: count only). decode=False skips
    decompressing chunks whose message indexes say everything needed (listing channels). preload:
    a summary read beforehand, so that channels are known before the first chunk. log_time
    (lo, hi) ns, with a preload that has chunk indexes: only the chunks with messages logged in
    [lo, hi] are read (windowed processing).
    Raises LogReadError when the file is not MCAP at all or cannot be opened.
    """
    wanted: np.ndarray | None = None
    if log_time is not None and preload is not None and preload.chunks is not None:
        ck = preload.chunks
        wanted = ck[(ck[:, 1] >= log_time[0]) & (ck[:, 0] <= log_time[1]), 2]
    p = os.fspath(path)
    sc = _Scanner(p, make_decoder, decode)
    try:
        f = open(p, "rb")  # noqa: SIM115 - closed below; the loop is long
    except OSError as err:
        raise LogReadError(f"Could not open {p}: {err.strerror or err}.") from err
    with f:
        size = os.fstat(f.fileno()).st_size
        sc.out.size = size
        if preload is not None:
            for s in preload.schemas.values():
                sc.schemas.setdefault(s.id, s)
            for c in preload.channels.values():
                if c.id not in sc.out.channels:
                    dec = sc.add_channel(c.id, channel_info(c, sc.schemas.get(c.schema_id)))
                    if dec is not None and wanted is None:
                        dec.expected = max(dec.expected, int(preload.counts.get(c.id, 0)))
        f.seek(0)
        if f.read(8) != raw.MAGIC:
            raise LogReadError(f"{p} is not an MCAP file (no MCAP magic at its start).")
        pos = 8
        pool = ThreadPoolExecutor(1, thread_name_prefix="mcap-unpack") if PREFETCH else None
        pending: tuple[bytes, int] | None = None
        indexes: list[tuple[int, np.ndarray]] = []
        damaged = False
        cut_at: int | None = None

        # Decompression (and CRC) of the next chunks runs on a helper thread while this one
        # decodes: both release the GIL, so on two cores they overlap.
        inflight: deque[tuple[Future[Unpacked], list[tuple[int, np.ndarray]], int]] = deque()
        failed = False

        def consume_one() -> bool:
            nonlocal failed
            fut, idx, at = inflight.popleft()
            if failed:
                return False
            data, note, fatal = fut.result()
            ok = sc.consume(data, note, fatal, idx, at)
            if ok:
                sc.out.n_chunks += 1
            else:
                failed = True
            return ok

        def flush_chunk(drain: bool = False) -> bool:
            nonlocal pending, indexes
            if pending is not None:
                body, at = pending
                idx, pending, indexes = indexes, None, []
                if not inflight and sc.counted_from_index(idx):
                    sc.out.n_chunks += 1
                elif pool is None:
                    data, note, fatal = sc.unpack(body, at)
                    inflight.append((_done((data, note, fatal)), idx, at))
                else:
                    inflight.append((pool.submit(sc.unpack, body, at), idx, at))
            while inflight and (drain or len(inflight) > PREFETCH):
                if not consume_one():
                    return False
            return not failed

        n_wanted = 0
        while True:
            if wanted is not None and pending is None:
                # only the wanted chunks (and their message indexes, which follow them)
                later = wanted[wanted >= pos]
                if not later.size or n_wanted == wanted.size:
                    if not flush_chunk():
                        damaged = True
                    sc.out.complete = True
                    break
                if later[0] > pos:
                    if not flush_chunk():
                        damaged = True
                        break
                    pos = int(later[0])
                    f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                if len(head):
                    cut_at = pos
                break
            op, ln = struct.unpack("<BQ", head)
            if op == raw.OP_MESSAGE_INDEX and pending is not None:
                if ln > size - pos - 9:  # a damaged length: never allocate it
                    cut_at = pos
                    break
                body = f.read(ln)
                if len(body) != ln:
                    cut_at = pos
                    break
                try:
                    cid, nbytes = struct.unpack_from("<HI", body)
                    pairs = np.frombuffer(body, "<u8", count=2 * (nbytes // 16), offset=6).reshape(
                        -1, 2
                    )
                    indexes.append((cid, pairs))
                except (ValueError, struct.error):
                    indexes = []  # an unreadable index: walk the chunk instead
                pos += 9 + ln
                continue
            if not flush_chunk():
                damaged = True
                break
            sc.out.bytes_used = pos
            if op in (raw.OP_DATA_END, raw.OP_FOOTER):
                sc.out.complete = True
                break
            if ln > size - pos - 9:
                cut_at = pos
                break
            if op == raw.OP_CHUNK and wanted is not None and not (wanted == pos).any():
                f.seek(ln, os.SEEK_CUR)
            elif op in (raw.OP_CHUNK, raw.OP_SCHEMA, raw.OP_CHANNEL, raw.OP_MESSAGE):
                body = f.read(ln)
                if len(body) != ln:
                    cut_at = pos
                    break
                if op == raw.OP_CHUNK:
                    pending = (body, pos)
                    n_wanted += 1
                elif op == raw.OP_MESSAGE:
                    if ln < 22:
                        damaged = True
                        break
                    sc.message(body)
                else:
                    sc.on_definition(op, body)
            else:
                f.seek(ln, os.SEEK_CUR)  # attachments, metadata, indexes: not needed to read
            pos += 9 + ln
        if not flush_chunk(drain=True):
            damaged = True
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        if not damaged and cut_at is None:
            sc.out.bytes_used = pos
        sc.flush_top()
    out = sc.out
    if not out.complete:
        used = out.bytes_used
        read = f"read {out.n_chunks} complete chunk(s) and {out.n_messages} message(s)"
        if damaged or cut_at is not None:
            why = "is damaged" if damaged else "is cut off"
            # the time read, not a share of the bytes (which says little: chunks, attachments
            # and the summary differ in size from the time they hold)
            out.notes.append(
                f"{p} {why} after byte {used} of {size}: {read}{span_read(out)}; the rest was "
                "dropped."
            )
        else:
            out.notes.append(f"{p} ends without a footer (cut off after a whole record?): {read}.")
    return out
