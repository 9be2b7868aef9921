"""Write a ROS 1 bag (v2.0) from whole arrays of messages: records laid out with numpy per chunk,
chunk index-data records and the index section (connections, chunk infos) as rosbag writes them.
"""

from __future__ import annotations

import bz2
import itertools
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np

from .mcap_raw import scatter_rows

MAGIC = b"#ROSBAG V2.0\n"
BAG_HEADER_SIZE = 4096

#: header_len, then the fields op=0x02, conn=<u32>, time=<sec u32><nsec u32>, then data_len.
MSG_RECORD_HEAD = np.dtype(
    [
        ("hl", "<u4"),
        ("op_len", "<u4"),
        ("op_key", "S3"),
        ("op", "u1"),
        ("conn_len", "<u4"),
        ("conn_key", "S5"),
        ("conn", "<u4"),
        ("time_len", "<u4"),
        ("time_key", "S5"),
        ("sec", "<u4"),
        ("nsec", "<u4"),
        ("dl", "<u4"),
    ]
)
assert MSG_RECORD_HEAD.itemsize == 46


def _field(name: str, value: bytes) -> bytes:
    item = name.encode() + b"=" + value
    return struct.pack("<I", len(item)) + item


def _record(fields: Sequence[tuple[str, bytes]], data: bytes) -> bytes:
    header = b"".join(_field(k, v) for k, v in fields)
    return struct.pack("<I", len(header)) + header + struct.pack("<I", len(data)) + data


def _time(t_ns: int) -> bytes:
    return struct.pack("<II", *divmod(int(t_ns), 1_000_000_000))


@dataclass
class Connection:
    """One topic: conn id, topic, ROS 1 type name (pkg/Name), md5sum, message definition."""

    id: int
    topic: str
    msgtype: str
    md5sum: str
    msgdef: str

    def record(self) -> bytes:
        data = b"".join(
            _field(k, v.encode())
            for k, v in (
                ("topic", self.topic),
                ("type", self.msgtype),
                ("md5sum", self.md5sum),
                ("message_definition", self.msgdef),
            )
        )
        return _record(
            [("op", b"\x07"), ("conn", struct.pack("<I", self.id)), ("topic", self.topic.encode())],
            data,
        )


