"""Throughput of the base-wrench regressor and of identification, against the compensation
(`sensor_wrench`, compiled kernel and numpy path) measured in the same run.

    PYTHONPATH=src python benchmarks/regressor.py
"""

from __future__ import annotations

import time

import numpy as np

from collision_sensing.core import dynamics
from collision_sensing.core.dynamics import sensor_wrench
from collision_sensing.core.model import build_arm
from collision_sensing.core.regressor import Segment, identify, regressor
from collision_sensing.core.urdf import load_urdf
from collision_sensing.robots import builtin_urdf


def _best(f, repeat: int = 3) -> float:
    out = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        out = min(out, time.perf_counter() - t)
    return out


def main() -> None:
    arm = build_arm(load_urdf(builtin_urdf("paper-arm")), "ft_sensor")
    rng = np.random.default_rng(0)
    n = 60_000  # 60 s at 1 kHz
    t = np.arange(n) * 1e-3
    om = rng.uniform(0.8, 3.0, size=(3, 2))
    amp = rng.uniform(0.2, 0.4, size=(3, 2))
    arg = om[None] * t[:, None, None]
    q = 0.3 + (amp[None] * np.sin(arg)).sum(-1)
    qd = ((amp * om)[None] * np.cos(arg)).sum(-1)
    qdd = -((amp * om**2)[None] * np.sin(arg)).sum(-1)
    rows = []
    dynamics.USE_KERNEL = True
    ref = _best(lambda: sensor_wrench(arm, q, qd, qdd))
    rows.append(("sensor_wrench (kernel)", ref))
    dynamics.USE_KERNEL = False
    rows.append(("sensor_wrench (numpy)", _best(lambda: sensor_wrench(arm, q, qd, qdd))))
    dynamics.USE_KERNEL = True
    rows.append(("regressor, 4096-sample chunks", _best(
        lambda: [regressor(arm, q[a : a + 4096], qd[a : a + 4096], qdd[a : a + 4096])
                 for a in range(0, n, 4096)])))  # fmt: skip
    w = sensor_wrench(arm, q, qd, qdd) + rng.normal(size=(n, 6)) * np.array(
        [0.05] * 3 + [0.002] * 3
    )
    seg = Segment(q, qd, qdd, w, np.ones(n, dtype=bool))
    rows.append(("identify (robust, 60 s)", _best(lambda: identify(arm, [seg]), repeat=1)))
    print(f"paper arm, {n} samples (timings on a shared machine are noisy)")
    print(f"{'what':34s} {'s':>8s} {'µs/sample':>10s} {'× kernel':>9s}")
    for name, sec in rows:
        print(f"{name:34s} {sec:8.3f} {sec / n * 1e6:10.2f} {sec / ref:9.1f}")


if __name__ == "__main__":
    main()
