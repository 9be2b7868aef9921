"""`cs evaluate`: a truth file against itself scores zero; a perturbed copy reports the
perturbation (size, direction, position, link, onset, missed and invented events)."""

from __future__ import annotations

import csv
import json
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from collision_sensing.app.evaluate import evaluate_files
from collision_sensing.cli import app as app_module
from collision_sensing.cli.app import main
from collision_sensing.errors import DataError
from collision_sensing.io.tables import read_events_csv
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import simulate, truth_csv_text


@pytest.fixture(scope="module")
def truth_rows(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, str]]]:
    sim = simulate("moving", urdf=builtin_urdf("paper-arm"), sensor_link="ft_sensor", seed=21)
    path = tmp_path_factory.mktemp("ev") / "run.truth.csv"
    path.write_text(truth_csv_text(sim, "run.mcap"))
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    return path, rows


def _write(path: Path, rows: list[dict[str, str]]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    return path


def _shift(text: str, seconds: str) -> str:
    """A time text moved by an exact decimal number of seconds."""
    return str(Decimal(text) + Decimal(seconds))


def _rot(v: np.ndarray, deg: float) -> np.ndarray:
    """v rotated by deg about an axis perpendicular to it."""
    a = np.cross(v, [0.3, -0.5, 0.8])
    a /= np.linalg.norm(a)
    t = np.radians(deg)
    return v * np.cos(t) + np.cross(a, v) * np.sin(t) + a * (a @ v) * (1 - np.cos(t))


def _run(args: list[str]) -> tuple[int, str]:
    res = CliRunner().invoke(app_module.app, args, terminal_width=120)
    return res.exit_code, res.output


def test_truth_against_itself_is_zero_error(truth_rows) -> None:  # type: ignore[no-untyped-def]
    path, _ = truth_rows
    ev = evaluate_files(path, path)
    s = ev.summary()
    assert (s["found"], s["missed"], s["invented"], s["link_correct"]) == (6, 0, 0, 6)
    for key in ("size_pct", "direction_deg", "position_pct", "position_mm", "onset_ms"):
        assert s[f"{key}_median"] == 0.0
        assert s[f"{key}_p95"] == 0.0
    code, out = _run(["evaluate", str(path), "--truth", str(path), "--json"])
    assert code == 0
    data = json.loads(out)
    assert data["summary"]["found"] == 6
    assert all(m["position_mm"] == 0.0 and m["onset_ms"] == 0.0 for m in data["matches"])


def test_perturbed_copy_reports_the_perturbation(truth_rows, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, rows = truth_rows
    rows = [dict(r) for r in rows]
    f0 = np.array([float(rows[0][f"force_{a}"]) for a in "xyz"])
    for a, v in zip("xyz", 1.1 * f0, strict=True):  # event 1: force 10 % larger
        rows[0][f"force_{a}"] = repr(float(v))
    f1 = np.array([float(rows[1][f"force_{a}"]) for a in "xyz"])
    for a, v in zip("xyz", _rot(f1, 5.0), strict=True):  # event 2: turned by 5°
        rows[1][f"force_{a}"] = repr(float(v))
    rows[2]["point_x"] = repr(float(rows[2]["point_x"]) + 0.003)  # event 3: 3 mm off
    rows[2]["point_y"] = repr(float(rows[2]["point_y"]) - 0.004)  # ... 5 mm in all
    rows[3]["t_onset"] = _shift(rows[3]["t_onset"], "0.007")  # event 4: 7 ms late
    rows[4]["link"] = "link0" if rows[4]["link"] != "link0" else "link1"  # event 5: wrong link
    invented = dict(rows[5])
    for key in ("t_onset", "t_end", "t_peak"):
        invented[key] = _shift(rows[5][key], "0.6")
    del rows[5]  # event 6 missed ...
    rows.append(invented)  # ... and an event invented 0.6 s later
    found = _write(tmp_path / "found.csv", rows)

    ev = evaluate_files(found, path)
    s = ev.summary()
    assert (s["truth"], s["found"], s["missed"], s["invented"]) == (6, 5, 1, 1)
    assert s["link_correct"] == 4
    assert ev.missed[0].event == 6
    by = {str(m.truth.event): m for m in ev.matches}
    assert by["1"].size_pct == pytest.approx(10.0, abs=1e-9)
    assert by["1"].direction_deg == pytest.approx(0.0, abs=1e-6)
    assert by["2"].direction_deg == pytest.approx(5.0, abs=1e-9)
    assert by["2"].size_pct == pytest.approx(0.0, abs=1e-9)
    assert by["3"].position_mm == pytest.approx(5.0, abs=1e-9)
    c3 = np.array([float(rows[2][f"point_{a}"]) for a in "xyz"]) - [0.003, -0.004, 0]
    assert by["3"].position_pct == pytest.approx(0.5 / np.linalg.norm(c3), rel=1e-6)
    assert by["4"].onset_ms == pytest.approx(7.0, abs=1e-9)
    assert not by["5"].link_correct
    for k in ("1", "2", "4", "5"):
        assert by[k].position_mm == 0.0
    assert s["onset_ms_median"] == 0.0
    assert s["onset_ms_p95"] == pytest.approx(np.percentile([0, 0, 0, 7, 0], 95), abs=1e-6)
    assert s["size_pct_p95"] == pytest.approx(np.percentile([10, 0, 0, 0, 0], 95), abs=1e-6)

    code, out = _run(["evaluate", str(found), "--truth", str(path)])
    assert code == 0
    assert "found 5 of 6, missed 1, invented 1; link right 4 of 5" in out
    assert "(wrong)" in out
    assert "missed: event 6" in out
    assert "invented: event 6" in out


def test_tolerance_decides_near_misses(truth_rows, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, rows = truth_rows
    r = dict(rows[0])
    r["t_onset"] = _shift(rows[0]["t_end"], "0.030")  # starts 30 ms after the true end
    r["t_end"] = _shift(rows[0]["t_end"], "0.130")
    found = _write(tmp_path / "late.csv", [r])
    assert evaluate_files(found, path, tolerance_ms=50).summary()["found"] == 1
    assert evaluate_files(found, path, tolerance_ms=10).summary()["found"] == 0


def test_logs_are_matched_by_file_name(truth_rows, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, rows = truth_rows
    two = [dict(r, log="a.mcap") for r in rows[:3]] + [dict(r, log="b.mcap") for r in rows[:3]]
    truth = _write(tmp_path / "truth2.csv", two)
    found = _write(
        tmp_path / "found2.csv",
        [dict(r, log=f"/data/logs/{r['log']}") for r in two if r["log"] == "a.mcap"],
    )
    s = evaluate_files(found, truth).summary()
    assert (s["found"], s["missed"], s["invented"]) == (3, 3, 0)


def test_unusable_csv_names_the_file_and_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("event,log,t_onset\n1,x,0.5\n")
    with pytest.raises(
        DataError, match=r"bad\.csv is not an events CSV: missing column\(s\) t_end"
    ):
        read_events_csv(bad)
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", str(bad), "--truth", str(bad)])
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert "bad.csv is not an events CSV" in err
    assert "Traceback" not in err


def test_unlocalised_detection_counts_as_found_without_position(truth_rows, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, rows = truth_rows
    r = dict(rows[0])
    for key in ("point_x", "point_y", "point_z", "force_x", "force_y", "force_z", "link"):
        r[key] = ""
    ev = evaluate_files(_write(tmp_path / "blank.csv", [r]), path)
    s = ev.summary()
    assert (s["found"], s["missed"], s["link_correct"]) == (1, 5, 0)
    assert np.isnan(ev.matches[0].position_mm)
    assert np.isnan(s["position_mm_median"])
    assert ev.matches[0].onset_ms == 0.0
    assert json.loads(json.dumps(ev.to_dict()))["summary"]["position_mm_median"] is None


def _cs(args: list[str]) -> tuple[int, str]:
    """Exit status and stdout + stderr of `cs ARGS` through its real entry point."""
    from .cli_run import cs

    code, out, err = cs(*args)
    return code, out + err


def test_a_truth_csv_needs_only_the_scored_columns(truth_rows, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, rows = truth_rows
    drop = {"log", "frame", "normal_x", "normal_y", "normal_z", "point_std_mm", "ambiguous",
            "event", "link_point_x", "link_point_y", "link_point_z"}  # fmt: skip
    slim = _write(
        tmp_path / "slim.csv", [{k: v for k, v in r.items() if k not in drop} for r in rows]
    )
    s = evaluate_files(path, slim).summary()
    assert (s["found"], s["missed"], s["invented"], s["link_correct"]) == (6, 0, 0, 6)
    assert s["position_mm_median"] == 0.0
    code, out = _cs(["evaluate", str(path), "--truth", str(slim)])
    assert code == 0, out
    # a scored column missing is still an error naming it
    no_force = _write(
        tmp_path / "nf.csv", [{k: v for k, v in r.items() if k != "force_y"} for r in rows]
    )
    code, out = _cs(["evaluate", str(path), "--truth", str(no_force)])
    assert code == 1 and "missing column(s) force_y" in out


def test_events_and_truth_of_different_logs_exit_1(truth_rows, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, rows = truth_rows
    other = _write(tmp_path / "other.csv", [dict(r, log="other.mcap") for r in rows])
    code, out = _cs(["evaluate", str(other), "--truth", str(path)])
    assert code == 1
    assert "are of log(s) other.mcap" in out and "of run.mcap: not the same log" in out
    # the same name but another time span (another recording of the same name)
    late = [dict(r, **{k: _shift(r[k], "100") for k in ("t_onset", "t_end", "t_peak")})
            for r in rows]  # fmt: skip
    code, out = _cs(["evaluate", str(_write(tmp_path / "late.csv", late)), "--truth", str(path)])
    assert code == 1 and "they do not overlap, so they are not from the same log" in out
    # spans overlapping but no event matching: "found 0 of 6" is not a score
    between = [dict(r, **{k: _shift(r[k], "0.6") for k in ("t_onset", "t_end", "t_peak")})
               for r in rows[:2]]  # fmt: skip
    p = _write(tmp_path / "between.csv", between)
    assert evaluate_files(p, path, tolerance_ms=1).summary()["found"] == 0  # the library scores
    code, out = _cs(["evaluate", str(p), "--truth", str(path), "--tolerance-ms", "1"])
    assert code == 1 and "none of the 2 events in" in out and "within 1 ms" in out
