"""`cs info` on every third-party log and on our own logs: channels listed as the conformance
files say, roles and hints shown, exit 1 with one line (never a traceback) on an unusable file."""

from __future__ import annotations

import collections
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from collision_sensing.cli.app import main
from collision_sensing.io import inspect_log, write_log


def _run(capsys: pytest.CaptureFixture[str], args: list[str]) -> tuple[int, str, str]:
    try:
        main(args)
        code = 0
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _conformance_expect(json_path: Path) -> list[tuple]:
    """(topic, message_encoding, schema name, count, first, last log time) from the .json."""
    recs = json.loads(json_path.read_text())["records"]
    schemas, chans = {}, {}
    times: dict[str, list[int]] = collections.defaultdict(list)
    for r in recs:
        f = dict(r["fields"])
        if r["type"] == "Schema":
            schemas[f["id"]] = f["name"]
        elif r["type"] == "Channel":
            chans[f["id"]] = (f["topic"], f["message_encoding"], schemas.get(f["schema_id"], ""))
        elif r["type"] == "Message":
            times[f["channel_id"]].append(int(f["log_time"]))
    return sorted(
        (*chans[c], len(times[c]), min(times[c], default=None), max(times[c], default=None))
        for c in chans
    )


def test_conformance_files_list_exactly_what_their_json_says(third_party: Path) -> None:
    files = sorted((third_party / "mcap-conformance").glob("*.mcap"))
    assert len(files) > 150
    for p in files:
        info = inspect_log(p)
        got = sorted(
            (c.topic, c.encoding, c.msgtype, c.count, c.t_first_ns, c.t_last_ns)
            for c in info.channels
        )
        assert got == _conformance_expect(p.with_suffix(".json")), p.name
        assert info.notes == [], p.name


def test_cs_info_on_every_third_party_file(
    third_party: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = sorted((third_party / "mcap-conformance").glob("*.mcap"))
    paths += [
        third_party / "ros2-db3" / "chatter.db3",
        *sorted((third_party / "rosbag2").iterdir()),
    ]
    for p in paths:
        code, out, err = _run(capsys, ["info", str(p)])
        assert "Traceback" not in out + err, p
        if code:
            assert code == 1, (p, err)
            assert len(err.strip().splitlines()) == 1, (p, err)
            continue
        if p.suffix == ".mcap":
            for topic, *_ in _conformance_expect(p.with_suffix(".json")):
                assert topic in out, (p.name, topic)
        assert "F/T sensor: missing: no WrenchStamped channel" in out, p
        assert "pass --ft-topic" in out


def test_rosbag2_dirs_match_their_metadata(
    third_party: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for bag in sorted((third_party / "rosbag2").iterdir()):
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        want = {
            t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], t["message_count"])
            for t in meta["topics_with_message_count"]
        }
        info = inspect_log(bag)
        got = {c.topic: (c.msgtype, c.count) for c in info.channels}
        assert got == want, bag.name
        code, out, _ = _run(capsys, ["info", str(bag)])
        assert code == 0
        for topic, (typ, count) in want.items():
            line = next(ln for ln in out.splitlines() if ln.startswith(topic + " "))
            assert typ in line
            assert f" {count} " in line


def test_bare_db3_matches_sqlite_counts(third_party: Path) -> None:
    import sqlite3

    db = third_party / "ros2-db3" / "chatter.db3"
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    want = dict(
        con.execute(
            "SELECT t.name, COUNT(m.id) FROM topics t "
            "LEFT JOIN messages m ON m.topic_id = t.id GROUP BY t.id"
        )
    )
    con.close()
    assert {c.topic: c.count for c in inspect_log(db).channels} == want


def test_cs_info_on_our_log_shows_roles_rates_and_hints(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    n = 2000
    t = np.arange(n, dtype=np.int64) * 1_000_000
    p = write_log(
        tmp_path / "x.mcap",
        "mcap",
        ft_t_ns=t,
        wrench=np.zeros((n, 6)),
        ft_frame="s",
        joint_t_ns=t[::2],
        joint_names=["a"],
        joint_position=np.zeros((n // 2, 1)),
        urdf="<robot/>",
    )
    code, out, err = _run(capsys, ["info", str(p)])
    assert code == 0, err
    ft_line = next(ln for ln in out.splitlines() if ln.startswith("/ft_sensor "))
    assert "geometry_msgs/msg/WrenchStamped" in ft_line
    assert " 2000 " in ft_line
    assert "1000" in ft_line
    assert "F/T sensor" in ft_line
    js_line = next(ln for ln in out.splitlines() if ln.startswith("/joint_states "))
    assert "500.0" in js_line
    assert " 1000 " in js_line
    assert "F/T sensor: /ft_sensor" in out
    assert "robot model: /robot_description" in out
    assert "motor currents: none (optional" in out


def test_no_ft_channel_exits_1_naming_what_it_has(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    n = 100
    t = np.arange(n, dtype=np.int64) * 1_000_000
    p = write_log(
        tmp_path / "x.mcap",
        "mcap",
        ft_t_ns=t,
        wrench=np.zeros((n, 6)),
        ft_frame="s",
        joint_t_ns=t,
        joint_names=["a"],
        joint_position=np.zeros((n, 1)),
        topics={"ft": "/ft_a"},
    )
    # Hide the only WrenchStamped behind --ft-topic pointing elsewhere: exit 1, one line.
    code, _out, err = _run(capsys, ["info", str(p), "--check", "--ft-topic", "/missing"])
    assert code == 1
    assert len(err.strip().splitlines()) == 1
    assert "no channel /missing" in err
    assert "/ft_a (geometry_msgs/msg/WrenchStamped)" in err
    code, _out, err = _run(capsys, ["info", str(p), "--check"])
    assert code == 0


def test_no_ft_channel_third_party_exits_1(
    third_party: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _out, err = _run(
        capsys, ["info", str(third_party / "rosbag2" / "mcap_talker"), "--check"]
    )
    assert code == 1
    line = err.strip()
    assert len(line.splitlines()) == 1
    assert "no WrenchStamped channel (F/T sensor)" in line
    assert "/rosout (rcl_interfaces/msg/Log)" in line
    assert "/topic (std_msgs/msg/String)" in line
    assert "pass --ft-topic" in line


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"\x89MCAP0\r\n",
        b"\x89MCAP0\r\n" + bytes(range(256)) * 4,
        b"#ROSBAG V2.0\ngarbage",
        b"SQLite format 3\x00" + bytes(200),
    ],
)
def test_broken_files_exit_1_or_list_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes
) -> None:
    p = tmp_path / "broken.mcap"
    p.write_bytes(content)
    code, out, err = _run(capsys, ["info", str(p)])
    assert "Traceback" not in out + err
    if code:
        assert code == 1
        assert len(err.strip().splitlines()) == 1
        assert "broken.mcap" in err
    else:
        assert "warning:" in out  # a cut-off MCAP: listed (empty) with the damage reported
