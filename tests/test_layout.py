"""The package's shape: core stays pure computation, the CLI answers --help and --version."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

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


#: Options several commands share: each must mean the same everywhere (one declaration in
#: cli/options.py). `cs simulate`'s --urdf/--robot name the robot to simulate, not the model of a
#: log, and are its own.
SHARED = ("--urdf", "--robot", "--config", "--ft-topic", "--joint-topic", "--current-topic",
          "--solver", "--wrench-sign", "--gravity", "--calibration", "--auto-calibrate", "--quiet")  # fmt: skip


def test_shared_options_are_the_same_in_every_command():
    import typer.main

    from collision_sensing.cli.app import app

    group = typer.main.get_command(app)  # a click group (typer may carry its own click)
    seen: dict[str, dict[str, tuple[object, ...]]] = {}
    for name, cmd in group.commands.items():
        if name == "simulate":
            continue
        for p in cmd.params:
            if p.param_type_name != "option":
                continue
            for opt in p.opts:
                if opt in SHARED:
                    spec = (tuple(sorted(p.opts + p.secondary_opts)), str(p.display_type), p.default,
                            p.help, p.is_flag)  # fmt: skip
                    seen.setdefault(opt, {})[name] = spec
    for opt, by_cmd in seen.items():
        assert len(set(by_cmd.values())) == 1, (opt, by_cmd)
    assert {"localize", "export", "batch", "calibrate"} <= set(seen["--urdf"])
    assert {"info", "localize", "batch", "calibrate"} <= set(seen["--ft-topic"])
    # and the help each command prints says so, word for word
    sign_help = seen["--wrench-sign"]["localize"][3]
    for c in ("localize", "batch", "calibrate"):
        text = CliRunner().invoke(app, [c, "--help"], terminal_width=200).output
        assert " ".join(str(sign_help).split()) in " ".join(text.replace("│", " ").split()), c


def test_localise_is_an_alias_of_localize():
    from collision_sensing.cli.app import app

    a = CliRunner().invoke(app, ["localise", "--help"], terminal_width=120).output
    b = CliRunner().invoke(app, ["localize", "--help"], terminal_width=120).output
    assert a.replace("cs localise", "cs localize") == b
    top = CliRunner().invoke(app, ["--help"], terminal_width=120).output
    assert "│ localise" not in top and "│ localize" in top  # listed once


@pytest.mark.parametrize(
    "args",
    [["localize", "LOG", "--plots", "-q"], ["localize", "LOG", "--plots", "-"],
     ["localize", "LOG", "-o", "--no-mcap"], ["export", "LOG", "--csv", "-v"],
     ["batch", "LOG", "--out-dir", "-q"], ["calibrate", "LOG", "-o", "-q"],
     ["localize", "LOG", "--config", "-q"], ["localize", "LOG", "--ft-topic", "-q"]],
)  # fmt: skip
def test_option_values_that_look_like_options_are_refused(args, tmp_path, monkeypatch):
    from collision_sensing.cli.app import app

    monkeypatch.chdir(tmp_path)
    log = Path(__file__).resolve().parents[1] / "sample_logs" / "paper_static.mcap"
    res = CliRunner().invoke(app, [str(log) if a == "LOG" else a for a in args],
                             terminal_width=200)  # fmt: skip
    assert res.exit_code == 2, res.output
    assert "looks like an option" in res.output or "standard output" in res.output
    assert list(tmp_path.iterdir()) == []  # nothing made under the option's name


def test_calibrate_output_is_dash_o_output_and_the_old_out_still_works(tmp_path):
    from collision_sensing.cli.app import app

    log = str(Path(__file__).resolve().parents[1] / "sample_logs" / "paper_static.mcap")
    out = str(tmp_path / "c.toml")
    for flag in ("-o", "--output", "--out"):  # --show is checked after the output
        res = CliRunner().invoke(app, ["calibrate", log, flag, out, "--show", "x"])
        assert res.exit_code == 2 and "--show must be" in res.output, (flag, res.output)
    res = CliRunner().invoke(app, ["calibrate", log, "-o", out, "--out", out])
    assert res.exit_code == 2 and "once" in res.output
    res = CliRunner().invoke(app, ["calibrate", log])
    assert res.exit_code == 2 and "-o/--output" in res.output
    helptext = CliRunner().invoke(app, ["calibrate", "--help"], terminal_width=200).output
    assert "--output" in helptext and "--out " not in helptext


@pytest.mark.parametrize("command", ["localize", "export", "batch", "calibrate"])
@pytest.mark.parametrize(
    ("args", "says"),
    [(["--urdf", "URDF", "--robot", "paper-arm"], "give --urdf or --robot, not both"),
     (["--wrench-sign", "2"], "--wrench-sign must be 1 or -1, not 2")],
)  # fmt: skip
def test_option_rules_are_the_same_for_every_command(command, args, says, tmp_path):
    """One place for the rules (app.options.Options.validate), so every command refuses alike."""
    from collision_sensing.cli.app import app
    from collision_sensing.robots import builtin_urdf

    urdf = tmp_path / "a.urdf"
    urdf.write_text(builtin_urdf("paper-arm"))
    log = str(Path(__file__).resolve().parents[1] / "sample_logs" / "paper_static.mcap")
    out = {
        "localize": ["-o", str(tmp_path / "o.mcap")],
        "export": ["--csv", str(tmp_path / "s.csv")],
        "batch": ["--out-dir", str(tmp_path / "b")],
        "calibrate": ["-o", str(tmp_path / "c.toml")],
    }
    argv = [command, log, *out[command], *(str(urdf) if a == "URDF" else a for a in args)]
    res = CliRunner().invoke(app, argv, terminal_width=200)
    assert res.exit_code == 2, res.output
    assert says in " ".join(res.output.replace("│", " ").split())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.urdf"]  # nothing written
