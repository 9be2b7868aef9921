"""Robust reading: undecodable neighbours, cut-off or damaged logs, errors naming what is there."""

from __future__ import annotations

import re
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.errors import LogReadError, MissingChannelError
from collision_sensing.io import inspect_log, list_channels, open_log, write_log
from collision_sensing.io import rosmsg as R
from collision_sensing.io.open import LogWarning


def _arrays(n: int = 4000, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    t = 2_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    return {
        "ft_t_ns": t,
        "wrench": rng.normal(size=(n, 6)),
        "ft_frame": "ft_sensor",
        "joint_t_ns": t + 500_000,
        "joint_names": ["a", "b", "c"],
        "joint_position": rng.normal(size=(n, 3)),
    }


def test_undecodable_schemas_on_other_channels_do_not_stop_us(tmp_path: Path) -> None:
    from mcap.writer import Writer

    kw = _arrays(300)
    store = R.typestore("cdr")
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2000)
        w.start(profile="ros2", library="test")
        ids = {}
        for typ in (R.WRENCH, R.JOINT_STATE):
            ids[typ] = w.register_schema(
                typ, "ros2msg", store.generate_msgdef(typ, ros_version=2)[0].encode()
            )
        odd = [
            ("/json", "json", w.register_schema("Thing", "jsonschema", b'{"type":"object"}')),
            ("/proto", "protobuf", w.register_schema("pkg.Msg", "protobuf", b"\x0a\x0bgarbage")),
            (
                "/bad_def",
                "cdr",
                w.register_schema("pkg/msg/Bad", "ros2msg", b"this is ### not a msg"),
            ),
            (
                "/old_ros1",
                "ros1",
                w.register_schema("pkg/Old", "ros1msg", b"Header header\nfloat32[3 x\n"),
            ),
            (
                "/srv_event",
                "cdr",
                w.register_schema(
                    "std_srvs/srv/Trigger_Event", "ros2msg", b"service_msgs/ServiceEventInfo info\n"
                ),
            ),
            ("/no_schema", "cdr", 0),
        ]
        ch_ft = w.register_channel("/ft_sensor", "cdr", ids[R.WRENCH])
        ch_j = w.register_channel("/joint_states", "cdr", ids[R.JOINT_STATE])
        odd_ch = [w.register_channel(t, enc, sid) for t, enc, sid in odd]
        ft = R.serialize_wrench(kw["ft_t_ns"], kw["wrench"], "ft_sensor", "cdr")
        js = R.serialize_joint_state(
            kw["joint_t_ns"], kw["joint_names"], kw["joint_position"], None, None, "cdr"
        )
        rng = np.random.default_rng(5)
        for i, t in enumerate(kw["ft_t_ns"].tolist()):
            w.add_message(ch_ft, t, ft[i].tobytes(), t)
            w.add_message(ch_j, t + 500_000, js[i].tobytes(), t)
            w.add_message(odd_ch[i % len(odd_ch)], t, rng.bytes(int(rng.integers(0, 40))), t)
        w.finish()
    rec = open_log(path)
    np.testing.assert_array_equal(rec.wrench, kw["wrench"])
    np.testing.assert_array_equal(rec.joint_position, kw["joint_position"])
    topics = {c.topic: c for c in list_channels(path)}
    assert set(topics) == {"/ft_sensor", "/joint_states", *(o[0] for o in odd)}
    assert topics["/json"].encoding == "json"
    assert topics["/proto"].count == 50


def test_bad_messages_in_the_ft_channel_are_dropped_with_a_note(tmp_path: Path) -> None:
    from mcap.writer import Writer

    kw = _arrays(200)
    store = R.typestore("cdr")
    path = tmp_path / "bad.mcap"
    ft = R.serialize_wrench(kw["ft_t_ns"], kw["wrench"], "ft_sensor", "cdr")
    js = R.serialize_joint_state(
        kw["joint_t_ns"], ["a", "b", "c"], kw["joint_position"], None, None, "cdr"
    )
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        s1 = w.register_schema(
            R.WRENCH, "ros2msg", store.generate_msgdef(R.WRENCH, ros_version=2)[0].encode()
        )
        s2 = w.register_schema(R.JOINT_STATE, "ros2msg", b"")
        c1, c2 = (
            w.register_channel("/ft_sensor", "cdr", s1),
            w.register_channel("/joint_states", "cdr", s2),
        )
        for i, t in enumerate(kw["ft_t_ns"].tolist()):
            w.add_message(c1, t, ft[i].tobytes() if i % 50 != 7 else b"\x00\x01\x00\x00\x01", t)
            w.add_message(c2, t, js[i].tobytes(), t)
        w.finish()
    with pytest.warns(LogWarning, match="4 message"):
        rec = open_log(path)
    keep = np.arange(200) % 50 != 7
    np.testing.assert_array_equal(rec.ft_t_ns, kw["ft_t_ns"][keep])
    np.testing.assert_array_equal(rec.wrench, kw["wrench"][keep])


