"""The annotated MCAP of CONTRACT.md: a streaming copy of the input log plus three new channels.

MCAP inputs are copied record by record: chunks and their message indexes byte-for-byte (only
chunk indexes and the summary are rebuilt, with the new offsets), so copying costs about as much
as reading the file. ROS 2 sqlite3 and ROS 1 bags are copied message by message (payload bytes
unchanged) into an MCAP with the ros2 resp. ros1 profile. The new channels use the input's
encoding: CDR for ROS 2 inputs, ROS 1 serialisation for ROS 1 inputs (copied bytes stay unchanged
that way), serialised without rosbags (`eventmsg`, `msgdefs`): the wrench in bulk into whole
records while the input is copied, the new chunks compressed on helper threads. The output is
written under a temporary name beside the target and renamed at the end.
"""

from __future__ import annotations

import os
import struct
import warnings
from collections.abc import Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..core.tftree import RobotTf, TfSource
from ..core.types import Event
from ..errors import CollisionSensingError, LogReadError, OutputError, brief
from . import mcap_bulk, rosmsg, tfmsg
from . import mcap_raw as raw
from .atomic import atomic_write
from .eventmsg import event_bytes
from .markers import event_markers
from .mcap_raw import McapWriter, Messages
from .msgdefs import msgdef
from .scan import Storage

TOPIC_WRENCH = "/collision/external_wrench"
TOPIC_EVENTS = "/collision/events"
TOPIC_MARKERS = "/collision/markers"
#: The annotated MCAP's channels all start so; an input's own are replaced, not duplicated.
COLLISION_PREFIX = "/collision/"
EVENT_TYPE = "collision_sensing/msg/CollisionEvent"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"

#: The CollisionEvent definition embedded as the schema of /collision/events (fields of the CSV).
COLLISION_EVENT_MSG = """\
# One collision found by collision-sensing (the fields of the events CSV).
# header.stamp = t_peak; header.frame_id = the sensor frame. Vectors in that frame at t_peak.
std_msgs/Header header
uint32 event
string log
builtin_interfaces/Time t_onset
builtin_interfaces/Time t_end
builtin_interfaces/Time t_peak
string link
string frame
geometry_msgs/Point point
geometry_msgs/Vector3 force
float64 force_norm
geometry_msgs/Vector3 normal
geometry_msgs/Point link_point
float64 point_std_mm
bool ambiguous
float64 direction_std_deg
string[] candidates
"""

COPY_BATCH = 65536
#: zstd level of the chunks written anew (the input's chunks are copied as they are). Measured
#: on the new channels of a 600 s, 1 kHz log (66 MB of records, mostly float64 noise): level 3
#: 43.2 MB, level 1 42.6 MB, -1 44.3 MB, -3 45.4 MB (+6.5%, +2.3% of the whole file) at about
#: half the compression CPU of level 1; lz4 50.8 MB at the CPU of -3.
ZSTD_LEVEL = -3
#: Helper threads that checksum and compress the new chunks while the next ones are laid out.
_CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
PACK_THREADS = min(_CORES, 4) if _CORES > 1 else 0


class AnnotationWarning(UserWarning):
    """The input was damaged; the annotated copy holds what could be read."""


# --------------------------------------------------------------------------- messages


