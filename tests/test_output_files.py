"""Every output file: the mode the umask gives, written atomically, and no two runs into one folder
colliding (temporary names are unique per write)."""

from __future__ import annotations

import ast
import os
import shutil
import stat
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import collision_sensing
from collision_sensing.errors import OutputError
from collision_sensing.io.atomic import atomic_directory, atomic_write

from .cli_run import cs

SRC = Path(collision_sensing.__file__).parent
SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


@pytest.fixture
def umask() -> Iterator[Callable[[int], None]]:
    """Set the process umask for the test (restored after)."""
    old = os.umask(0o022)
    os.umask(old)

    def set_(mask: int) -> None:
        os.umask(mask)

    yield set_
    os.umask(old)


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file())


def _no_temporaries(folder: Path) -> None:
    left = [p.name for p in folder.rglob(".*")]
    assert left == [], f"temporary files left behind: {left}"


# --------------------------------------------------------------------------- modes, every output


@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_every_output_file_has_the_umask_mode(tmp_path: Path, umask, mask: int) -> None:
    pytest.importorskip("matplotlib")
    umask(mask)
    want_file, want_dir = 0o666 & ~mask, 0o777 & ~mask
    sim = tmp_path / "sim"
    # Simulated logs in the three formats (MCAP, ROS 1, ROS 2 folder), truth CSVs, settings TOMLs.
    for name in ("s.mcap", "s.bag", "s2"):
        code, out, err = cs("simulate", str(sim / name), "--scenario", "static", "--duration", "3")
        assert code == 0, err
    out = tmp_path / "out"
    out.mkdir()
    log, cfg = sim / "s.mcap", sim / "s.toml"
    code, _, err = cs("localize", str(log), "--config", str(cfg), "-o", str(out / "a.mcap"),
                      "--csv", str(out / "a.events.csv"), "--plots", str(out / "png"), "-q")  # fmt: skip
    assert code == 0, err
    code, _, err = cs("export", str(log), "--config", str(cfg), "--csv", str(out / "a.samples.csv"))
    assert code == 0, err
    code, _, err = cs("calibrate", str(log), "--config", str(cfg), "-o", str(out / "cal.toml"))
    assert code == 0, err
    # In a process of its own: batch workers start from a server process that keeps the umask
    # it started with (as a real run's does: the umask is set before cs starts).
    batch = subprocess.run(
        [sys.executable, "-m", "collision_sensing", "batch", str(sim / "s.bag"), "--out-dir",
         str(out / "batch"), "--plots", str(out / "batch"), "--jobs", "1", "-q"],
        env={**os.environ, "PYTHONPATH": str(SRC.parent)}, capture_output=True, text=True,
    )  # fmt: skip
    assert batch.returncode == 0, batch.stderr
    names = {p.relative_to(tmp_path).as_posix() for p in _files(tmp_path)}
    expected = {
        "sim/s.mcap", "sim/s.bag", "sim/s2/s2.db3", "sim/s2/metadata.yaml",
        "sim/s.truth.csv", "sim/s2.truth.csv", "sim/s.toml", "sim/s2.toml",
        "out/a.mcap", "out/a.events.csv", "out/a.samples.csv", "out/cal.toml",
        "out/png/s.timeline.png", "out/png/s.event1.png",
        "out/batch/s.annotated.mcap", "out/batch/s.events.csv", "out/batch/events.csv",
        "out/batch/summary.csv", "out/batch/s.timeline.png", "out/batch/s.event1.png",
    }  # fmt: skip
    assert expected <= names, expected - names
    wrong = {n: oct(_mode(tmp_path / n)) for n in sorted(names) if _mode(tmp_path / n) != want_file}
    assert wrong == {}, f"want {oct(want_file)}"
    assert _mode(sim / "s2") == want_dir  # the ROS 2 bag folder
    _no_temporaries(tmp_path)


