"""An MCAP file listed from its summary and indexes, without reading the data: what `cs info`
shows of a multi-GB log in milliseconds.

The summary's Statistics give each channel's message count; its Chunk Indexes say which chunks
hold which channels; a channel's first and last log times come from the Message Index records of
the chunks at its two ends (a few kB each). The messages of channels that need decoding (the
robot description, a latched string) are read from the chunks that hold them, and only those.

`scan_indexed` returns None when the file lacks what this needs (no summary, no statistics, no
chunk indexes, messages outside chunks, an index that does not add up): the caller then streams
the whole file (`mcap_bulk.scan_mcap`), which also reports damage that no index can show.
"""

from __future__ import annotations

import os
import struct
from typing import BinaryIO

import numpy as np

from . import mcap_raw as raw
from .mcap_bulk import ChunkIndex, _Scanner, _u64, channel_info, read_summary
from .scan import DecoderFactory, Scan


def _index_times(f: BinaryIO, offset: int, cid: int, size: int) -> np.ndarray | None:
    """(n, 2) uint64 (log time, offset in the chunk's records) of the Message Index record at
    `offset` for channel cid; None when it is not one."""
    if offset + 15 > size:
        return None
    f.seek(offset)
    head = f.read(15)
    op, ln, got, nbytes = struct.unpack("<BQHI", head)
    if op != raw.OP_MESSAGE_INDEX or got != cid or nbytes % 16 or 6 + nbytes > ln:
        return None
    body = f.read(nbytes)
    if len(body) != nbytes:
        return None
    return np.frombuffer(body, "<u8").reshape(-1, 2)


def _span(f: BinaryIO, chunks: list[ChunkIndex], cid: int, size: int) -> tuple[int, int] | None:
    """The first and last log time of channel cid's messages, from the message indexes of the
    chunks at either end of its time range (the chunks whose range could hold an earlier first
    or a later last message); None when an index is unreadable or empty."""
    first: int | None = None
    for c in sorted(chunks, key=lambda c: c.t_start):
        if first is not None and c.t_start >= first:
            break
        rows = _index_times(f, c.index_offsets[cid], cid, size)
        if rows is None:
            return None
        if len(rows):
            t = int(rows[:, 0].min())
            first = t if first is None else min(first, t)
    last: int | None = None
    for c in sorted(chunks, key=lambda c: c.t_end, reverse=True):
        if last is not None and c.t_end <= last:
            break
        rows = _index_times(f, c.index_offsets[cid], cid, size)
        if rows is None:
            return None
        if len(rows):
            t = int(rows[:, 0].max())
            last = t if last is None else max(last, t)
    if first is None or last is None:
        return None
    return first, last


def scan_indexed(
    path: str | os.PathLike[str], make_decoder: DecoderFactory | None = None
) -> Scan | None:
    """List an MCAP file from its summary and indexes; the channels make_decoder gives a decoder
    for have their messages decoded from the chunks that hold them (keep it to small channels:
    the robot description). None when the file's summary or indexes do not allow it."""
    p = os.fspath(path)
    with open(p, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(8) != raw.MAGIC:
            return None
        summ = read_summary(f, size)
        if summ is None or not summ.statistics or not summ.indexes_ok or not summ.chunk_indexes:
            return None
        sc = _Scanner(p, make_decoder, decode=True)
        sc.out.size = size
        sc.schemas.update(summ.schemas)
        by_channel: dict[int, list[ChunkIndex]] = {}
        for c in summ.chunk_indexes:
            for cid in c.index_offsets:
                by_channel.setdefault(cid, []).append(c)
        if sum(summ.counts.values()) != summ.message_count:
            return None
        for cid, n in summ.counts.items():
            if n and (cid not in summ.channels or cid not in by_channel):
                return None  # a message outside chunks, or on a channel the summary lacks
        for ch in summ.channels.values():
            if ch.schema_id and ch.schema_id not in summ.schemas:
                return None  # the schema is only in the data section
        for cid, ch in sorted(summ.channels.items()):
            sc.add_channel(cid, channel_info(ch, summ.schemas.get(ch.schema_id)))
            n = int(summ.counts.get(cid, 0))
            if not n:
                continue
            span = _span(f, by_channel[cid], cid, size)
            if span is None:
                return None
            sc.out.channels[cid].note_times(n, *span)
            sc.out.n_messages += n
        for cid in sc.out.decoders:
            for c in sorted(by_channel.get(cid, []), key=lambda c: c.offset):
                if not _decode_chunk(f, sc, c, cid, size):
                    return None
        sc.out.n_chunks = len(summ.chunk_indexes)
        sc.out.complete = True
        sc.out.bytes_used = size
    return sc.out


def _decode_chunk(f: BinaryIO, sc: _Scanner, c: ChunkIndex, cid: int, size: int) -> bool:
    """Decode channel cid's messages in chunk c (False: the chunk or its index is damaged)."""
    rows = _index_times(f, c.index_offsets[cid], cid, size)
    if rows is None or c.offset + c.length > size:
        return False
    f.seek(c.offset)
    rec = f.read(c.length)
    if len(rec) != c.length or rec[0] != raw.OP_CHUNK:
        return False
    data, _note, _fatal = sc.unpack(rec[9:], c.offset)
    if data is None:
        return False
    buf = np.frombuffer(data, np.uint8)
    offs = rows[:, 1].astype(np.int64)
    order = np.argsort(offs, kind="stable")
    offs = offs[order]
    if len(offs) and (offs.max() + 9 + 22 > len(buf)):
        return False
    ln = _u64(buf, offs + 1).astype(np.int64)
    cids = buf[offs + 9].astype(np.int64) | (buf[offs + 10].astype(np.int64) << 8)
    if (
        np.any(buf[offs] != raw.OP_MESSAGE)
        or np.any(ln < 22)
        or np.any(offs + 9 + ln > len(buf))
        or np.any(cids != cid)
    ):
        return False
    dec = sc.out.decoders[cid]
    dec.add(buf, offs + 9 + 22, ln - 22)
    return True


def has_channel(path: str | os.PathLike[str], topic: str) -> bool | None:
    """Whether an MCAP file's summary lists a channel on `topic`; None when that cannot be told
    from a summary (not an MCAP file, no summary, no channels in it)."""
    try:
        with open(path, "rb") as f:
            if f.read(8) != raw.MAGIC:
                return None
            summ = read_summary(f, os.fstat(f.fileno()).st_size)
    except OSError:
        return None
    if summ is None or not summ.channels:
        return None
    return any(c.topic == topic for c in summ.channels.values())
