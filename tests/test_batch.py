"""`cs batch` over a folder of mixed-format simulated logs with two corrupt ones: the same events as
one `cs localize` per log, the same CSVs on a Dask cluster, a clean Ctrl-C and a resume."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.app.batch import find_logs, output_names
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import simulate, write_simulation

from .cli_run import cs

REPO = Path(__file__).resolve().parents[1]
URDF = builtin_urdf("paper-arm")
#: (file name, scenario, seed, format): 12 simulated logs of 3 s, in all four formats.
SIMS = [
    ("static_a.mcap", "static", 11, "mcap"),
    ("moving_a.mcap", "moving", 12, "mcap"),
    ("sliding_a.mcap", "sliding", 13, "mcap"),
    ("static_b.bag", "static", 14, "bag"),
    ("moving_b.bag", "moving", 15, "bag"),
    ("async_b.bag", "async", 16, "bag"),
    ("moving_c", "moving", 17, "ros2"),
    ("static_c", "static", 18, "ros2"),
    ("ambiguous_c", "ambiguous", 19, "ros2"),
    ("moving_d.mcap", "moving", 20, "mcap"),
    ("static_e.bag", "static", 21, "bag"),
    ("bare_src", "moving", 22, "ros2"),  # its .db3 is moved out: a bare sqlite3 file
]
#: Copies under other names, two of them sharing a stem with a log elsewhere in the tree.
COPIES = [
    ("static_a.mcap", "fleet/robot1/static_a.mcap"),
    ("static_a.mcap", "fleet/robot2/static_a.mcap"),
    ("moving_b.bag", "fleet/robot1/moving_b.bag"),
    ("moving_c", "fleet/robot2/moving_c"),
    ("moving_a.mcap", "copy_moving_a.mcap"),
    ("static_b.bag", "copy_static_b.bag"),
    ("sliding_a.mcap", "fleet/sliding_a.mcap"),
    ("moving_d.mcap", "moving_d.bag.mcap"),
]
CORRUPT = {
    "notes.mcap": "is not a log cs can read",  # a text file named .mcap
    "garbage.bag": "is not a log cs can read",  # random bytes
}


@pytest.fixture(scope="module")
def logs_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, tuple[int, float]]]:
    """The batch folder and, per simulated log name, (F/T samples, F/T span s) as simulated."""
    d = tmp_path_factory.mktemp("fleet")
    truth: dict[str, tuple[int, float]] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, scen, seed, fmt in SIMS:
            sim = simulate(scen, urdf=URDF, sensor_link="ft_sensor", seed=seed, duration_s=3.0)
            write_simulation(sim, d / name, fmt)
            r = sim.recording
            truth[name] = (r.n_ft, r.duration_s)
    # a bare .db3 (no metadata.yaml beside it)
    shutil.move(d / "bare_src" / "bare_src.db3", d / "bare.db3")
    shutil.rmtree(d / "bare_src")
    truth["bare.db3"] = truth.pop("bare_src")
    for src, dst in COPIES:
        (d / dst).parent.mkdir(parents=True, exist_ok=True)
        if (d / src).is_dir():
            shutil.copytree(d / src, d / dst)
        else:
            shutil.copy2(d / src, d / dst)
        truth[dst] = truth[src]
    (d / "notes.mcap").write_text("These are not the logs you are looking for.\n")
    (d / "garbage.bag").write_bytes(np.random.default_rng(7).bytes(3000))
    return d, truth


def _rows(p: Path) -> list[dict[str, str]]:
    with p.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def local_run(logs_dir, tmp_path_factory) -> tuple[Path, int, str]:
    d, _ = logs_dir
    out = tmp_path_factory.mktemp("batch_out")
    code, stdout, stderr = cs("batch", str(d), "--out-dir", str(out), "--jobs", "2")
    return out, code, stdout + stderr


def test_batch_reports_failures_and_matches_single_runs(logs_dir, local_run, tmp_path):
    d, truth = logs_dir
    out, code, text = local_run
    assert code == 1, text
    rows = _rows(out / "summary.csv")
    assert len(rows) == len(truth) + len(CORRUPT) == 22
    failed = {Path(r["log"]).name: r["reason"] for r in rows if r["status"] == "failed"}
    assert set(failed) == set(CORRUPT)
    for name, why in CORRUPT.items():
        assert why in failed[name]
        assert "\n" not in failed[name]
        assert f"{d / name}: " in text and why in text  # listed by name and reason
    assert "2 logs failed" in text
    assert "\x1b[" not in text  # not a terminal: no bars, no colour
    assert "20 ok, 2 failed" in text
    # every log found once, each format seen; samples and durations as simulated
    ok = [r for r in rows if r["status"] == "ok"]
    assert {r["format"] for r in ok} == {"mcap", "ros1", "ros2", "sqlite"}
    for r in ok:
        rel = Path(r["log"]).relative_to(d).as_posix()
        n, dur = truth[rel]
        assert int(r["samples"]) <= n and int(r["samples"]) >= n - 20
        assert abs(float(r["duration_s"]) - dur) < 0.02
        assert int(r["events"]) >= 1
    names = [r["name"] for r in rows]
    assert len(set(names)) == len(names)
    assert {"fleet__robot1__static_a", "fleet__robot2__static_a", "static_a"} <= set(names)

    # the combined CSV is the concatenation of one `cs localize --csv` per log, in summary order
    parts: list[str] = []
    for i, r in enumerate(ok):
        single = tmp_path / f"{i}.csv"
        c, so, se = cs(
            "localize", r["log"], "-o", str(tmp_path / f"{i}.mcap"), "--csv", str(single), "-q"
        )
        assert c == 0, so + se
        lines = single.read_text().splitlines(keepends=True)
        if not parts:
            parts.append(lines[0])
        parts.extend(lines[1:])
        assert int(r["events"]) == len(lines) - 1
        assert (out / f"{r['name']}.events.csv").read_bytes() == single.read_bytes()
        if i == 0:  # the annotated MCAP too, byte for byte
            assert (out / f"{r['name']}.annotated.mcap").read_bytes() == (
                tmp_path / f"{i}.mcap"
            ).read_bytes()
    combined = (out / "events.csv").read_text()
    assert combined == "".join(parts)
    assert sum(int(r["events"]) for r in ok) == len(combined.splitlines()) - 1
    assert not list(out.glob(".*.tmp"))


def test_batch_on_dask_cluster_gives_identical_csvs(logs_dir, local_run, tmp_path):
    from dask.distributed import LocalCluster

    d, _ = logs_dir
    ref, _, _ = local_run
    out = tmp_path / "dask"
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        code, so, se = cs(
            "batch", str(d), "--out-dir", str(out), "--scheduler", cluster.scheduler_address
        )
    assert code == 1, so + se
    assert (out / "events.csv").read_bytes() == (ref / "events.csv").read_bytes()
    strip = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert strip(_rows(out / "summary.csv")) == strip(_rows(ref / "summary.csv"))
    for p in ref.glob("*.events.csv"):
        assert (out / p.name).read_bytes() == p.read_bytes()


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_interrupt_leaves_no_partial_files_and_skip_existing_resumes(logs_dir, local_run, tmp_path):
    d, _ = logs_dir
    ref, _, _ = local_run
    out = tmp_path / "resume"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "collision_sensing",
            "batch",
            str(d),
            "--out-dir",
            str(out),
            "--jobs",
            "1",
            "--verbose",
        ],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    # No clock: wait (blocking reads) for the 4th successful log's line, which is printed after its
    # outputs are in place; then freeze the whole group at once, so that the Ctrl-C arrives at a
    # known point however loaded the machine is.
    finished, head = 0, []
    while finished < 4:
        line = proc.stderr.readline()
        assert line, "the batch ended before 4 logs were finished: " + "".join(head)
        head.append(line)
        finished += line.startswith("ok ")
    os.killpg(proc.pid, signal.SIGSTOP)
    assert proc.poll() is None, "the batch finished before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C: to the whole process group, workers too
    os.killpg(proc.pid, signal.SIGCONT)
    so, se = proc.communicate(timeout=60)
    se = "".join(head) + se
    assert proc.returncode == 130, so + se
    assert "interrupted" in se and "--skip-existing" in se, so + se

    files = sorted(p.name for p in out.iterdir())
    assert not [f for f in files if f.endswith(".tmp") or f.startswith(".")], files
    assert "events.csv" not in files, files
    done = {f.removesuffix(".events.csv") for f in files if f.endswith(".events.csv")}
    mcaps = {f.removesuffix(".annotated.mcap") for f in files if f.endswith(".annotated.mcap")}
    n_ok = len(list(ref.glob("*.events.csv")))
    assert done == mcaps and 4 <= len(done) < n_ok, (files, se)  # outputs in complete pairs
    for name in done:  # and each is complete: the same bytes as the uninterrupted run
        assert (out / f"{name}.events.csv").read_bytes() == (
            ref / f"{name}.events.csv"
        ).read_bytes()
        assert (out / f"{name}.annotated.mcap").stat().st_size == (
            ref / f"{name}.annotated.mcap"
        ).stat().st_size
    summary = _rows(out / "summary.csv")
    assert {r["name"] for r in summary if r["status"] == "ok"} == done, (summary, files)
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}

    code, so, se = cs("batch", str(d), "--out-dir", str(out), "--jobs", "2", "--skip-existing")
    assert code == 1, so + se
    rows = _rows(out / "summary.csv")
    skipped = {r["name"] for r in rows if r["status"] == "skipped"}
    assert skipped == done, rows
    assert f"{20 - len(done)} ok, 2 failed, {len(done)} skipped" in so, so + se
    for name in done:  # not redone
        for f in (f"{name}.events.csv", f"{name}.annotated.mcap"):
            assert (out / f).stat().st_mtime_ns == mtimes[f]
    skipped_rows = [r for r in rows if r["status"] == "skipped"]
    ref_rows = {r["name"]: r for r in _rows(ref / "summary.csv")}
    for r in skipped_rows:  # stats carried over from the interrupted run's summary
        assert r["samples"] == ref_rows[r["name"]]["samples"]
        assert r["events"] == ref_rows[r["name"]]["events"]
    assert (out / "events.csv").read_bytes() == (ref / "events.csv").read_bytes()


def test_find_logs_and_unique_names(tmp_path):
    (tmp_path / "a.mcap").write_bytes(b"x")
    (tmp_path / "a.bag").write_bytes(b"x")
    (tmp_path / "a.annotated.mcap").write_bytes(b"x")  # an output of cs localize: not an input
    (tmp_path / ".hidden.mcap").write_bytes(b"x")
    (tmp_path / "notes.txt").write_text("x")
    bag = tmp_path / "run" / "bag1"
    bag.mkdir(parents=True)
    (bag / "metadata.yaml").write_text("x")
    (bag / "bag1_0.db3").write_bytes(b"x")  # inside a bag directory: part of it
    (tmp_path / "run" / "loose.db3").write_bytes(b"x")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "b.mcap").write_bytes(b"x")  # the output folder is not searched
    found = find_logs([tmp_path], exclude=[tmp_path / "out"])
    rel = [p.relative_to(tmp_path).as_posix() for p in found]
    assert rel == ["a.bag", "a.mcap", "run/bag1", "run/loose.db3"]
    assert output_names(found) == ["a_bag", "a_mcap", "bag1", "loose"]
    assert [p.name for p in find_logs([tmp_path], ["*.mcap"])] == [
        "a.annotated.mcap",
        "a.mcap",
        "b.mcap",
    ]
    assert [p.name for p in find_logs([tmp_path], ["run/*"])] == ["bag1", "loose.db3"]
    # the same file twice (and its bag directory named by its metadata.yaml) is one log
    assert find_logs([bag, bag / "metadata.yaml", tmp_path / "a.mcap", tmp_path / "a.mcap"]) == [
        bag,
        tmp_path / "a.mcap",
    ]
    x, y = tmp_path / "x" / "r.mcap", tmp_path / "y" / "r.mcap"
    assert output_names([x, y, tmp_path / "r.mcap"]) == ["x__r", "y__r", "r"]
    code, _so, se = cs("batch", str(tmp_path / "nope"), "--out-dir", str(tmp_path / "o"))
    assert code == 1 and "does not exist" in se
    code, _so, se = cs(
        "batch", str(tmp_path / "run"), "--glob", "*.xyz", "--out-dir", str(tmp_path / "o")
    )
    assert code == 1 and "no logs found" in se
    # --quiet: nothing on stdout, the failures (these files are not logs) on stderr; an earlier
    # run's outputs of a log that fails now are removed, another log's are not
    q = tmp_path / "q"
    q.mkdir()
    stale = [q / "bag1.annotated.mcap", q / "bag1.events.csv", q / "bag1.event1.png"]
    other = q / "bag1.x.event1.png"
    for p in [*stale, other]:
        p.write_bytes(b"old")
    code, so, se = cs("batch", str(tmp_path / "run"), "--out-dir", str(q), "-q")
    assert code == 1 and so == ""
    assert "2 logs failed" in se and "bag1" in se and "loose.db3" in se
    assert not any(p.exists() for p in stale) and other.exists()


def test_batch_plots_one_per_log_and_event(tmp_path):
    pytest.importorskip("matplotlib")
    src = REPO / "sample_logs"
    out = tmp_path / "o"
    code, so, se = cs(
        "batch",
        str(src / "paper_static.mcap"),
        str(src / "paper_async.bag"),
        "--out-dir",
        str(out),
        "--plots",
        str(out),
        "--config",
        str(src / "paper_static.toml"),
        "--verbose",
    )
    assert code == 0, so + se
    assert f"ok     {src / 'paper_static.mcap'}: 4 events, 6000 samples" in se
    for name in ("paper_static", "paper_async"):
        n = len(_rows(out / f"{name}.events.csv"))
        assert n == len(_rows(src / f"{name}.truth.csv"))
        assert (out / f"{name}.timeline.png").stat().st_size > 10_000
        assert sorted(p.name for p in out.glob(f"{name}.event*.png")) == sorted(
            f"{name}.event{k}.png" for k in range(1, n + 1)
        )


def crash_on_boom(path, name, out_dir, opts, plots=False, log=None):
    """A stand-in for process_log whose worker dies (as on a segfault) on logs named boom*."""
    from collision_sensing.app.batch import _say, process_log

    _say(name, "read")
    if name.startswith("boom"):
        os._exit(70)
    return process_log(path, name, out_dir, opts, plots, log)


def test_a_crashing_worker_costs_one_log(tmp_path):
    from collision_sensing.app.batch import LogResult, Observer, _Item, _run_local
    from collision_sensing.app.options import Options

    src = REPO / "sample_logs"
    logs = [src / "paper_static.mcap", src / "paper_async.bag", src / "paper_moving_ros2"]
    items = [_Item(p, n, str(p)) for p, n in zip(logs, ["a", "boom", "c"], strict=True)]
    results: dict[str, LogResult] = {}
    _run_local(items, tmp_path, Options(), False, 2, results, Observer(), task=crash_on_boom)
    assert results["boom"].status == "failed" and "worker process died" in results["boom"].reason
    assert results["a"].status == "ok" and results["c"].status == "ok"
    assert results["a"].events == 4 and results["c"].events == 2


def test_progress_bar_on_a_terminal_only(tmp_path):
    """On a terminal (a pty here) the batch bar and the running logs' phases show; the piped runs
    of the other tests carry no escape codes."""
    import pty

    src = REPO / "sample_logs"
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "collision_sensing",
            "batch",
            str(src / "paper_static.mcap"),
            str(src / "paper_moving.mcap"),
            "--out-dir",
            str(tmp_path / "o"),
            "--jobs",
            "2",
        ],
        env={**_env(), "COLUMNS": "120", "TERM": "xterm"},
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=slave,
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    so, _ = proc.communicate(timeout=120)
    os.close(master)
    tty = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, tty
    assert "batch (2 workers)" in tty and "\x1b[" in tty  # the bar, drawn with escape codes
    assert "paper_static: " in tty or "paper_moving: " in tty  # a running log's phase line
    assert b"\x1b[" not in so  # stdout is a pipe: plain text
    assert b"batch: 2 logs: 2 ok, 0 failed, 0 skipped" in so


def test_batch_takes_the_calibration_options(tmp_path):
    """--auto-calibrate reaches every log of a batch; --calibration with it is refused (usage)."""
    import shutil

    from .cli_run import cs

    src = Path(__file__).resolve().parents[1] / "sample_logs"
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copy(src / "paper_moving.mcap", logs)
    code, out, err = cs(
        "batch",
        str(logs),
        "--out-dir",
        str(tmp_path / "out"),
        "--jobs",
        "1",
        "--auto-calibrate",
        "--config",
        str(src / "paper_moving.toml"),
    )
    assert code == 0, err
    rows = (tmp_path / "out" / "events.csv").read_text().splitlines()
    assert len(rows) == 1 + 6  # header + the six collisions of the sample log
    code, out, err = cs(
        "batch",
        str(logs),
        "--out-dir",
        str(tmp_path / "out2"),
        "--auto-calibrate",
        "--calibration",
        str(tmp_path / "c.toml"),
    )
    assert code == 2


def test_skip_existing_redoes_other_settings_and_a_second_batch_merges(tmp_path):
    """Issue 19: `--skip-existing` after changing --solver (or the settings file's contents)
    redoes the logs, as summary.csv's settings_hash shows; a second batch with fewer logs into the
    same folder keeps the earlier ones in events.csv and summary.csv, and says so."""
    import shutil

    src = REPO / "sample_logs"
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("paper_static.mcap", "paper_ambiguous.mcap"):
        shutil.copy(src / name, logs)
    out = tmp_path / "out"
    cfg = tmp_path / "s.toml"
    shutil.copy(src / "paper_static.toml", cfg)
    base = ("--out-dir", str(out), "--jobs", "1", "--config", str(cfg))
    code, _, err = cs("batch", str(logs), *base)
    assert code == 0, err
    rows = _rows(out / "summary.csv")
    assert list(rows[0])[-1] == "settings_hash"
    first = {r["name"]: r["settings_hash"] for r in rows}
    assert len(set(first.values())) == 1 and len(next(iter(first.values()))) == 16
    events = (out / "events.csv").read_text().splitlines()
    n_events = len(events) - 1
    assert n_events >= 4
    # the same settings: skipped
    code, o, err = cs("batch", str(logs), *base, "--skip-existing")
    assert code == 0 and "0 ok, 0 failed, 2 skipped" in o, o + err
    # another solver: redone, and said so
    code, o, err = cs("batch", str(logs), *base, "--skip-existing", "--solver", "paper")
    assert code == 0 and "2 ok, 0 failed, 0 skipped" in o, o + err
    assert "2 log(s) redone: their outputs were made with other settings" in o
    second = {r["name"]: r["settings_hash"] for r in _rows(out / "summary.csv")}
    assert second.keys() == first.keys() and not set(second.values()) & set(first.values())
    # the settings file's contents changed (same path): redone too
    cfg.write_text(cfg.read_text().replace("ft_force_n = 0.05", "ft_force_n = 0.06"))
    code, o, err = cs("batch", str(logs), *base, "--skip-existing", "--solver", "paper")
    assert code == 0 and "2 ok" in o and "redone" in o, o + err
    # a second batch with one of the two logs: the other one stays in the combined CSVs
    code, o, err = cs("batch", str(logs / "paper_static.mcap"), *base)
    assert code == 0, err
    assert "also keep 1 log(s) of earlier runs there (paper_ambiguous)" in o
    names = [r["name"] for r in _rows(out / "summary.csv")]
    assert sorted(names) == ["paper_ambiguous", "paper_static"]
    merged = (out / "events.csv").read_text().splitlines()
    assert len(merged) - 1 == n_events
    assert any("paper_ambiguous" in ln for ln in merged[1:])
