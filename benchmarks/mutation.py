"""Mutation testing: plant small, plausible bugs in the code, one at a time, and see whether the tests
catch them (not part of CI; a habit before merging changes to the numerics).

Run: python benchmarks/mutation.py [--targets NAME ...] [--budget SECONDS] [--max-per-target N]
                                   [--report FILE] [--list]

Each target is a module (or some of its functions) and the test selection that should guard it
(TARGETS below). For every mutation site the module is rewritten in a private copy of src/ with one
change (a small AST mutator: + <-> -, * <-> /, < <-> <=, > <-> >=, == <-> !=, and <-> or, `not x`
-> x, -x -> x, x.T -> x, a number n -> n + 1 (int) or 2 n (float), 0.0 -> 1.0), and the selection
runs against that copy (pytest -x, the plugin cache off, Hypothesis derandomised). A mutant is
killed when a test fails, survives when all pass, and times out after 3x the clean run's time
(counted as killed: the bug made the code hang). The report lists every survivor with its line;
each must then be killed by a new test or explained as equivalent in docs/mutation-report.md.

The machine is shared: the runs are sequential, the budget (seconds, all targets together) stops
the run early and the report says how many mutants were left untried. mutmut is installed in the
venv too; this script exists because it can mutate numba kernels and point each module at its
own fast test selection.
"""

from __future__ import annotations

import argparse
import ast
import copy
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PKG = "src/collision_sensing"


@dataclass(frozen=True)
class Target:
    """A module (optionally only some of its functions) and the tests that should guard it."""

    name: str
    module: str  # path under src/collision_sensing
    tests: tuple[str, ...]  # pytest arguments
    functions: tuple[str, ...] = ()  # empty: the whole module


#: The detector's fast selection: the exact-onset test and one case of each hard behaviour.
DETECT_TESTS = (
    "tests/test_detect.py",
    "tests/test_detect_hard.py",
    "-k",
    "exact or slow_200ms and 2.0 or dither or two_contacts and 30 or 15ms or fast and 1.0",
)

TARGETS = [
    Target(
        "model-gravity",
        "core/model.py",
        ("tests/test_references.py", "tests/test_dynamics.py"),
        ("gravity_in_sensor", "total_mass", "ancestors", "joints_supporting"),
    ),
    Target(
        "dynamics",
        "core/dynamics.py",
        ("tests/test_references.py", "tests/test_dynamics.py"),
        ("_packed", "gravity_wrench", "sensor_wrench", "contact_wrench"),
    ),
    Target(
        "detect",
        "core/detect.py",
        DETECT_TESTS,
        ("detect", "_spans"),
    ),
    Target(
        "detect-kernel",
        "core/_detect_kernel.py",
        DETECT_TESTS,
        ("_onset", "_scan"),
    ),
    Target(
        "localize-uncertainty",
        "core/localize.py",
        ("tests/test_uncertainty.py", "tests/test_localize.py", "-k", "not ur5 and not six"),
        ("solve_wls", "_torque_chi2", "equivalent_sigma"),
    ),
    Target(
        "app-evaluate",
        "app/evaluate.py",
        ("tests/test_evaluate.py",),
        ("_match_group", "evaluate", "_ratio"),
    ),
]

_SWAP = {
    ast.Add: ast.Sub,
    ast.Sub: ast.Add,
    ast.Mult: ast.Div,
    ast.Div: ast.Mult,
    ast.Lt: ast.LtE,
    ast.LtE: ast.Lt,
    ast.Gt: ast.GtE,
    ast.GtE: ast.Gt,
    ast.Eq: ast.NotEq,
    ast.NotEq: ast.Eq,
    ast.And: ast.Or,
    ast.Or: ast.And,
}


@dataclass
class Mutant:
    line: int
    what: str
    source: str
    outcome: str = "untried"
    seconds: float = 0.0


@dataclass
class Result:
    target: Target
    clean_seconds: float
    mutants: list[Mutant] = field(default_factory=list)


