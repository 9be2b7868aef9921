"""Shared helpers for the io tests: the third-party data folder, message sets with known arrays,
and writers that use the ecosystem's own libraries (rosbags, mcap) rather than ours."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class MsgSet:
    """Messages to write and the arrays a reader must return for them.

    ft: (t_ns, log_ns, frame, wrench(6)); joints/currents: (t_ns, log_ns, names, pos, vel, eff).
    """

    ft: list[tuple[int, int, str, list[float]]] = field(default_factory=list)
    joints: list[tuple[int, int, list[str], list[float], list[float], list[float]]] = field(
        default_factory=list
    )
    currents: list[tuple[int, int, list[str], list[float], list[float], list[float]]] = field(
        default_factory=list
    )
    urdf: str | None = "<robot name='r'/>"

    def expected_joints(self, which: str = "joints") -> dict[str, Any]:
        """Union of names in first-seen order; NaN where a message lacks a joint or a field."""
        msgs = getattr(self, which)
        names: list[str] = []
        for m in msgs:
            for n in m[2]:
                if n not in names:
                    names.append(n)
        col = {n: i for i, n in enumerate(names)}
        out: dict[str, Any] = {"t": np.array([m[0] for m in msgs], np.int64), "names": tuple(names)}
        for k, key in ((3, "position"), (4, "velocity"), (5, "effort")):
            if not any(len(m[k]) for m in msgs):
                out[key] = None
                continue
            arr = np.full((len(msgs), len(names)), np.nan)
            for i, m in enumerate(msgs):
                for n, v in zip(m[2], m[k], strict=False):
                    arr[i, col[n]] = v
            out[key] = arr
        return out


def make_msgset(
    seed: int = 0,
    seconds: float = 2.0,
    *,
    shuffle_names: bool = False,
    extra_joint_every: int = 0,
    varying_frames: bool = False,
    drop_velocity_every: int = 0,
    currents: bool = True,
) -> MsgSet:
    """Async channels: F/T ~1 kHz, joints ~250 Hz, currents ~100 Hz, each with jitter and a
    receive delay (log time = stamp + delay), so readers must use header stamps."""
    rng = np.random.default_rng(seed)
    base = 1_700_000_000_123_456_789
    ms = MsgSet()
    joints = [f"joint_{i}" for i in range(1, 7)]

    def stamps(rate: float, offset_ns: int) -> np.ndarray:
        n = int(seconds * rate)
        t = base + offset_ns + (np.arange(n) * 1e9 / rate).astype(np.int64)
        t += rng.integers(-int(0.05e9 / rate), int(0.05e9 / rate), n)
        return t

    for i, t in enumerate(stamps(1000.0, 0).tolist()):
        frame = "ft_sensor" if not varying_frames or i % 3 else "ft_link_b"
        ms.ft.append((t, t + int(rng.integers(1e4, 1e6)), frame, rng.normal(0, 10, 6).tolist()))
    for i, t in enumerate(stamps(250.0, 1_300_000).tolist()):
        names = list(joints)
        if shuffle_names:
            rng.shuffle(names)
        if extra_joint_every and i % extra_joint_every == 0:
            names.insert(int(rng.integers(0, len(names) + 1)), "gripper_finger")
        n = len(names)
        pos = rng.normal(0, 1, n).tolist()
        vel = (
            []
            if drop_velocity_every and i % drop_velocity_every == 0
            else rng.normal(0, 1, n).tolist()
        )
        eff = rng.normal(0, 5, n).tolist()
        ms.joints.append((t, t + int(rng.integers(1e4, 1e6)), names, pos, vel, eff))
    if currents:
        for t in stamps(100.0, 700_000).tolist():
            ms.currents.append((t, t + 1000, joints[:4], [], [], rng.normal(0, 2, 4).tolist()))
    return ms


# --------------------------------------------------------------------------- rosbags writers


def _ros_objects(store: Any, ms: MsgSet, ros1: bool) -> list[tuple[str, str, int, Any]]:
    T = store.types["builtin_interfaces/msg/Time"]
    H = store.types["std_msgs/msg/Header"]
    V = store.types["geometry_msgs/msg/Vector3"]
    W = store.types["geometry_msgs/msg/Wrench"]
    WS = store.types["geometry_msgs/msg/WrenchStamped"]
    JS = store.types["sensor_msgs/msg/JointState"]
    S = store.types["std_msgs/msg/String"]

    def header(t: int, frame: str, seq: int) -> Any:
        kw = {"seq": seq} if ros1 else {}
        return H(**kw, stamp=T(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000), frame_id=frame)

    out: list[tuple[str, str, int, Any]] = []
    if ms.urdf is not None:
        t0 = min(m[0] for m in ms.ft)
        out.append(("/robot_description", "std_msgs/msg/String", t0 - 1, S(data=ms.urdf)))
    for i, (t, log, frame, w) in enumerate(ms.ft):
        msg = WS(
            header=header(t, frame, i),
            wrench=W(force=V(x=w[0], y=w[1], z=w[2]), torque=V(x=w[3], y=w[4], z=w[5])),
        )
        out.append(("/ft_sensor", "geometry_msgs/msg/WrenchStamped", log, msg))
    for topic, msgs in (("/joint_states", ms.joints), ("/motor_currents", ms.currents)):
        for i, (t, log, names, pos, vel, eff) in enumerate(msgs):
            msg = JS(
                header=header(t, "", i),
                name=list(names),
                position=np.asarray(pos, float),
                velocity=np.asarray(vel, float),
                effort=np.asarray(eff, float),
            )
            out.append((topic, "sensor_msgs/msg/JointState", log, msg))
    out.sort(key=lambda x: x[2])
    return out


def write_rosbags(path: Path, kind: str, ms: MsgSet) -> Path:
    """kind: "ros2-sqlite", "ros2-mcap" (rosbags' rosbag2 writer) or "ros1" (rosbag1 writer)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    ros1 = kind == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    items = _ros_objects(store, ms, ros1)
    if ros1:
        writer: Any = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        conns: dict[str, Any] = {}
        for topic, typ, log, msg in items:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=store)
            data = store.serialize_ros1(msg, typ) if ros1 else store.serialize_cdr(msg, typ)
            writer.write(conns[topic], log, data)
    return path


