"""The README's first screen and .ci/run say the same two commands."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_commands():
    readme = ROOT.joinpath("README.md").read_text(encoding="utf-8")
    first = re.search(r"```bash\n(.*?)```", readme, re.S)
    assert first
    cmds = [c for c in first.group(1).splitlines() if c.strip()]
    assert cmds[0].startswith("pip install . && cs localize sample_logs/")
    assert cmds[1] == "pip install '.[test]' && pytest"
    ci = ROOT.joinpath(".ci/run").read_text(encoding="utf-8")
    for c in cmds:
        assert c in ci
    log = cmds[0].split("cs localize ")[1].split()[0]
    assert (ROOT / log).is_file()


# --- issue 19, item 10: links stay inside the repository, the column tables match the code -------

README = ROOT / "README.md"
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _readme() -> str:
    return README.read_text(encoding="utf-8")


def test_every_link_resolves_inside_the_repository():
    links = LINK.findall(_readme())
    assert len(links) >= 6  # the pictures, the layout, the docs
    headings = {
        re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
        for h in re.findall(r"^#+ (.*)$", _readme(), re.M)
    }
    for target in links:
        assert not re.match(r"[a-z]+:", target), f"{target}: README links only to repository files"
        path, _, anchor = target.partition("#")
        if not path:
            assert anchor in headings, target
            continue
        p = (README.parent / path).resolve()
        assert p.exists(), f"README links to {target}, which is not in the repository"
        assert ROOT.resolve() in p.parents, f"{target} leaves the repository"
    for doc in ("METHOD.md", "CONTRACT.md", "architecture.md"):
        assert f"(docs/{doc})" in _readme(), doc


def test_the_docs_copies_are_those_of_the_shared_specs():
    """docs/METHOD.md and docs/CONTRACT.md are the project's specs, kept up to date."""
    for name in ("METHOD.md", "CONTRACT.md"):
        ours = ROOT / "docs" / name
        assert ours.is_file()
        shared = ROOT.parent / "shared" / "docs" / name
        if shared.is_file():  # the working copies' shared specs (absent in a plain checkout)
            assert ours.read_text(encoding="utf-8") == shared.read_text(encoding="utf-8"), name


def _table_after(marker: str) -> list[str]:
    """The names in the first column of the first table after `marker` (each cell's `code`
    spans, in order; '\\|' unescaped)."""
    text = _readme()
    i = text.index(marker)
    rows = []
    started = False
    for line in text[i:].splitlines()[1:]:
        line = line.strip()
        if line.startswith("|"):
            started = True
            cell = re.split(r"(?<!\\)\|", line)[1]
            if set(cell.strip()) <= set("-: ") or cell.strip() == "column":
                continue
            rows += [c.replace("\\|", "|") for c in re.findall(r"`([^`]+)`", cell)]
        elif started:
            break
    return rows


def test_the_column_tables_match_the_headers_the_code_writes(tmp_path):
    from collision_sensing.app.batch import SUMMARY_COLUMNS
    from collision_sensing.core.types import EVENT_COLUMNS, SAMPLE_COLUMNS
    from collision_sensing.io.tables import EVENT_EXTRA_COLUMNS, write_events_csv

    # the headers as written (not only the constants): an events CSV with no events
    written = write_events_csv(tmp_path / "e.csv", []).read_text().splitlines()[0].split(",")
    assert written == [*EVENT_COLUMNS, *EVENT_EXTRA_COLUMNS]
    assert _table_after("**The events CSV**") == written
    assert _table_after("**The per-sample CSV**") == list(SAMPLE_COLUMNS)
    assert _table_after("- `summary.csv`: one row per log") == list(SUMMARY_COLUMNS)


def test_the_events_table_is_explained_column_by_column():
    from collision_sensing.cli.localize import events_table

    shown = [str(c.header).replace("\\[", "[") for c in events_table([], "t").columns]
    assert _table_after("**The events table**") == shown


def test_the_readme_says_what_the_tool_does_in_the_order_it_does_it():
    text = " ".join(_readme().split())
    assert "under the results" not in text
    assert "`note: …` lines (what the analysis measured or assumed" in text
    for topic in ("/ft_sensor", "/joint_states", "/motor_currents", "/robot_description"):
        assert f"`{topic}`" in text
    assert "Layouts → Import from file" in text and "**Accuracy.**" in text
