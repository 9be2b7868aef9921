"""Long logs (issue 16): `cs localize` in a new process on 600 s and 3600 s logs, windowed (the
default window_s) and, with --whole, the whole log at once (window_s = 0), against the floor.

Per log: the floor (read the file and decompress every chunk, bench_read.floor, best of two),
the command's wall time and its ratio to the floor, its peak RSS (os.wait4's ru_maxrss of that
child alone) and, for comparison, the size of the decoded arrays (F/T stamps and wrench, joint
stamps, positions, velocities, efforts, current stamps and currents, as `open_log` would hold
them for the whole log). With --check, the 600 s log's events CSV and annotated MCAP messages of
the windowed run are compared with those of one window (the same first pass).

The logs are the paper arm in smooth motion with a collision every 1.2 s (F/T 1 kHz, joints and
currents 500 Hz, zstd MCAP); they are simulated into DIR (default /tmp/cs-bench-long) once.

Run: PYTHONPATH=src python benchmarks/bench_long.py [--dir DIR] [--seconds 600 3600] [--whole]
     [--check]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_read import floor


def simulate_log(path: Path, seconds: float) -> None:
    from collision_sensing.robots import builtin_urdf
    from collision_sensing.sim.simulate import simulate, write_simulation

    t0 = time.perf_counter()
    sim = simulate("moving", urdf=builtin_urdf("paper-arm"), sensor_link="ft_sensor", seed=9,
                   duration_s=seconds, control="kinematic")  # fmt: skip
    write_simulation(sim, path)
    print(f"simulated {seconds:.0f} s in {time.perf_counter() - t0:.0f} s "
          f"({path.stat().st_size / 1e6:.0f} MB)")  # fmt: skip


def run_child(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of one new process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _pid, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        err = p.stderr.read().decode() if p.stderr else ""
        raise SystemExit(f"{' '.join(cmd)} failed: {err[-2000:]}")
    return wall, ru.ru_maxrss / 1024.0


def decoded_mib(log: Path) -> float:
    """The decoded arrays' size for the whole log: bytes per message of each stream (from its
    first 10 s) times the message counts of the summary."""
    from collision_sensing.io import mcap_bulk
    from collision_sensing.io.open import log_span, open_log

    lo, _hi = log_span(log) or (0, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = open_log(log, log_time=(lo, lo + 10_000_000_000))
    with open(log, "rb") as f:
        summ = mcap_bulk.read_summary(f, os.fstat(f.fileno()).st_size)
    assert summ is not None
    counts = {summ.channels[c].topic: n for c, n in summ.counts.items()}

    def per_row(*arrays: object) -> float:
        return sum(a.nbytes / a.shape[0] for a in arrays if a is not None and a.shape[0])  # type: ignore[attr-defined]

    def n(role: str) -> int:
        return counts.get(rec.topics.get(role, ""), 0)

    ft = per_row(rec.ft_t_ns, rec.wrench) * n("ft")
    j = per_row(rec.joint_t_ns, rec.joint_position, rec.joint_velocity, rec.joint_effort)
    c = per_row(rec.current_t_ns, rec.current)
    total = ft + j * n("joints") + c * n("currents")
    return total / 2**20


def check_identical(log: Path, cfg: Path, tmp: Path) -> str:
    """The windowed run's events CSV and annotated MCAP against one window with the same first
    pass (in this process)."""
    from mcap.reader import make_reader

    from collision_sensing.app.options import Options
    from collision_sensing.app.process import analyse, analyse_windowed, write_outputs

    opts = Options(config=str(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _r, res_w = analyse(log, opts)
        a = write_outputs(log, res_w, out=tmp / "w.mcap", events_csv=tmp / "w.csv", opts=opts)
        del res_w
        _r, res_1 = analyse_windowed(log, opts, window_s=float("inf"))
        b = write_outputs(log, res_1, out=tmp / "1.mcap", events_csv=tmp / "1.csv", opts=opts)
        n_ev = len(res_1.events)
        del res_1

    def messages(p: Path) -> list[tuple[str, int, bytes]]:
        with open(p, "rb") as f:
            return sorted(
                (ch.topic, m.log_time, bytes(m.data))
                for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)
            )

    same_csv = a[1].read_bytes() == b[1].read_bytes()
    ma, mb = messages(a[0]), messages(b[0])
    return (
        f"events CSV identical: {same_csv} ({n_ev} events); annotated MCAP messages identical: "
        f"{ma == mb} ({len(ma):,} messages)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--dir", type=Path, default=Path("/tmp/cs-bench-long"))
    ap.add_argument("--seconds", type=float, nargs="+", default=[600.0, 3600.0])
    ap.add_argument("--whole", action="store_true", help="also the whole log at once")
    ap.add_argument("--check", action="store_true", help="identity check on the first log")
    ap.add_argument("--no-warmup", action="store_true", help="the kernels are compiled already")
    args = ap.parse_args()
    args.dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    rows = []
    for k, secs in enumerate(args.seconds):
        log = args.dir / f"long{secs:.0f}.mcap"
        if not log.exists():
            simulate_log(log, secs)
        cfg = log.with_suffix(".toml")
        whole_cfg = args.dir / f"long{secs:.0f}.whole.toml"
        whole_cfg.write_text(cfg.read_text() + "\n[processing]\nwindow_s = 0\n")
        cmd = [sys.executable, "-m", "collision_sensing", "localize", str(log), "-q",
               "-o", str(args.dir / "out.mcap"), "--csv", str(args.dir / "out.csv")]  # fmt: skip
        if (
            k == 0 and not args.no_warmup
        ):  # warm-up: compiled kernels (the floor puts each log in the page cache)
            run_child([*cmd, "--config", str(cfg)], env)
        t_floor = min(_timed(lambda log=log: floor(log)) for _ in range(2))
        wall, rss = run_child([*cmd, "--config", str(cfg)], env)
        t_floor = min(t_floor, _timed(lambda log=log: floor(log)))
        row = [f"{secs:.0f} s", t_floor, wall, wall / t_floor, rss, decoded_mib(log)]
        if args.whole:
            w_wall, w_rss = run_child([*cmd, "--config", str(whole_cfg)], env)
            row += [w_wall, w_wall / t_floor, w_rss]
        rows.append(row)
        if args.check and k == 0:
            print(check_identical(log, cfg, args.dir))
    head = f"{'log':<8}{'floor s':>9}{'localize s':>12}{'× floor':>9}{'peak MiB':>10}{'decoded MiB':>13}"
    if args.whole:
        head += f"{'whole s':>10}{'× floor':>9}{'peak MiB':>10}"
    print(f"\ncs localize in a new process (window_s default; whole = window_s 0)\n{head}")
    for r in rows:
        line = f"{r[0]:<8}{r[1]:>9.2f}{r[2]:>12.2f}{r[3]:>9.1f}{r[4]:>10.0f}{r[5]:>13.0f}"
        if args.whole:
            line += f"{r[6]:>10.2f}{r[7]:>9.1f}{r[8]:>10.0f}"
        print(line)
    if len(rows) > 1:
        print(f"peak RSS {rows[-1][0]} / {rows[0][0]}: {rows[-1][4] / rows[0][4]:.2f}")


def _timed(fn) -> float:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
