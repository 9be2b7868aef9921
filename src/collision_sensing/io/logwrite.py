"""Write a robot log (F/T, joints, currents, URDF) as MCAP, a ROS 2 bag or a ROS 1 bag, fast.

Payloads are laid out in bulk with numpy (`rosmsg`); message times are the header stamps. MCAP and
ROS 1 files are laid out chunk by chunk with numpy too (`mcap_raw`, `ros1_write`); a ROS 2 sqlite3
bag goes through rosbags' writer (one insert per message: the slow format to write). The file is
written beside its target under a temporary name and renamed into place when complete.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import OutputError
from . import rosmsg
from .atomic import atomic_directory, atomic_write
from .mcap_raw import McapWriter, Messages

#: Default topic per role (CONTRACT.md).
DEFAULT_TOPICS: dict[str, str] = {
    "ft": "/ft_sensor",
    "joints": "/joint_states",
    "currents": "/motor_currents",
    "robot_description": "/robot_description",
}

FORMATS = ("mcap", "ros2", "ros1")


def _as_2d(name: str, arr: np.ndarray | None, rows: int, cols: int) -> np.ndarray | None:
    if arr is None:
        return None
    out = np.asarray(arr, np.float64)
    if out.shape != (rows, cols):
        raise ValueError(f"{name} must have shape ({rows}, {cols}), got {out.shape}")
    return out


def write_log(
    path: str | os.PathLike[str],
    fmt: str,
    *,
    ft_t_ns: np.ndarray,
    wrench: np.ndarray,
    ft_frame: str,
    joint_t_ns: np.ndarray,
    joint_names: Sequence[str],
    joint_position: np.ndarray,
    joint_velocity: np.ndarray | None = None,
    joint_effort: np.ndarray | None = None,
    current_t_ns: np.ndarray | None = None,
    current_names: Sequence[str] = (),
    current: np.ndarray | None = None,
    urdf: str | None = None,
    topics: Mapping[str, str] | None = None,
    chunk_size: int = 1 << 20,
    compression: str = "zstd",
) -> Path:
    """Write a log at `path` in `fmt` ("mcap", "ros2" = ROS 2 sqlite3 bag directory, "ros1").

    ft_t_ns (T,) int64 ns, wrench (T, 6) N and N m in `ft_frame`; joint_t_ns (Tj,), joint_names
    (n,), joint_position (Tj, n) rad, joint_velocity / joint_effort (Tj, n) or None (empty arrays
    in the messages); current_t_ns (Tc,), current_names (m,), current (Tc, m) A written as the
    `effort` of a JointState; urdf written once on /robot_description at the first stamp.
    topics overrides the default topic per role ("ft", "joints", "currents",
    "robot_description"). chunk_size and compression ("zstd", "lz4", "none") apply to MCAP; a ROS 1
    bag takes chunk_size and "lz4" or "bz2" (anything else: uncompressed chunks); a ROS 2 sqlite3
    bag ignores both.
    Returns the path written.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown log format {fmt!r}; use one of {', '.join(FORMATS)}")
    topic = {**DEFAULT_TOPICS, **(topics or {})}
    enc = "ros1" if fmt == "ros1" else "cdr"
    ft_t = np.asarray(ft_t_ns, np.int64).reshape(-1)
    j_t = np.asarray(joint_t_ns, np.int64).reshape(-1)
    names = tuple(joint_names)
    w = _as_2d("wrench", wrench, len(ft_t), 6)
    pos = _as_2d("joint_position", joint_position, len(j_t), len(names))
    vel = _as_2d("joint_velocity", joint_velocity, len(j_t), len(names))
    eff = _as_2d("joint_effort", joint_effort, len(j_t), len(names))
    assert w is not None
    assert pos is not None

    # (topic, msgtype, log times, payload block or list of bytes)
    streams: list[tuple[str, str, np.ndarray, np.ndarray | list[bytes]]] = []
    t_first = int(min(ft_t.min(initial=2**62), j_t.min(initial=2**62)))
    if urdf is not None:
        t0 = t_first if t_first < 2**62 else 0
        streams.append(
            (
                topic["robot_description"],
                rosmsg.STRING,
                np.array([t0], np.int64),
                [rosmsg.serialize_string(urdf, enc)],
            )
        )
    streams.append(
        (topic["ft"], rosmsg.WRENCH, ft_t, rosmsg.serialize_wrench(ft_t, w, ft_frame, enc))
    )
    streams.append(
        (
            topic["joints"],
            rosmsg.JOINT_STATE,
            j_t,
            rosmsg.serialize_joint_state(j_t, names, pos, vel, eff, enc),
        )
    )
    if current_t_ns is not None and current is not None:
        c_t = np.asarray(current_t_ns, np.int64).reshape(-1)
        c_names = tuple(current_names)
        cur = _as_2d("current", current, len(c_t), len(c_names))
        assert cur is not None
        streams.append(
            (
                topic["currents"],
                rosmsg.JOINT_STATE,
                c_t,
                rosmsg.serialize_joint_state(c_t, c_names, None, None, cur, enc),
            )
        )

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        if fmt == "mcap":
            _write_mcap(target, streams, chunk_size, compression)
        elif fmt == "ros1":
            _write_ros1(target, streams, chunk_size, compression)
        else:
            _write_ros2(target, streams)
    except OSError as err:
        raise OutputError(f"Could not write {target}: {err}.") from err
    return target


