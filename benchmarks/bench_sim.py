"""The simulator on long logs: time and peak memory of `simulate` and `write_simulation` (MCAP).

Cases: the paper arm `moving` (a collision every 1.2 s) and, as the reference measured in the same
run, `no-collision` (the same motion, no contacts: the RNEA floor), both in the kinematic mode (the
fast generator); then, with --control servo (or impedance), the same two closed loop (the arm's
equations of motion integrated at 0.5 ms with the controller in the loop). Each case runs in its
own process so that its peak RSS is its own.

Run: PYTHONPATH=src python benchmarks/bench_sim.py [--seconds 600 60] [--control servo]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.simulate import simulate, write_simulation
name, dur, out, control = sys.argv[1], float(sys.argv[2]), Path(sys.argv[3]), sys.argv[4]
t0 = time.perf_counter()
sim = simulate(name, urdf=builtin_urdf("paper-arm"), sensor_link="ft_sensor", seed=9,
               duration_s=dur, control=control)
t1 = time.perf_counter()
rss_sim = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
write_simulation(sim, out)
t2 = time.perf_counter()
print(json.dumps({"n": int(sim.recording.n_ft), "contacts": len(sim.scenario.contacts),
                  "t_sim": t1 - t0, "t_write": t2 - t1, "rss_sim": rss_sim,
                  "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "mb": out.stat().st_size / 1e6}))
"""


def _case(name: str, seconds: float, tmp: str, control: str = "kinematic") -> dict[str, float]:
    out = os.path.join(tmp, f"{name}_{control}_{seconds:g}.mcap")
    text = subprocess.run(
        [sys.executable, "-c", CHILD, name, str(seconds), out, control],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    res: dict[str, float] = json.loads(text.strip().splitlines()[-1])
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, nargs="+", default=[600.0, 60.0])
    ap.add_argument("--control", nargs="*", default=[], help="closed-loop modes to add")
    args = ap.parse_args()
    print(f"{'case':<28}{'samples':>9}{'contacts':>9}{'sim [s]':>9}{'× ref':>7}"
          f"{'write [s]':>10}{'peak RSS MB':>12}{'× ref':>7}{'MCAP MB':>9}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        for seconds in args.seconds:
            ref = _case("no-collision", seconds, tmp)
            cases = [("no-collision", ref), ("moving", _case("moving", seconds, tmp))]
            for mode in args.control:
                for name in ("no-collision", "moving"):
                    cases.append((f"{name} {mode}", _case(name, seconds, tmp, mode)))
            for name, r in cases:
                print(
                    f"{name + f' {seconds:g} s':<28}{r['n']:>9,}{r['contacts']:>9}"
                    f"{r['t_sim']:>9.1f}{r['t_sim'] / ref['t_sim']:>7.2f}{r['t_write']:>10.1f}"
                    f"{r['rss']:>12.0f}{r['rss'] / ref['rss']:>7.2f}{r['mb']:>9.1f}"
                )


if __name__ == "__main__":
    main()
