"""Bad input through the real entry point: hostile or broken URDFs, bad data in logs written here,
refused and interrupted outputs, and every third-party log. Each ends with exit 0 (with a note
that counts what was dropped) or exit 1 with a short message; none with a traceback or litter."""

from __future__ import annotations

import os
import re
import stat
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.core.types import Recording
from collision_sensing.core.urdf import load_urdf, load_urdf_file
from collision_sensing.errors import CollisionSensingError, LogReadError, ModelError, OutputError
from collision_sensing.io import open_log, write_log
from collision_sensing.robots import builtin_urdf

from .cli_run import cs
from .faultkit import SAMPLES, leftovers, problems, run_cs, sha256_tree

TOML = str(SAMPLES / "paper_static.toml")


# --------------------------------------------------------------------------- a small good log


@pytest.fixture(scope="module")
def rec() -> Recording:
    """1.1 s of paper_static.mcap (one collision at about 0.13 s into the slice)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = open_log(SAMPLES / "paper_static.mcap")
    t0 = int(r.ft_t_ns[0])
    lo, hi = t0 + 700_000_000, t0 + 1_800_000_000
    mf = (r.ft_t_ns >= lo) & (r.ft_t_ns < hi)
    mj = (r.joint_t_ns >= lo) & (r.joint_t_ns < hi)
    assert r.current is not None and r.current_t_ns is not None
    mc = (r.current_t_ns >= lo) & (r.current_t_ns < hi)
    return Recording(
        ft_t_ns=r.ft_t_ns[mf], wrench=r.wrench[mf], ft_frame=r.ft_frame,
        joint_t_ns=r.joint_t_ns[mj], joint_names=r.joint_names,
        joint_position=r.joint_position[mj], joint_velocity=None, joint_effort=None,
        current_t_ns=r.current_t_ns[mc], current_names=r.current_names, current=r.current[mc],
        urdf=r.urdf, source="", topics={}, notes=(),
    )  # fmt: skip


def _write(path: Path, rec: Recording, fmt: str = "mcap", **over: object) -> Path:
    kw: dict[str, object] = {
        "ft_t_ns": rec.ft_t_ns, "wrench": rec.wrench, "ft_frame": rec.ft_frame,
        "joint_t_ns": rec.joint_t_ns, "joint_names": rec.joint_names,
        "joint_position": rec.joint_position, "current_t_ns": rec.current_t_ns,
        "current_names": rec.current_names, "current": rec.current, "urdf": rec.urdf,
    }  # fmt: skip
    kw.update(over)
    return write_log(path, fmt, **kw)  # type: ignore[arg-type]


def _localize(log: Path, tmp: Path, *extra: str) -> tuple[int, str, str]:
    out = tmp / "out"
    out.mkdir(exist_ok=True)
    return cs("localize", str(log), "-o", str(out / "o.mcap"), "--config", TOML, *extra)


def _clean(code: int, stdout: str, stderr: str, name: str | None = None) -> None:
    from .faultkit import Outcome

    assert not problems(Outcome(code, stdout, stderr), expect_name=name), (code, stdout, stderr)


# --------------------------------------------------------------------------- URDF attacks

_PAPER = builtin_urdf("paper-arm")
_BOMB = (
    '<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
    + "".join(
        f'<!ENTITY lol{i} "{("&lol" + str(i - 1) + ";") * 10 if i else "&lol;" * 10}">'
        for i in range(10)
    )
    + ']><robot name="r"><link name="&lol9;"/></robot>'
)
_EXTERNAL = (
    '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
    '<robot name="r"><link name="&x;"/></robot>'
)
_NESTED = "<robot name='r'>" + "<a>" * 1_000_000 + "</a>" * 1_000_000 + "</robot>"  # 7 MB
_NESTED_10MB = "<robot name='r'>" + "<ab>" * 1_200_000 + "</ab>" * 1_200_000 + "</robot>"
_CYCLE = """<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
<joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>
<joint name="j2" type="fixed"><parent link="b"/><child link="c"/></joint>
<joint name="j3" type="fixed"><parent link="c"/><child link="a"/></joint></robot>"""
_MISSING_LINK = """<robot name="r"><link name="a"/>
<joint name="j1" type="revolute"><parent link="a"/><child link="ghost"/><axis xyz="0 0 1"/>
</joint></robot>"""

URDF_CASES = [
    ("entity bomb", _BOMB, "entities"),
    ("external entity", _EXTERNAL, "entities or external"),
    ("10 MB of nesting", _NESTED_10MB, "more than 64 deep"),
    ("1e6 nested elements", _NESTED, "more than 64 deep"),
    ("cycle", _CYCLE, "cycle|root"),
    ("missing link", _MISSING_LINK, "ghost"),
    ("empty", "", "not well-formed|empty"),
    ("not a robot", "<html><body/></html>", "robot"),
]


@pytest.mark.parametrize(("what", "text", "match"), URDF_CASES, ids=[c[0] for c in URDF_CASES])
def test_urdf_attacks_are_refused_fast_by_the_library(what: str, text: str, match: str) -> None:
    # CPU time of this process, not the wall clock: the machine's load does not count. An attack
    # that got through (entity expansion, a million-deep tree) costs minutes of CPU.
    t0 = time.process_time()
    with pytest.raises(ModelError, match=match) as ei:
        load_urdf(text, origin="robot.urdf")
    assert time.process_time() - t0 < 1.0, what
    msg = str(ei.value)
    assert msg.startswith("robot.urdf") and "\n" not in msg and len(msg) < 400, msg


@pytest.mark.parametrize(("what", "text", "match"), URDF_CASES, ids=[c[0] for c in URDF_CASES])
def test_urdf_attacks_are_refused_fast_by_cs_localize(
    tmp_path: Path, rec: Recording, what: str, text: str, match: str
) -> None:
    log = _write(tmp_path / "x.mcap", rec)
    urdf = tmp_path / "robot.urdf"
    urdf.write_text(text)
    cs("localize", str(log), "--robot", "paper-arm", "--no-mcap", "-q")  # warm the imports
    t0 = time.process_time()  # CPU time (in-process run): generous for a refusal, not for an attack
    code, out, err = _localize(log, tmp_path, "--urdf", str(urdf))
    assert time.process_time() - t0 < 3.0, what
    assert code == 1
    _clean(code, out, err, "robot.urdf")
    import re

    assert re.search(match, err), err
    assert leftovers(tmp_path / "out", set()) == []


def test_urdf_file_that_is_huge_or_missing(tmp_path: Path) -> None:
    big = tmp_path / "big.urdf"
    big.write_bytes(b"<robot name='r'>" + b" " * 21_000_000 + b"</robot>")
    t0 = time.process_time()
    with pytest.raises(ModelError, match=r"over the .* limit"):
        load_urdf_file(str(big))
    assert time.process_time() - t0 < 1.0  # CPU time: refused by its size, not parsed
    with pytest.raises(ModelError, match="cannot read URDF"):
        load_urdf_file(str(tmp_path / "nope.urdf"))


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a log at all")
    code, _, err = cs("info", str(bad))
    assert code == 1 and err.startswith("error: ") and "bad.mcap" in err
    with pytest.raises(LogReadError, match=r"bad\.mcap"):
        cs("--debug", "info", str(bad))


# --------------------------------------------------------------------------- bad data


def _note(stdout: str, pattern: str) -> str:
    import re

    lines = [ln for ln in stdout.splitlines() if ln.startswith("note:") and re.search(pattern, ln)]
    assert lines, f"no note matching {pattern!r} in:\n{stdout}"
    return lines[0]


def _count(note: str) -> int:
    import re

    m = re.search(r"(\d+) (?:samples|stamps|gaps|clock|header)", note)
    assert m, note
    return int(m.group(1))


def test_nan_and_inf_samples_are_dropped_and_counted(tmp_path: Path, rec: Recording) -> None:
    w = rec.wrench.copy()
    w[[10, 20, 30], 2] = np.nan
    w[40, 0] = np.inf
    q = rec.joint_position.copy()
    q[[5, 6], 1] = np.nan
    code, out, err = _localize(_write(tmp_path / "x.mcap", rec, wrench=w, joint_position=q),
                               tmp_path)  # fmt: skip
    _clean(code, out, err)
    assert code == 0
    assert _count(_note(out, "^note: F/T: dropped .* NaN")) == 4
    assert _count(_note(out, "^note: joints: dropped .* NaN")) == 2
    assert "1 collision" in out


def test_duplicate_and_backward_stamps(tmp_path: Path, rec: Recording) -> None:
    t = rec.ft_t_ns.copy()
    t[100:105] = t[99]  # five duplicates of one stamp
    tj = rec.joint_t_ns.copy()
    tj[[50, 51]] = tj[[51, 50]]  # header stamps of one pair swapped: one step backwards
    code, out, err = _localize(_rosbags_log(tmp_path / "bag", rec, ft_t_ns=t, joint_stamps=tj),
                               tmp_path)  # fmt: skip
    _clean(code, out, err)
    assert code == 0
    assert _count(_note(out, "^note: F/T: dropped .* duplicate")) == 5
    assert "1 collision" in out
    # Arrival order is not stamp order in real logs (latency): the reader sorts by header stamp
    # quietly. A recording handed over unsorted is sorted with a count.
    from collision_sensing.core.align import clean_stamps

    t_j, _, notes = clean_stamps(tj, rec.joint_position, "joints")
    assert (np.diff(t_j) > 0).all() and notes == [
        "joints: 1 stamps went backwards; samples sorted by stamp"
    ]


def test_clock_jump_keeps_the_longest_stretch(tmp_path: Path, rec: Recording) -> None:
    # A clock set while recording: the last 100 F/T samples are 30 years later.
    t = rec.ft_t_ns.copy()
    t[-100:] += 30 * 365 * 86400 * 10**9
    code, out, err = _localize(_write(tmp_path / "x.mcap", rec, ft_t_ns=t), tmp_path)
    _clean(code, out, err)
    assert code == 0
    note = _note(out, "^note: F/T: 1 clock jump")
    assert f"kept the longest stretch ({t.size - 100} samples), dropped 100" in note
    assert "1 collision" in out


def test_joint_gap_is_noted_and_not_analysed(tmp_path: Path, rec: Recording) -> None:
    keep = np.ones(rec.joint_t_ns.size, bool)
    keep[300:400] = False  # 200 ms without joint data
    code, out, err = _localize(
        _write(tmp_path / "x.mcap", rec, joint_t_ns=rec.joint_t_ns[keep],
               joint_position=rec.joint_position[keep]), tmp_path)  # fmt: skip
    _clean(code, out, err)
    assert code == 0
    assert _count(_note(out, "^note: joints: 1 gaps longer than 100 ms")) == 1


def test_joint_names_missing_from_the_model_or_the_log(tmp_path: Path, rec: Recording) -> None:
    # An extra joint the URDF lacks is ignored; a moving model joint absent from the log is an
    # error naming it (CONTRACT.md "Stamps"), unless the settings fix it ([joints.fixed]).
    extra = np.column_stack([rec.joint_position, np.zeros(rec.joint_t_ns.size)])
    code, out, err = _localize(
        _write(tmp_path / "x.mcap", rec, joint_names=(*rec.joint_names, "gripper"),
               joint_position=extra), tmp_path)  # fmt: skip
    _clean(code, out, err)
    assert code == 0 and "1 collision" in out
    short = _write(tmp_path / "y.mcap", rec, joint_names=rec.joint_names[:2],
                   joint_position=rec.joint_position[:, :2])  # fmt: skip
    code, out, err = _localize(short, tmp_path)
    _clean(code, out, err, "y.mcap")
    assert code == 1
    assert err.strip().splitlines()[0] == (
        f"error: {short}: joint channel has no data for moving joint(s) joint3 of the model; "
        "record them, or give each a constant position in the settings ([joints.fixed] "
        "joint3 = POSITION)."
    )
    # The static arm's joint3 fixed at its recorded value: the same events as the full log.
    q3 = float(rec.joint_position[0, 2])
    assert np.ptp(rec.joint_position[:, 2]) < 1e-3
    toml = tmp_path / "fixed.toml"
    toml.write_text(Path(TOML).read_text() + f"\n[joints.fixed]\njoint3 = {q3!r}\n")
    out_dir = tmp_path / "out"
    out_dir.mkdir(exist_ok=True)
    code, out, err = cs(
        "localize",
        str(short),
        "--no-mcap",
        "--config",
        str(toml),
        "--csv",
        str(out_dir / "fixed.csv"),
    )
    _clean(code, out, err)
    assert code == 0 and "1 collision" in out
    _note(out, "^note: joints: joint3 held at the settings' .joints.fixed. position")
    full = _write(tmp_path / "z.mcap", rec)
    code, out, err = cs(
        "localize", str(full), "--no-mcap", "--config", TOML, "--csv", str(out_dir / "full.csv")
    )
    assert code == 0
    import csv

    with open(out_dir / "fixed.csv") as fa, open(out_dir / "full.csv") as fb:
        a, b = list(csv.DictReader(fa)), list(csv.DictReader(fb))
    assert len(a) == len(b) == 1
    for key in ("point_x", "point_y", "point_z", "force_x", "force_y", "force_z"):
        assert abs(float(a[0][key]) - float(b[0][key])) < 2e-3, key


def _rosbags_log(path: Path, rec: Recording, n_pos: int = 3,
                 ft_t_ns: np.ndarray | None = None,
                 joint_stamps: np.ndarray | None = None) -> Path:  # fmt: skip
    """A ROS 2 bag written by rosbags, not by us: every other JointState carries only n_pos
    positions for its 3 names; ft_t_ns / joint_stamps replace the header stamps (the bag's
    receive times stay the original, sorted ones)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    JointState, WrenchStamped = ts.types["sensor_msgs/msg/JointState"], ts.types[
        "geometry_msgs/msg/WrenchStamped"]  # fmt: skip
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    Wrench, Vector3 = ts.types["geometry_msgs/msg/Wrench"], ts.types["geometry_msgs/msg/Vector3"]
    String = ts.types["std_msgs/msg/String"]

    def hdr(t: int, frame: str = "") -> object:
        return Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id=frame)

    with Writer(path, version=9) as w:
        cj = w.add_connection("/joint_states", JointState.__msgtype__, typestore=ts)
        cf = w.add_connection("/ft_sensor", WrenchStamped.__msgtype__, typestore=ts)
        cu = w.add_connection("/robot_description", String.__msgtype__, typestore=ts)
        t0 = int(rec.ft_t_ns[0])
        w.write(cu, t0, ts.serialize_cdr(String(data=rec.urdf), String.__msgtype__))
        ft_h = rec.ft_t_ns if ft_t_ns is None else ft_t_ns
        for t, th, f in zip(rec.ft_t_ns.tolist(), ft_h.tolist(), rec.wrench, strict=True):
            msg = WrenchStamped(
                header=hdr(th, rec.ft_frame),
                wrench=Wrench(
                    force=Vector3(x=f[0], y=f[1], z=f[2]), torque=Vector3(x=f[3], y=f[4], z=f[5])
                ),
            )
            w.write(cf, t, ts.serialize_cdr(msg, WrenchStamped.__msgtype__))
        j_h = (rec.joint_t_ns if joint_stamps is None else joint_stamps).tolist()
        for k, (t, q) in enumerate(zip(rec.joint_t_ns.tolist(), rec.joint_position, strict=True)):
            n = n_pos if k % 2 else 3  # every other message is short
            msg = JointState(header=hdr(j_h[k]), name=list(rec.joint_names), position=q[:n].copy(),
                             velocity=np.zeros(0), effort=np.zeros(0))  # fmt: skip
            w.write(cj, t, ts.serialize_cdr(msg, JointState.__msgtype__))
    return path