@lru_cache(maxsize=2)
def _store(encoding: str) -> Any:
    """A rosbags typestore that knows CollisionEvent (built once: it costs ~0.3 s)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if encoding == "ros1" else Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(COLLISION_EVENT_MSG, EVENT_TYPE))
    if tfmsg.TF_MESSAGE not in store.types:  # rosbags' Noetic store lacks tf2_msgs
        store.register(
            get_types_from_msg("geometry_msgs/TransformStamped[] transforms", tfmsg.TF_MESSAGE)
        )
    return store


_NUMERIC = {
    "bool": bool, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}  # fmt: skip


def build(store: Any, typename: str, values: dict[str, Any] | None = None) -> Any:
    """A message of `typename` with fields from `values` (nested dicts allowed), the rest zero."""
    from rosbags.interfaces import Nodetype

    values = values or {}
    _consts, fields = store.fielddefs[typename]
    kw: dict[str, Any] = {}
    for name, (node, detail) in fields:
        v = values.get(name)
        if node == Nodetype.NAME:
            kw[name] = v if v is not None and not isinstance(v, dict) else build(store, detail, v)
        elif node == Nodetype.BASE:
            base = detail[0]
            if v is None:
                v = "" if base == "string" else (False if base == "bool" else 0)
            kw[name] = v
        else:  # ARRAY or SEQUENCE
            (sub_node, sub), length = detail
            if sub_node == Nodetype.NAME:
                items = list(v or [])
                kw[name] = [x if not isinstance(x, dict) else build(store, sub, x) for x in items]
                while node == Nodetype.ARRAY and len(kw[name]) < length:
                    kw[name].append(build(store, sub))
            elif sub[0] == "string":
                kw[name] = list(v or ([""] * length if node == Nodetype.ARRAY else []))
            else:
                dt = _NUMERIC[sub[0]]
                arr = np.asarray(v if v is not None else [], dtype=dt)
                if node == Nodetype.ARRAY and arr.size == 0:
                    arr = np.zeros(length, dt)
                kw[name] = arr
    return store.types[typename](**kw)


def _time(t_ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nsec}


def _xyz(v: Sequence[float] | np.ndarray) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _serialize(store: Any, msg: Any, typename: str, encoding: str) -> bytes:
    if encoding == "ros1":
        return bytes(store.serialize_ros1(msg, typename))
    return bytes(store.serialize_cdr(msg, typename))


def _event_values(ev: Event, frame: str) -> dict[str, Any]:
    fr = ev.frame or frame
    return {
        "header": {"stamp": _time(ev.t_peak_ns), "frame_id": fr},
        "event": int(ev.event),
        "log": ev.log,
        "t_onset": _time(ev.t_onset_ns),
        "t_end": _time(ev.t_end_ns),
        "t_peak": _time(ev.t_peak_ns),
        "link": ev.link,
        "frame": fr,
        "point": _xyz(ev.point),
        "force": _xyz(ev.force),
        "force_norm": ev.force_norm,
        "normal": _xyz(ev.normal),
        "link_point": _xyz(ev.link_point),
        "point_std_mm": float(ev.point_std_mm),
        "ambiguous": bool(ev.ambiguous),
        "direction_std_deg": float(ev.direction_std_deg),
        "candidates": list(ev.candidates),
    }


def event_message(store: Any, ev: Event, frame: str) -> Any:
    """The CollisionEvent message of one Event, built with rosbags (the reference for
    `eventmsg.event_bytes`, which the writer uses)."""
    return build(store, EVENT_TYPE, _event_values(ev, frame))


def marker_message(store: Any, specs: Sequence[dict[str, Any]]) -> Any:
    """A MarkerArray of `markers.marker_specs` built with rosbags: the reference for
    `markers.marker_array_bytes`, which the writer uses."""
    return build(store, MARKER_ARRAY, {"markers": list(specs)})


def _schema_name(typename: str, encoding: str) -> str:
    return typename.replace("/msg/", "/") if encoding == "ros1" else typename


@dataclass
class _NewMessages:
    """The new channels' payloads, serialised before their channel ids are known (so that this
    can run while the input is copied): wrench and /tf records (channel id 0 until
    `_add_new_channels` sets it) and the per-event bytes."""

    t_ns: np.ndarray
    records: np.ndarray
    wrench: np.ndarray
    t_ev: np.ndarray
    events: list[bytes]
    t_mk: np.ndarray
    markers: list[bytes]
    tf: RobotTf | None = None
    tf_records: np.ndarray | None = None
    tf_body: np.ndarray | None = None


def _records(t: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Message records with room for fixed-size payloads, and the payload view to serialise
    into (straight into whole records: no separate payload block to copy)."""
    recs = raw.message_records(0, t, size)
    return recs, recs[:, raw.MESSAGE_HEADER.itemsize :]


def _event_markers(
    events: Sequence[Event], frame: str, encoding: str, geometry: Sequence[Any] | None
) -> tuple[np.ndarray, list[bytes]]:
    """Each event's MarkerArray ADD (at onset) and DELETE (after the hold), time-sorted.
    geometry: per event (frame, point (3,), force (3,)) in that frame (the contact link's);
    None: the event's own sensor-frame point and force."""
    items: list[tuple[int, bytes]] = []
    for k, ev in enumerate(events):
        fr, p, f = geometry[k] if geometry is not None else (ev.frame or frame, ev.point, ev.force)
        items += event_markers(ev, fr, np.asarray(p, float), np.asarray(f, float), encoding)
    items.sort(key=lambda x: x[0])
    return np.array([x[0] for x in items], np.int64), [x[1] for x in items]


