"""The annotated MCAP: read back by rosbags' AnyReader and by mcap's reader, it holds every input
message byte-for-byte, the attachments and metadata, plus the new channels with the values written.
Also the events and per-sample CSVs round trip exactly."""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
import pytest
from iohelpers import make_msgset, write_mcap_lib, write_rosbags

from collision_sensing.core.types import EVENT_COLUMNS, SAMPLE_COLUMNS, Event
from collision_sensing.errors import OutputError
from collision_sensing.io import (
    inspect_log,
    open_log,
    read_events_csv,
    read_samples_csv,
    write_annotated,
    write_events_csv,
    write_log,
    write_samples_csv,
)
from collision_sensing.io import rosmsg as R
from collision_sensing.io.writer import EVENT_TYPE, TOPIC_EVENTS, TOPIC_MARKERS, TOPIC_WRENCH


def _events(t_ns: np.ndarray) -> list[Event]:
    out = []
    for i in range(3):
        out.append(
            Event(
                event=i + 1,
                log="run_7",
                t_onset_ns=int(t_ns[100 * i + 10]),
                t_end_ns=int(t_ns[100 * i + 60]),
                t_peak_ns=int(t_ns[100 * i + 25]),
                link=f"link_{i + 2}",
                frame="ft_sensor",
                point=(0.1 * i, -0.2, 0.3 + i / 7),
                force=(1.5, -2.25, 3.0 + i),
                normal=(0.0, 0.6, 0.8),
                link_point=(0.01, 0.02, 0.03 * i),
                point_std_mm=4.5 + i,
                ambiguous=bool(i % 2),
                direction_std_deg=2.5,
                candidates=("link_3", "link_4") if i % 2 else (),
            )
        )
    return out


def _mcap_messages(path: Path) -> dict[str, list[tuple[int, int, int, bytes]]]:
    """topic -> [(log_time, publish_time, sequence, data)] read with the mcap library (no index)."""
    from mcap.reader import make_reader

    out: dict[str, list] = collections.defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _s, ch, m in reader.iter_messages(log_time_order=False):
            out[ch.topic].append((m.log_time, m.publish_time, m.sequence, bytes(m.data)))
    return out


def _rosbags_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = collections.defaultdict(list)
    with AnyReader([path]) as r:
        for conn, t, raw in r.messages():
            out[conn.topic].append((t, bytes(raw)))
    return out


