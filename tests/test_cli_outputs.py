"""Where the outputs go and how they read (issue 19, items 6 and 9): a bag's .db3 never gets its
output inside the bag folder, '-' is standard output, missing folders are created with a note, the
notes stay whole lines when piped, and counts agree with their nouns."""

from __future__ import annotations

import ast
import csv
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

from collision_sensing.app.options import counted
from collision_sensing.core.types import EVENT_COLUMNS, SAMPLE_COLUMNS
from collision_sensing.io.tables import EVENT_EXTRA_COLUMNS

from .cli_run import cs

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"
SRC = REPO / "src" / "collision_sensing"


def test_a_bags_db3_gets_its_output_beside_the_bag_folder(tmp_path):
    bag = tmp_path / "run7"
    shutil.copytree(SAMPLES / "paper_moving_ros2", bag)
    db3 = next(bag.glob("*.db3"))
    before = sorted(p.name for p in bag.iterdir())
    code, out, err = cs("localize", str(db3), "--config", str(SAMPLES / "paper_moving_ros2.toml"))
    assert code == 0, err
    assert sorted(p.name for p in bag.iterdir()) == before  # nothing written inside the bag
    target = tmp_path / "run7.annotated.mcap"  # named after the bag, beside it
    assert target.is_file() and f"wrote {target}" in out
    code, _out, err = cs("localize", str(db3), "-o", str(bag / "x.mcap"), "--no-mcap",
                         "--csv", str(bag / "e.csv"))  # fmt: skip
    assert code == 1 and "refusing to write" in err and "inside" in err
    assert sorted(p.name for p in bag.iterdir()) == before


def test_events_csv_to_standard_output(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cs("localize", str(SAMPLES / "paper_static.mcap"), "--config",
                        str(SAMPLES / "paper_static.toml"), "--no-mcap", "--csv", "-")  # fmt: skip
    assert code == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == [*EVENT_COLUMNS, *EVENT_EXTRA_COLUMNS]
    assert len(rows) == 1 + 4  # the four collisions, and nothing but the CSV on stdout
    assert "4 collisions" in err and "onset [s]" in err  # the table went to stderr
    assert not (tmp_path / "-").exists()


def test_export_output_spellings_and_standard_output(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    log = str(SAMPLES / "paper_static.mcap")
    cfg = str(SAMPLES / "paper_static.toml")
    code, out, err = cs("export", log, "--config", cfg, "-o", "-")
    assert code == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == list(SAMPLE_COLUMNS) and len(rows) == 1 + 6000
    assert not (tmp_path / "-").exists()
    new = tmp_path / "a" / "b" / "s.csv"
    code, out, err = cs("export", log, "--config", cfg, "--output", str(new))
    assert code == 0, err
    assert new.is_file()
    assert f"note: created the folder {new.parent} (it did not exist)" in err
    old = tmp_path / "old.csv"  # CONTRACT.md's spelling, hidden but kept
    code, out, err = cs("export", log, "--config", cfg, "--csv", str(old))
    assert code == 0, err
    assert old.read_bytes() == new.read_bytes()
    code, out, err = cs("export", log, "-o", str(old), "--csv", str(old))
    assert code == 2 and "once" in err


def test_simulate_creates_its_folder_and_says_so(tmp_path):
    out = tmp_path / "new" / "s.mcap"
    code, so, err = cs("simulate", str(out), "--duration", "2")
    assert code == 0, err
    assert out.is_file()
    assert f"note: created the folder {out.parent} (it did not exist)" in so


def test_notes_are_whole_lines_when_piped(tmp_path):
    deep = tmp_path / ("a-folder-with-a-long-name-" * 4) / ("and-another-one-" * 4)
    env = {**os.environ, "PYTHONPATH": str(SRC.parent), "COLUMNS": "60"}
    res = subprocess.run(
        [sys.executable, "-m", "collision_sensing", "localize", str(SAMPLES / "paper_static.mcap"),
         "--config", str(SAMPLES / "paper_static.toml"), "-o", str(deep / "o.mcap")],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    note = f"note: created the folder {deep} (it did not exist)"
    assert len(note) > 160
    assert note in res.stdout.splitlines()  # one line, however narrow the terminal would be
    assert f"wrote {deep / 'o.mcap'}" in res.stdout.splitlines()


def test_counts_agree_with_their_nouns():
    assert counted(1, "collision") == "1 collision"
    assert counted(0, "collision") == "0 collisions"
    assert counted(4, "event") == "4 events"
    # and no command words a plural by hand (the rule lives in counted)
    for f in [*sorted((SRC / "cli").glob("*.py")), SRC / "app" / "plots.py"]:
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                assert "'s' if" not in node.value, f
            if (isinstance(node, ast.IfExp) and isinstance(node.body, ast.Constant)
                    and isinstance(node.orelse, ast.Constant)):  # fmt: skip
                pair = {node.body.value, node.orelse.value}
                assert pair != {"s", ""}, f"{f}:{node.lineno}: use counted()"


def test_cs_info_on_an_annotated_mcap_shows_the_events_on_the_tables_time_base(tmp_path):
    out = tmp_path / "a.mcap"
    code, so_loc, err = cs("localize", str(SAMPLES / "paper_async.bag"), "--config",
                           str(SAMPLES / "paper_async.toml"), "-o", str(out))  # fmt: skip
    assert code == 0, err
    code, so_info, err = cs("info", str(out))
    assert code == 0, err

    def rows(text: str) -> list[list[str]]:
        return [[c.strip() for c in ln.split("│")[1:-1]] for ln in text.splitlines()
                if ln.startswith("│") and "link" in ln and "primitive" not in ln]  # fmt: skip

    assert rows(so_info) == rows(so_loc) and len(rows(so_loc)) == 2  # the same rows, onsets too
    assert "onsets from t = 1700000000.000 s" in so_info
