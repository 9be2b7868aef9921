"""`cs info` from an MCAP's summary and indexes: the same listing as streaming the whole file, the
robot description read from its own chunk, and no data chunk touched (a damaged one goes unseen
unless --check streams the file)."""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from tests.cli_run import cs

from collision_sensing.io import inspect_log, open_log, write_log
from collision_sensing.io import mcap_raw as raw
from collision_sensing.io.mcap_bulk import read_summary
from collision_sensing.io.mcap_index import scan_indexed
from collision_sensing.io.open import LogWarning

URDF = """<robot name="r"><link name="base"/><link name="ft_sensor"/>
<joint name="j" type="fixed"><parent link="base"/><child link="ft_sensor"/></joint></robot>"""


def _log(path: Path, n: int = 30_000, seed: int = 0) -> Path:
    """F/T at 1 kHz, joints at 500 Hz with jittered stamps, a URDF, in several zstd chunks."""
    rng = np.random.default_rng(seed)
    t = 3_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    tj = t[::2] + rng.integers(0, 400_000, size=t[::2].size)
    write_log(
        path,
        "mcap",
        ft_t_ns=t,
        wrench=rng.normal(size=(n, 6)),
        ft_frame="ft_sensor",
        joint_t_ns=tj,
        joint_names=["a", "b"],
        joint_position=rng.normal(size=(tj.size, 2)),
        urdf=URDF,
        chunk_size=64 << 10,
    )
    return path


def _listing(li) -> list[tuple]:  # type: ignore[no-untyped-def]
    return [(c.topic, c.msgtype, c.encoding, c.count, c.t_first_ns, c.t_last_ns)
            for c in li.channels]  # fmt: skip


def test_index_listing_equals_the_streamed_one(tmp_path: Path) -> None:
    p = _log(tmp_path / "a.mcap")
    fast = inspect_log(p, description=True)
    full = inspect_log(p, index=False, description=True)
    assert fast.from_index and not full.from_index
    assert _listing(fast) == _listing(full)
    # independent truth: the arrays as written, and open_log's own decoding
    rec = open_log(p)
    ft = {c.topic: c for c in fast.channels}["/ft_sensor"]
    assert (ft.count, ft.t_first_ns, ft.t_last_ns) == (
        rec.ft_t_ns.size, int(rec.ft_t_ns[0]), int(rec.ft_t_ns[-1]))  # fmt: skip
    js = {c.topic: c for c in fast.channels}["/joint_states"]
    assert (js.t_first_ns, js.t_last_ns) == (int(rec.joint_t_ns.min()), int(rec.joint_t_ns.max()))
    assert fast.urdf == full.urdf == rec.urdf == URDF
    assert fast.roles == full.roles
    with open(p, "rb") as f:
        assert len(read_summary(f, p.stat().st_size).chunk_indexes) > 10  # type: ignore[union-attr]


def test_info_reads_no_data_chunk(tmp_path: Path) -> None:
    """Damage every chunk but the robot description's: the index listing does not notice (it
    never reads them), decoding the data (cs localize, cs info --check) does."""
    p = _log(tmp_path / "b.mcap")
    with open(p, "rb") as f:
        summ = read_summary(f, p.stat().st_size)
    assert summ is not None
    rd = next(c.id for c in summ.channels.values() if c.topic == "/robot_description")
    data = bytearray(p.read_bytes())
    damaged = 0
    for c in summ.chunk_indexes:
        if rd in c.index_offsets:
            continue
        assert data[c.offset] == raw.OP_CHUNK
        mid = c.offset + c.length // 2
        data[mid : mid + 64] = b"\xff" * 64
        damaged += 1
    assert damaged > 10
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    fast = inspect_log(bad, description=True)
    assert fast.from_index and fast.notes == []
    assert _listing(fast) == _listing(inspect_log(p, description=True))
    assert fast.urdf == URDF
    with warnings.catch_warnings(record=True) as seen:  # decoding the data finds it
        warnings.simplefilter("always")
        open_log(bad)
    assert any(issubclass(w.category, LogWarning) and "damaged" in str(w.message) for w in seen)
    code, out, err = cs("info", str(bad))
    assert code == 0, err
    assert "/ft_sensor" in out and "30000" in out


