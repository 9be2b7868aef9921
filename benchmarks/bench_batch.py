"""`cs batch --jobs 2` against `--jobs 1` over 20 copies of a short log, this tree against a
reference tree (default the committed HEAD, --ref REV or a source folder), all in one run.

The log is `cs simulate LOG.mcap --scenario moving --duration 10` (the paper arm in smooth motion,
F/T at 1 kHz, joints and currents at 500 Hz, a collision every ~1.2 s). Each batch is one `cs batch`
process, timed from start to exit (worker start-up included; wall, and the CPU of the `cs batch`
process itself: its pool workers' CPU is not reaped into it, so that column is the parent's
start-up and bookkeeping only), writing the annotated MCAP and the events CSV of every copy; all batches must give
the same combined events CSV. An untimed warm-up batch over one copy runs first per tree (kernel
cache, page cache), so every timed run starts warm. The runs of the two trees alternate.

Run: PYTHONPATH=src python benchmarks/bench_batch.py [--copies 20] [--seconds 10] [--jobs 2]
     [--ref REV | --ref SRC_DIR | --ref '']
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _reftree import reference_src  # benchmarks/ is on sys.path when run as a script

SRC = Path(__file__).resolve().parents[1] / "src"


def _cs(*args: str, src: str = str(SRC)) -> float:
    """Run cs from the tree `src`; returns the CPU seconds of it and its workers."""
    env = dict(os.environ)
    env["PYTHONPATH"] = src
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(
        [sys.executable, "-m", "collision_sensing", *args], env=env, capture_output=True, text=True
    )
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"cs {' '.join(args)} failed ({r.returncode}):\n{r.stdout}{r.stderr}")
    return (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--copies", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument(
        "--ref", default="HEAD", help="reference: a git revision or a source folder ('': none)"
    )
    ap.add_argument("--jobs", type=int, default=2, help="workers of the parallel run")
    ap.add_argument("--keep", type=Path, default=None, help="work here and keep the files")
    args = ap.parse_args()
    tmp = Path(args.keep or tempfile.mkdtemp(prefix="bench_batch_"))
    logs = tmp / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    src = tmp / "moving60.mcap"
    if not src.exists():
        t0 = time.perf_counter()
        _cs(
            "simulate",
            str(src),
            "--scenario",
            "moving",
            "--duration",
            f"{args.seconds:g}",
            "--seed",
            "7",
        )
        print(
            f"simulated {args.seconds:g} s in {time.perf_counter() - t0:.1f} s "
            f"({src.stat().st_size / 1e6:.1f} MB)"
        )
    for k in range(args.copies):
        dst = logs / f"copy{k:02d}.mcap"
        if not dst.exists():
            shutil.copyfile(src, dst)
    config = tmp / "moving60.toml"

    # Warm-up (not timed): one log through `cs batch` compiles or loads the numeric kernels' cache
    # and reads the logs into the page cache, so the --jobs 1 run is not the one that pays for it.
    trees = [("this tree", str(SRC))] + (
        [("reference", reference_src(args.ref))] if args.ref else []
    )
    warm = tmp / "warm"
    warm.mkdir(exist_ok=True)
    shutil.copyfile(src, warm / "w.mcap")
    for _name, tree in trees:
        _cs("batch", str(warm), "--out-dir", str(tmp / "out_warm"), "--jobs", "1",
            "--config", str(config), "--quiet", src=tree)  # fmt: skip
    for f in logs.iterdir():
        f.read_bytes()
    rows = []
    for jobs in (1, args.jobs):
        for name, tree in trees:
            out = tmp / f"out_{name.replace(' ', '_')}_j{jobs}"
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            cpu = _cs("batch", str(logs), "--out-dir", str(out), "--jobs", str(jobs),
                      "--config", str(config), "--quiet", src=tree)  # fmt: skip
            rows.append((name, jobs, time.perf_counter() - t0, cpu, out))
    ref = next(r for r in rows if r[0] == trees[-1][0] and r[1] == 1)
    first = (rows[0][4] / "events.csv").read_bytes()
    same = all((r[4] / "events.csv").read_bytes() == first for r in rows)
    n_events = len(first.decode().splitlines()) - 1
    recorded = args.copies * args.seconds
    print(
        f"\ncs batch over {args.copies} copies of a {args.seconds:g} s log "
        f"({recorded:g} s of recording, {n_events} events), {os.cpu_count()} CPUs; "
        f"reference: {trees[-1][0]} --jobs 1"
    )
    print(f"{'tree':<11}{'jobs':>5}{'wall [s]':>9}{'s / log':>8}{'parent CPU':>11}{'/ log':>8}"
          f"{'speed-up':>9}{'CPU ratio':>10}")  # fmt: skip
    for name, jobs, t, cpu, _ in rows:
        print(f"{name:<11}{jobs:>5}{t:9.1f}{t / args.copies:8.2f}{cpu:11.1f}"
              f"{cpu / args.copies:8.2f}{ref[2] / t:9.2f}{cpu / ref[3]:10.2f}")  # fmt: skip
    print(f"combined events.csv identical between the runs: {same}")
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