def _sites(tree: ast.Module, functions: tuple[str, ...]) -> list[tuple[ast.AST, str]]:
    """(node, kind) of every mutation site inside the selected functions (docstrings excluded)."""
    roots: list[ast.AST] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and (not functions or node.name in functions):
            roots.append(node)
    out: list[tuple[ast.AST, str]] = []
    seen: set[int] = set()
    for root in roots:
        doc = ast.get_docstring(root, clean=False)
        for node in ast.walk(root):
            if id(node) in seen:
                continue
            seen.add(id(node))
            if isinstance(node, ast.BinOp) and type(node.op) in _SWAP:
                out.append((node, "binop"))
            elif isinstance(node, ast.Compare):
                for i, op in enumerate(node.ops):
                    if type(op) in _SWAP:
                        out.append((node, f"cmp{i}"))
            elif isinstance(node, ast.BoolOp):
                out.append((node, "boolop"))
            elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.Not, ast.USub)):
                out.append((node, "unary"))
            elif isinstance(node, ast.Attribute) and node.attr == "T":
                out.append((node, "transpose"))
            elif (
                isinstance(node, ast.Constant)
                and isinstance(node.value, (int, float))
                and not isinstance(node.value, bool)
                and node.value != doc
            ):
                out.append((node, "number"))
    return out


def _key(node: ast.AST) -> tuple[object, ...]:
    """A node's position and type: unique among the nodes of one tree (nested operations share a
    start, not an end)."""
    pos = ("lineno", "col_offset", "end_lineno", "end_col_offset")
    return (*(getattr(node, a, None) for a in pos), type(node).__name__)


class _Apply(ast.NodeTransformer):
    """Replace the one node `target` (by position) with its mutant."""

    def __init__(self, target: ast.AST, kind: str) -> None:
        self.key = _key(target)
        self.kind = kind
        self.what = ""

    def _is(self, node: ast.AST) -> bool:
        return _key(node) == self.key

    def generic_visit(self, node: ast.AST) -> ast.AST:
        node = super().generic_visit(node)
        if not self._is(node):
            return node
        k = self.kind
        if k == "binop":
            assert isinstance(node, ast.BinOp)
            new = _SWAP[type(node.op)]()
            self.what = f"{type(node.op).__name__} -> {type(new).__name__}"
            node.op = new
        elif k.startswith("cmp"):
            assert isinstance(node, ast.Compare)
            i = int(k[3:])
            new = _SWAP[type(node.ops[i])]()
            self.what = f"{type(node.ops[i]).__name__} -> {type(new).__name__}"
            node.ops[i] = new
        elif k == "boolop":
            assert isinstance(node, ast.BoolOp)
            new = _SWAP[type(node.op)]()
            self.what = f"{type(node.op).__name__} -> {type(new).__name__}"
            node.op = new
        elif k == "unary":
            assert isinstance(node, ast.UnaryOp)
            self.what = f"drop {type(node.op).__name__}"
            return node.operand
        elif k == "transpose":
            assert isinstance(node, ast.Attribute)
            self.what = "drop .T"
            return node.value
        elif k == "number":
            assert isinstance(node, ast.Constant)
            v = node.value
            new_v = v + 1 if isinstance(v, int) else (1.0 if v == 0.0 else 2.0 * v)
            self.what = f"{v!r} -> {new_v!r}"
            node.value = new_v
        return node


def mutants(path: Path, functions: tuple[str, ...]) -> list[Mutant]:
    text = path.read_text()
    tree = ast.parse(text)
    out = []
    for node, kind in _sites(tree, functions):
        t2 = copy.deepcopy(tree)
        ap = _Apply(node, kind)
        t2 = ap.visit(t2)
        ast.fix_missing_locations(t2)
        src = ast.unparse(t2)
        if src != ast.unparse(tree):
            out.append(Mutant(node.lineno, ap.what, src))  # type: ignore[attr-defined]
    return out


