"""`cs export`: writing the per-sample table of a long log as CSV and as Parquet, in one run.

The log's pipeline runs once (with per-sample localisation, as `cs export` does); then the table
is written as CSV (the reference, the shortest-repr floats) and as Parquet (pyarrow, zstd), each
timed (wall and CPU) and read back: the Parquet values must equal the CSV's. The read + decompress
floor of the log is measured in the same run, for scale.

Run: PYTHONPATH=src python benchmarks/bench_export.py LOG.mcap [--config LOG.toml]
(e.g. /tmp/long/ur600.mcap: `cs simulate /tmp/long/ur600.mcap --robot ur5e-like --scenario moving
--control kinematic --duration 600 --seed 9`)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_read import floor

from collision_sensing.app.options import Options
from collision_sensing.app.process import analyse
from collision_sensing.io.tables import read_samples_csv, write_samples_csv, write_samples_parquet


def _timed(fn):  # type: ignore[no-untyped-def]
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("log", type=Path)
    ap.add_argument("--config", type=Path, default=None, help="default: LOG_STEM.toml if present")
    args = ap.parse_args()
    cfg = args.config or args.log.with_suffix(".toml")
    opts = Options(config=str(cfg) if cfg.exists() else None)
    t_floor = min(_timed(lambda: floor(args.log))[0] for _ in range(2))
    t_an, _c_an, (_rec, res) = _timed(lambda: analyse(args.log, opts, track_samples=True))
    names = [res.arm.link_names[i] if i >= 0 else "" for i in res.track.link]
    cols = {
        "t_ns": res.aligned.t_ns,
        "wrench": res.aligned.wrench,
        "ext_wrench": res.external,
        "contact": res.detection.contact,
        "link": names,
        "point": res.track.point,
        "force": res.track.force,
    }
    tmp = Path(tempfile.mkdtemp(prefix="bench_export_"))
    t_csv, c_csv, p_csv = _timed(lambda: write_samples_csv(tmp / "s.csv", **cols))
    t_pq, c_pq, p_pq = _timed(lambda: write_samples_parquet(tmp / "s.parquet", **cols))
    import pyarrow as pa
    import pyarrow.parquet as pq

    ref = read_samples_csv(p_csv)
    tab = pq.read_table(p_pq)
    same = np.array_equal(tab.column("t").cast(pa.int64()).to_numpy(), ref["t_ns"])
    for k in ref:
        if k in ("t_ns", "link"):
            continue
        col = tab.column(k).combine_chunks().to_numpy(zero_copy_only=False)
        same &= np.array_equal(col.astype(ref[k].dtype), ref[k], equal_nan=k != "contact")
    n = res.aligned.t_ns.size
    print(f"\n{args.log.name}: {n:,} rows, {len(res.events)} events; pipeline {t_an:.1f} s")
    print(f"{'step':<34}{'wall [s]':>9}{'CPU [s]':>9}{'x CSV':>7}{'x floor':>9}{'MB':>8}")
    print(f"{'floor: read + decompress the log':<34}{t_floor:>9.2f}{'':>9}{'':>7}{1.0:>9.2f}"
          f"{args.log.stat().st_size / 1e6:>8.1f}")  # fmt: skip
    for name, t, c, p in (("write CSV (reference)", t_csv, c_csv, p_csv),
                          ("write Parquet (pyarrow, zstd)", t_pq, c_pq, p_pq)):  # fmt: skip
        print(f"{name:<34}{t:>9.2f}{c:>9.2f}{c / c_csv:>7.2f}{t / t_floor:>9.2f}"
              f"{p.stat().st_size / 1e6:>8.1f}")  # fmt: skip
    print(f"Parquet read back through pyarrow equals the CSV read back: {bool(same)}")


if __name__ == "__main__":
    main()