def test_jointstate_with_mismatched_array_lengths(tmp_path: Path, rec: Recording) -> None:
    log = _rosbags_log(tmp_path / "bag", rec, n_pos=2)
    code, out, err = _localize(log, tmp_path)
    _clean(code, out, err)
    assert code == 0, err
    # The short messages lack joint3: NaN there, dropped with a count (half the messages).
    n_short = rec.joint_t_ns.size // 2
    assert _count(_note(out, "^note: joints: dropped .* NaN")) == n_short


def test_wrench_frame_that_is_not_a_urdf_link(tmp_path: Path, rec: Recording) -> None:
    code, out, err = _localize(_write(tmp_path / "x.mcap", rec, ft_frame="ati_mini45"), tmp_path)
    assert code == 1
    _clean(code, out, err)
    assert "ati_mini45" in err and "link" in err


def test_empty_logs(tmp_path: Path, rec: Recording) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    code, out, err = _localize(empty, tmp_path)
    assert code == 1 and "empty" in err
    _clean(code, out, err, "empty.mcap")
    none = _write(tmp_path / "none.mcap", rec, ft_t_ns=rec.ft_t_ns[:0], wrench=rec.wrench[:0],
                  joint_t_ns=rec.joint_t_ns[:0], joint_position=rec.joint_position[:0],
                  current_t_ns=None, current_names=(), current=None, urdf=None)  # fmt: skip
    for cmd in ("info", "localize"):
        code, out, err = cs("info", str(none)) if cmd == "info" else _localize(none, tmp_path)
        _clean(code, out, err, "none.mcap")
    assert (code == 1 and "no readable messages" in err) or "no WrenchStamped" in err