def test_no_summary_or_no_statistics_falls_back_to_streaming(tmp_path: Path) -> None:
    p = _log(tmp_path / "c.mcap", n=4000)
    data = p.read_bytes()
    # cut the footer off: no summary can be found
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-20])
    assert scan_indexed(cut) is None
    li = inspect_log(cut)
    assert not li.from_index
    # the statistics record renamed to an unknown opcode: counts unknown, stream instead
    with open(p, "rb") as f:
        size = p.stat().st_size
        f.seek(size - 8 - 29)
        _op, _ln, start, _o, _c = struct.unpack("<BQQQI", f.read(29))
    buf = bytearray(data)
    pos = start
    while buf[pos] != raw.OP_FOOTER:
        (ln,) = struct.unpack_from("<Q", buf, pos + 1)
        if buf[pos] == raw.OP_STATISTICS:
            buf[pos] = 0x80  # a private-use opcode readers skip
        pos += 9 + ln
    nostat = tmp_path / "nostat.mcap"
    nostat.write_bytes(bytes(buf))
    assert scan_indexed(nostat) is None
    assert _listing(inspect_log(nostat)) == _listing(inspect_log(p))


@pytest.mark.parametrize("log", ["paper_static.mcap", "paper_moving.mcap"])
def test_sample_logs_index_equals_stream(log: str) -> None:
    p = Path(__file__).resolve().parents[2] / "sample_logs" / log
    fast = inspect_log(p, description=True)
    full = inspect_log(p, index=False, description=True)
    assert fast.from_index
    assert _listing(fast) == _listing(full) and fast.urdf == full.urdf


def test_ros1_bag_listed_from_its_index(tmp_path: Path) -> None:
    """A ROS 1 bag: counts from the chunk infos, spans from the index data after the end chunks,
    the description from its chunk; a bag cut off before its index is streamed instead."""
    rng = np.random.default_rng(4)
    n = 20_000
    t = 5_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    tj = t[::4] + rng.integers(0, 900_000, size=t[::4].size)
    p = tmp_path / "a.bag"
    write_log(p, "ros1", ft_t_ns=t, wrench=rng.normal(size=(n, 6)), ft_frame="ft_sensor",
              joint_t_ns=tj, joint_names=["a"], joint_position=rng.normal(size=(tj.size, 1)),
              urdf=URDF, chunk_size=32 << 10)  # fmt: skip
    from collision_sensing.io.ros1_bulk import scan_ros1_indexed

    sc = scan_ros1_indexed(p)
    assert sc is not None and sc.n_chunks > 10
    fast = inspect_log(p, description=True)
    full = inspect_log(p, index=False, description=True)
    assert fast.from_index and not full.from_index
    assert _listing(fast) == _listing(full)
    js = {c.topic: c for c in fast.channels}["/joint_states"]
    assert (js.count, js.t_first_ns, js.t_last_ns) == (tj.size, int(tj.min()), int(tj.max()))
    assert fast.urdf == URDF
    cut = tmp_path / "cut.bag"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    assert scan_ros1_indexed(cut) is None
    assert not inspect_log(cut).from_index


def test_has_channel_tells_plain_logs_from_annotated_ones(tmp_path: Path) -> None:
    from collision_sensing.io.mcap_index import has_channel
    from collision_sensing.io.writer import TOPIC_EVENTS

    assert TOPIC_EVENTS == "/collision/events"  # the literal cs info checks without io.writer
    p = _log(tmp_path / "d.mcap", n=3000)
    assert has_channel(p, "/ft_sensor") is True
    assert has_channel(p, TOPIC_EVENTS) is False
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[:-30])
    assert has_channel(cut, TOPIC_EVENTS) is None  # no summary: cannot tell
