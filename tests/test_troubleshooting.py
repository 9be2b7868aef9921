"""The README's troubleshooting table and the code stay in step: every error message the source can
raise (each `XxxError(f"...")` of the exception tree, variable parts shown as `…`) is in the
table, and every pattern in the table is a message the source still raises."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from collision_sensing import errors

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "collision_sensing"
ERROR_NAMES = {
    name
    for name, obj in vars(errors).items()
    if isinstance(obj, type) and issubclass(obj, errors.CollisionSensingError)
}
HOLE = "…"


def _templates(node: ast.expr) -> list[str]:
    """The message templates an argument can produce, with every formatted value as HOLE."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.JoinedStr):
        return ["".join(v.value if isinstance(v, ast.Constant) else HOLE for v in node.values)]
    if isinstance(node, ast.IfExp):
        return _templates(node.body) + _templates(node.orelse)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return [a + b for a in _templates(node.left) for b in _templates(node.right)]
    return [HOLE]


def _norm(t: str) -> str:
    t = re.sub(rf"(?:{HOLE})+", HOLE, " ".join(t.split()))
    return t.replace("`", "'")  # backticks cannot sit inside a Markdown code span


def source_messages() -> dict[str, list[str]]:
    """template -> ["file:line", ...] for every construction of one of our errors in src/."""
    found: dict[str, list[str]] = {}
    for f in sorted(SRC.rglob("*.py")):
        tree = ast.parse(f.read_text(encoding="utf-8"))
        for n in ast.walk(tree):
            if (isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
                    and n.func.id in ERROR_NAMES and n.args):  # fmt: skip
                for t in _templates(n.args[0]):
                    if t.strip(HOLE + " .:"):  # a message built elsewhere: its parts are listed
                        found.setdefault(_norm(t), []).append(f"{f.relative_to(SRC)}:{n.lineno}")
    return found


def readme_rows() -> list[tuple[list[str], str, str]]:
    """([pattern, ...], cause, what to do) for each row of the README's troubleshooting table."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    m = re.search(r"^## Troubleshooting\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, "README.md has no '## Troubleshooting' section"
    rows = []
    for line in m.group(1).splitlines():
        if not line.startswith("|") or set(line) <= set("|-: "):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if cells[0] == "message":
            continue
        assert len(cells) == 3, f"a troubleshooting row needs 3 cells: {line}"
        rows.append((re.findall(r"`([^`]+)`", cells[0]), cells[1], cells[2]))
    return rows


def test_every_error_message_is_in_the_troubleshooting_table() -> None:
    in_table = {_norm(p) for pats, _, _ in readme_rows() for p in pats}
    missing = {t: where for t, where in source_messages().items() if t not in in_table}
    assert not missing, "not in README's troubleshooting table:\n" + "\n".join(
        f"`{t}`  ({', '.join(w)})" for t, w in sorted(missing.items())
    )


def test_every_table_row_is_a_real_message_with_a_cause_and_a_remedy() -> None:
    known = set(source_messages())
    rows = readme_rows()
    assert len(rows) >= 20
    for pats, cause, todo in rows:
        assert pats, f"row without a message pattern: {cause}"
        for p in pats:
            assert _norm(p) in known, f"README lists `{p}`, which the source no longer raises"
        assert len(cause) > 10 and len(todo) > 10, pats


def test_the_extraction_sees_messages_built_in_branches() -> None:
    msgs = source_messages()
    assert len(msgs) >= 100
    # Both branches of a conditional message and both kinds of role error are collected.
    assert any(t.startswith(f"{HOLE} has no readable channels: it") for t in msgs)
    assert f"no {HOLE} channel ({HOLE}) in {HOLE}; it has: {HOLE}; pass {HOLE}." in msgs
