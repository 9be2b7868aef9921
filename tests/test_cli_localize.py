"""`cs localize` / `cs export` end to end on the shipped sample logs."""

from __future__ import annotations

import csv
import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from collision_sensing.cli.app import app
from collision_sensing.core.types import EVENT_COLUMNS, SAMPLE_COLUMNS

from .cli_run import cs

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
runner = CliRunner()


def _sha(p: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(p.rglob("*")) if p.is_dir() else [p]:
        if f.is_file():
            h.update(f.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("log", ["paper_static.mcap", "paper_async.bag", "paper_moving_ros2"])
def test_localize_writes_annotated_mcap_and_csv_that_evaluate_reads(tmp_path, log):
    src = SAMPLES / log
    stem = log.split(".")[0]
    before = _sha(src)
    out, ev_csv = tmp_path / "out.mcap", tmp_path / "events.csv"
    r = runner.invoke(
        app,
        [
            "localize",
            str(src),
            "-o",
            str(out),
            "--csv",
            str(ev_csv),
            "--config",
            str(SAMPLES / f"{stem}.toml"),
        ],
        env={"COLUMNS": "160"},
    )
    assert r.exit_code == 0, r.output
    assert "collisions" in r.output and "wrote" in r.output
    assert _sha(src) == before  # the input is never modified
    with ev_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0].keys())[: len(EVENT_COLUMNS)] == EVENT_COLUMNS
    r = runner.invoke(
        app, ["evaluate", str(ev_csv), "--truth", str(SAMPLES / f"{stem}.truth.csv"), "--json"]
    )
    assert r.exit_code == 0, r.output
    import json

    summary = json.loads(r.output)["summary"]
    assert summary["missed"] == 0 and summary["invented"] == 0
    assert summary["found"] == len(rows)

    # both readers see the new channels, decoding to what was written
    from mcap.reader import make_reader

    with out.open("rb") as fh:
        reader = make_reader(fh)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        assert {
            "/collision/external_wrench",
            "/collision/events",
            "/collision/markers",
            "/ft_sensor",
            "/joint_states",
        } <= topics
        n_ev = sum(1 for _ in reader.iter_messages(topics=["/collision/events"]))
    assert n_ev == len(rows)
    if log.endswith(".bag"):
        # A ROS 1 input keeps ROS 1 encoding (bytes unchanged); rosbags' AnyReader reads only ROS 2
        # MCAP, so read it back through our own reader (tests/io decode its new channels).
        from collision_sensing.io.open import open_log

        assert open_log(out).n_ft == open_log(src).n_ft
        return
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as ar:
        conns = [c for c in ar.connections if c.topic == "/collision/events"]
        decoded = [ar.deserialize(raw, c.msgtype) for c, _, raw in ar.messages(connections=conns)]
        conns = [c for c in ar.connections if c.topic == "/collision/external_wrench"]
        n = sum(1 for _ in ar.messages(connections=conns))
    assert n > 1000
    assert [d.link for d in decoded] == [r["link"] for r in rows]
    np.testing.assert_allclose(
        [d.force_norm for d in decoded], [float(r["force_norm"]) for r in rows], rtol=1e-12
    )


