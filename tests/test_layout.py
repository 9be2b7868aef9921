"""The package's shape: core stays pure computation, the CLI answers --help and --version."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import collision_sensing

CORE = Path(collision_sensing.__file__).parent / "core"
FORBIDDEN = ("collision_sensing.io", "collision_sensing.cli", "typer", "rich", "matplotlib")


def test_core_imports_no_io_cli_or_ui():
    offenders = []
    for path in CORE.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                if node.level:  # relative: resolve against collision_sensing.core
                    base = ["collision_sensing", "core"][: 2 - (node.level - 1)]
                    mod = ".".join([*base, mod] if mod else base)
                names = [mod]
            offenders += [f"{path.name}: {n}" for n in names if n.startswith(FORBIDDEN)]
    assert offenders == []
    assert len(list(CORE.glob("*.py"))) >= 6


def test_core_import_pulls_in_no_ui_modules():
    code = (
        "import sys, collision_sensing.core.dynamics, collision_sensing.core.urdf; "
        "print(','.join(m for m in ('typer', 'rich', 'matplotlib', 'collision_sensing.io', "
        "'collision_sensing.cli') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_cli_help_and_version():
    exe = [sys.executable, "-m", "collision_sensing"]
    out = subprocess.run([*exe, "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"cs (collision-sensing) {collision_sensing.__version__}"
    out = subprocess.run(
        [*exe, "--help"],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "COLUMNS": "100"},
    )
    assert "Usage: cs" in out.stdout
    assert "--version" in out.stdout
