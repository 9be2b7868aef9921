"""The reaction-aware joint fits (issue 14) against the method before them, in the same run.

New: q and logged q̇ fused over a 0.321 s window, detection on causal fits, then centred fits with
breakpoints at the contacts (`[alignment] breakpoints`, `fuse_joint_velocity`). Old: q̈ from the
logged q̇ alone over 0.161 s, detection on the centred fits. Both on `sample_logs/paper_moving.mcap`
and on a longer simulated log (`cs simulate --scenario moving`, kinematic); the pipeline's phases,
best of a few runs each, and the ratio new / old.

Run: PYTHONPATH=src python benchmarks/bench_reaction.py [--seconds 120] [--repeat 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

from collision_sensing.app.config import load_arm
from collision_sensing.core.pipeline import run
from collision_sensing.core.settings import Settings
from collision_sensing.io.open import open_log
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.simulate import simulate, write_simulation

ROOT = Path(__file__).resolve().parents[1]
NEW = {"breakpoints": True, "fuse_joint_velocity": True, "derivative_window_s": 0.321}
OLD = {"breakpoints": False, "fuse_joint_velocity": False, "derivative_window_s": 0.161}


def _best(rec, arm, s: Settings, repeat: int) -> tuple[float, dict[str, float], int]:
    run(rec, arm, s)  # warm-up: compiled kernels, coefficient caches
    best, phases, n_ev = float("inf"), {}, 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = run(rec, arm, s)
        t = time.perf_counter() - t0
        if t < best:
            best, phases, n_ev = t, dict(res.timings), len(res.events)
    return best, phases, n_ev


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=120.0, help="length of the long log")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    logs = [ROOT / "sample_logs" / "paper_moving.mcap"]
    tmp = Path(tempfile.mkdtemp())
    sim = simulate("moving", urdf=builtin_urdf("paper-arm"), sensor_link="ft_sensor", seed=9,
                   duration_s=args.seconds, control="kinematic")  # fmt: skip
    logs.append(write_simulation(sim, tmp / f"moving_{args.seconds:.0f}s.mcap")[0])
    base = Settings()
    print(f"{'log':<22}{'method':<8}{'events':>7}{'total s':>9}  phases s")
    for log in logs:
        rec = open_log(log)
        arm = load_arm(urdf_path=None, robot=None, urdf_text=rec.urdf,
                       sensor_frame=rec.ft_frame, origin=str(log))  # fmt: skip
        out = {}
        for name, kw in (("old", OLD), ("new", NEW)):
            t, ph, n_ev = _best(rec, arm, replace(base, **kw), args.repeat)
            out[name] = t
            detail = " ".join(f"{k}={v:.3f}" for k, v in ph.items() if k != "total")
            print(f"{log.name:<22}{name:<8}{n_ev:>7}{t:>9.3f}  {detail}")
        print(f"{log.name:<22}{'ratio':<8}{'':>7}{out['new'] / out['old']:>9.2f}  new / old")


if __name__ == "__main__":
    main()