def test_default_output_beside_the_input_and_refusals(tmp_path):
    log = tmp_path / "x.mcap"
    shutil.copy(SAMPLES / "paper_static.mcap", log)
    r = runner.invoke(app, ["localize", str(log), "--robot", "paper-arm", "-q"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "x.annotated.mcap").stat().st_size > log.stat().st_size
    code, out, err = cs("localize", str(log), "-o", str(log))
    assert code == 1
    assert err.startswith("error: refusing to write")
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 2
    code, out, err = cs("localize", str(tmp_path / "missing.mcap"))
    assert code == 1
    assert "missing.mcap" in err and "Traceback" not in err


def test_export_per_sample_csv(tmp_path):
    out = tmp_path / "samples.csv"
    r = runner.invoke(app, ["export", str(SAMPLES / "paper_static.mcap"), "--csv", str(out)])
    assert r.exit_code == 0, r.output
    with out.open() as fh:
        rd = csv.reader(fh)
        header = next(rd)
        rows = list(rd)
    assert tuple(header[: len(SAMPLE_COLUMNS)]) == SAMPLE_COLUMNS
    assert len(rows) == 6000
    contact = np.array([int(r[13]) for r in rows])
    assert 0.1 < contact.mean() < 0.3  # four contacts of 200-330 ms in 6 s
    located = [r for r in rows if r[14]]
    assert located and all(r[14].startswith("link") for r in located)


def test_rows_limits_the_printed_table_not_the_outputs(tmp_path):
    src = SAMPLES / "paper_static.mcap"
    ev_csv = tmp_path / "events.csv"
    r = runner.invoke(
        app,
        ["localize", str(src), "-o", str(tmp_path / "o.mcap"), "--csv", str(ev_csv), "--rows", "2"],
        env={"COLUMNS": "160"},
    )
    assert r.exit_code == 0, r.output
    with ev_csv.open() as fh:
        assert len(list(csv.reader(fh))) == 1 + 4  # header and every event
    assert "... and 2 more (--rows 0 prints them all" in r.output
    assert "the --csv file and the annotated MCAP" in r.output
    table_rows = [ln for ln in r.output.splitlines() if ln.strip().startswith("│ ")]
    assert [ln.split("│")[1].strip() for ln in table_rows] == ["1", "2"], r.output
    r = runner.invoke(
        app, ["localize", str(src), "--no-mcap", "--rows", "0"], env={"COLUMNS": "160"}
    )
    assert r.exit_code == 0 and "more (--rows" not in r.output


def _table_rows(text: str) -> list[list[str]]:
    return [[c.strip() for c in line.split("│")[1:-1]] for line in text.splitlines()
            if line.startswith("│")]  # fmt: skip


def test_table_times_from_the_log_start_csv_absolute(tmp_path):
    src, cfg = SAMPLES / "paper_static.mcap", SAMPLES / "paper_static.toml"
    ev_csv = tmp_path / "e.csv"
    code, out, err = cs(
        "localize", str(src), "--config", str(cfg), "--no-mcap", "--csv", str(ev_csv)
    )
    assert code == 0, err
    from collision_sensing.io.open import open_log
    from collision_sensing.io.tables import read_events_csv

    t0 = int(open_log(src).ft_t_ns[0])
    events = read_events_csv(ev_csv)
    assert events[0].t_onset_ns > 1e18  # the CSV keeps the absolute header stamps
    rows = _table_rows(out)
    assert len(rows) == len(events) == 4
    for row, ev in zip(rows, events, strict=True):
        assert float(row[1]) == pytest.approx((ev.t_onset_ns - t0) * 1e-9, abs=1e-3)
    assert f"6.0 s from t = {t0 * 1e-9:.3f} s)" in out  # the table's origin, named


def test_ambiguous_column_names_candidates_only_when_there_are_some():
    from collision_sensing.cli.localize import _ambiguous
    from collision_sensing.io.tables import read_events_csv

    ev = read_events_csv(SAMPLES / "paper_static.truth.csv")[0]
    from dataclasses import replace

    assert _ambiguous(replace(ev, ambiguous=False)) == "no"
    assert _ambiguous(replace(ev, ambiguous=True, candidates=())) == "yes"
    assert (
        _ambiguous(replace(ev, ambiguous=True, candidates=("link2", "link3")))
        == "yes: link2, link3"
    )


def test_end_samples_note_only_when_verbose_unless_joints_start_late(tmp_path):
    src, cfg = SAMPLES / "paper_static.mcap", SAMPLES / "paper_static.toml"
    edge = "F/T samples lie outside the joint data's time span"
    code, out, err = cs("localize", str(src), "--config", str(cfg), "--no-mcap")
    assert code == 0, err
    assert edge not in out + err
    code, out, err = cs("localize", str(src), "--config", str(cfg), "--no-mcap", "--verbose")
    assert code == 0, err
    assert edge in out  # the wording core/align uses, which app/process.py filters on
    # Joint data that start 1 s after the F/T data: a sixth of the log unanalysed, always said.
    from dataclasses import replace

    from collision_sensing.app.process import notes_for_user
    from collision_sensing.io.open import open_log

    rec = open_log(src)
    late = rec.joint_t_ns >= rec.ft_t_ns[0] + 1_000_000_000
    cut = {k: None if getattr(rec, k) is None else getattr(rec, k)[late]
           for k in ("joint_t_ns", "joint_position", "joint_velocity", "joint_effort")}  # fmt: skip
    rec = replace(rec, **cut)
    from collision_sensing.app.config import load_arm, settings_from_toml
    from collision_sensing.core.pipeline import run

    arm = load_arm(urdf_path=None, robot=None, urdf_text=rec.urdf, sensor_frame=rec.ft_frame,
                   origin=str(src))  # fmt: skip
    res = run(rec, arm, settings_from_toml(cfg))
    shown = notes_for_user(rec, res)
    assert any(edge in n and n.startswith("joints: 1") for n in shown), shown
