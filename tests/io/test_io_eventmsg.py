"""The annotated MCAP's hand-written messages and embedded schema texts against rosbags: the
CollisionEvent and MarkerArray bytes of `eventmsg` equal rosbags' build + serialise for varied
events in CDR and ROS 1, they decode with rosbags and with mcap-ros2-support, and `msgdefs`
holds what rosbags generates for the three new channels.

Run as a script to regenerate src/collision_sensing/io/msgdefs.py after changing a definition.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.core.types import Event
from collision_sensing.io import eventmsg, markers, msgdefs, rosmsg
from collision_sensing.io.tfmsg import TF_MESSAGE
from collision_sensing.io.writer import (
    EVENT_TYPE,
    MARKER_ARRAY,
    _serialize,
    _store,
    event_message,
    marker_message,
)

TYPES = (rosmsg.WRENCH, EVENT_TYPE, MARKER_ARRAY, TF_MESSAGE)


def _random_events(n: int, seed: int) -> list[Event]:
    """Events with the awkward cases mixed in: zero, tiny, huge and non-finite forces, negative
    and large times, empty / long / non-ASCII strings, odd string lengths (CDR padding)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        force = rng.normal(0, 40, 3)
        k = i % 7
        if k == 1:
            force = np.zeros(3)
        elif k == 2:
            force = np.array([1e-300, 0.0, 0.0])
        elif k == 3:
            force = np.array([math.nan, 1.0, 2.0])
        elif k == 4:
            force = np.array([math.inf, 0.0, -3.0])
        t0 = int(rng.integers(-(2**40), 2**60)) if i % 5 else int(rng.integers(0, 10**9))
        dur = int(rng.integers(0, 10**9))
        names = ["", "a", "link_2", "ünïcode_link", "x" * int(rng.integers(1, 40))]
        cands = tuple(names[j] for j in rng.integers(0, len(names), int(rng.integers(0, 4))))
        out.append(
            Event(
                event=int(rng.integers(0, 2**30 - 1)),  # marker ids are int32
                log=names[i % len(names)],
                t_onset_ns=t0,
                t_end_ns=t0 + dur,
                t_peak_ns=t0 + int(rng.integers(-10, dur + 10)),
                link=names[(i + 2) % len(names)],
                frame=names[(i + 1) % len(names)],
                point=tuple(rng.normal(0, 0.5, 3)),
                force=tuple(force),
                normal=tuple(rng.normal(0, 1, 3)),
                link_point=tuple(rng.normal(0, 0.1, 3)),
                point_std_mm=float(rng.exponential(3.0)),
                ambiguous=bool(i % 2),
                direction_std_deg=float(rng.exponential(1.0)) if i % 3 else math.nan,
                candidates=cands,
            )
        )
    return out


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
def test_hand_written_bytes_equal_rosbags(encoding: str) -> None:
    store = _store(encoding)
    events = _random_events(60, seed=3)
    for ev in events:
        for frame in ("ft_sensor", "s"):
            ref = _serialize(store, event_message(store, ev, frame), EVENT_TYPE, encoding)
            assert eventmsg.event_bytes(ev, frame, encoding) == ref
            for delete in (False, True):
                specs = markers.marker_specs(
                    ev, frame, np.array(ev.point), np.array(ev.force), delete=delete
                )
                ref = _serialize(store, marker_message(store, specs), MARKER_ARRAY, encoding)
                assert markers.marker_array_bytes(specs, encoding) == ref
            # the writer's path, without the dicts, gives the same bytes
            p, f = np.array(ev.point), np.array(ev.force)
            (_t0, add), (_t1, rm) = markers.event_markers(ev, frame, p, f, encoding)
            assert add == markers.marker_array_bytes(
                markers.marker_specs(ev, frame, p, f), encoding
            )
            assert rm == markers.marker_array_bytes(
                markers.marker_specs(ev, frame, p, f, delete=True), encoding
            )


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
def test_bytes_decode_to_the_event(encoding: str) -> None:
    store = _store(encoding)
    de = store.deserialize_ros1 if encoding == "ros1" else store.deserialize_cdr
    for ev in _random_events(14, seed=5):
        msg = de(eventmsg.event_bytes(ev, "ft_sensor", encoding), EVENT_TYPE)
        assert msg.header.frame_id == (ev.frame or "ft_sensor")
        assert msg.t_onset.sec * 10**9 + msg.t_onset.nanosec == ev.t_onset_ns
        assert msg.t_peak.sec * 10**9 + msg.t_peak.nanosec == ev.t_peak_ns
        np.testing.assert_array_equal([msg.force.x, msg.force.y, msg.force.z], ev.force)
        assert tuple(msg.candidates) == ev.candidates
        assert msg.link == ev.link and msg.log == ev.log
        (t_add, add), (t_rm, rm) = markers.event_markers(
            ev, "link_x", np.array(ev.link_point), np.array(ev.force), encoding
        )
        sphere, arrow, text = de(add, MARKER_ARRAY).markers
        assert {m.id for m in (sphere, arrow, text)} == {ev.event}
        assert [m.ns for m in (sphere, arrow, text)] == [
            "collision/contact", "collision/force", "collision/label"
        ]  # fmt: skip
        assert (sphere.type, arrow.type, text.type) == (2, 0, 9)
        assert all(m.frame_locked and m.header.frame_id == "link_x" for m in (sphere, arrow, text))
        assert all(m.action == 0 for m in (sphere, arrow, text))
        assert t_add == ev.t_onset_ns
        life = arrow.lifetime.sec * 10**9 + arrow.lifetime.nanosec
        assert life == max(ev.t_end_ns - ev.t_onset_ns, 0) + markers.HOLD_NS == t_rm - t_add
        assert sphere.color.r == pytest.approx(markers.color(ev.event)[0], rel=1e-7)
        head = arrow.points[1]
        np.testing.assert_array_equal([head.x, head.y, head.z], ev.link_point)
        assert ev.link in text.text and f"{ev.force_norm:.1f} N" in text.text
        gone = de(rm, MARKER_ARRAY).markers
        assert [(m.ns, m.id, m.action) for m in gone] == [
            (m.ns, m.id, 2) for m in (sphere, arrow, text)
        ]