def test_paper_outputs_have_the_umask_mode(tmp_path: Path, umask) -> None:
    pytest.importorskip("matplotlib")
    umask(0o022)
    code, _, err = cs("paper", "--out-dir", str(tmp_path), "--samples", "2")
    assert code == 0, err
    files = _files(tmp_path)
    assert {p.name for p in files} == {"experiment1.csv", "experiment2.csv", "figure8.png",
                                       "figure9.png", "report.md"}  # fmt: skip
    assert {oct(_mode(p)) for p in files} == {oct(0o644)}
    _no_temporaries(tmp_path)


# --------------------------------------------------------------------------- atomic


def test_atomic_write_keeps_the_old_file_on_an_error(tmp_path: Path) -> None:
    target = tmp_path / "out.csv"
    target.write_text("old\n")

    def half_write(exc: BaseException) -> None:
        with atomic_write(target, "w") as f:
            f.write("new, half written")
            raise exc

    for exc in (ValueError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            half_write(exc)
        assert target.read_text() == "old\n"
        _no_temporaries(tmp_path)
    with atomic_write(target, "w") as f:
        f.write("new\n")
    assert target.read_text() == "new\n"


def test_atomic_write_errors_name_the_file(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutputError, match=r"Could not write .*file/x\.csv"):
        atomic_write(blocker / "x.csv", "w").__enter__()


def test_atomic_directory_replaces_the_folder_whole(tmp_path: Path) -> None:
    target = tmp_path / "bag"
    target.mkdir()
    (target / "old.db3").write_text("old")

    def half_fill() -> None:
        with atomic_directory(target) as d:
            d.mkdir()
            (d / "new.db3").write_text("half")
            raise RuntimeError

    with pytest.raises(RuntimeError):
        half_fill()
    assert [p.name for p in target.iterdir()] == ["old.db3"]
    with atomic_directory(target) as d:
        d.mkdir()
        (d / "new.db3").write_text("new")
    assert [p.name for p in target.iterdir()] == ["new.db3"]
    _no_temporaries(tmp_path)


def test_an_interrupted_annotated_mcap_leaves_the_previous_one(tmp_path: Path, monkeypatch) -> None:
    from collision_sensing.io import writer

    out, csv = tmp_path / "a.mcap", tmp_path / "a.csv"
    log = SAMPLES / "paper_static.mcap"
    cfg = SAMPLES / "paper_static.toml"
    code, _, err = cs("localize", str(log), "--config", str(cfg), "-o", str(out), "--csv", str(csv))
    assert code == 0, err
    before = out.read_bytes()

    def interrupted(*_a: object, **_k: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(writer, "_add_new_channels", interrupted)
    with pytest.raises(KeyboardInterrupt):
        writer.write_annotated(log, out, ext_t_ns=[0], ext_wrench=[[0.0] * 6], frame="f",
                               events=[])  # fmt: skip
    assert out.read_bytes() == before
    _no_temporaries(tmp_path)


def test_every_file_write_goes_through_io_atomic() -> None:
    """No module but io/atomic.py makes temporary files, renames or opens a file for writing."""
    offenders = []
    for path in SRC.rglob("*.py"):
        if path.relative_to(SRC).as_posix() == "io/atomic.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = (
                f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            )
            bad = name in ("mkstemp", "mkdtemp", "NamedTemporaryFile", "rename", "write_text",
                           "write_bytes", "savefig") and not (
                name == "savefig" and node.args and isinstance(node.args[0], ast.Name)
                and node.args[0].id in ("f", "fh")
            )  # fmt: skip
            if name in ("write_text", "write_bytes"):  # Path's; io.atomic's are plain names
                bad = isinstance(f, ast.Attribute)
            if name == "replace" and isinstance(f, ast.Attribute):
                bad = isinstance(f.value, ast.Name) and f.value.id == "os"
            if name in ("open", "fdopen"):
                modes = [a.value for a in node.args[1:2] if isinstance(a, ast.Constant)]
                modes += [k.value.value for k in node.keywords
                          if k.arg == "mode" and isinstance(k.value, ast.Constant)]  # fmt: skip
                bad = any(isinstance(m, str) and set(m) & set("wax+") for m in modes)
            if bad:
                offenders.append(f"{path.relative_to(SRC)}:{node.lineno} {name}")
    assert offenders == []


# --------------------------------------------------------------------------- concurrent runs


def _race(write: Callable[[int], object], n: int = 6, rounds: int = 5) -> None:
    """n threads call write(k) at the same moment, `rounds` times; every call must succeed."""
    errors: list[BaseException] = []
    for _ in range(rounds):
        barrier = threading.Barrier(n)

        def run(k: int, barrier: threading.Barrier = barrier) -> None:
            try:
                barrier.wait()
                write(k)
            except BaseException as err:
                errors.append(err)

        threads = [threading.Thread(target=run, args=(k,)) for k in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert errors == []


def test_concurrent_writers_of_one_file_never_collide(tmp_path: Path) -> None:
    import numpy as np

    from collision_sensing.app.batch import LogResult, write_summary
    from collision_sensing.app.config import load_arm
    from collision_sensing.core.calibration import calibrate
    from collision_sensing.io.calibration import read_calibration, write_calibration
    from collision_sensing.io.logwrite import write_log
    from collision_sensing.io.open import open_log
    from collision_sensing.io.tables import read_events_csv, write_events_csv, write_samples_csv

    rec = open_log(SAMPLES / "paper_static.mcap")
    arm = load_arm(urdf_path=None, robot=None, urdf_text=rec.urdf, sensor_frame=rec.ft_frame,
                   origin="x")  # fmt: skip
    cal = calibrate([rec], arm)
    expected = (tmp_path / "one.toml", tmp_path / "one.csv")
    write_calibration(expected[0], cal)
    _race(lambda k: write_calibration(tmp_path / "cal.toml", cal))
    assert (tmp_path / "cal.toml").read_bytes() == expected[0].read_bytes()
    read_calibration(tmp_path / "cal.toml")

    events = read_events_csv(SAMPLES / "paper_static.truth.csv")
    write_events_csv(expected[1], events)
    _race(lambda k: write_events_csv(tmp_path / "events.csv", events))
    assert (tmp_path / "events.csv").read_bytes() == expected[1].read_bytes()
    t = np.arange(50, dtype=np.int64)
    _race(lambda k: write_samples_csv(tmp_path / "s.csv", t_ns=t, wrench=np.zeros((50, 6)),
                                      ext_wrench=np.zeros((50, 6)), contact=np.zeros(50, bool),
                                      link=[""] * 50, point=np.full((50, 3), np.nan),
                                      force=np.full((50, 3), np.nan)))  # fmt: skip
    _race(lambda k: write_summary(tmp_path / "summary.csv", [LogResult(f"log{k}", f"n{k}")]))
    for fmt, name in (("mcap", "l.mcap"), ("ros1", "l.bag"), ("ros2", "l2")):
        _race(
            lambda k, fmt=fmt, name=name: write_log(
                tmp_path / name, fmt, ft_t_ns=rec.ft_t_ns[:100], wrench=rec.wrench[:100],
                ft_frame=rec.ft_frame, joint_t_ns=rec.joint_t_ns[:50],
                joint_names=rec.joint_names, joint_position=rec.joint_position[:50],
            ),
            n=4, rounds=2,
        )  # fmt: skip
        assert open_log(tmp_path / name).ft_t_ns.size == 100
    _no_temporaries(tmp_path)


def test_two_cs_localize_runs_into_one_folder(tmp_path: Path) -> None:
    """Two processes writing the same outputs at once: both succeed, the files are whole."""
    log, cfg = SAMPLES / "paper_static.mcap", SAMPLES / "paper_static.toml"
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "collision_sensing", "localize", str(log), "--config", str(cfg),
           "-o", str(out / "a.mcap"), "--csv", str(out / "a.csv"), "-q"]  # fmt: skip
    out.mkdir()
    env = {**os.environ, "PYTHONPATH": str(SRC.parent)}
    procs = [subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    ref = tmp_path / "ref"
    ref.mkdir()
    code, _, err = cs("localize", str(log), "--config", str(cfg), "-o", str(ref / "a.mcap"),
                      "--csv", str(ref / "a.csv"), "-q")  # fmt: skip
    assert code == 0, err
    for name in ("a.mcap", "a.csv"):
        assert (out / name).read_bytes() == (ref / name).read_bytes()
    _no_temporaries(out)
    shutil.rmtree(ref)