def _prepare(
    encoding: str,
    t: np.ndarray,
    wr: np.ndarray,
    frame: str,
    events: Sequence[Event],
    tf: RobotTf | TfSource | None = None,
    geometry: Sequence[Any] | None = None,
    only: set[str] | None = None,
    tf_part: Future[_TfPart] | None = None,
) -> _NewMessages:
    """The new messages; the tree's from `tf_part` when another thread prepares it."""
    if isinstance(tf, TfSource):
        geometry = tf.geometry()
    recs, body = _records(t, rosmsg.wrench_layout(frame, encoding).size)
    rosmsg.serialize_wrench(t, wr, frame, encoding, out=body)
    t_mk, mk = _event_markers(events, frame, encoding, geometry)
    part = tf_part.result() if tf_part is not None else _prepare_tf(encoding, tf, only)
    return _NewMessages(
        t,
        recs,
        body,
        np.array([int(ev.t_peak_ns) for ev in events], np.int64),
        [event_bytes(ev, frame, encoding) for ev in events],
        t_mk,
        mk,
        *part,
    )


_TfPart = tuple[RobotTf | None, np.ndarray | None, np.ndarray | None]


def _prepare_tf(encoding: str, tf: RobotTf | TfSource | None, only: set[str] | None) -> _TfPart:
    """The tree (computed here from a TfSource, restricted to `only`) and its /tf records."""
    if isinstance(tf, TfSource):
        tf = tf.tree()
    if tf is not None and only is not None:
        tf = tf.only(only)
    if tf is None or not tf.child or not tf.t_ns.size:
        return tf, None, None
    edges = tfmsg.tf_edges(tf)
    recs, body = _records(tf.t_ns, tfmsg.tf_layout(edges, encoding).size)
    tfmsg.serialize_tf(tf.t_ns, edges, tf.translation, tf.rotation, encoding, out=body)
    return tf, recs, body


def _add_new_channels(w: McapWriter, encoding: str, new: _NewMessages) -> None:
    schema_enc = "ros1msg" if encoding == "ros1" else "ros2msg"
    sid0 = max(w.schemas, default=0) + 1
    cid0 = max(w.channels, default=0) + 1
    specs = [
        (TOPIC_WRENCH, rosmsg.WRENCH),
        (TOPIC_EVENTS, EVENT_TYPE),
        (TOPIC_MARKERS, MARKER_ARRAY),
    ]
    tf = new.tf
    if tf is not None and tf.static:
        specs.append((tfmsg.TOPIC_TF_STATIC, tfmsg.TF_MESSAGE))
    if new.tf_records is not None:
        specs.append((tfmsg.TOPIC_TF, tfmsg.TF_MESSAGE))
    ids: dict[str, int] = {}
    sids: dict[str, int] = {}
    for k, (topic, typename) in enumerate(specs):
        text, md5 = msgdef(typename, encoding)
        if typename not in sids:
            sids[typename] = w.add_schema(
                _schema_name(typename, encoding), schema_enc, text.encode(), sid0 + len(sids)
            )
        meta = {}
        if encoding == "ros1":
            meta = {"md5sum": md5, "callerid": "/cs"}
            if topic == tfmsg.TOPIC_TF_STATIC:
                meta["latching"] = "1"
        elif topic == tfmsg.TOPIC_TF_STATIC:  # callerid: tells cs's /tf from an input's
            meta = {"offered_qos_profiles": tfmsg.TF_STATIC_QOS, "callerid": "/cs"}
        elif topic == tfmsg.TOPIC_TF:
            meta = {"offered_qos_profiles": tfmsg.TF_QOS, "callerid": "/cs"}
        ids[topic] = w.add_channel(topic, encoding, sids[typename], meta, cid0 + k)
    ch = raw.MESSAGE_HEADER.fields["ch"][1]  # type: ignore[index]  # a structured dtype
    new.records[:, ch : ch + 2] = np.array([ids[TOPIC_WRENCH]], "<u2").view(np.uint8)
    groups = [Messages(ids[TOPIC_WRENCH], new.t_ns, new.wrench, records=new.records)]
    if new.events:
        groups.append(Messages(ids[TOPIC_EVENTS], new.t_ev, new.events))
        groups.append(Messages(ids[TOPIC_MARKERS], new.t_mk, new.markers))
    w.write_messages(groups)
    # The tree in chunks of its own: interleaved with the wrench, the many short runs would
    # make the writer lay every chunk out message by message (several times slower).
    groups = []
    if tf is not None and tfmsg.TOPIC_TF_STATIC in ids:
        # Latched, so first: at the earliest time of the file.
        firsts = [int(x[0]) for x in (new.t_ns, tf.t_ns) if x.size]
        if w.t_min is not None:
            firsts.append(int(w.t_min))
        t0 = min(firsts, default=0)
        groups.append(
            Messages(
                ids[tfmsg.TOPIC_TF_STATIC], np.array([t0]), [tfmsg.static_bytes(tf, t0, encoding)]
            )
        )
    if new.tf_records is not None and new.tf_body is not None and tf is not None:
        new.tf_records[:, ch : ch + 2] = np.array([ids[tfmsg.TOPIC_TF]], "<u2").view(np.uint8)
        groups.append(Messages(ids[tfmsg.TOPIC_TF], tf.t_ns, new.tf_body, records=new.tf_records))
    w.write_messages(groups)


