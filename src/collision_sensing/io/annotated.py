"""Reading back what `writer.write_annotated` added to an annotated MCAP: which of the tool's own
channels it has, and its events (from /collision/events), for `cs info`."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.types import Event
from . import tfmsg
from .rosmsg import WRENCH as WRENCH_TYPE
from .writer import EVENT_TYPE, TOPIC_EVENTS, TOPIC_MARKERS, TOPIC_WRENCH, _store

#: The channels the annotated MCAP adds (the /tf pair only when the input had no tree).
TOOL_TOPICS = (TOPIC_WRENCH, TOPIC_EVENTS, TOPIC_MARKERS, tfmsg.TOPIC_TF_STATIC, tfmsg.TOPIC_TF)


@dataclass(frozen=True)
class Annotation:
    """The tool's channels found in a file (topic -> message count) and its events; t0_ns: the
    first F/T sample's stamp (the first /collision/external_wrench message's), the time origin
    of `cs localize`'s table, or None."""

    channels: dict[str, int]
    events: list[Event]
    t0_ns: int | None = None


def _ns(t: Any) -> int:
    return int(t.sec) * 1_000_000_000 + int(getattr(t, "nanosec", getattr(t, "nsec", 0)))


def _event(m: Any) -> Event:
    def v(x: Any) -> tuple[float, float, float]:
        return (float(x.x), float(x.y), float(x.z))

    return Event(
        event=int(m.event), log=str(m.log), t_onset_ns=_ns(m.t_onset), t_end_ns=_ns(m.t_end),
        t_peak_ns=_ns(m.t_peak), link=str(m.link), frame=str(m.frame), point=v(m.point),
        force=v(m.force), normal=v(m.normal), link_point=v(m.link_point),
        point_std_mm=float(m.point_std_mm), ambiguous=bool(m.ambiguous),
        direction_std_deg=float(m.direction_std_deg), candidates=tuple(m.candidates),
    )  # fmt: skip


def read_annotation(path: str | os.PathLike[str]) -> Annotation | None:
    """The tool's channels and events in an MCAP written by `write_annotated`; None when the
    file is not one (not an MCAP, or without /collision/events)."""
    from mcap.reader import make_reader

    p = Path(path)
    if not p.is_file():
        return None
    with open(p, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            return None
        f.seek(0)
        try:
            reader = make_reader(f)
            summ = reader.get_summary()
        except Exception:
            return None
        if summ is None:
            return None
        counts = summ.statistics.channel_message_counts if summ.statistics else {}
        found: dict[str, int] = {}
        for c in summ.channels.values():
            ours = c.topic.startswith("/collision/") or c.metadata.get("callerid") == "/cs"
            if c.topic in TOOL_TOPICS and ours:
                found[c.topic] = found.get(c.topic, 0) + int(counts.get(c.id, 0))
        if TOPIC_EVENTS not in found:
            return None
        events = []
        for _s, ch, m in reader.iter_messages(topics=[TOPIC_EVENTS]):
            enc = "ros1" if ch.message_encoding == "ros1" else "cdr"
            store = _store(enc)
            de = store.deserialize_ros1 if enc == "ros1" else store.deserialize_cdr
            events.append(_event(de(m.data, EVENT_TYPE)))
        t0_ns = None
        for _s, ch, m in reader.iter_messages(topics=[TOPIC_WRENCH], log_time_order=True):
            enc = "ros1" if ch.message_encoding == "ros1" else "cdr"
            store = _store(enc)
            de = store.deserialize_ros1 if enc == "ros1" else store.deserialize_cdr
            t0_ns = _ns(de(m.data, WRENCH_TYPE).header.stamp)
            break
    return Annotation(found, events, t0_ns)
