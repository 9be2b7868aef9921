"""Reads an annotated MCAP's /tf, /tf_static and markers back (with the mcap library and rosbags)
and composes the transforms as tf2 would, for the tests (not part of cs)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation


def matrix(tr: Any) -> np.ndarray:
    """4x4 from a geometry_msgs/Transform."""
    t, r = tr.translation, tr.rotation
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()
    out[:3, 3] = [t.x, t.y, t.z]
    return out


@dataclass
class Tree:
    """static: child -> (parent, T_parent_child); moving: child -> (parent, stamps (N,),
    T (N, 4, 4)); markers: (log_time, Marker) of /collision/markers; channels: topic -> count."""

    static: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    moving: dict[str, tuple[str, np.ndarray, np.ndarray]] = field(default_factory=dict)
    markers: list[tuple[int, Any]] = field(default_factory=list)
    events: list[Any] = field(default_factory=list)
    channels: dict[str, int] = field(default_factory=dict)

    @property
    def frames(self) -> set[str]:
        out = set(self.static) | set(self.moving)
        out |= {p for p, _ in self.static.values()} | {v[0] for v in self.moving.values()}
        return out

    def parent(self, child: str) -> str | None:
        if child in self.static:
            return self.static[child][0]
        if child in self.moving:
            return self.moving[child][0]
        return None

    def to_root(self, frame: str, t_ns: int) -> tuple[str, np.ndarray]:
        """(root, T_root_frame) at exactly stamp t_ns (a /tf message must carry that stamp)."""
        T = np.eye(4)
        seen = set()
        while (p := self.parent(frame)) is not None:
            assert frame not in seen, f"a loop in the tree at {frame}"
            seen.add(frame)
            if frame in self.static:
                step = self.static[frame][1]
            else:
                _p, stamps, Ts = self.moving[frame]
                k = int(np.searchsorted(stamps, t_ns))
                assert k < stamps.size and stamps[k] == t_ns, f"no /tf of {frame} at {t_ns}"
                step = Ts[k]
            T = step @ T
            frame = p
        return frame, T

    def between(self, target: str, frame: str, t_ns: int) -> np.ndarray:
        """T_target_frame at t_ns through the common root."""
        r1, T1 = self.to_root(target, t_ns)
        r2, T2 = self.to_root(frame, t_ns)
        assert r1 == r2, f"{target} and {frame} are not in one tree ({r1}, {r2})"
        return np.linalg.inv(T1) @ T2


def read_tree(path: Path) -> Tree:
    from mcap.reader import make_reader

    from collision_sensing.io.writer import _store

    tree = Tree()
    acc: dict[str, tuple[str, list[int], list[np.ndarray]]] = {}
    with open(path, "rb") as f:
        r = make_reader(f)
        summ = r.get_summary()
        assert summ is not None
        for c in summ.channels.values():
            tree.channels[c.topic] = tree.channels.get(c.topic, 0) + int(
                summ.statistics.channel_message_counts.get(c.id, 0)
            )
        for sch, ch, m in r.iter_messages(
            topics=["/tf", "/tf_static", "/collision/markers", "/collision/events"]
        ):
            enc = "ros1" if ch.message_encoding == "ros1" else "cdr"
            store = _store(enc)
            name = sch.name if "/msg/" in sch.name else sch.name.replace("/", "/msg/")
            de = store.deserialize_ros1 if enc == "ros1" else store.deserialize_cdr
            msg = de(m.data, name)
            if ch.topic == "/collision/markers":
                tree.markers += [(m.log_time, mk) for mk in msg.markers]
                continue
            if ch.topic == "/collision/events":
                tree.events.append(msg)
                continue
            for tr in msg.transforms:
                child, parent = tr.child_frame_id, tr.header.frame_id
                if ch.topic == "/tf_static":
                    assert child not in tree.static, f"{child} twice on /tf_static"
                    tree.static[child] = (parent, matrix(tr.transform))
                else:
                    t = tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec
                    p, ts, Ts = acc.setdefault(child, (parent, [], []))
                    assert p == parent, f"{child} has two parents"
                    ts.append(t)
                    Ts.append(matrix(tr.transform))
    for child, (p, ts, Ts) in acc.items():
        order = np.argsort(ts, kind="stable")
        tree.moving[child] = (p, np.asarray(ts, np.int64)[order], np.asarray(Ts)[order])
    assert not set(tree.static) & set(tree.moving), "a frame both static and moving"
    return tree