# --------------------------------------------------------------------------- copying


class _Batch:
    """Messages gathered for a message-level copy, written in time-merged batches."""

    def __init__(self, w: McapWriter) -> None:
        self.w = w
        self.items: dict[int, tuple[list[int], list[bytes]]] = {}
        self.n = 0

    def add(self, cid: int, t: int, data: bytes) -> None:
        ts, ps = self.items.setdefault(cid, ([], []))
        ts.append(t)
        ps.append(data)
        self.n += 1
        if self.n >= COPY_BATCH:
            self.flush()

    def flush(self) -> None:
        groups = []
        for cid, (ts, ps) in self.items.items():
            lens = np.fromiter((len(p) for p in ps), np.int64, len(ps))
            starts = np.zeros(len(ps), np.int64)
            starts[1:] = np.cumsum(lens)[:-1]
            joined = np.frombuffer(b"".join(ps), np.uint8)
            groups.append(Messages(cid, np.asarray(ts, np.int64), (joined, starts, lens)))
        self.w.write_messages(groups)
        self.items.clear()
        self.n = 0


def _defs_conflict(w: McapWriter, summ: mcap_bulk.McapSummary | None) -> bool:
    if summ is None:
        return bool(w.channels)  # unknown ids in a second file: do not trust them
    for s in summ.schemas.values():
        body = raw.schema_body(s.id, s.name, s.encoding, s.data)
        if s.id in w.schemas and w.schemas[s.id] != body:
            return True
    for c in summ.channels.values():
        body = raw.channel_body(c.id, c.schema_id, c.topic, c.message_encoding, c.metadata)
        if c.id in w.channels and w.channels[c.id] != body:
            return True
    return False


def _walk_chunk(
    records: bytes | memoryview, w: McapWriter
) -> tuple[dict[int, bytes], np.ndarray, np.ndarray]:
    """Definitions found in a chunk go to the summary; returns rebuilt message indexes."""
    mv = memoryview(records)
    pos, end = 0, len(mv)
    per: dict[int, list[tuple[int, int]]] = {}
    while pos + 9 <= end:
        op, ln = struct.unpack_from("<BQ", mv, pos)
        if pos + 9 + ln > end:
            raise ValueError("a record runs past the end of its chunk")
        body = mv[pos + 9 : pos + 9 + ln]
        if op == raw.OP_MESSAGE:
            cid, _seq, log = struct.unpack_from("<HIQ", body)
            per.setdefault(cid, []).append((log, pos))
        elif op == raw.OP_SCHEMA:
            w.note_schema_body(body)
        elif op == raw.OP_CHANNEL:
            w.note_channel_body(body)
        pos += 9 + ln
    indexes = {cid: np.asarray(v, "<u8").tobytes() for cid, v in per.items()}
    logs = (
        np.concatenate([np.asarray([x[0] for x in v], np.int64) for v in per.values()])
        if per
        else np.zeros(0, np.int64)
    )
    cids = (
        np.concatenate([np.full(len(v), c, np.int64) for c, v in per.items()])
        if per
        else np.zeros(0, np.int64)
    )
    return indexes, logs, cids


