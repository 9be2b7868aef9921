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