def _check_new_channels(
    out_path: Path, t: np.ndarray, ext: np.ndarray, events: list[Event], encoding: str
) -> None:
    from mcap.reader import make_reader

    store = R.typestore(encoding)
    from collision_sensing.io.writer import _store

    store = _store(encoding)
    de = store.deserialize_ros1 if encoding == "ros1" else store.deserialize_cdr
    with open(out_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        chans = {c.topic: c for c in summary.channels.values()}
        schemas = summary.schemas
        ev_schema = schemas[chans[TOPIC_EVENTS].schema_id]
        assert ev_schema.name == (
            EVENT_TYPE if encoding == "cdr" else "collision_sensing/CollisionEvent"
        )
        assert ev_schema.encoding == ("ros2msg" if encoding == "cdr" else "ros1msg")
        assert b"float64 point_std_mm" in ev_schema.data
        assert b"MSG: geometry_msgs/Point" in ev_schema.data
        msgs = _mcap_messages(out_path)
    wr = msgs[TOPIC_WRENCH]
    assert [m[0] for m in wr] == t.tolist()
    dec = [de(m[3], R.WRENCH) for m in wr]
    got = np.array(
        [
            [
                d.wrench.force.x,
                d.wrench.force.y,
                d.wrench.force.z,
                d.wrench.torque.x,
                d.wrench.torque.y,
                d.wrench.torque.z,
            ]
            for d in dec
        ]
    )
    np.testing.assert_array_equal(got, ext)
    assert {d.header.frame_id for d in dec} == {"ft_sensor"}
    evs = [de(m[3], EVENT_TYPE) for m in msgs[TOPIC_EVENTS]]
    assert len(evs) == len(events)
    for msg, ev in zip(evs, events, strict=True):
        assert msg.event == ev.event
        assert msg.link == ev.link
        assert msg.log == ev.log
        assert msg.t_peak.sec * 10**9 + msg.t_peak.nanosec == ev.t_peak_ns
        assert msg.t_onset.sec * 10**9 + msg.t_onset.nanosec == ev.t_onset_ns
        assert (msg.point.x, msg.point.y, msg.point.z) == ev.point
        assert (msg.force.x, msg.force.y, msg.force.z) == ev.force
        assert msg.force_norm == pytest.approx(ev.force_norm, rel=1e-15)
        assert (msg.link_point.x, msg.link_point.y, msg.link_point.z) == ev.link_point
        assert msg.ambiguous == ev.ambiguous
        assert tuple(msg.candidates) == ev.candidates
        assert msg.point_std_mm == ev.point_std_mm
    marks = [de(m[3], "visualization_msgs/msg/MarkerArray") for m in msgs[TOPIC_MARKERS]]
    adds = [ma for ma in marks if ma.markers[0].action == 0]
    assert len(adds) == len(events) and len(marks) == 2 * len(events)  # an ADD and a DELETE
    for ma, ev in zip(adds, events, strict=True):
        sphere, arrow, text = ma.markers
        assert (sphere.type, arrow.type, text.type) == (2, 0, 9)
        assert sphere.header.frame_id == "ft_sensor"  # no tree given: the sensor frame
        assert sphere.header.stamp.sec * 10**9 + sphere.header.stamp.nanosec == ev.t_onset_ns
        p = sphere.pose.position
        assert (p.x, p.y, p.z) == ev.point
        head = arrow.points[1]
        tail = arrow.points[0]
        assert (head.x, head.y, head.z) == ev.point
        d = np.array([head.x - tail.x, head.y - tail.y, head.z - tail.z])
        f = np.array(ev.force)
        np.testing.assert_allclose(d / np.linalg.norm(d), f / np.linalg.norm(f), atol=1e-12)
        assert ev.link in text.text


def _annotate(
    inp: Path, tmp: Path, n: int | None = None
) -> tuple[Path, np.ndarray, np.ndarray, list[Event]]:
    rec = open_log(inp)
    rng = np.random.default_rng(11)
    ext = rng.normal(size=rec.wrench.shape)
    events = _events(rec.ft_t_ns)
    out = tmp / "out" / "annotated.mcap"
    assert (
        write_annotated(
            inp, out, ext_t_ns=rec.ft_t_ns, ext_wrench=ext, frame="ft_sensor", events=events
        )
        == out
    )
    assert [p.name for p in out.parent.iterdir()] == ["annotated.mcap"]  # temp file renamed away
    return out, rec.ft_t_ns, ext, events


def test_annotated_mcap_copies_every_record(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer

    ms = make_msgset(seed=4, shuffle_names=True)
    src = write_mcap_lib(tmp_path / "in.mcap", ms, chunk_size=8192)
    # Add an attachment, metadata and a channel with metadata and an odd encoding via the library.
    with_extras = tmp_path / "in2.mcap"
    with open(src, "rb") as f, open(with_extras, "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(g, chunk_size=8192)
        w.start(profile="ros2", library="test")
        for s in summary.schemas.values():
            w.register_schema(s.name, s.encoding, s.data)
        for c in summary.channels.values():
            w.register_channel(
                c.topic,
                c.message_encoding,
                c.schema_id,
                {"k": c.topic, "note": "x"},
            )
        js = w.register_schema("Blob", "jsonschema", b"{}")
        cj = w.register_channel("/json", "json", js, {"x": "y"})
        for _s, c, m in reader.iter_messages(log_time_order=False):
            w.add_message(c.id, m.log_time, m.data, m.publish_time, m.sequence)
        for i in range(5):
            w.add_message(cj, 1_700_000_000_123_456_789 + i, b'{"i": %d}' % i, 0, i)
        w.add_attachment(1, 2, "calib.yaml", "text/yaml", b"a: 1\n")
        w.add_metadata("robot", {"serial": "A-17"})
        w.finish()
    out, t, ext, events = _annotate(with_extras, tmp_path)
    before, after = _mcap_messages(with_extras), _mcap_messages(out)
    for topic, msgs in before.items():
        assert after[topic] == msgs, topic  # byte-for-byte, times and sequence too
    assert set(after) == set(before) | {TOPIC_WRENCH, TOPIC_EVENTS, TOPIC_MARKERS}
    with open(with_extras, "rb") as f, open(out, "rb") as g:
        a, b = make_reader(f), make_reader(g)
        sa, sb = a.get_summary(), b.get_summary()
        ca = {
            c.topic: (c.message_encoding, c.metadata, sa.schemas[c.schema_id])
            for c in sa.channels.values()
        }
        cb = {
            c.topic: (c.message_encoding, c.metadata, sb.schemas[c.schema_id])
            for c in sb.channels.values()
        }
        for topic, (enc, meta, sch) in ca.items():
            assert cb[topic][:2] == (enc, meta)
            assert (cb[topic][2].name, cb[topic][2].encoding, cb[topic][2].data) == (
                sch.name,
                sch.encoding,
                sch.data,
            )
        atts = [
            (x.name, x.media_type, x.data, x.log_time, x.create_time) for x in b.iter_attachments()
        ]
        assert atts == [("calib.yaml", "text/yaml", b"a: 1\n", 2, 1)]
        assert [(m.name, m.metadata) for m in b.iter_metadata()] == [("robot", {"serial": "A-17"})]
        assert sb.statistics.message_count == sa.statistics.message_count + len(t) + 3 * len(events)
    # rosbags cannot open an MCAP with a jsonschema channel at all (KeyError on the encoding), so
    # its read-back uses the annotated copy of the plain ROS 2 input.
    out_plain = write_annotated(
        src, tmp_path / "plain.mcap", ext_t_ns=t, ext_wrench=ext, frame="ft_sensor", events=events
    )
    rb_in, rb_out = _rosbags_messages(src), _rosbags_messages(out_plain)
    assert set(rb_out) == set(rb_in) | {TOPIC_WRENCH, TOPIC_EVENTS, TOPIC_MARKERS}
    for topic, msgs in rb_in.items():
        assert rb_out[topic] == msgs
    _check_new_channels(out, t, ext, events, "cdr")
    # And we read our own output: same recording as the input.
    rec_in, rec_out = open_log(with_extras), open_log(out)
    np.testing.assert_array_equal(rec_in.wrench, rec_out.wrench)
    np.testing.assert_array_equal(rec_in.joint_position, rec_out.joint_position)


def test_annotated_from_our_chunked_log(tmp_path: Path) -> None:
    n = 4000
    rng = np.random.default_rng(0)
    t = 10**9 + np.arange(n, dtype=np.int64) * 10**6
    src = write_log(
        tmp_path / "in.mcap",
        "mcap",
        ft_t_ns=t,
        wrench=rng.normal(size=(n, 6)),
        ft_frame="ft_sensor",
        joint_t_ns=t + 7,
        joint_names=list("abcdef"),
        joint_position=rng.normal(size=(n, 6)),
        urdf="<robot/>",
        chunk_size=16 * 1024,
    )
    out, t_out, ext, events = _annotate(src, tmp_path)
    before, after = _mcap_messages(src), _mcap_messages(out)
    for topic, msgs in before.items():
        assert after[topic] == msgs
    assert _rosbags_messages(out)["/ft_sensor"] == _rosbags_messages(src)["/ft_sensor"]
    _check_new_channels(out, t_out, ext, events, "cdr")
    # rosbags decodes the new channels from the definitions embedded in the file alone.
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as r:
        conns = [c for c in r.connections if c.topic.startswith("/collision/")]
        got = collections.defaultdict(list)
        for conn, _t, raw in r.messages(conns):
            got[conn.topic].append(r.deserialize(raw, conn.msgtype))
    assert [m.link for m in got[TOPIC_EVENTS]] == [e.link for e in events]
    assert [
        m.markers[0].pose.position.z for m in got[TOPIC_MARKERS] if m.markers[0].action == 0
    ] == [e.point[2] for e in events]
    np.testing.assert_array_equal([m.wrench.torque.y for m in got[TOPIC_WRENCH]], ext[:, 4])


@pytest.mark.parametrize("kind", ["ros2-sqlite", "ros2-mcap"])
def test_annotated_from_ros2_bags(tmp_path: Path, kind: str) -> None:
    ms = make_msgset(seed=9, extra_joint_every=4)
    bag = write_rosbags(tmp_path / "bag", kind, ms)
    out, t, ext, events = _annotate(bag, tmp_path)
    before, after = _rosbags_messages(bag), _rosbags_messages(out)
    for topic, msgs in before.items():
        assert after[topic] == msgs, topic
    mc = _mcap_messages(out)
    for topic, msgs in before.items():
        assert [(m[0], m[3]) for m in mc[topic]] == msgs
    _check_new_channels(out, t, ext, events, "cdr")


def test_annotated_from_ros1_bag_keeps_ros1_encoding(tmp_path: Path) -> None:
    """ROS 1 input: copied messages and the new channels are in ROS 1 encoding (ros1 profile),
    so the copied bytes stay unchanged. rosbags' AnyReader reads only ros2-profile MCAP, so the
    read-back here is the mcap library plus rosbags' ROS 1 deserialiser."""
    from mcap.reader import make_reader
    from rosbags.rosbag1 import Reader

    ms = make_msgset(seed=2, shuffle_names=True)
    bag = write_rosbags(tmp_path / "x.bag", "ros1", ms)
    out, t, ext, events = _annotate(bag, tmp_path)
    with Reader(bag) as r:
        before = collections.defaultdict(list)
        for conn, ts, raw in r.messages():
            before[conn.topic].append((ts, bytes(raw)))
    after = _mcap_messages(out)
    for topic, msgs in before.items():
        assert [(m[0], m[3]) for m in after[topic]] == msgs, topic
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros1"
        summary = reader.get_summary()
        assert {c.message_encoding for c in summary.channels.values()} == {"ros1"}
        ft = next(c for c in summary.channels.values() if c.topic == "/ft_sensor")
        assert summary.schemas[ft.schema_id].name == "geometry_msgs/WrenchStamped"
    _check_new_channels(out, t, ext, events, "ros1")
    rec = open_log(out)  # and we read the ROS 1 MCAP back
    np.testing.assert_array_equal(rec.wrench, np.array([m[3] for m in ms.ft]))


def test_annotated_refuses_to_overwrite_input(tmp_path: Path) -> None:
    n = 10
    t = np.arange(n, dtype=np.int64)
    src = write_log(
        tmp_path / "in.mcap",
        "mcap",
        ft_t_ns=t,
        wrench=np.zeros((n, 6)),
        ft_frame="s",
        joint_t_ns=t,
        joint_names=["a"],
        joint_position=np.zeros((n, 1)),
    )
    data = src.read_bytes()
    with pytest.raises(OutputError, match="Refusing to overwrite the input"):
        write_annotated(src, src, ext_t_ns=t, ext_wrench=np.zeros((n, 6)), frame="s", events=[])
    assert src.read_bytes() == data


def test_annotated_from_truncated_input_warns_and_is_valid(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    n = 4000
    t = 10**9 + np.arange(n, dtype=np.int64) * 10**6
    full = write_log(
        tmp_path / "in.mcap",
        "mcap",
        ft_t_ns=t,
        wrench=np.ones((n, 6)),
        ft_frame="s",
        joint_t_ns=t,
        joint_names=["a"],
        joint_position=np.zeros((n, 1)),
        chunk_size=16 * 1024,
    )
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    with pytest.warns(UserWarning, match="cut off"):
        rec = open_log(cut)
    with pytest.warns(UserWarning, match="cut off"):
        out = write_annotated(
            cut,
            tmp_path / "o.mcap",
            ext_t_ns=rec.ft_t_ns,
            ext_wrench=np.zeros((rec.n_ft, 6)),
            frame="s",
            events=[],
        )
    with open(out, "rb") as f:
        counts = make_reader(f).get_summary().statistics.channel_message_counts
    assert sorted(counts.values())[-1] == rec.n_ft


# --------------------------------------------------------------------------- CSVs


def test_events_csv_round_trip_is_exact(tmp_path: Path) -> None:
    t = np.array([1_700_000_000_123_456_789 + k * 1_000_003 for k in range(400)], np.int64)
    events = _events(t)
    events.append(
        Event(
            event=9,
            log="l,with comma",
            t_onset_ns=-1,
            t_end_ns=0,
            t_peak_ns=5,
            link="",
            frame="f",
            point=(np.nan, 1e-300, -0.0),
            force=(1 / 3, 2.0, 3.0),
            normal=(0.0, 0.0, 1.0),
            link_point=(0.1, 0.2, 0.3),
            point_std_mm=np.nan,
            ambiguous=False,
        )
    )
    p = write_events_csv(tmp_path / "ev.csv", events)
    header = p.read_text().splitlines()[0].split(",")
    assert tuple(header[: len(EVENT_COLUMNS)]) == EVENT_COLUMNS
    assert "1700000000.148456864" in p.read_text()  # 9 decimals from the int ns
    back = read_events_csv(p)
    assert len(back) == len(events)
    for a, b in zip(back, events, strict=True):
        assert (a.t_onset_ns, a.t_end_ns, a.t_peak_ns) == (b.t_onset_ns, b.t_end_ns, b.t_peak_ns)
        assert a.log == b.log
        assert a.link == b.link
        assert a.ambiguous == b.ambiguous
        np.testing.assert_array_equal(a.point, b.point)
        np.testing.assert_array_equal(a.force, b.force)
        np.testing.assert_array_equal(a.link_point, b.link_point)
        assert a.candidates == b.candidates
    # Seconds as floats agree with sec + nanosec * 1e-9 to float precision.
    row = p.read_text().splitlines()[1].split(",")
    assert float(row[EVENT_COLUMNS.index("t_peak")]) == pytest.approx(
        events[0].t_peak_ns * 1e-9, abs=1e-6
    )


def test_samples_csv_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    n = 500
    t = 3_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    contact = np.zeros(n, bool)
    contact[100:180] = True
    pt = np.where(contact[:, None], rng.normal(size=(n, 3)), np.nan)
    fo = np.where(contact[:, None], rng.normal(size=(n, 3)), np.nan)
    links = np.where(contact, "link_4", "")
    wr, ex = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    p = write_samples_csv(
        tmp_path / "s.csv",
        t_ns=t,
        wrench=wr,
        ext_wrench=ex,
        contact=contact,
        link=links,
        point=pt,
        force=fo,
    )
    lines = p.read_text().splitlines()
    assert tuple(lines[0].split(",")) == SAMPLE_COLUMNS
    assert lines[1].endswith(",0" + "," * 7)  # empty localisation fields out of contact
    back = read_samples_csv(p)
    np.testing.assert_array_equal(back["t_ns"], t)
    np.testing.assert_array_equal(back["fx"], wr[:, 0])
    np.testing.assert_array_equal(back["ext_tz"], ex[:, 5])
    np.testing.assert_array_equal(back["contact"], contact)
    np.testing.assert_array_equal(back["point_y"], pt[:, 1])
    assert list(back["link"][98:102]) == ["", "", "link_4", "link_4"]


def test_samples_csv_in_pieces_equals_one_piece(tmp_path: Path, monkeypatch) -> None:
    """Rows are formatted a piece at a time; the slow path (NaN values, negative stamps) lands on
    the right rows across piece boundaries."""
    from collision_sensing.io import tables

    rng = np.random.default_rng(9)
    n = 53
    t = np.arange(n, dtype=np.int64) * 1_000_000 - 5_000_000  # the first five stamps negative
    contact = np.zeros(n, bool)
    contact[6:30] = True
    wr, ex = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    wr[[13, 14, 41], 2] = np.nan
    pt = np.where(contact[:, None], rng.normal(size=(n, 3)), np.nan)
    pt[20, 1] = np.nan  # in contact, one coordinate missing
    fo = np.where(contact[:, None], rng.normal(size=(n, 3)), np.nan)
    kw = {
        "t_ns": t,
        "wrench": wr,
        "ext_wrench": ex,
        "contact": contact,
        "link": np.where(contact, "link_2", ""),
        "point": pt,
        "force": fo,
    }
    whole = write_samples_csv(tmp_path / "whole.csv", **kw).read_bytes()
    monkeypatch.setattr(tables, "SAMPLE_ROWS_PER_PIECE", 7)
    assert write_samples_csv(tmp_path / "pieces.csv", **kw).read_bytes() == whole
    lines = whole.decode().splitlines()
    assert len(lines) == n + 1 and lines[14 + 1].split(",")[3] == ""  # NaN as an empty field
    assert lines[1].startswith("-0.005")


def test_annotated_copy_of_every_conformance_file(third_party: Path, tmp_path: Path) -> None:
    """Every MCAP variant (chunked or not, with or without indexes, summary, repeated records):
    the copy yields the same messages, attachments and metadata as the .json says the input
    holds, plus the new channels."""
    import json

    from mcap.reader import make_reader

    files = sorted((third_party / "mcap-conformance").glob("*.mcap"))
    for p in files:
        recs = json.loads(p.with_suffix(".json").read_text())["records"]
        want_msgs = sorted(
            (int(f["log_time"]), bytes(int(x) for x in f["data"]))
            for r in recs
            if r["type"] == "Message"
            for f in [dict(r["fields"])]
        )
        want_att = sorted(dict(r["fields"])["name"] for r in recs if r["type"] == "Attachment")
        want_meta = sorted(dict(r["fields"])["name"] for r in recs if r["type"] == "Metadata")
        out = write_annotated(
            p,
            tmp_path / "o.mcap",
            ext_t_ns=np.array([5, 6]),
            ext_wrench=np.zeros((2, 6)),
            frame="s",
            events=[],
        )
        with open(out, "rb") as f:
            reader = make_reader(f)
            got = sorted(
                (m.log_time, bytes(m.data))
                for _s, c, m in reader.iter_messages(log_time_order=False)
                if not c.topic.startswith("/collision/")
            )
            assert got == want_msgs, p.name
            assert sorted(a.name for a in reader.iter_attachments()) == want_att, p.name
            assert sorted(m.name for m in reader.iter_metadata()) == want_meta, p.name
            counts = reader.get_summary().statistics.channel_message_counts
        ids = {c.topic: c for c in inspect_log(out).channels}
        assert ids["/collision/external_wrench"].count == 2, p.name
        assert sum(counts.values()) == len(want_msgs) + 2, p.name
