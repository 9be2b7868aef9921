"""`cs batch --jobs 2` against `--jobs 1` over 20 copies of a 60 s log, in one run.

The log is `cs simulate LOG.mcap --scenario moving --duration 60` (the paper arm in smooth motion,
F/T at 1 kHz, joints and currents at 500 Hz, a collision every ~1.2 s). Each batch is one `cs batch`
process, timed from start to exit (worker start-up included), writing the annotated MCAP and the
events CSV of every copy; both batches must give the same combined events CSV. An untimed
warm-up batch over one copy runs first (kernel cache, page cache), so both timed runs start warm.

Run: PYTHONPATH=src python benchmarks/bench_batch.py [--copies 20] [--seconds 60] [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _cs(*args: str) -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run(
        [sys.executable, "-m", "collision_sensing", *args], env=env, capture_output=True, text=True
    )
    if r.returncode != 0:
        raise SystemExit(f"cs {' '.join(args)} failed ({r.returncode}):\n{r.stdout}{r.stderr}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--copies", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=60.0)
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
    warm = tmp / "warm"
    warm.mkdir(exist_ok=True)
    shutil.copyfile(src, warm / "w.mcap")
    _cs("batch", str(warm), "--out-dir", str(tmp / "out_warm"), "--jobs", "1",
        "--config", str(config), "--quiet")  # fmt: skip
    for f in logs.iterdir():
        f.read_bytes()
    rows = []
    for jobs in (1, args.jobs):
        out = tmp / f"out_j{jobs}"
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        _cs(
            "batch",
            str(logs),
            "--out-dir",
            str(out),
            "--jobs",
            str(jobs),
            "--config",
            str(config),
            "--quiet",
        )
        rows.append((jobs, time.perf_counter() - t0, out))
    ref_t = rows[0][1]
    same = (rows[0][2] / "events.csv").read_bytes() == (rows[1][2] / "events.csv").read_bytes()
    n_events = len((rows[0][2] / "events.csv").read_text().splitlines()) - 1
    recorded = args.copies * args.seconds
    print(
        f"\ncs batch over {args.copies} copies of a {args.seconds:g} s log "
        f"({recorded:g} s of recording, {n_events} events), {os.cpu_count()} CPUs"
    )
    print(f"{'jobs':>5} {'wall [s]':>9} {'s / log':>8} {'x real time':>12} {'speed-up':>9}")
    for jobs, t, _ in rows:
        print(f"{jobs:>5} {t:9.1f} {t / args.copies:8.2f} {recorded / t:12.0f} {ref_t / t:9.2f}")
    print(f"combined events.csv identical between the runs: {same}")
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