def _write_mcap(
    target: Path,
    streams: list[tuple[str, str, np.ndarray, np.ndarray | list[bytes]]],
    chunk_size: int,
    compression: str,
) -> None:
    store = rosmsg.typestore("cdr")
    with atomic_write(target, "wb") as f:
        out = McapWriter(f, profile="ros2", chunk_size=chunk_size, compression=compression)
        schema_ids: dict[str, int] = {}
        groups = []
        for topic, msgtype, t, payload in streams:
            if msgtype not in schema_ids:
                text = store.generate_msgdef(msgtype, ros_version=2)[0]
                schema_ids[msgtype] = out.add_schema(msgtype, "ros2msg", text.encode())
            cid = out.add_channel(topic, "cdr", schema_ids[msgtype])
            groups.append(Messages(cid, t, payload))
        out.write_messages(groups)
        out.finish()


def _write_ros1(
    target: Path,
    streams: list[tuple[str, str, np.ndarray, np.ndarray | list[bytes]]],
    chunk_size: int,
    compression: str,
) -> None:
    from . import ros1_write

    store = rosmsg.typestore("ros1")
    conns = []
    for i, (topic, msgtype, _t, _p) in enumerate(streams):
        text, md5 = store.generate_msgdef(msgtype, ros_version=1)
        conns.append(ros1_write.Connection(i, topic, msgtype.replace("/msg/", "/"), md5, text))
    with atomic_write(target, "w+b") as f:
        ros1_write.write_bag(
            f, conns, [(s[2], s[3]) for s in streams], chunk_size=chunk_size,
            compression=compression if compression in ("lz4", "bz2") else "none",
        )  # fmt: skip


def _write_ros2(
    target: Path, streams: list[tuple[str, str, np.ndarray, np.ndarray | list[bytes]]]
) -> None:
    from rosbags.rosbag2 import Writer

    with atomic_directory(target) as inner:  # named as the target: rosbags names the .db3 after it
        store = rosmsg.typestore("cdr")
        # Merge by time so a player sees the messages in order.
        t_all = np.concatenate([s[2] for s in streams])
        src = np.concatenate([np.full(len(s[2]), i) for i, s in enumerate(streams)])
        row = np.concatenate([np.arange(len(s[2])) for s in streams])
        order = np.argsort(t_all, kind="stable")
        with Writer(inner, version=9) as writer:
            conns = [writer.add_connection(s[0], s[1], typestore=store) for s in streams]
            payloads = [s[3] for s in streams]
            rows = zip(src[order].tolist(), row[order].tolist(), t_all[order].tolist(), strict=True)
            cursor = getattr(getattr(writer, "storage", None), "cursor", None)
            if cursor is not None and isinstance(getattr(writer, "counts", None), dict):
                # One executemany instead of a Python-level insert per message; the writer's own
                # counters are kept right, so its metadata.yaml is as if it wrote them.
                def records() -> Iterator[tuple[int, int, bytes]]:
                    for i, r, t in rows:
                        p = payloads[i][r]
                        yield conns[i].id, t, p if isinstance(p, bytes) else p.tobytes()

                cursor.executemany(
                    "INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)", records()
                )
                for c, s in zip(conns, streams, strict=True):
                    writer.counts[c.id] += len(s[2])
                if len(t_all):
                    writer.min_timestamp = min(writer.min_timestamp, int(t_all.min()))
                    writer.max_timestamp = max(writer.max_timestamp, int(t_all.max()))
            else:
                for i, r, t in rows:
                    p = payloads[i][r]
                    writer.write(conns[i], t, p if isinstance(p, bytes) else p.tobytes())