def test_cdr_bytes_decode_with_mcap_ros2_support() -> None:
    """An independent CDR decoder (mcap-ros2-support), given the embedded schema texts."""
    from mcap.records import Schema
    from mcap_ros2._dynamic import generate_dynamic

    for typename, make in (
        (EVENT_TYPE, eventmsg.event_bytes),
        (
            MARKER_ARRAY,
            lambda ev, fr, enc: markers.marker_array_bytes(
                markers.marker_specs(ev, fr, np.array(ev.point), np.array(ev.force)), enc
            ),
        ),
    ):
        text, _md5 = msgdefs.msgdef(typename, "cdr")
        schema = Schema(id=1, name=typename, encoding="ros2msg", data=text.encode())
        decode = generate_dynamic(schema.name, text)[typename]
        for ev in _random_events(14, seed=8):
            msg = decode(make(ev, "ft_sensor", "cdr"))
            if typename == EVENT_TYPE:
                assert msg.event == ev.event and msg.link == ev.link
                assert list(msg.candidates) == list(ev.candidates)
                assert msg.point_std_mm == ev.point_std_mm
                assert msg.t_end.sec * 10**9 + msg.t_end.nanosec == ev.t_end_ns
            else:
                sphere, arrow, text = msg.markers
                p = sphere.pose.position
                np.testing.assert_array_equal([p.x, p.y, p.z], ev.point)
                assert sphere.pose.orientation.w == 1.0
                assert len(arrow.points) == 2 and len(sphere.points) == 0
                assert arrow.ns == "collision/force" and text.text == markers.label(ev)


def _generated() -> dict[tuple[str, str], tuple[str, str]]:
    out = {}
    for encoding, version in (("cdr", 2), ("ros1", 1)):
        store = _store(encoding)
        for t in TYPES:
            text, md5 = store.generate_msgdef(t, ros_version=version)
            out[(t, encoding)] = (text, md5)
    return out


def test_embedded_schemas_are_what_rosbags_generates() -> None:
    assert _generated() == msgdefs.MSGDEFS, (
        "src/collision_sensing/io/msgdefs.py is stale: regenerate it with "
        "`PYTHONPATH=src python tests/io/test_io_eventmsg.py`."
    )


def _write_module(path: Path) -> None:
    lines = [
        '"""Schema texts (and ROS 1 md5 sums) of the annotated MCAP\'s three new channels, as',
        "rosbags generates them (`generate_msgdef`), so that writing needs no typestore. Generated",
        "by `PYTHONPATH=src python tests/io/test_io_eventmsg.py` (then `ruff format` it); a test",
        "checks it is current.",
        '"""',
        "",
        "from __future__ import annotations",
        "",
        "MSGDEFS: dict[tuple[str, str], tuple[str, str]] = {",
    ]
    for (t, enc), (text, md5) in _generated().items():
        lines.append(f"    ({t!r}, {enc!r}): (")
        for part in text.splitlines(keepends=True):
            lines.append(f"        {part!r}")
        lines.append(f"        , {md5!r},")
        lines.append("    ),")
    lines += [
        "}",
        "",
        "",
        "def msgdef(typename: str, encoding: str) -> tuple[str, str]:",
        '    """(schema text, md5) of a new channel\'s type, "cdr" (ros2msg) or "ros1" (ros1msg)."""',
        "    return MSGDEFS[(typename, encoding)]",
        "",
    ]
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    target = Path(__file__).resolve().parents[2] / "src/collision_sensing/io/msgdefs.py"
    _write_module(target)
    print(f"wrote {target}", file=sys.stderr)
