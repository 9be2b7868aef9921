"""Round trips: logs written by rosbags, by mcap and by our write_log decode to exactly the arrays
written, in all three formats, with async rates, shuffled / extra joints and varying frame ids."""

from __future__ import annotations

import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from iohelpers import MsgSet, make_msgset, write_mcap_lib, write_rosbags

from collision_sensing.io import open_log, write_log
from collision_sensing.io import rosmsg as R
from collision_sensing.io.open import LogWarning


def _check(rec, ms: MsgSet) -> None:
    t = np.array([m[0] for m in ms.ft], np.int64)
    w = np.array([m[3] for m in ms.ft])
    np.testing.assert_array_equal(rec.ft_t_ns, t)
    np.testing.assert_array_equal(rec.wrench, w)
    exp = ms.expected_joints()
    np.testing.assert_array_equal(rec.joint_t_ns, exp["t"])
    assert rec.joint_names == exp["names"]
    for key in ("position", "velocity", "effort"):
        got, want = getattr(rec, f"joint_{key}"), exp[key]
        if want is None:
            assert got is None
        else:
            np.testing.assert_array_equal(got, want)  # NaN == NaN for assert_array_equal
    if ms.currents:
        cur = ms.expected_joints("currents")
        np.testing.assert_array_equal(rec.current_t_ns, cur["t"])
        assert rec.current_names == cur["names"]
        np.testing.assert_array_equal(rec.current, cur["effort"])
    else:
        assert rec.current is None
    assert rec.urdf == ms.urdf


WRITERS = {
    "rosbags-ros2-sqlite": lambda p, ms: write_rosbags(p / "bag", "ros2-sqlite", ms),
    "rosbags-ros2-mcap": lambda p, ms: write_rosbags(p / "bag", "ros2-mcap", ms),
    "rosbags-ros1": lambda p, ms: write_rosbags(p / "x.bag", "ros1", ms),
    "mcap-lib": lambda p, ms: write_mcap_lib(p / "x.mcap", ms),
}