def write_mcap_lib(path: Path, ms: MsgSet, *, chunk_size: int = 4096) -> Path:
    """The same messages through the `mcap` library's ROS 2 writer (its own CDR encoder)."""
    from mcap_ros2.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)

    def schema(w: Writer, typ: str) -> Any:
        return w.register_msgdef(typ, store.generate_msgdef(typ, ros_version=2)[0])

    def stamp(t: int) -> dict[str, int]:
        return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}

    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        s_w, s_j, s_s = (
            schema(w, t)
            for t in (
                "geometry_msgs/msg/WrenchStamped",
                "sensor_msgs/msg/JointState",
                "std_msgs/msg/String",
            )
        )
        items: list[tuple[int, str, Any, dict[str, Any]]] = []
        if ms.urdf is not None:
            items.append(
                (min(m[0] for m in ms.ft) - 1, "/robot_description", s_s, {"data": ms.urdf})
            )
        for t, log, frame, wr in ms.ft:
            xyz = ("x", "y", "z")
            items.append(
                (
                    log,
                    "/ft_sensor",
                    s_w,
                    {
                        "header": {"stamp": stamp(t), "frame_id": frame},
                        "wrench": {
                            "force": dict(zip(xyz, wr[:3], strict=True)),
                            "torque": dict(zip(xyz, wr[3:], strict=True)),
                        },
                    },
                )
            )
        for topic, msgs in (("/joint_states", ms.joints), ("/motor_currents", ms.currents)):
            for t, log, names, pos, vel, eff in msgs:
                items.append(
                    (
                        log,
                        topic,
                        s_j,
                        {
                            "header": {"stamp": stamp(t), "frame_id": ""},
                            "name": names,
                            "position": pos,
                            "velocity": vel,
                            "effort": eff,
                        },
                    )
                )
        items.sort(key=lambda x: x[0])
        for log, topic, sch, msg in items:
            w.write_message(topic, sch, msg, log_time=log, publish_time=log)
        w.finish()
    return path