def test_logs_with_only_some_roles(tmp_path: Path, rec: Recording) -> None:
    # Joints only: the F/T role is missing, and the message says what the log has.
    from rosbags.rosbag1 import Writer  # noqa: F401 - ensures rosbags is importable here

    only_joints = tmp_path / "joints.mcap"
    write_log(only_joints, "mcap", ft_t_ns=rec.ft_t_ns[:0], wrench=rec.wrench[:0],
              ft_frame="", joint_t_ns=rec.joint_t_ns, joint_names=rec.joint_names,
              joint_position=rec.joint_position, urdf=rec.urdf,
              topics={"ft": "/unused"})  # fmt: skip
    code, out, err = _localize(only_joints, tmp_path)
    assert code == 1
    _clean(code, out, err, "joints.mcap")
    assert "--ft-topic" in err
    # No currents: fine (they are optional). No URDF: a hint to pass one, then --robot works.
    code, out, err = _localize(
        _write(tmp_path / "nocur.mcap", rec, current_t_ns=None, current_names=(), current=None),
        tmp_path)  # fmt: skip
    _clean(code, out, err)
    assert code == 0 and "1 collision" in out
    nourdf = _write(tmp_path / "nourdf.mcap", rec, urdf=None)
    code, out, err = _localize(nourdf, tmp_path)
    assert code == 1 and "--urdf FILE or --robot NAME" in err
    _clean(code, out, err, "nourdf.mcap")
    code, out, err = _localize(nourdf, tmp_path, "--robot", "paper-arm")
    assert code == 0 and "1 collision" in out