CASES = {
    "plain": {},
    "shuffled-names": {"shuffle_names": True},
    "extra-joints": {"extra_joint_every": 7, "drop_velocity_every": 5},
    "varying-frame": {"varying_frames": True, "shuffle_names": True, "extra_joint_every": 3},
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("writer", list(WRITERS))
def test_third_party_writers_round_trip(tmp_path: Path, writer: str, case: str) -> None:
    ms = make_msgset(seed=zlib.crc32(f"{writer}:{case}".encode()) % 1000, **CASES[case])
    path = WRITERS[writer](tmp_path, ms)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = open_log(path)
    _check(rec, ms)
    assert rec.topics["ft"] == "/ft_sensor"
    assert rec.topics["joints"] == "/joint_states"
    assert rec.topics["currents"] == "/motor_currents"
    if case == "varying-frame":
        assert rec.ft_frame == "ft_sensor"  # two of every three messages
        assert any("changes frame_id" in n for n in rec.notes)
        assert any(issubclass(c.category, LogWarning) for c in caught)
    else:
        assert rec.ft_frame == "ft_sensor"
        assert rec.notes == ()


@pytest.mark.parametrize("fmt", ["mcap", "ros2", "ros1"])
def test_write_log_round_trip(tmp_path: Path, fmt: str) -> None:
    rng = np.random.default_rng(3)
    n = 5000
    ft_t = 1_000_000_000 + np.cumsum(rng.integers(900_000, 1_100_000, n))
    j_t = 1_000_400_000 + np.cumsum(rng.integers(3_500_000, 4_500_000, n // 4))
    c_t = 1_000_200_000 + np.cumsum(rng.integers(9_000_000, 11_000_000, n // 10))
    names = ["shoulder", "elbow", "wrist_1", "wrist_2", "wrist_3", "base"]
    kw = {
        "ft_t_ns": ft_t,
        "wrench": rng.normal(size=(n, 6)),
        "ft_frame": "ft_sensor",
        "joint_t_ns": j_t,
        "joint_names": names,
        "joint_position": rng.normal(size=(len(j_t), 6)),
        "joint_velocity": rng.normal(size=(len(j_t), 6)),
        "joint_effort": None,
        "current_t_ns": c_t,
        "current_names": names[:2],
        "current": rng.normal(size=(len(c_t), 2)),
        "urdf": "<robot name='x'/>",
        "chunk_size": 64 * 1024,
    }
    out = tmp_path / {"mcap": "a.mcap", "ros2": "bag2", "ros1": "a.bag"}[fmt]
    assert write_log(out, fmt, **kw) == out
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temp left behind
    rec = open_log(out)
    np.testing.assert_array_equal(rec.ft_t_ns, ft_t)
    np.testing.assert_array_equal(rec.wrench, kw["wrench"])
    np.testing.assert_array_equal(rec.joint_t_ns, j_t)
    np.testing.assert_array_equal(rec.joint_position, kw["joint_position"])
    np.testing.assert_array_equal(rec.joint_velocity, kw["joint_velocity"])
    assert rec.joint_effort is None
    assert rec.joint_names == tuple(names)
    np.testing.assert_array_equal(rec.current_t_ns, c_t)
    np.testing.assert_array_equal(rec.current, kw["current"])
    assert rec.current_names == tuple(names[:2])
    assert rec.urdf == "<robot name='x'/>"
    assert rec.ft_frame == "ft_sensor"
    # The wrench sign flag flips the wrench, nothing else.
    flipped = open_log(out, wrench_sign=-1.0)
    np.testing.assert_array_equal(flipped.wrench, -kw["wrench"])


def test_write_log_readable_by_mcap_and_rosbags(tmp_path: Path) -> None:
    """Our MCAP writer's output decodes in both ecosystem readers with the values written."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    n = 300
    t = 5_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    w = np.arange(n * 6, dtype=float).reshape(n, 6)
    q = np.arange(n * 3, dtype=float).reshape(n, 3) / 7
    p = write_log(
        tmp_path / "x.mcap",
        "mcap",
        ft_t_ns=t,
        wrench=w,
        ft_frame="s",
        joint_t_ns=t + 3,
        joint_names=["a", "b", "c"],
        joint_position=q,
        urdf="<robot/>",
        chunk_size=2048,
    )
    with open(p, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        got = {"/ft_sensor": [], "/joint_states": [], "/robot_description": []}
        first = None
        for _s, ch, m, msg in reader.iter_decoded_messages(log_time_order=False):
            first = first or ch.topic
            got[ch.topic].append((m.log_time, msg))
    assert first == "/robot_description"
    ft = got["/ft_sensor"]
    assert [lt for lt, _ in ft] == t.tolist()
    assert [m.wrench.torque.z for _, m in ft] == w[:, 5].tolist()
    assert [list(m.position) for _, m in got["/joint_states"]] == q.tolist()
    assert got["/robot_description"][0][1].data == "<robot/>"
    with AnyReader([p]) as r:
        conn = next(c for c in r.connections if c.topic == "/ft_sensor")
        vals = [r.deserialize(raw, conn.msgtype).wrench.force.x for _, _, raw in r.messages([conn])]
    assert vals == w[:, 0].tolist()


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
@pytest.mark.parametrize("frame", ["", "a", "abcd", "ft_sensor_link"])
def test_bulk_serialisers_match_rosbags_bytes(encoding: str, frame: str) -> None:
    store = R.typestore(encoding)
    T, H = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]
    V, W = store.types["geometry_msgs/msg/Vector3"], store.types["geometry_msgs/msg/Wrench"]
    WS, JS = store.types[R.WRENCH], store.types[R.JOINT_STATE]
    seq = {"seq": 0} if encoding == "ros1" else {}
    ser = store.serialize_ros1 if encoding == "ros1" else store.serialize_cdr
    hdr = H(**seq, stamp=T(sec=12, nanosec=345), frame_id=frame)
    msg = WS(header=hdr, wrench=W(force=V(x=1.0, y=2.0, z=3.0), torque=V(x=4.0, y=5.0, z=6.0)))
    mine = R.serialize_wrench(
        np.array([12_000_000_345]), np.array([[1, 2, 3, 4, 5, 6.0]]), frame, encoding
    )
    assert mine[0].tobytes() == bytes(ser(msg, R.WRENCH))
    for names in ([], ["j"], ["j1", "joint_two", "x"]):
        p = np.arange(len(names)) * 1.5
        for vel in (None, p + 1):
            msg = JS(
                header=hdr,
                name=names,
                position=p,
                effort=p + 2,
                velocity=np.zeros(0) if vel is None else vel,
            )
            mine = R.serialize_joint_state(
                np.array([12_000_000_345]),
                names,
                p[None],
                None if vel is None else vel[None],
                (p + 2)[None],
                encoding,
                frame,
            )
            ref = bytes(ser(msg, R.JOINT_STATE))
            assert mine[0].tobytes() == ref
            layout = R.layout_of(ref, R.JOINT_STATE, encoding)
            assert layout is not None
            assert layout.names == tuple(names)


def test_bulk_and_fallback_agree_on_odd_payloads(tmp_path: Path) -> None:
    """A payload with trailing padding, one with a garbled header and messages alternating
    between two joint orders: bulk and per-message paths together give the exact arrays."""
    from collision_sensing.io.decode import JointDecoder, WrenchDecoder

    n = 50
    t = np.arange(n, dtype=np.int64) * 1000 + 7
    w = np.random.default_rng(1).normal(size=(n, 6))
    block = R.serialize_wrench(t, w, "f", "cdr")
    payloads = [row.tobytes() for row in block]
    payloads[10] += b"\x00\x00\x00\x00"  # Fast-DDS style 4-byte tail padding
    payloads[20] = payloads[20][:4] + b"\xff" * (len(payloads[20]) - 4)  # undecodable
    buf = np.frombuffer(b"".join(payloads), np.uint8)
    lens = np.array([len(p) for p in payloads])
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    dec = WrenchDecoder("/ft", "cdr")
    dec.add(buf, starts, lens)
    got_t, got_w, _frames = dec.result()
    keep = np.arange(n) != 20
    # The garbled one either fails to decode (dropped) or decodes to what its bytes say; it must
    # never shift or corrupt its neighbours.
    if len(got_t) == n - 1:
        np.testing.assert_array_equal(got_t, t[keep])
        np.testing.assert_array_equal(got_w, w[keep])
        assert dec.bad == 1
    else:
        np.testing.assert_array_equal(np.delete(got_w, 20, 0), w[keep])

    orders = [["a", "b", "c"], ["c", "a", "b"]]
    jd = JointDecoder("/j", "ros1")
    rows = []
    for i in range(n):
        nm = orders[i % 2]
        q = np.array([{"a": 1.0, "b": 2.0, "c": 3.0}[x] * (i + 1) for x in nm])
        rows.append(
            R.serialize_joint_state(t[i : i + 1], nm, q[None], None, None, "ros1")[0].tobytes()
        )
    buf = np.frombuffer(b"".join(rows), np.uint8)
    lens = np.array([len(r) for r in rows])
    jd.add(buf, np.concatenate([[0], np.cumsum(lens)[:-1]]), lens)
    _jt, names, fields = jd.result()
    assert names == ("a", "b", "c")
    np.testing.assert_array_equal(
        fields["position"], np.outer(np.arange(1, n + 1), [1.0, 2.0, 3.0])
    )
    assert jd.n_generic == 0  # both orders decoded in bulk


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_mcap_chunk_compressions(tmp_path: Path, compression: str) -> None:
    from mcap.reader import make_reader

    n = 2000
    t = np.arange(n, dtype=np.int64) * 1_000_000
    w = np.random.default_rng(6).normal(size=(n, 6))
    p = write_log(tmp_path / "c.mcap", "mcap", ft_t_ns=t, wrench=w, ft_frame="s", joint_t_ns=t,
                  joint_names=["a"], joint_position=w[:, :1], compression=compression,
                  chunk_size=8192)  # fmt: skip
    with open(p, "rb") as f:
        reader = make_reader(f)
        comps = {c.compression for c in reader.get_summary().chunk_indexes}
        assert sum(1 for _ in reader.iter_messages()) == 2 * n
    assert comps == {"" if compression == "none" else compression}
    np.testing.assert_array_equal(open_log(p).wrench, w)


@pytest.mark.parametrize("compression", ["none", "lz4", "bz2"])
def test_our_ros1_bags_read_by_rosbags(tmp_path: Path, compression: str) -> None:
    """write_log's own ROS 1 writer: rosbags' reader sees the connections, counts, stamps and
    values written (an independent check of the bag layout)."""
    from rosbags.highlevel import AnyReader

    rng = np.random.default_rng(12)
    n = 3000
    t = 5 * 10**9 + np.cumsum(rng.integers(900_000, 1_100_000, n))
    w = rng.normal(size=(n, 6))
    jt = t[::3] + 77
    q = rng.normal(size=(len(jt), 2))
    p = write_log(tmp_path / "x.bag", "ros1", ft_t_ns=t, wrench=w, ft_frame="ft",
                  joint_t_ns=jt, joint_names=["a", "b"], joint_position=q, urdf="<robot/>",
                  chunk_size=20_000, compression=compression)  # fmt: skip
    with AnyReader([p]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        assert counts == {"/robot_description": 1, "/ft_sensor": n, "/joint_states": len(jt)}
        ft = [c for c in r.connections if c.topic == "/ft_sensor"]
        got_t, got_w = [], []
        for conn, stamp, raw in r.messages(ft):
            m = r.deserialize(raw, conn.msgtype)
            got_t.append(stamp)
            got_w.append([m.wrench.force.x, m.wrench.torque.z])
            assert m.header.frame_id == "ft"
        js = [c for c in r.connections if c.topic == "/joint_states"]
        got_q = [list(r.deserialize(raw, c.msgtype).position) for c, _, raw in r.messages(js)]
    assert got_t == t.tolist()
    np.testing.assert_array_equal(np.array(got_w), w[:, [0, 5]])
    np.testing.assert_array_equal(np.array(got_q), q)


def test_our_ros2_bags_read_by_rosbags(tmp_path: Path) -> None:
    """write_log's ROS 2 bag: metadata.yaml counts and start, and the values rosbags reads."""
    import yaml
    from rosbags.highlevel import AnyReader

    rng = np.random.default_rng(13)
    n = 2000
    t = 7 * 10**9 + np.cumsum(rng.integers(900_000, 1_100_000, n))
    w = rng.normal(size=(n, 6))
    jt = t[::2] + 5
    p = write_log(tmp_path / "bag", "ros2", ft_t_ns=t, wrench=w, ft_frame="ft", joint_t_ns=jt,
                  joint_names=["a"], joint_position=rng.normal(size=(len(jt), 1)))  # fmt: skip
    meta = yaml.safe_load((p / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {
        x["topic_metadata"]["name"]: x["message_count"] for x in meta["topics_with_message_count"]
    }
    assert counts == {"/ft_sensor": n, "/joint_states": len(jt)}
    assert meta["message_count"] == n + len(jt)
    assert meta["starting_time"]["nanoseconds_since_epoch"] == int(t[0])
    with AnyReader([p]) as r:
        ft = [c for c in r.connections if c.topic == "/ft_sensor"]
        got = [r.deserialize(raw, c.msgtype).wrench.torque.x for c, _, raw in r.messages(ft)]
    np.testing.assert_array_equal(got, w[:, 3])
