"""One vocabulary across the commands (issue 19): every command's options parsed from the command
objects and from the rendered --help; the shared ones have one name, type and default, every option
has help text and a shown default, and the output options follow one rule."""

from __future__ import annotations

import re
from collections import defaultdict
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from collision_sensing.cli.app import app

ROOT_CMD: Any = typer.main.get_command(app)
CTX: Any = ROOT_CMD.make_context("cs", ["--help"], resilient_parsing=True)
COMMANDS = sorted(ROOT_CMD.commands)
runner = CliRunner()


#: Shared options whose default differs for a reason: (option, command) -> why.
OWN_DEFAULT = {
    ("--robot", "simulate"): "simulate needs a robot (the paper arm); the others read the log's",
    ("--urdf", "simulate"): "simulate's robot defaults to its --robot, not a log's model",
}


def _options(name: str) -> list[Any]:
    cmd = ROOT_CMD.commands[name]
    ctx = cmd.make_context(name, [], parent=CTX, resilient_parsing=True)
    return [p for p in cmd.get_params(ctx) if p.param_type_name == "option" and p.name != "help"]


def _visible(name: str) -> list[Any]:
    return [p for p in _options(name) if not p.hidden]


def _long(p: Any) -> str:
    return next(o for o in p.opts if o.startswith("--"))


def _type(p: Any) -> str:
    return str(p.type_descriptor.annotation)


def _help_text(name: str) -> str:
    res = runner.invoke(app, [name, "--help"], env={"COLUMNS": "400", "NO_COLOR": "1"})
    assert res.exit_code == 0, res.output
    return res.output


def test_every_command_is_checked():
    assert {"info", "localize", "localise", "export", "batch", "calibrate", "simulate",
            "evaluate", "paper"} <= set(COMMANDS)  # fmt: skip


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_has_help_and_a_shown_default(name):
    text = _help_text(name)
    assert "<bool>" not in text  # flags are flags, not values
    blocks = _option_blocks(text)
    for p in _visible(name):
        assert p.help and p.help.strip(), f"cs {name} {_long(p)} has no help text"
        block = blocks.get(_long(p))
        assert block is not None, f"cs {name} --help does not list {_long(p)}"
        if p.required or "required" in block:
            continue
        assert "[default:" in block, f"cs {name} {_long(p)} shows no default: {block}"


def _option_blocks(text: str) -> dict[str, str]:
    """--long -> its rows of the rendered options panel, joined (help wraps onto later rows)."""
    blocks: dict[str, list[str]] = {}
    current: list[str] | None = None
    for ln in text.splitlines():
        m = re.match(r"^│\s*(?:\*\s+)?(--[\w-]+)", ln)
        if m:
            current = blocks.setdefault(m.group(1), [])
        elif not ln.startswith("│") or re.match(r"^│\s*(?:\*\s+)?-\w", ln):
            current = None
        if current is not None:
            current.append(ln.strip("│ "))
    return {k: " ".join(v) for k, v in blocks.items()}


def test_shared_options_have_one_name_type_and_default():
    seen: dict[str, list[tuple[str, Any]]] = defaultdict(list)
    for name in COMMANDS:
        for p in _options(name):
            seen[_long(p)].append((name, p))
    shared = {k: v for k, v in seen.items() if len(v) > 1}
    # the options every analysing command takes are among them
    for k in ("--urdf", "--robot", "--config", "--ft-topic", "--joint-topic", "--solver",
              "--wrench-sign", "--gravity", "--package-path", "--xacro-arg", "--quiet",
              "--verbose", "--plots", "--output", "--out-dir"):  # fmt: skip
        assert k in shared, f"{k} is not shared"
    for k, uses in shared.items():
        (n0, p0), rest = uses[0], uses[1:]
        for n, p in rest:
            where = f"{k}: cs {n0} vs cs {n}"
            assert sorted(p.opts) == sorted(p0.opts), where  # the same short alias, or none
            assert _type(p) == _type(p0), where
            assert p.is_flag == p0.is_flag and p.multiple == p0.multiple, where
            if p.required or p0.required or (k, n) in OWN_DEFAULT:
                continue
            assert p.default == p0.default, where
    # a short alias means one long option everywhere
    short: dict[str, set[str]] = defaultdict(set)
    for k, uses in seen.items():
        for _, p in uses:
            for o in p.opts:
                if not o.startswith("--"):
                    short[o].add(k)
    assert all(len(v) == 1 for v in short.values()), dict(short)


def test_the_output_options_follow_one_rule():
    names = {n: {_long(p): p for p in _options(n)} for n in COMMANDS}
    for n in ("localize", "export", "calibrate"):  # one main output file: -o/--output
        assert "-o" in names[n]["--output"].opts, n
    for n in ("batch", "paper"):  # folders: --out-dir
        assert "--out-dir" in names[n] and "--output" not in names[n], n
    for n in ("localize", "batch"):  # --plots takes a folder everywhere
        p = names[n]["--plots"]
        assert not p.is_flag and _type(p) == _type(names["localize"]["--output"]), n
    # old spellings still work, hidden (CONTRACT.md names `cs export LOG --csv SAMPLES.csv`)
    assert names["export"]["--csv"].hidden
    assert names["calibrate"]["--out"].hidden
    for n in COMMANDS:
        visible = {_long(p) for p in _visible(n)}
        assert "--out" not in visible, n


@pytest.mark.parametrize(
    "args",
    [
        ["localize", "x.mcap", "--plots", "-q"],
        ["localise", "x.mcap", "--plots", "-q"],
        ["localize", "x.mcap", "-o", "-v"],
        ["batch", "x.mcap", "--out-dir", "-q"],
        ["batch", "x.mcap", "--out-dir", "o", "--plots", "-q"],
        ["export", "x.mcap", "-o", "--quiet"],
        ["calibrate", "x.mcap", "-o", "-"],
    ],
)
def test_values_that_look_like_options_are_refused(args, tmp_path):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert "looks like an option" in res.output or "standard output" in res.output
    assert not (tmp_path / "-q").exists()
