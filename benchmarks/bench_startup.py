"""Start-up: `cs localize` on a 1 s log in a new process (warm kernel cache), and its breakdown.

Each row is a new process, timed from start to exit (wall) and by its CPU time (user + sys, what
it costs on an idle machine: on a shared one the wall clock mostly measures the neighbours). The
reference is the same rows run with another source tree (default: git revision HEAD; --ref REV or a source folder),
in the same run; `--ref ''` skips it. The breakdown comes from one instrumented process per tree:
imports (the CLI, then what `cs localize` loads), numba's runtime, loading the cached kernels
(the first pipeline run minus a second one in the same process), reading, pipeline, writing.

The log is `cs simulate LOG --robot ur5e-like --scenario moving --duration 1` (made once in
--work). An untimed first `cs localize` per tree fills numba's cache (and says how long the
compile took when it had to compile).

Run: PYTHONPATH=src python benchmarks/bench_startup.py [--ref REV] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _reftree import reference_src  # benchmarks/ is on sys.path when run as a script

SRC = Path(__file__).resolve().parents[1] / "src"

#: The instrumented child: one process, each step timed (wall, CPU).
_CHILD = r"""
import json, sys, time, os
T = {}
def mark(name, t0, c0):
    T[name] = (time.perf_counter() - t0, time.process_time() - c0)
    return time.perf_counter(), time.process_time()
log, out, cfg = sys.argv[1:4]
t, c = time.perf_counter(), time.process_time()
import collision_sensing.cli.app  # what `cs` loads before parsing the command line
t, c = mark("import the CLI (cs --help)", t, c)
import collision_sensing.app.process as P
from collision_sensing.app.options import Options
t, c = mark("import the app and core (cs localize)", t, c)
import numba
t, c = mark("import numba", t, c)
opts = Options(config=cfg)
s = opts.settings()
rec = P.read_log(log, opts)
arm = P.arm_of(log, rec, opts)
t, c = mark("read the log, build the arm", t, c)
from collision_sensing.core.pipeline import run

res = run(rec, arm, s)
t1, c1 = time.perf_counter() - t, time.process_time() - c
t, c = time.perf_counter(), time.process_time()
res = run(rec, arm, s)
t, c = mark("pipeline (second run)", t, c)
T["load the cached kernels (first run - second)"] = (t1 - T["pipeline (second run)"][0],
                                                     c1 - T["pipeline (second run)"][1])
P.write_outputs(log, res, out=__import__("pathlib").Path(out), opts=opts)
t, c = mark("write the annotated MCAP (1st: tf kernel)", t, c)
print(json.dumps(T))
"""


def _env(src: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = src
    return env


def _timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """(wall s, CPU s of the child, stdout)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout}{r.stderr}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, cpu, r.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "--ref", default="HEAD", help="reference: a git revision or a source folder ('': none)"
    )
    ap.add_argument("--repeat", type=int, default=3, help="runs per row (the minimum is shown)")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "cs_bench_startup")
    args = ap.parse_args()
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    log = work / "ur1.mcap"
    py = sys.executable
    trees = [("this tree", str(SRC))] + (
        [("reference", reference_src(args.ref))] if args.ref else []
    )
    if not log.exists():
        _timed([py, "-m", "collision_sensing", "simulate", str(log), "--robot", "ur5e-like",
                "--scenario", "moving", "--duration", "1", "--seed", "3"], _env(str(SRC)))  # fmt: skip
    cfg = str(work / "ur1.toml")
    loc = ["localize", str(log), "-o", str(work / "out.mcap"), "--config", cfg, "-q"]
    for name, src in trees:  # fill numba's cache (the first run after an install compiles)
        wall, cpu, _ = _timed([py, "-m", "collision_sensing", *loc], _env(src))
        print(f"{name}: first cs localize {wall:.1f} s wall, {cpu:.1f} s CPU")
    rows = {
        "python -c pass": [py, "-c", "pass"],
        "cs --help": [py, "-m", "collision_sensing", "--help"],
        "cs info (1 s log)": [py, "-m", "collision_sensing", "info", str(log)],
        "cs localize (1 s log)": [py, "-m", "collision_sensing", *loc],
    }
    res: dict[str, dict[str, tuple[float, float]]] = {n: {} for n, _ in trees}
    for _ in range(args.repeat):  # interleaved, so that both trees see the same load
        for row, cmd in rows.items():
            for name, src in trees:
                w, c, _ = _timed(cmd, _env(src))
                old = res[name].get(row, (float("inf"), float("inf")))
                res[name][row] = (min(old[0], w), min(old[1], c))
    print(f"\nnew process, warm cache, min of {args.repeat}; CPU = user + sys of the process")
    hdr = f"{'command':<26}{'wall [s]':>9}{'CPU [s]':>9}"
    if len(trees) > 1:
        hdr += f"{'ref wall':>10}{'ref CPU':>9}{'CPU ratio':>10}"
    print(hdr)
    for row in rows:
        w, c = res["this tree"][row]
        line = f"{row:<26}{w:>9.3f}{c:>9.3f}"
        if len(trees) > 1:
            rw, rc = res["reference"][row]
            line += f"{rw:>10.3f}{rc:>9.3f}{c / rc:>10.2f}"
        print(line)
    print("\nbreakdown (one instrumented process each; wall / CPU seconds)")
    parts: dict[str, dict[str, list[float]]] = {}
    for name, src in trees:
        best: dict[str, list[float]] = {}
        for _ in range(args.repeat):
            _w, _c, out = _timed([py, "-c", _CHILD, str(log), str(work / "b.mcap"), cfg], _env(src))
            for k, (tw, tc) in json.loads(out.strip().splitlines()[-1]).items():
                b = best.setdefault(k, [float("inf"), float("inf")])
                b[0], b[1] = min(b[0], tw), min(b[1], tc)
        parts[name] = best
    keys = list(parts["this tree"])
    print(f"{'step':<46}" + "".join(f"{n + ' wall':>16}{'CPU':>8}" for n, _ in trees))
    for k in keys:
        print(f"{k:<46}" + "".join(f"{parts[n][k][0]:>16.3f}{parts[n][k][1]:>8.3f}"
                                   for n, _ in trees))  # fmt: skip


if __name__ == "__main__":
    main()