# --------------------------------------------------------------------------- outputs


def test_output_equal_to_an_input_is_refused(tmp_path: Path, rec: Recording) -> None:
    log = _write(tmp_path / "x.mcap", rec)
    bag = _write(tmp_path / "bag", rec, "ros2")
    urdf = tmp_path / "r.urdf"
    urdf.write_text(rec.urdf or "")
    before = {p: sha256_tree(p) for p in (log, bag, urdf)}
    cases = [
        (log, ["-o", str(log)]),
        (log, ["-o", str(tmp_path / "o.mcap"), "--csv", str(log)]),
        (bag, ["-o", str(bag / "inside.mcap")]),
        (bag, ["-o", str(next(bag.glob("*.db3")))]),
        (log, ["-o", str(urdf), "--urdf", str(urdf)]),
        (log, ["-o", str(tmp_path / "same"), "--csv", str(tmp_path / "same")]),
    ]
    for src, args in cases:
        code, out, err = cs("localize", str(src), "--config", TOML, *args)
        assert code == 1, (args, err)
        _clean(code, out, err)
        assert "refusing to write" in err or "two outputs" in err, err
    assert {p: sha256_tree(p) for p in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag", "r.urdf", "x.mcap"]


@pytest.mark.parametrize("where", ["annotated", "csv", "interrupt"])
def test_failure_during_write_leaves_nothing(
    tmp_path: Path, rec: Recording, monkeypatch: pytest.MonkeyPatch, where: str
) -> None:
    from collision_sensing.io import mcap_raw

    log = _write(tmp_path / "x.mcap", rec)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("not ours")
    if where == "annotated":  # the disk fills up halfway through the annotated MCAP

        def finish(self):  # type: ignore[no-untyped-def]
            self.f.write(b"\0" * 1000)
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(mcap_raw.McapWriter, "finish", finish)
    else:  # the CSV, written after the MCAP, fails (or the user presses Ctrl-C there)
        exc: BaseException = (
            OutputError("Could not write e.csv: No space left on device.")
            if where == "csv" else KeyboardInterrupt()
        )  # fmt: skip

        def write_csv(path, events):  # type: ignore[no-untyped-def]
            # Write half the file for real into the temp file, then fail.
            import tempfile

            fd, tmp = tempfile.mkstemp(prefix=f".{Path(path).name}.", suffix=".tmp",
                                       dir=Path(path).parent)  # fmt: skip
            try:
                os.write(fd, b"event,log,t_onset\n1,x,")
                raise exc
            finally:
                os.close(fd)
                Path(tmp).unlink(missing_ok=True)

        monkeypatch.setattr("collision_sensing.app.process.write_events_csv", write_csv)
    code, stdout, err = cs("localize", str(log), "--config", TOML, "-o", str(out / "o.mcap"),
                           "--csv", str(out / "e.csv"))  # fmt: skip
    expected = 130 if where == "interrupt" else 1
    assert code == expected, err
    if where != "interrupt":
        _clean(code, stdout, err)
        assert "No space left on device" in err
    assert leftovers(out, {"keep.txt"}) == []


def test_interrupt_inside_the_annotated_writer_leaves_no_temp_file(
    tmp_path: Path, rec: Recording, monkeypatch: pytest.MonkeyPatch
) -> None:
    from collision_sensing.io import mcap_raw
    from collision_sensing.io.writer import write_annotated

    log = _write(tmp_path / "x.mcap", rec)

    def finish(self):  # type: ignore[no-untyped-def]
        self.f.write(b"\0" * 1000)
        raise KeyboardInterrupt

    monkeypatch.setattr(mcap_raw.McapWriter, "finish", finish)
    with pytest.raises(KeyboardInterrupt):
        write_annotated(log, tmp_path / "o.mcap", ext_t_ns=rec.ft_t_ns, ext_wrench=rec.wrench,
                        frame="ft_sensor", events=[])  # fmt: skip
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap"]


def test_outputs_get_the_usual_file_mode(tmp_path: Path, rec: Recording) -> None:
    log = _write(tmp_path / "x.mcap", rec)
    mask = os.umask(0o022)
    try:
        code, _out, err = cs("localize", str(log), "--config", TOML, "-o", str(tmp_path / "o.mcap"),
                            "--csv", str(tmp_path / "e.csv"))  # fmt: skip
    finally:
        os.umask(mask)
    assert code == 0, err
    for p in ("o.mcap", "e.csv"):  # mkstemp's 0600 would hide them from other users
        assert stat.S_IMODE((tmp_path / p).stat().st_mode) == 0o644, p


def test_output_folder_that_does_not_exist(tmp_path: Path, rec: Recording) -> None:
    # one rule for every command (issue 19): a missing output folder is created, and said so
    log = _write(tmp_path / "x.mcap", rec)
    code, out, err = cs("localize", str(log), "--config", TOML,
                        "-o", str(tmp_path / "no" / "o.mcap"))  # fmt: skip
    assert code == 0, err
    assert (tmp_path / "no" / "o.mcap").is_file()
    assert f"note: created the folder {tmp_path / 'no'} (it did not exist)" in out
    _clean(code, out, err)


# --------------------------------------------------------------------------- third-party logs


def _third_party_logs(root: Path) -> list[Path]:
    logs = sorted(root.glob("mcap-conformance/*.mcap"))
    logs += sorted(p for p in (root / "rosbag2").iterdir() if p.is_dir())
    logs += sorted(root.glob("ros2-db3/*.db3"))
    return logs


def test_every_third_party_log_is_handled_cleanly(third_party: Path, tmp_path: Path) -> None:
    logs = _third_party_logs(third_party)
    assert len(logs) >= 160
    out = tmp_path / "out"
    out.mkdir()
    failures, outcomes = [], {"info": [0, 0], "localize": [0, 0]}
    for log in logs:
        before = sha256_tree(log)
        for cmd in ("info", "localize"):
            args = ["-o", str(out / "o.mcap")] if cmd == "localize" else []
            o = run_cs(cmd, str(log), *args)
            outcomes[cmd][min(o.code, 1)] += 1
            bad = problems(o, expect_name=log.name)
            if leftovers(out, {"o.mcap"} if o.code == 0 else set()):
                bad.append(f"left {leftovers(out, set())}")
            if bad:
                failures.append(f"{cmd} {log.relative_to(third_party)}: {bad}")
            for p in out.iterdir():
                p.unlink()
        assert sha256_tree(log) == before, log
    assert not failures, "\n".join(failures[:20])
    # info reads every one of them; none has a F/T channel, so localize rejects each with a reason.
    assert outcomes["info"] == [len(logs), 0], outcomes
    assert outcomes["localize"] == [0, len(logs)], outcomes


def test_third_party_localize_reasons_name_the_missing_role(third_party: Path) -> None:
    code, _, err = cs("localize", str(third_party / "rosbag2" / "mcap_talker"))
    assert code == 1
    assert "no WrenchStamped channel (F/T sensor)" in err and "/topic" in err
    code, _, err = cs("localize", str(third_party / "mcap-conformance" / "NoData.mcap"))
    assert code == 1 and "NoData.mcap" in err


def test_unexpected_errors_are_ours(tmp_path: Path) -> None:
    # A directory, a fifo-less path, a file without permission: all CollisionSensingErrors.
    d = tmp_path / "dir"
    d.mkdir()
    for target in (d, tmp_path / "missing.bag"):
        code, out, err = cs("info", str(target))
        assert code == 1
        _clean(code, out, err, target.name)
    assert issubclass(OutputError, CollisionSensingError)


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_log_cut_off_at_the_end_is_read_up_to_the_damage(
    tmp_path: Path, rec: Recording, fmt: str
) -> None:
    log = _write(tmp_path / ("x.mcap" if fmt == "mcap" else "x.bag"), rec, fmt, chunk_size=16384)
    data = log.read_bytes()
    log.write_bytes(data[: int(len(data) * 0.8)])  # a recorder killed at 80 %
    code, out, err = _localize(log, tmp_path)
    _clean(code, out, err)
    assert code == 0
    warn = [ln for ln in err.splitlines() if "cut off" in ln]
    # issue 19: the warning states the time read, not a share of the bytes
    assert warn and "% of the file" not in warn[0] and "x." in warn[0], err
    m = re.search(r"the first ([\d.]+) s of messages \(t = ([\d.]+) to ([\d.]+) s\)", warn[0])
    assert m, warn[0]
    read_s, t0, t1 = (float(g) for g in m.groups())
    assert read_s == pytest.approx(t1 - t0, abs=0.06)
    full_s = (rec.ft_t_ns[-1] - rec.ft_t_ns[0]) * 1e-9
    assert 0.4 * full_s < read_s < 0.9 * full_s
    n = int(re.search(r"collisions? \((\d+) F/T samples, ([\d.]+) s", out).group(1))
    assert 0.4 * rec.ft_t_ns.size < n < 0.9 * rec.ft_t_ns.size
    table_s = float(re.search(r"F/T samples, ([\d.]+) s from", out).group(1))
    assert abs(table_s - read_s) < 0.15  # the table's span: what was analysed of what was read


# --- hostile mesh files: refused in bounded time and memory, with a clear message ---------------


def _mesh_urdf(tmp_path: Path, mesh: str) -> Path:
    urdf = tmp_path / "r.urdf"
    urdf.write_text(
        '<robot name="h"><link name="base"/><joint name="j" type="revolute"><parent link="base"/>'
        '<child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
        '</joint><link name="b"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" '
        'iyy="0.01" iyz="0" izz="0.01"/></inertial><collision><geometry>'
        f'<mesh filename="{mesh}"/></geometry></collision></link></robot>'
    )
    return urdf


def _refused(tmp_path: Path, mesh: str, match: str) -> None:
    import resource
    import time

    from collision_sensing.app.config import load_arm
    from collision_sensing.errors import ModelError

    urdf = _mesh_urdf(tmp_path, mesh)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with pytest.raises(ModelError, match=match) as e:
        load_arm(urdf_path=str(urdf), robot=None, urdf_text=None, sensor_frame="base", origin="t")
    assert time.perf_counter() - t0 < 5.0
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 200_000  # kB
    assert "\n" not in str(e.value) and "<link 'b'>" in str(e.value)


def test_stl_header_claiming_a_billion_triangles(tmp_path: Path) -> None:
    import struct

    (tmp_path / "big.stl").write_bytes(b"\0" * 80 + struct.pack("<I", 10**9) + b"\0" * 500)
    _refused(tmp_path, "big.stl", r"binary STL header claims 1000000000 triangles, over the")
    (tmp_path / "cut.stl").write_bytes(b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 500)
    _refused(tmp_path, "cut.stl", r"claims 1000 triangles but the file holds 10: it is truncated")


def test_dae_entity_bomb(tmp_path: Path) -> None:
    ents = '<!ENTITY a "aaaaaaaaaa">' + "".join(
        f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">' for i in range(8)
    )
    (tmp_path / "bomb.dae").write_text(
        f'<?xml version="1.0"?><!DOCTYPE COLLADA [{ents}]><COLLADA><asset>&i;</asset></COLLADA>'
    )
    _refused(tmp_path, "bomb.dae", r"the DAE declares XML entities; a Collada file needs none")


def test_two_gigabyte_mesh(tmp_path: Path) -> None:
    with open(tmp_path / "huge.stl", "wb") as fh:  # sparse: no disk used
        fh.truncate(2 * 1024**3)
    _refused(tmp_path, "huge.stl", r"the file is 2048 MiB, over the 256 MiB limit")


def test_two_gigabyte_mesh_path(tmp_path: Path) -> None:
    """A mesh file name of absurd length is refused by the URDF parser before any lookup."""
    from collision_sensing.core.urdf import load_urdf
    from collision_sensing.errors import ModelError

    text = _mesh_urdf(tmp_path, "a" * 5_000_000 + ".stl").read_text()
    with pytest.raises(ModelError, match=r"<mesh filename> is 5000004 characters long"):
        load_urdf(text)