def _copy_chunk(
    body: bytes, mis: list[tuple[int, bytes]], w: McapWriter, dec: mcap_bulk._Scanner
) -> None:
    mv = memoryview(body)
    t0, t1, usize, _crc = struct.unpack_from("<QQQI", mv)
    cur = raw.Cursor(mv, 28)
    compression = cur.string()
    rlen = cur.u64()
    head, packed = mv[: cur.pos], mv[cur.pos : cur.pos + rlen]
    if len(packed) != rlen:
        raise ValueError("chunk records run past the chunk")
    known = bool(mis) and all(cid in w.channels for cid, _ in mis)
    if known:
        logs_by = [(cid, np.frombuffer(p, "<u8").reshape(-1, 2)[:, 0]) for cid, p in mis]
        w.copy_chunk(bytes(head), packed, t0, t1, usize, compression, dict(mis))
        for cid, log in logs_by:
            w.count_channel(cid, log)
        return
    records = dec.decompress(compression, packed, usize)
    if len(records) != usize:
        raise ValueError("chunk does not decompress to its stated size")
    indexes, logs, cids = _walk_chunk(records, w)
    w.copy_chunk(bytes(head), packed, t0, t1, usize, compression, indexes)
    w.count_copied(logs, cids)


def _copy_mcap(path: Path, w: McapWriter, notes: list[str]) -> str:
    """Copy one MCAP file into `w`; returns its header profile."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        summ = mcap_bulk.read_summary(f, size)
        if _defs_conflict(w, summ):
            return _copy_mcap_remap(path, w, notes)
        if summ is not None:
            for s in summ.schemas.values():
                w.note_schema_body(raw.schema_body(s.id, s.name, s.encoding, s.data))
            for c in summ.channels.values():
                w.note_channel_body(
                    raw.channel_body(c.id, c.schema_id, c.topic, c.message_encoding, c.metadata)
                )
        f.seek(0)
        if f.read(8) != raw.MAGIC:
            raise LogReadError(f"{path} is not an MCAP file (no MCAP magic at its start).")
        dec = mcap_bulk._Scanner(str(path), None, False)
        profile = ""
        pos = 8
        pending: bytes | None = None
        mis: list[tuple[int, bytes]] = []
        complete = False
        while True:
            head = f.read(9)
            if len(head) < 9:
                break
            op, ln = struct.unpack("<BQ", head)
            if ln > size - pos - 9:
                break
            body = f.read(ln)
            if op == raw.OP_MESSAGE_INDEX and pending is not None:
                cid, nbytes = struct.unpack_from("<HI", body)
                mis.append((cid, body[6 : 6 + nbytes]))
                pos += 9 + ln
                continue
            if pending is not None:
                try:
                    _copy_chunk(pending, mis, w, dec)
                except Exception as err:  # damaged chunk: stop copying here
                    notes.append(
                        f"{path}: chunk before byte {pos} is damaged ({brief(err)}); copied up to it."
                    )
                    pending = None
                    break
                pending, mis = None, []
            if op == raw.OP_HEADER:
                profile = raw.Cursor(body).string()
            elif op == raw.OP_SCHEMA:
                w.add_schema_body(body)
            elif op == raw.OP_CHANNEL:
                w.add_channel_body(body)
            elif op == raw.OP_MESSAGE:
                w.copy_message_body(body)
            elif op == raw.OP_CHUNK:
                pending = body
            elif op == raw.OP_ATTACHMENT:
                w.add_attachment_body(body)
            elif op == raw.OP_METADATA:
                w.add_metadata_body(body)
            elif op in (raw.OP_DATA_END, raw.OP_FOOTER):
                complete = True
                break
            pos += 9 + ln
        if pending is not None:
            try:
                _copy_chunk(pending, mis, w, dec)
            except Exception as err:
                notes.append(f"{path}: its last chunk is damaged ({brief(err)}); copied up to it.")
        if not complete:
            notes.append(
                f"{path} is cut off after byte {pos} of {size}; copied what precedes the damage."
            )
    return profile


def _copy_mcap_remap(
    path: Path,
    w: McapWriter,
    notes: list[str],
    drop_topics: set[str] = frozenset(),  # type: ignore[assignment]
    drop_metadata: set[str] = frozenset(),  # type: ignore[assignment]
) -> str:
    """Message-level copy with new schema/channel ids (for a split bag file whose ids clash),
    leaving out the channels on drop_topics (with their messages) and the Metadata records
    named in drop_metadata."""
    from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    sid_map: dict[int, int] = {}
    cid_map: dict[int, int] = {}
    by_schema = {v: k for k, v in w.schemas.items()}
    by_channel = {v: k for k, v in w.channels.items()}
    batch = _Batch(w)
    profile = ""
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Header):
                    profile = rec.profile
                elif isinstance(rec, Schema):
                    sid = max(w.schemas, default=0) + 1
                    body = raw.schema_body(sid, rec.name, rec.encoding, rec.data)
                    key = raw.schema_body(0, rec.name, rec.encoding, rec.data)
                    found = next((k for b, k in by_schema.items() if b[2:] == key[2:]), None)
                    if found is None:
                        w.add_schema_body(body)
                        by_schema[body] = sid
                        found = sid
                    sid_map[rec.id] = found
                elif isinstance(rec, Channel) and rec.topic in drop_topics:
                    continue
                elif isinstance(rec, Channel):
                    cid = max(w.channels, default=0) + 1
                    sid = sid_map.get(rec.schema_id, 0)
                    body = raw.channel_body(cid, sid, rec.topic, rec.message_encoding, rec.metadata)
                    found = next((k for b, k in by_channel.items() if b[2:] == body[2:]), None)
                    if found is None:
                        w.add_channel_body(body)
                        by_channel[body] = cid
                        found = cid
                    cid_map[rec.id] = found
                elif isinstance(rec, Message) and rec.channel_id in cid_map:
                    batch.add(cid_map[rec.channel_id], rec.log_time, bytes(rec.data))
                elif isinstance(rec, Attachment):
                    batch.flush()
                    w.add_attachment_body(
                        raw.attachment_body(
                            rec.log_time, rec.create_time, rec.name, rec.media_type, rec.data
                        )
                    )
                elif isinstance(rec, Metadata) and rec.name not in drop_metadata:
                    batch.flush()
                    w.add_metadata_body(raw.metadata_body(rec.name, rec.metadata))
        except Exception as err:  # a cut-off split file: keep what came before the damage
            notes.append(f"{path} is damaged ({type(err).__name__}); copied what precedes it.")
    batch.flush()
    return profile


def _copy_sqlite(db: Path, w: McapWriter, compression: str, notes: list[str]) -> None:
    import sqlite3

    store = rosmsg.typestore("cdr")
    from .bags import connect_sqlite

    con = connect_sqlite(db)
    try:
        cols = {r[1] for r in con.execute("PRAGMA table_info(topics)")}
        qos_col = "offered_qos_profiles" if "offered_qos_profiles" in cols else "''"
        topics = con.execute(
            f"SELECT id, name, type, serialization_format, {qos_col} FROM topics"
        ).fetchall()
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        defs: dict[str, tuple[str, str]] = {}
        if "message_definitions" in tables:
            for typ, enc, text in con.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            ):
                defs[str(typ)] = (str(enc), str(text))
        cmap: dict[int, int] = {}
        for tid, name, typ, fmt, qos in topics:
            enc, text = defs.get(str(typ), ("", ""))
            if not text:
                try:
                    text, enc = store.generate_msgdef(str(typ), ros_version=2)[0], "ros2msg"
                except (
                    Exception
                ):  # a type rosbags does not know: keep the channel without definition
                    text, enc = "", ""
            sid = w.add_schema(str(typ), enc or "ros2msg", text.encode()) if text else 0
            meta = {"offered_qos_profiles": str(qos)} if qos else {}
            cmap[int(tid)] = w.add_channel(str(name), str(fmt or "cdr"), sid, meta)
        dctx = None
        if compression == "zstd":
            import zstandard

            dctx = zstandard.ZstdDecompressor()
        batch = _Batch(w)
        n = 0
        try:
            cur = con.execute(
                "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id"
            )
            while rows := cur.fetchmany(8192):
                for tid, t, data in rows:
                    if int(tid) in cmap:
                        blob = dctx.decompress(data, max_output_size=1 << 30) if dctx else data
                        batch.add(cmap[int(tid)], int(t), bytes(blob))
                n += len(rows)
        except sqlite3.DatabaseError as err:  # damaged pages: keep what was read, as read
            if n:
                notes.append(f"{db} is damaged after {n} messages ({brief(err)}); copied those.")
            else:  # the time-ordered query failed outright: salvage topic by topic, as read
                notes.append(
                    f"{db} is damaged ({brief(err)}); copied what each topic still yields."
                )
                for tid, cid in cmap.items():
                    try:
                        for t, data in con.execute(
                            "SELECT timestamp, data FROM messages WHERE topic_id = ? "
                            "ORDER BY timestamp, id",
                            (tid,),
                        ):
                            blob = dctx.decompress(data, max_output_size=1 << 30) if dctx else data
                            batch.add(cid, int(t), bytes(blob))
                    except sqlite3.DatabaseError:
                        continue
        batch.flush()
    finally:
        con.close()


def _copy_ros1(path: Path, w: McapWriter, notes: list[str]) -> None:
    """Copy a ROS 1 bag (payload bytes unchanged) as ros1-encoded channels, chunk by chunk."""
    from . import ros1_bulk

    cmap: dict[int, int] = {}
    pending: list[Messages] = []
    count = 0

    def flush() -> None:
        nonlocal pending, count
        w.write_messages(pending)
        pending, count = [], 0

    def on_messages(
        fields: dict[str, bytes], cid: int, buf: np.ndarray, starts: np.ndarray, lens: np.ndarray,
        t: np.ndarray,
    ) -> None:  # fmt: skip
        nonlocal count
        if cid not in cmap:
            typ = fields.get("type", b"").decode()
            sid = w.add_schema(typ, "ros1msg", fields.get("message_definition", b""))
            meta = {"md5sum": fields.get("md5sum", b"").decode()}
            for key in ("callerid", "latching"):
                if key in fields:
                    meta[key] = fields[key].decode()
            cmap[cid] = w.add_channel(fields.get("topic", b"").decode(), "ros1", sid, meta)
        pending.append(Messages(cmap[cid], t, (buf, starts, lens)))
        count += len(t)
        if count >= COPY_BATCH:
            flush()

    scan = ros1_bulk.scan_ros1(path, None, on_messages)
    flush()
    notes.extend(scan.notes)


# --------------------------------------------------------------------------- the input's own


def _annotated_topics(sources: list[tuple[Storage, Path]]) -> list[str]:
    """The input's /collision/* channels: an annotated MCAP's own (a new run replaces them)."""
    ours: set[str] = set()
    for storage, p in sources:
        if storage is not Storage.MCAP:
            continue
        with open(p, "rb") as f:
            try:
                summ = mcap_bulk.read_summary(f, os.fstat(f.fileno()).st_size)
            except Exception:
                summ = None
        topics = {c.topic for c in summ.channels.values()} if summ is not None else set()
        ours |= {t for t in topics if t.startswith(COLLISION_PREFIX)}
    return sorted(ours)


def _missing_frames(
    robot: set[str], fmt: str, sources: list[tuple[Storage, Path]], notes: list[str]
) -> set[str] | None:
    """Which of the robot's frames to add: None for all (the input has no /tf of its own), else
    those its own /tf and /tf_static lack (a note says which)."""
    has, frames = tfmsg.input_tf_frames(fmt, sources)
    if not has:
        return None
    lacking = robot - frames
    if lacking:
        notes.append(
            f"{sources[0][1]} has its own /tf without the robot's frame(s) "
            f"{', '.join(sorted(lacking))}; added those on new /tf and /tf_static channels."
        )
    return lacking


# --------------------------------------------------------------------------- entry point


def write_annotated(
    input_path: str | os.PathLike[str],
    output_path: str | os.PathLike[str],
    *,
    ext_t_ns: np.ndarray,
    ext_wrench: np.ndarray,
    frame: str,
    events: Iterable[Event],
    chunk_size: int = 1 << 20,
    compression: str = "zstd",
    tf: RobotTf | TfSource | None = None,
    marker_geometry: Sequence[Any] | None = None,
    metadata: dict[str, dict[str, str]] | None = None,
) -> Path:
    """Write the annotated MCAP: every record of `input_path` plus the collision channels, and a
    Metadata record per entry of `metadata` (name -> string map), e.g. the stream time offsets.

    ext_t_ns (T,) int64 ns and ext_wrench (T, 6) N, N m in `frame` (the compensated external
    wrench, one message per F/T sample on /collision/external_wrench); events: one
    CollisionEvent each at t_peak, and MarkerArrays (sphere, force arrow, label) added at onset
    and deleted after the end plus `markers.HOLD_NS`. marker_geometry: per event (frame, point
    (3,), force (3,)), the contact link's frame and the vectors in it; None: the sensor frame.
    tf: the robot's transform tree (`core.tftree.RobotTf`, or a `TfSource` to compute it and
    the marker geometry on the helper thread while the input is copied), written as /tf_static
    and /tf unless the input has its own /tf (then only the robot frames its tree lacks are
    added, with a note).
    An input that is itself an annotated MCAP: its /collision/* channels (and the Metadata records
    named in `metadata`) are left out, with a note, so they are not written twice. Raises
    LogReadError for an unreadable input, OutputError when the output cannot be written.
    """
    from .open import detect

    fmt, sources, comp = detect(input_path)
    drop = _annotated_topics(sources)
    target = Path(output_path)
    src_paths = {Path(p).resolve() for _, p in sources} | {Path(input_path).resolve()}
    if target.resolve() in src_paths:
        raise OutputError(f"Refusing to overwrite the input {target}; choose another output path.")
    evs = list(events)
    t = np.asarray(ext_t_ns, np.int64).reshape(-1)
    wr = np.asarray(ext_wrench, np.float64)
    if wr.size != 6 * t.shape[0]:  # checked before any file is made; rows of 6 values each
        rows = wr.size // 6 if wr.size % 6 == 0 else round(wr.size / 6, 2)
        raise OutputError(f"ext_wrench has {rows} rows but ext_t_ns has {t.shape[0]}.")
    wr = wr.reshape(-1, 6)
    notes: list[str] = []
    if drop:
        notes.append(
            f"{input_path} is already an annotated MCAP: its {', '.join(drop)} channel(s)"
            f"{' and metadata ' + ', '.join(metadata) if metadata else ''} are left out and "
            "replaced by this run's."
        )
    only: set[str] | None = None
    if tf is not None:
        robot = (
            tf.frames()
            if isinstance(tf, TfSource)
            else {c for _p, c, _t, _r in tf.static} | set(tf.child)
        )
        only = _missing_frames(robot, fmt, sources, notes)
        if only is not None and not only:
            tf = None  # the input's tree has the whole robot
    try:
        with atomic_write(target, "wb") as f:
            encoding = "ros1" if fmt == "ros1" else "cdr"
            profile = "ros1" if fmt == "ros1" else "ros2"
            if fmt in ("mcap", "ros2") and sources and sources[0][0] is Storage.MCAP:
                with open(sources[0][1], "rb") as fh:
                    fh.read(8)
                    try:
                        op, ln = struct.unpack("<BQ", fh.read(9))
                        profile = (
                            raw.Cursor(fh.read(min(ln, 1 << 16))).string()
                            if op == raw.OP_HEADER
                            else ""
                        )
                    except (struct.error, ValueError, UnicodeDecodeError):
                        profile = ""
                encoding = "ros1" if profile == "ros1" else "cdr"
            w = McapWriter(
                f,
                profile=profile or "ros2",
                chunk_size=chunk_size,
                compression=compression,
                level=ZSTD_LEVEL,
                workers=PACK_THREADS,
            )
            # The new messages are serialised on a helper while this thread copies the input
            # (mostly file I/O, which releases the GIL).
            # The robot's tree on a second helper (its kernels release the GIL).
            helper = (
                ThreadPoolExecutor(2, thread_name_prefix="cs-annotate") if PACK_THREADS else None
            )
            try:
                prep = None
                if helper is not None:
                    part = helper.submit(_prepare_tf, encoding, tf, only) if tf else None
                    prep = helper.submit(
                        _prepare, encoding, t, wr, frame, evs, tf, marker_geometry, only, part
                    )
                for storage, p in sources:
                    if storage is Storage.MCAP and drop:  # message by message, leaving ours
                        _copy_mcap_remap(p, w, notes, set(drop), set(metadata or ()))
                    elif storage is Storage.MCAP:
                        _copy_mcap(p, w, notes)
                    elif storage is Storage.SQLITE:
                        _copy_sqlite(p, w, comp, notes)
                    else:
                        _copy_ros1(p, w, notes)
                new = (
                    prep.result()
                    if prep is not None
                    else _prepare(encoding, t, wr, frame, evs, tf, marker_geometry, only)
                )
                if new.tf is not None:
                    notes.extend(new.tf.notes)
                _add_new_channels(w, encoding, new)
                for name, data in (metadata or {}).items():
                    w.add_metadata(name, {str(k): str(v) for k, v in data.items()})
                w.finish()
            finally:
                w.close()
                if helper is not None:
                    helper.shutdown(wait=True, cancel_futures=True)
    except CollisionSensingError:  # atomic_write has removed the partial output
        raise
    except Exception as err:  # sqlite3 / rosbags / struct errors while copying the input
        raise LogReadError(
            f"Could not copy {input_path} into {target}: {type(err).__name__}: {brief(err)}."
        ) from err
    for note in notes:
        warnings.warn(note, AnnotationWarning, stacklevel=2)
    return target
