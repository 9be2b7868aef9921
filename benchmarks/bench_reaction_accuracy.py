"""Issue 14's "Must show" matrix on the closed-loop simulator: UR5e-like and Panda arms, servo and
impedance control, static and moving scenarios (and two-candidate lines), with the reaction-aware
method (`[alignment] breakpoints`, `fuse_joint_velocity`, 0.321 s). Per cell: collisions found /
true, invented, right link, medians of position (mm), direction (deg), |size| (%), and the onset
error's range (ms). Joint and current streams' offsets fixed at their true 0 (see tests/
test_reaction.py's xfail on the estimated offset under impedance control).

Run: PYTHONPATH=src python benchmarks/bench_reaction_accuracy.py [--seconds 4] [--old]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from collision_sensing.app.evaluate import evaluate
from collision_sensing.core.pipeline import run
from collision_sensing.core.settings import Settings
from collision_sensing.robots import builtin_sensor_link, builtin_urdf
from collision_sensing.sim.simulate import simulate

NEW = {"breakpoints": True, "fuse_joint_velocity": True, "derivative_window_s": 0.321}
OLD = {"breakpoints": False, "fuse_joint_velocity": False, "derivative_window_s": 0.161}
FIXED = {"joint_time_offset_s": 0.0, "current_time_offset_s": 0.0}
NOISE = {"noise_force_n": 0.05, "noise_torque_nm": 0.002}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--old", action="store_true", help="the method before issue 14 instead")
    ap.add_argument("--robots", default="ur5e-like,panda")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    method = OLD if args.old else NEW
    print(f"{'robot':<10}{'control':<10}{'scenario':<10}{'found':>7}{'inv':>4}{'link':>6}"
          f"{'pos mm':>8}{'dir deg':>8}{'size %':>8}{'onset ms':>14}{'sim s':>7}")  # fmt: skip
    for robot in args.robots.split(","):
        urdf = builtin_urdf(robot)
        for ctrl in ("servo", "impedance"):
            for k, scen in enumerate(("static", "moving", "ambiguous")):
                t0 = time.perf_counter()
                sim = simulate(scen, urdf=urdf, sensor_link=builtin_sensor_link(robot),
                               seed=31 + k, duration_s=args.seconds, control=ctrl)  # fmt: skip
                t_sim = time.perf_counter() - t0
                s = Settings().with_values(
                    {**NOISE, **method, **FIXED, "torque_constants": sim.torque_constants}
                )
                ev = evaluate(run(sim.recording, sim.arm, s).events, [t.event for t in sim.truth])
                m = ev.matches
                if not m:
                    print(f"{robot:<10}{ctrl:<10}{scen:<10}{0:>4}/{len(sim.truth):<2}")
                    continue
                on = [x.onset_ms for x in m]
                print(
                    f"{robot:<10}{ctrl:<10}{scen:<10}{len(m):>4}/{len(sim.truth):<2}"
                    f"{len(ev.invented):>4}{sum(x.link_correct for x in m):>4}/{len(m):<1}"
                    f"{np.median([x.position_mm for x in m]):>8.2f}"
                    f"{np.median([x.direction_deg for x in m]):>8.3f}"
                    f"{np.median([abs(x.size_pct) for x in m]):>8.3f}"
                    f"{min(on):>7.1f}..{max(on):<5.1f}{t_sim:>7.1f}"
                )


if __name__ == "__main__":
    main()
