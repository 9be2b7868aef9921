"""Writing the annotated MCAP against the decode floor, on the 600 s, 1 kHz log of bench_e2e.

`write_annotated` copies every input record and adds one /collision/external_wrench message per
F/T sample plus an event and a marker message per collision. Here the wrench written is the
logged one and the events are the log's truth CSV (same counts and sizes as `cs localize`
output, without running the pipeline). The floor (read + decompress every chunk) and
`open_log` are timed in the same rounds, alternately, so that load changes hit all rows alike.

Run: PYTHONPATH=src python benchmarks/bench_write.py [--keep DIR] [--scenario moving] [--repeat 5]
(--keep: the log lives in DIR as e2e.mcap, simulated there first if missing, as bench_e2e does.)
Timings are wall clock, best of the rounds, plus the median per-round ratio; the machine may be
shared, so they are noisy.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_read import floor

from collision_sensing.io.open import open_log
from collision_sensing.io.tables import read_events_csv
from collision_sensing.io.writer import write_annotated


def _log(args: argparse.Namespace) -> Path:
    tmp = Path(args.keep or tempfile.mkdtemp())
    tmp.mkdir(parents=True, exist_ok=True)
    log = tmp / "e2e.mcap"
    if not log.exists():
        from collision_sensing.robots import builtin_urdf
        from collision_sensing.sim.simulate import simulate, write_simulation

        t0 = time.perf_counter()
        sim = simulate(args.scenario, urdf=builtin_urdf("paper-arm"), sensor_link="ft_sensor",
                       seed=9, duration_s=args.seconds, control=args.control)  # fmt: skip
        write_simulation(sim, log)
        print(f"simulated {args.seconds:.0f} s in {time.perf_counter() - t0:.1f} s")
    return log


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, default=None, help="the log's folder (kept)")
    ap.add_argument("--scenario", default="moving", help="cs simulate scenario (default moving)")
    ap.add_argument(
        "--control",
        default="kinematic",
        help="simulator mode: kinematic (default: the fast generator the reference "
        "figures were measured with), servo or impedance (closed loop, slower)",
    )
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    log = _log(args)
    truth = log.with_name(log.stem + ".truth.csv")
    events = read_events_csv(truth) if truth.exists() else []
    rec = open_log(log)
    out_dir = Path(tempfile.mkdtemp(prefix="bench_write."))
    out = out_dir / "annotated.mcap"

    def write() -> None:
        write_annotated(log, out, ext_t_ns=rec.ft_t_ns, ext_wrench=rec.wrench,
                        frame=rec.ft_frame, events=events)  # fmt: skip

    def timed(fn, before=None) -> float:  # type: ignore[no-untyped-def]
        if before is not None:
            before()
        gc.collect()
        t0 = time.perf_counter()
        fn()
        return time.perf_counter() - t0

    keys = ("floor", "read", "fresh", "over")
    runs: dict[str, list[float]] = {k: [] for k in keys}
    for _ in range(args.repeat):
        runs["floor"].append(timed(lambda: floor(log)))
        runs["read"].append(timed(lambda: open_log(log)))
        runs["fresh"].append(timed(write, before=lambda: out.unlink(missing_ok=True)))
        runs["over"].append(timed(write))  # out exists: the rename also frees the old file
    f = np.array(runs["floor"])
    t_floor = float(f.min())
    names = {
        "floor": "floor: read + decompress",
        "read": "read (open_log)",
        "fresh": "write_annotated, new output",
        "over": "write_annotated, overwriting",
    }
    n = rec.n_ft
    size_in, size_out = log.stat().st_size / 1e6, out.stat().st_size / 1e6
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\n{log}: {n:,} F/T samples, {len(events)} events; {size_in:.1f} MB in, "
          f"{size_out:.1f} MB annotated")  # fmt: skip
    print(f"machine: {os.cpu_count()} cores, load average {load:.2f} (timings scale with it)")
    print(f"{'phase':<32}{'best [s]':>9}{'µs/sample':>11}{'× floor':>9}  (median ratio)")
    for k in keys:
        t = min(runs[k])
        med = float(np.median(np.array(runs[k]) / f))
        print(f"{names[k]:<32}{t:>9.3f}{t / n * 1e6:>11.2f}{t / t_floor:>9.2f}  ({med:.2f})")
    out.unlink(missing_ok=True)
    out_dir.rmdir()


if __name__ == "__main__":
    main()