def _stream_count(path: Path, topic: str) -> int:
    """Messages of `topic` the mcap library's stream reader yields before the damage."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    ids, n = set(), 0
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Channel) and rec.topic == topic:
                    ids.add(rec.id)
                elif isinstance(rec, Message) and rec.channel_id in ids:
                    n += 1
        except Exception:  # the library stops at the damage, as we should
            pass
    return n


@pytest.mark.parametrize("fraction", [0.37, 0.5, 0.81])
def test_truncated_mcap_is_read_to_its_last_complete_chunk(tmp_path: Path, fraction: float) -> None:
    kw = _arrays(6000)
    full = write_log(tmp_path / "full.mcap", "mcap", chunk_size=32 * 1024, **kw)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.warns(LogWarning, match=r"cut off after byte \d+ of \d+: read \d+ complete chunk"):
        rec = open_log(cut)
    k = _stream_count(cut, "/ft_sensor")
    assert 0 < k < 6000
    assert rec.n_ft == k
    np.testing.assert_array_equal(rec.ft_t_ns, kw["ft_t_ns"][:k])
    np.testing.assert_array_equal(rec.wrench, kw["wrench"][:k])
    kj = _stream_count(cut, "/joint_states")
    np.testing.assert_array_equal(rec.joint_position, kw["joint_position"][:kj])
    # the note says how much of the log's time was read (issue 19: not a share of the bytes)
    note = next(n for n in rec.notes if "cut off" in n)
    m = re.search(r"the first (\d+\.\d) s of messages \(t = ([\d.]+) to ([\d.]+) s\)", note)
    assert m, note
    t0 = min(rec.ft_t_ns[0], rec.joint_t_ns[0]) * 1e-9
    t1 = max(rec.ft_t_ns[-1], rec.joint_t_ns[-1]) * 1e-9
    assert abs(float(m.group(2)) - t0) < 1e-3 and abs(float(m.group(3)) - t1) < 1e-3, note
    assert abs(float(m.group(1)) - (t1 - t0)) <= 0.051, note
    # The listing reports the same damage and the counts that were usable.
    info = inspect_log(cut)
    assert {c.topic: c.count for c in info.channels}["/ft_sensor"] == k
    assert info.notes


def test_truncated_inside_message_indexes_keeps_that_chunk(tmp_path: Path) -> None:
    kw = _arrays(3000)
    full = write_log(tmp_path / "full.mcap", "mcap", chunk_size=16 * 1024, **kw)
    data = full.read_bytes()
    # Find the first chunk and its message indexes; cut in the middle of the second index.
    pos, recs = 8, []
    while pos < len(data):
        op, ln = struct.unpack_from("<BQ", data, pos)
        recs.append((op, pos, ln))
        pos += 9 + ln
        if op == 0x0F:
            break
    first_chunk = next(i for i, r in enumerate(recs) if r[0] == 0x06)
    mi = [r for r in recs[first_chunk + 1 :] if r[0] == 0x07]
    op, at, ln = mi[1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: at + 9 + ln // 2])
    with pytest.warns(LogWarning, match="cut off"):
        rec = open_log(cut)
    k = _stream_count(cut, "/ft_sensor")
    assert rec.n_ft == k > 0
    np.testing.assert_array_equal(rec.ft_t_ns, kw["ft_t_ns"][:k])


def test_corrupt_chunk_in_the_middle_stops_there_with_a_warning(tmp_path: Path) -> None:
    kw = _arrays(6000)
    full = write_log(tmp_path / "full.mcap", "mcap", chunk_size=32 * 1024, **kw)
    data = bytearray(full.read_bytes())
    chunks = []
    pos = 8
    while True:
        op, ln = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            chunks.append((pos, ln))
        if op == 0x0F:
            break
        pos += 9 + ln
    at, ln = chunks[len(chunks) // 2]
    mid = at + 9 + ln // 2
    data[mid : mid + 64] = bytes(64)  # zero a stretch of compressed data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.warns(LogWarning):
        rec = open_log(bad)
    assert any(
        re.search(r"chunk at byte \d+ (does not decompress|fails its size/CRC)", n)
        for n in rec.notes
    )
    assert any("is damaged after byte" in n for n in rec.notes)
    assert 0 < rec.n_ft < 6000
    np.testing.assert_array_equal(rec.ft_t_ns, kw["ft_t_ns"][: rec.n_ft])


@pytest.mark.parametrize("compression", ["lz4", "bz2", "none"])
def test_truncated_ros1_bag_is_read_to_its_last_complete_chunk(
    tmp_path: Path, compression: str
) -> None:
    from rosbags.rosbag1 import Reader

    kw = _arrays(6000)
    full = write_log(tmp_path / "x.bag", "ros1", chunk_size=40_000, compression=compression, **kw)
    np.testing.assert_array_equal(open_log(full).wrench, kw["wrench"])  # the whole bag first
    size = full.stat().st_size
    cut_at = int(size * 0.6)
    with Reader(full) as r:  # truth from the intact bag's own index
        ft = next(c.id for c in r.connections if c.topic == "/ft_sensor")
        whole = [
            ci
            for ci in r.chunk_infos
            if r.chunks[ci.pos].datapos + r.chunks[ci.pos].datasize <= cut_at
        ]
        k = sum(ci.connection_counts.get(ft, 0) for ci in whole)
    assert 0 < k < 6000
    cut = tmp_path / "cut.bag"
    cut.write_bytes(full.read_bytes()[:cut_at])
    with pytest.warns(LogWarning, match=r"cut off after byte \d+ of \d+: read \d+ complete chunk"):
        rec = open_log(cut)
    np.testing.assert_array_equal(rec.ft_t_ns, kw["ft_t_ns"][:k])
    np.testing.assert_array_equal(rec.wrench, kw["wrench"][:k])


def test_unindexed_ros1_bag_is_streamed(tmp_path: Path) -> None:
    """A bag whose writer never wrote the index (index_pos = 0): read by streaming, with a note."""
    kw = _arrays(3000)
    full = write_log(tmp_path / "x.bag", "ros1", chunk_size=40_000, **kw)
    data = bytearray(full.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    index_pos = struct.unpack_from("<Q", data, at)[0]
    data[at : at + 8] = bytes(8)
    unindexed = tmp_path / "unindexed.bag"
    unindexed.write_bytes(bytes(data[:index_pos]))
    with pytest.warns(LogWarning, match="no index section"):
        rec = open_log(unindexed)
    np.testing.assert_array_equal(rec.wrench, kw["wrench"])
    np.testing.assert_array_equal(rec.joint_position, kw["joint_position"])


def test_no_ft_channel_names_what_the_log_has(tmp_path: Path) -> None:
    kw = _arrays(100)
    p = write_log(tmp_path / "x.mcap", "mcap", **kw, topics={"ft": "/wrench_a"})
    # One WrenchStamped on a non-default topic: found by type.
    assert open_log(p).topics["ft"] == "/wrench_a"
    p2 = tmp_path / "two.mcap"
    _two_wrench_log(p2, kw)
    with pytest.raises(
        MissingChannelError,
        match=r"no WrenchStamped channel \(F/T sensor\) in .*two\.mcap; "
        r"it has: .*/wrench_a \(geometry_msgs/msg/WrenchStamped\).*/wrench_b.*; pass --ft-topic",
    ):
        open_log(p2)
    assert open_log(p2, ft_topic="/wrench_b").topics["ft"] == "/wrench_b"
    with pytest.raises(
        MissingChannelError, match=r"no channel /nope in .*; it has: .*check --ft-topic"
    ):
        open_log(p2, ft_topic="/nope")
    with pytest.raises(
        MissingChannelError, match=r"/joint_states .* is sensor_msgs/msg/JointState, not"
    ):
        open_log(p2, ft_topic="/joint_states")


def _two_wrench_log(path: Path, kw: dict) -> None:
    from mcap.writer import Writer

    store = R.typestore("cdr")
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="t")
        s1 = w.register_schema(
            R.WRENCH, "ros2msg", store.generate_msgdef(R.WRENCH, ros_version=2)[0].encode()
        )
        s2 = w.register_schema(R.JOINT_STATE, "ros2msg", b"")
        ca, cb = (
            w.register_channel("/wrench_a", "cdr", s1),
            w.register_channel("/wrench_b", "cdr", s1),
        )
        cj = w.register_channel("/joint_states", "cdr", s2)
        ft = R.serialize_wrench(kw["ft_t_ns"], kw["wrench"], "s", "cdr")
        js = R.serialize_joint_state(
            kw["joint_t_ns"], kw["joint_names"], kw["joint_position"], None, None, "cdr"
        )
        for i, t in enumerate(kw["ft_t_ns"].tolist()):
            for c in (ca, cb):
                w.add_message(c, t, ft[i].tobytes(), t)
            w.add_message(cj, t, js[i].tobytes(), t)
        w.finish()


def test_role_resolution_by_type_and_name(tmp_path: Path) -> None:
    kw = _arrays(200)
    rng = np.random.default_rng(2)
    p = write_log(
        tmp_path / "x.mcap",
        "mcap",
        **kw,
        current_t_ns=kw["ft_t_ns"][::4],
        current_names=["a"],
        current=rng.normal(size=(50, 1)),
        topics={"ft": "/arm/wrench", "joints": "/arm/joints", "currents": "/arm/motor_current"},
    )
    rec = open_log(p)
    assert rec.topics == {
        "ft": "/arm/wrench",
        "joints": "/arm/joints",
        "currents": "/arm/motor_current",
    }
    assert rec.current.shape == (50, 1)
    assert rec.urdf is None


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda d: d / "nope.mcap", r"nope\.mcap does not exist"),
        (lambda d: (d / "e.mcap", (d / "e.mcap").write_bytes(b""))[0], r"e\.mcap is empty"),
        (
            lambda d: (d / "t.txt", (d / "t.txt").write_text("hello\n"))[0],
            r"t\.txt is not a log cs",
        ),
        (
            lambda d: (d / "dir", (d / "dir").mkdir())[0],
            r"dir is a directory without metadata\.yaml",
        ),
    ],
)
def test_unusable_inputs_give_one_line_errors(tmp_path: Path, make, match: str) -> None:
    path = make(tmp_path)
    with pytest.raises(LogReadError, match=match) as err:
        open_log(path)
    assert "\n" not in str(err.value)


def test_ros2_bag_with_missing_storage_file(tmp_path: Path) -> None:
    bag = write_log(tmp_path / "bag", "ros2", **_arrays(100))
    for db in bag.glob("*.db3"):
        db.unlink()
    with pytest.raises(LogReadError, match="missing"):
        open_log(bag)


def test_bare_db3_and_metadata_path(tmp_path: Path) -> None:
    kw = _arrays(300)
    bag = write_log(tmp_path / "bag", "ros2", **kw)
    db = next(bag.glob("*.db3"))
    bare = tmp_path / "bare.db3"
    shutil.copy(db, bare)
    for target in (bare, bag / "metadata.yaml"):
        rec = open_log(target)
        np.testing.assert_array_equal(rec.wrench, kw["wrench"])


def test_cut_inside_the_first_chunk_warns_then_names_what_is_missing(tmp_path: Path) -> None:
    from iohelpers import make_msgset, write_mcap_lib

    # The mcap library writes channel records inside chunks: cut in the first one, nothing is left.
    src = write_mcap_lib(tmp_path / "x.mcap", make_msgset(seed=1), chunk_size=1 << 20)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[:2000])
    with (
        pytest.warns(LogWarning, match=r"cut off after byte \d+ .*0 complete chunk"),
        pytest.raises(MissingChannelError, match=r"no WrenchStamped channel .*it has: no channels"),
    ):
        open_log(cut)
