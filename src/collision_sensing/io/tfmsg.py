"""tf2_msgs/msg/TFMessage in bulk, as CDR or ROS 1 bytes, for the annotated MCAP's /tf and
/tf_static; and the frames an input's own /tf and /tf_static already carry.

A /tf message holds every movable joint's transform at one stamp; the frame names fix its byte
layout, so N messages are one (N, size) block stamped from a template (as `rosmsg` does for the
wrench), with no loop over messages.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from ..core.tftree import RobotTf
from . import rosmsg
from .scan import Storage

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"

#: The QoS that rosbag2 records for a latched (transient-local) /tf_static, in the
#: `offered_qos_profiles` channel metadata: `ros2 bag play` then republishes it latched.
TF_STATIC_QOS = """\
- history: 3
  depth: 0
  reliability: 1
  durability: 1
  deadline:
    sec: 2147483647
    nsec: 4294967295
  lifespan:
    sec: 2147483647
    nsec: 4294967295
  liveliness: 1
  liveliness_lease_duration:
    sec: 2147483647
    nsec: 4294967295
  avoid_ros_namespace_conventions: false
"""
#: ... and the volatile, reliable QoS of /tf.
TF_QOS = TF_STATIC_QOS.replace("durability: 1", "durability: 2")


@lru_cache(maxsize=64)
def tf_layout(edges: tuple[tuple[str, str], ...], encoding: str) -> rosmsg.Layout:
    """Layout of a TFMessage with these (parent, child) transforms, in "cdr" or "ros1"; fields
    sec{k}, nsec{k} (seq{k} in ROS 1) and tr{k} (translation xyz, rotation xyzw: 7 float64)."""
    b = rosmsg._Builder(encoding)
    b.u32(len(edges))
    for k, (parent, child) in enumerate(edges):
        if encoding == "ros1":
            b.var(f"seq{k}", "<u4", 1)
            b.var(f"sec{k}", "<u4", 1)
        else:
            b.var(f"sec{k}", "<i4", 1)
        b.var(f"nsec{k}", "<u4", 1)
        b.string(parent)
        b.string(child)
        b.var(f"tr{k}", "<f8", 7)
    return b.finish()


def serialize_tf(
    t_ns: np.ndarray,
    edges: tuple[tuple[str, str], ...],
    translation: np.ndarray,
    rotation: np.ndarray,
    encoding: str,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) ns, (N, J, 3) m, (N, J, 4) xyzw -> (N, size) uint8 TFMessage payloads (into `out`
    when given), every transform of a message stamped with its t_ns."""
    layout = tf_layout(edges, encoding)
    t = np.asarray(t_ns, np.int64)
    n = t.shape[0]
    block = np.empty((n, layout.size), np.uint8) if out is None else out
    block[:] = layout.template
    sec, nsec = rosmsg.split_stamps(t)
    values = np.concatenate(
        [np.asarray(translation, np.float64), np.asarray(rotation, np.float64)], axis=2
    )
    for k in range(len(edges)):
        rosmsg._put(block, layout, f"sec{k}", sec)
        rosmsg._put(block, layout, f"nsec{k}", nsec)
        rosmsg._put(block, layout, f"tr{k}", values[:, k])
    return block


def static_bytes(tf: RobotTf, t_ns: int, encoding: str) -> bytes:
    """The one latched /tf_static message: every fixed joint's transform, stamped t_ns."""
    edges = tuple((p, c) for p, c, _t, _r in tf.static)
    tr = np.array([[t for _p, _c, t, _r in tf.static]]).reshape(1, len(edges), 3)
    rot = np.array([[r for _p, _c, _t, r in tf.static]]).reshape(1, len(edges), 4)
    return serialize_tf(np.array([t_ns]), edges, tr, rot, encoding)[0].tobytes()


def tf_edges(tf: RobotTf) -> tuple[tuple[str, str], ...]:
    """(parent, child) of the moving transforms, in message order."""
    return tuple(zip(tf.parent, tf.child, strict=True))


# --------------------------------------------------------------------------- the input's tree

#: How much of an input's /tf is read to learn its frames (from its first message on), ns.
INPUT_TF_SPAN_NS = 2_000_000_000


def _children(msgs: list[Any]) -> set[str]:
    out = set()
    for m in msgs:
        for tr in getattr(m, "transforms", []):
            out.add(str(tr.child_frame_id).lstrip("/"))
    return out


def input_tf_frames(fmt: str, sources: list[tuple[str, Any]]) -> tuple[bool, set[str]]:
    """Whether the input has its own /tf or /tf_static, and the child frames they carry: all of
    /tf_static, and /tf over its first INPUT_TF_SPAN_NS (every publisher of a moving frame
    sends it at its rate, so each shows up there)."""
    from pathlib import Path

    mcaps = [Path(p) for kind, p in sources if kind is Storage.MCAP]
    if mcaps and len(mcaps) == len(sources):
        return _mcap_tf_frames(mcaps)
    return _rosbags_tf_frames(fmt, sources)


def _mcap_tf_frames(paths: list[Any]) -> tuple[bool, set[str]]:
    from mcap.reader import make_reader

    found = False
    msgs: list[Any] = []
    for path in paths:
        with open(path, "rb") as f:
            try:
                reader = make_reader(f)
                summary = reader.get_summary()
            except Exception:  # no usable summary: read nothing (the copy reports damage)
                continue
            if summary is None:
                continue
            chans = [c for c in summary.channels.values() if c.topic in (TOPIC_TF, TOPIC_TF_STATIC)]
            if not chans:
                continue
            found = True
            starts: dict[str, int] = {}
            for c in chans:
                for _s, ch, m in reader.iter_messages(topics=[c.topic], log_time_order=False):
                    if ch.topic == TOPIC_TF:
                        t0 = starts.setdefault(ch.topic, m.log_time)
                        if m.log_time - t0 > INPUT_TF_SPAN_NS:
                            break
                    msgs.append(_decode(m.data, ch.message_encoding))
    return found, _children(msgs)


def _decode(data: bytes, encoding: str) -> Any:
    from .writer import _store  # a typestore that knows TFMessage in ROS 1 too

    store = _store("ros1" if encoding == "ros1" else "cdr")
    try:
        if encoding == "ros1":
            return store.deserialize_ros1(bytes(data), TF_MESSAGE)
        return store.deserialize_cdr(bytes(data), TF_MESSAGE)
    except Exception:
        return None


def _rosbags_tf_frames(fmt: str, sources: list[tuple[str, Any]]) -> tuple[bool, set[str]]:
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    paths = sorted({Path(p) if kind is not Storage.SQLITE else Path(p).parent for kind, p in sources})
    msgs: list[Any] = []
    try:
        with AnyReader(paths) as r:
            conns = [c for c in r.connections if c.topic in (TOPIC_TF, TOPIC_TF_STATIC)]
            if not conns:
                return False, set()
            for c in conns:
                t0 = None
                for _conn, t, data in r.messages([c]):
                    if c.topic == TOPIC_TF:
                        t0 = t if t0 is None else t0
                        if t - t0 > INPUT_TF_SPAN_NS:
                            break
                    try:
                        msgs.append(r.deserialize(data, c.msgtype))
                    except Exception:
                        continue
    except Exception:
        return False, set()
    return True, _children(msgs)
