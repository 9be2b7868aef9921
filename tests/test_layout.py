"""The package's shape: core stays pure computation, the CLI answers --help and --version."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import collision_sensing

PKG = Path(collision_sensing.__file__).parent
CORE = PKG / "core"
FORBIDDEN = ("collision_sensing.io", "collision_sensing.cli", "typer", "rich", "matplotlib")


def imports_of(package: str) -> list[tuple[str, str]]:
    """(file, imported module) for every import in collision_sensing.<package>, relative imports
    resolved against the importing module."""
    found = []
    for path in (PKG / package).rglob("*.py"):
        module = [
            "collision_sensing",
            package,
            *path.relative_to(PKG / package).with_suffix("").parts,
        ]
        if module[-1] == "__init__":
            module = module[:-1]
            module.append("__init__")  # a package's relative imports resolve against itself
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                if node.level:  # relative: resolve against the importing module's package
                    base = module[: len(module) - node.level]
                    mod = ".".join([*base, mod] if mod else base)
                names = [mod] + ([f"{mod}.{a.name}" for a in node.names] if not node.module else [])
            found += [(path.relative_to(PKG).as_posix(), n) for n in names]
    return found


def test_core_imports_no_io_cli_or_ui():
    offenders = [f"{f}: {n}" for f, n in imports_of("core") if n.startswith(FORBIDDEN)]
    assert offenders == []
    assert len(list(CORE.glob("*.py"))) >= 6


def test_app_imports_no_typer_or_rich():
    """The application layer is usable without the CLI: the CLI is its skin."""
    bad = ("typer", "rich", "collision_sensing.cli")
    offenders = [f"{f}: {n}" for f, n in imports_of("app") if n.startswith(bad)]
    assert offenders == []
    assert {"process.py", "batch.py", "calibrate.py", "options.py"} <= {
        p.name for p in (PKG / "app").glob("*.py")
    }


def test_io_imports_neither_the_application_layer_nor_the_cli():
    bad = ("collision_sensing.app", "collision_sensing.cli", "typer", "rich")
    offenders = [f"{f}: {n}" for f, n in imports_of("io") if n.startswith(bad)]
    assert offenders == []


def test_cli_commands_are_registered_without_an_import_circle():
    """cli/app.py registers the commands; no command module imports cli/app.py back."""
    back = [
        f for f, n in imports_of("cli") if n == "collision_sensing.cli.app" and f != "cli/app.py"
    ]
    assert back == []
    code = (
        "from collision_sensing.cli.app import app; "
        "print(' '.join(c.name or c.callback.__name__ for c in app.registered_commands))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    names = out.stdout.split()
    assert names[:2] == ["info", "localize"]
    assert {"export", "simulate", "evaluate", "paper", "calibrate", "batch"} <= set(names)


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


def test_architecture_map_names_every_module_and_only_those():
    """docs/architecture.md (linked from the README) has one row per module of the package."""
    import re

    repo = Path(__file__).resolve().parents[1]  # the checkout (the package may be installed)
    src = repo / "src" / "collision_sensing"
    doc = (repo / "docs" / "architecture.md").read_text(encoding="utf-8")
    rows = set(re.findall(r"^\| `([\w/]+\.py)` \|", doc, flags=re.M))
    modules = {p.relative_to(src).as_posix() for p in src.rglob("*.py")}
    assert sorted(modules - rows) == [], "modules missing from docs/architecture.md"
    assert sorted(rows - modules) == [], "docs/architecture.md names modules that do not exist"
    readme = (repo / "README.md").read_text(encoding="utf-8")
    assert "(docs/architecture.md)" in readme
