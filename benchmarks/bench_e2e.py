"""End to end: `cs localize` on a simulated 600 s, 1 kHz log, phase by phase, against the decode floor.

The log is the paper arm in smooth motion with a collision every 1.2 s (`cs simulate --scenario
moving --duration 600`; `--scenario no-collision` for the same motion without contacts), F/T at 1 kHz and joints and currents at 500 Hz, in MCAP with zstd chunks.
The floor (read the file and decompress every chunk) is measured in the same run.

Run: PYTHONPATH=src python benchmarks/bench_e2e.py [--seconds 600] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_read import floor

from collision_sensing.app.config import load_arm, settings_from_toml
from collision_sensing.app.evaluate import evaluate
from collision_sensing.core.pipeline import run
from collision_sensing.core.tftree import TfSource
from collision_sensing.io.open import open_log
from collision_sensing.io.tables import read_events_csv, write_events_csv
from collision_sensing.io.writer import write_annotated
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.simulate import simulate, write_simulation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--keep", type=Path, default=None, help="write the log here and keep it")
    ap.add_argument("--scenario", default="moving", help="cs simulate scenario (default moving)")
    ap.add_argument(
        "--control",
        default="kinematic",
        help="simulator mode: kinematic (default: the fast generator the reference "
        "figures were measured with), servo or impedance (closed loop, slower)",
    )
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    tmp = Path(args.keep or tempfile.mkdtemp())
    tmp.mkdir(parents=True, exist_ok=True)
    log = tmp / "e2e.mcap"
    if not log.exists():
        t0 = time.perf_counter()
        sim = simulate(
            args.scenario,
            urdf=builtin_urdf("paper-arm"),
            sensor_link="ft_sensor",
            seed=9,
            duration_s=args.seconds,
            control=args.control,
        )
        write_simulation(sim, log)
        print(
            f"simulated {args.seconds:.0f} s in {time.perf_counter() - t0:.1f} s "
            f"({log.stat().st_size / 1e6:.1f} MB)"
        )

    t_floor = min(_timed(lambda: floor(log))[0] for _ in range(2))
    # The command itself in a new process, first (no threads of this process about): start-up
    # (interpreter, imports, loading the cached compiled kernels) included; the first call after
    # an install also compiles the kernels, which the untimed first run here takes care of.
    cmd = [
        sys.executable,
        "-m",
        "collision_sensing",
        "localize",
        str(log),
        "-o",
        str(tmp / "e2e.cli.mcap"),
        "--csv",
        str(tmp / "e2e.cli.csv"),
        "--config",
        str(tmp / "e2e.toml"),
    ]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    t_cli = np.inf
    for _ in range(2):
        (tmp / "e2e.cli.mcap").unlink(missing_ok=True)  # as for the write row above
        t_cli = min(
            t_cli, _timed(lambda: subprocess.run(cmd, env=env, check=True, capture_output=True))[0]
        )
    t_imp = min(
        _timed(
            lambda: subprocess.run(
                [sys.executable, "-c", "import collision_sensing.app.process"], env=env, check=True
            )
        )[0]
        for _ in range(2)
    )
    t_read, rec = _timed(lambda: open_log(log))
    s = settings_from_toml(tmp / "e2e.toml")
    arm = load_arm(
        urdf_path=None, robot=None, urdf_text=rec.urdf, sensor_frame=rec.ft_frame, origin=str(log)
    )
    run(rec, arm, s)  # warm-up: compiled kernels, caches
    t_run, res = _timed(lambda: run(rec, arm, s))
    out = tmp / "e2e.annotated.mcap"
    out.unlink(missing_ok=True)  # else the rename also frees a previous run's 120 MB (~0.05 s)

    def write() -> None:  # as `cs localize` does it: the robot's /tf and the markers' frames too
        tf = TfSource(res.arm, res.aligned, tuple(res.events), s.tf_rate_hz)
        write_annotated(
            log,
            out,
            ext_t_ns=res.aligned.t_ns,
            ext_wrench=res.external,
            frame=arm.sensor_link,
            events=res.events,
            tf=tf,
        )

    t_write, _ = _timed(write)
    t_csv, _ = _timed(lambda: write_events_csv(tmp / "e2e.csv", res.events))
    n = rec.n_ft
    rows = [("floor: read + decompress", t_floor), ("read (open_log)", t_read)]
    rows += [(f"  {k}", v) for k, v in res.timings.items() if k != "total"]
    rows += [
        ("pipeline (align..localise)", t_run),
        ("write annotated MCAP", t_write),
        ("write events CSV", t_csv),
    ]
    total = t_read + t_run + t_write + t_csv
    print(f"\ncs localize, {n:,} F/T samples ({rec.duration_s:.0f} s), {len(res.events)} events")
    print(f"{'phase':<30}{'time [s]':>10}{'µs/sample':>11}{'× floor':>9}")
    for name, t in rows:
        print(f"{name:<30}{t:>10.3f}{t / n * 1e6:>11.2f}{t / t_floor:>9.2f}")
    print(f"{'end to end':<30}{total:>10.3f}{total / n * 1e6:>11.2f}{total / t_floor:>9.2f}")
    print(
        f"{'cs localize (new process)':<30}{t_cli:>10.3f}{t_cli / n * 1e6:>11.2f}"
        f"{t_cli / t_floor:>9.2f}"
    )
    print(
        f"{'  of which start-up, imports':<30}{t_imp:>10.3f}{t_imp / n * 1e6:>11.2f}"
        f"{t_imp / t_floor:>9.2f}"
    )
    ev = evaluate(res.events, read_events_csv(tmp / "e2e.truth.csv"))
    print(f"found {len(ev.matches)}, missed {len(ev.missed)}, invented {len(ev.invented)}")
    print(
        f"annotated MCAP {out.stat().st_size / 1e6:.1f} MB (input {log.stat().st_size / 1e6:.1f} MB)"
    )


def _timed(fn):  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


if __name__ == "__main__":
    main()
