"""What a log's channels are (`ChannelInfo`) and which of them fill the roles of CONTRACT.md."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from . import rosmsg
from .logwrite import DEFAULT_TOPICS

ROLE_TYPES: dict[str, str] = {
    "ft": rosmsg.WRENCH,
    "joints": rosmsg.JOINT_STATE,
    "currents": rosmsg.JOINT_STATE,
    "robot_description": rosmsg.STRING,
}


@dataclass
class ChannelInfo:
    """One topic of a log: type, encodings, message count and log-time span (int ns)."""

    topic: str
    msgtype: str
    encoding: str
    schema_encoding: str = ""
    count: int = 0
    t_first_ns: int | None = None
    t_last_ns: int | None = None
    ids: set[int] = field(default_factory=set)

    @property
    def ros_type(self) -> str:
        """The type as `pkg/msg/Name` (ROS 1 names normalised)."""
        return rosmsg.normalize_msgtype(self.msgtype) if self.msgtype else ""

    @property
    def span_s(self) -> float:
        if self.t_first_ns is None or self.t_last_ns is None:
            return 0.0
        return (self.t_last_ns - self.t_first_ns) * 1e-9

    @property
    def rate_hz(self) -> float | None:
        """Mean message rate over the span, or None with fewer than two messages."""
        if self.count < 2 or self.span_s <= 0:
            return None
        return (self.count - 1) / self.span_s

    def note_times(self, count: int, t_min: int, t_max: int) -> None:
        if count <= 0:
            return
        self.count += count
        self.t_first_ns = t_min if self.t_first_ns is None else min(self.t_first_ns, t_min)
        self.t_last_ns = t_max if self.t_last_ns is None else max(self.t_last_ns, t_max)


def merge_channels(infos: Iterable[ChannelInfo]) -> list[ChannelInfo]:
    """One entry per (topic, type, encoding), counts and spans combined, first seen first."""
    out: dict[tuple[str, str, str], ChannelInfo] = {}
    for c in infos:
        key = (c.topic, c.ros_type, c.encoding)
        if key not in out:
            out[key] = ChannelInfo(c.topic, c.msgtype, c.encoding, c.schema_encoding)
        m = out[key]
        m.ids |= c.ids
        if c.count and c.t_first_ns is not None and c.t_last_ns is not None:
            m.note_times(c.count, c.t_first_ns, c.t_last_ns)
        elif c.count:
            m.count += c.count
    return list(out.values())


def _decodable(c: ChannelInfo) -> bool:
    return c.encoding in ("cdr", "ros1")


def resolve_roles(
    channels: Iterable[ChannelInfo], overrides: Mapping[str, str | None] | None = None
) -> dict[str, str | None]:
    """role -> topic per CONTRACT.md: a flag, else the default topic, else the only channel of the
        type (currents: the only JointState topic with "current" in its name; the robot description:
        only a String topic named like one; the joints never a channel named like currents, so
    that one channel never fills two roles). None where nothing fits. A flag naming an absent topic
        resolves to that topic anyway: the caller reports it.
    """
    chans = [c for c in channels if _decodable(c)]
    overrides = overrides or {}
    out: dict[str, str | None] = {}
    for role, msgtype in ROLE_TYPES.items():
        flag = overrides.get(role)
        if flag:
            out[role] = flag
            continue
        of_type = [c for c in chans if c.ros_type == msgtype]
        topics = list(dict.fromkeys(c.topic for c in of_type))
        default = DEFAULT_TOPICS[role]
        if default in topics:
            out[role] = default
            continue
        if role == "currents":
            cands = [t for t in topics if "current" in t.lower()]
        elif role == "joints":
            # A currents channel is never taken for the joints as well (one channel, one role).
            taken = {DEFAULT_TOPICS["currents"]} | {t for t in topics if "current" in t.lower()}
            taken.add(overrides.get("currents") or "")
            cands = [t for t in topics if t not in taken]
        elif role == "robot_description":
            cands = [t for t in topics if t.rstrip("/").endswith("robot_description")]
        else:
            cands = topics
        out[role] = cands[0] if len(cands) == 1 else None
    if (
        out["currents"] is not None
        and out["currents"] == out["joints"]
        and not overrides.get("currents")
    ):
        out["currents"] = None  # --joint-topic named the currents channel: it is the joints'
    return out


def shared_roles(roles: Mapping[str, str | None]) -> str | None:
    """The first channel that fills two roles (given so by two flags), else None."""
    seen: dict[str, str] = {}
    for role, topic in roles.items():
        if topic and topic in seen:
            return topic
        if topic:
            seen[topic] = role
    return None