def _pytest(src_dir: Path, tests: tuple[str, ...], timeout: float | None) -> tuple[str, float]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(src_dir)
    env["HYPOTHESIS_PROFILE"] = "ci"
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - t0
    dt = time.monotonic() - t0
    if r.returncode == 0:
        return "survived", dt
    if r.returncode == 1:
        return "killed", dt
    return f"error {r.returncode}", dt  # collection error etc.: also a kill, reported apart


def spread(ms: list[Mutant], at_most: int | None) -> list[Mutant]:
    """At most `at_most` of the mutants, evenly spread over the module (deterministic)."""
    if at_most is None or len(ms) <= at_most:
        return ms
    step = len(ms) / at_most
    return [ms[int(i * step)] for i in range(at_most)]


def run(
    targets: list[Target],
    budget: float,
    at_most: int | None = None,
    log: bool = True,
    report_to: Path | None = None,
) -> list[Result]:
    t_start = time.monotonic()
    work = Path(tempfile.mkdtemp(prefix="cs_mutation_"))
    results = []
    try:
        shutil.copytree(REPO / "src", work / "src", ignore=shutil.ignore_patterns("__pycache__"))
        for tg in targets:
            orig = REPO / PKG / tg.module
            dst = work / PKG / tg.module
            outcome, clean = _pytest(work / "src", tg.tests, None)
            if outcome != "survived":
                raise SystemExit(f"{tg.name}: the clean test selection does not pass ({outcome})")
            res = Result(tg, clean)
            res.mutants = spread(mutants(orig, tg.functions), at_most)
            results.append(res)
            if log:
                print(f"{tg.name}: {len(res.mutants)} mutants, clean run {clean:.0f} s", flush=True)
            for m in res.mutants:
                if time.monotonic() - t_start > budget:
                    break
                dst.write_text(m.source)
                m.outcome, m.seconds = _pytest(work / "src", tg.tests, 3 * clean + 30)
                if log:
                    print(f"  {tg.module}:{m.line} {m.what}: {m.outcome}", flush=True)
                if report_to is not None:  # partial results survive an interruption
                    report_to.write_text(report(results))
            shutil.copyfile(orig, dst)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return results


def report(results: list[Result]) -> str:
    lines = [
        "| target | mutants | killed | survived | untried | score |",
        "|---|---|---|---|---|---|",
    ]
    tot_k = tot_s = 0
    for r in results:
        k = sum(m.outcome not in ("survived", "untried") for m in r.mutants)
        s = sum(m.outcome == "survived" for m in r.mutants)
        u = sum(m.outcome == "untried" for m in r.mutants)
        tot_k, tot_s = tot_k + k, tot_s + s
        score = f"{100 * k / (k + s):.0f} %" if k + s else "-"
        lines.append(f"| {r.target.name} | {len(r.mutants)} | {k} | {s} | {u} | {score} |")
    if tot_k + tot_s:
        lines.append(f"| all | | {tot_k} | {tot_s} | | {100 * tot_k / (tot_k + tot_s):.0f} % |")
    lines += ["", "Survivors:", ""]
    for r in results:
        for m in r.mutants:
            if m.outcome == "survived":
                lines.append(f"- `{r.target.module}:{m.line}` {m.what}")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--targets", nargs="*", default=None, help=", ".join(t.name for t in TARGETS))
    ap.add_argument("--budget", type=float, default=3600.0, help="seconds for all targets")
    ap.add_argument("--report", type=Path, default=None, help="write the markdown table here")
    ap.add_argument("--list", action="store_true", help="only list the mutants")
    ap.add_argument("--max-per-target", type=int, default=None, help="evenly spread sample")
    args = ap.parse_args()
    chosen = [t for t in TARGETS if args.targets is None or t.name in args.targets]
    if args.list:
        for t in chosen:
            for m in spread(mutants(REPO / PKG / t.module, t.functions), args.max_per_target):
                print(f"{t.module}:{m.line} {m.what}")
        return
    text = report(run(chosen, args.budget, args.max_per_target, report_to=args.report))
    print(text)
    if args.report:
        args.report.write_text(text)


if __name__ == "__main__":
    main()