def write_bag(
    f: BinaryIO,
    connections: Sequence[Connection],
    streams: Sequence[tuple[np.ndarray, np.ndarray | list[bytes]]],
    *,
    chunk_size: int = 1 << 20,
    compression: str = "none",
) -> None:
    """Write a bag: streams[i] = (t_ns (n,), payloads: (n, size) uint8 or n bytes) of
    connections[i]. Messages are merged by time; compression "none", "lz4" or "bz2"."""
    if compression == "lz4":
        import lz4.frame

        compress = lz4.frame.compress
    elif compression == "bz2":
        compress = bz2.compress
    else:
        compression, compress = "none", None
    f.write(MAGIC)
    f.write(b"\x00" * BAG_HEADER_SIZE)  # rewritten once the index position is known

    sizes, srcs, rows, times = [], [], [], []
    for i, (t, p) in enumerate(streams):
        n = len(t)
        if isinstance(p, np.ndarray):
            sizes.append(np.full(n, p.shape[1], np.int64))
        else:
            sizes.append(np.fromiter((len(x) for x in p), np.int64, n))
        srcs.append(np.full(n, i, np.int64))
        rows.append(np.arange(n, dtype=np.int64))
        times.append(np.asarray(t, np.int64))
    t_all = np.concatenate(times) if times else np.zeros(0, np.int64)
    perm = np.argsort(t_all, kind="stable")
    src = np.concatenate(srcs)[perm] if srcs else np.zeros(0, np.int64)
    row = np.concatenate(rows)[perm] if rows else np.zeros(0, np.int64)
    t_all = t_all[perm]
    size = (
        np.concatenate(sizes)[perm] if sizes else np.zeros(0, np.int64)
    ) + MSG_RECORD_HEAD.itemsize
    ends = np.cumsum(size)
    cuts = [0]
    while cuts[-1] < len(size):
        base = ends[cuts[-1] - 1] if cuts[-1] else 0
        nxt = int(np.searchsorted(ends, base + chunk_size, side="left")) + 1
        cuts.append(min(max(nxt, cuts[-1] + 1), len(size)))
    if len(cuts) == 1:
        cuts.append(0)  # no messages: one empty chunk still carries the connections

    written: set[int] = set()
    chunk_infos: list[bytes] = []
    for a, b in itertools.pairwise(cuts):
        first = np.unique(src[a:b]).tolist()
        pending = [c for c in connections if c.id not in written and (c.id in first or a == 0)]
        conn_bytes = b"".join(c.record() for c in pending)
        written.update(c.id for c in pending)
        sel_src, sel_row, sel_t, sel_size = src[a:b], row[a:b], t_all[a:b], size[a:b]
        off = np.zeros(len(sel_size), np.int64)
        if len(sel_size):
            off[1:] = np.cumsum(sel_size)[:-1]
        off += len(conn_bytes)
        total = len(conn_bytes) + int(sel_size.sum())
        buf = np.empty(total, np.uint8)
        buf[: len(conn_bytes)] = np.frombuffer(conn_bytes, np.uint8)
        index_records = []
        per_conn = []
        for i in np.unique(sel_src).tolist():
            mask = np.nonzero(sel_src == i)[0]
            r = sel_row[mask]
            t, payload = streams[i]
            cid = connections[i].id
            head = np.zeros(len(mask), MSG_RECORD_HEAD)
            head["hl"], head["op_len"], head["op_key"], head["op"] = 38, 4, b"op=", 2
            head["conn_len"], head["conn_key"], head["conn"] = 9, b"conn=", cid
            head["time_len"], head["time_key"] = 13, b"time="
            sec, nsec = np.divmod(sel_t[mask], 1_000_000_000)
            head["sec"], head["nsec"] = sec, nsec
            head["dl"] = sel_size[mask] - MSG_RECORD_HEAD.itemsize
            hb = head.view(np.uint8).reshape(len(mask), -1)
            if isinstance(payload, np.ndarray):
                rec = np.empty((len(mask), hb.shape[1] + payload.shape[1]), np.uint8)
                rec[:, : hb.shape[1]] = hb
                rec[:, hb.shape[1] :] = payload[r]
                scatter_rows(buf, off[mask], rec)
            else:
                scatter_rows(buf, off[mask], hb)
                for s, k in zip((off[mask] + hb.shape[1]).tolist(), r.tolist(), strict=True):
                    buf[s : s + len(payload[k])] = np.frombuffer(payload[k], np.uint8)
            idx = np.empty((len(mask), 3), "<u4")
            idx[:, 0], idx[:, 1], idx[:, 2] = sec, nsec, off[mask]
            index_records.append(
                _record(
                    [
                        ("op", b"\x04"),
                        ("ver", struct.pack("<I", 1)),
                        ("conn", struct.pack("<I", cid)),
                        ("count", struct.pack("<I", len(mask))),
                    ],
                    idx.tobytes(),
                )
            )
            per_conn.append((cid, len(mask)))
        raw = buf.tobytes()
        packed = raw if compress is None else compress(raw)
        chunk_pos = f.tell()
        f.write(
            _record(
                [
                    ("op", b"\x05"),
                    ("compression", compression.encode()),
                    ("size", struct.pack("<I", len(raw))),
                ],
                packed,
            )
        )
        for rec_bytes in index_records:
            f.write(rec_bytes)
        t0 = int(sel_t.min()) if len(sel_t) else 0
        t1 = int(sel_t.max()) if len(sel_t) else 0
        counts = b"".join(struct.pack("<II", c, k) for c, k in per_conn)
        chunk_infos.append(
            _record(
                [
                    ("op", b"\x06"),
                    ("ver", struct.pack("<I", 1)),
                    ("chunk_pos", struct.pack("<Q", chunk_pos)),
                    ("start_time", _time(t0)),
                    ("end_time", _time(t1)),
                    ("count", struct.pack("<I", len(per_conn))),
                ],
                counts,
            )
        )

    index_pos = f.tell()
    for c in connections:
        f.write(c.record())
    for ci in chunk_infos:
        f.write(ci)
    header = b"".join(
        _field(k, v)
        for k, v in (
            ("op", b"\x03"),
            ("index_pos", struct.pack("<Q", index_pos)),
            ("conn_count", struct.pack("<I", len(connections))),
            ("chunk_count", struct.pack("<I", len(chunk_infos))),
        )
    )
    pad = BAG_HEADER_SIZE - 8 - len(header)
    f.seek(len(MAGIC))
    f.write(struct.pack("<I", len(header)) + header + struct.pack("<I", pad) + b" " * pad)
