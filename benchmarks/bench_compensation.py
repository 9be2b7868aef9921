"""Compensation throughput: cs's chunked numpy Newton-Euler against a per-sample Pinocchio loop.

Run: PYTHONPATH=src python benchmarks/bench_compensation.py [--samples N]
All three compute w_gravity + w_dynamics in the sensor frame for the same N random states of a
6-joint arm (the UR5 of example-robot-data): equal work on both sides of every ratio. Each is warmed
up first (JIT compile / cache load, Pinocchio's first calls) and timed after.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pinocchio as pin
from tests.fixtures import UR5, erd_urdf
from tests.pin_reference import PinocchioSensor

from collision_sensing.core import dynamics
from collision_sensing.core.dynamics import sensor_wrench
from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import load_urdf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--chunk", type=int, default=None)
    args = ap.parse_args()
    urdf = erd_urdf(UR5).read_text()  # fails saying how to install example-robot-data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = build_arm(load_urdf(urdf), "world")
    rng = np.random.default_rng(0)
    n = args.samples
    q = rng.uniform(-np.pi, np.pi, (n, arm.n_joints))
    qd = rng.uniform(-2, 2, (n, arm.n_joints))
    qdd = rng.uniform(-10, 10, (n, arm.n_joints))
    kw = {} if args.chunk is None else {"chunk": args.chunk}

    t0 = time.perf_counter()
    sensor_wrench(arm, q[:10_000], qd[:10_000], qdd[:10_000], **kw)  # warm-up (compiles)
    t_first = time.perf_counter() - t0
    try:
        import numba

        threads = numba.get_num_threads()
    except ImportError:
        threads = 0
    t0 = time.perf_counter()
    ours = sensor_wrench(arm, q, qd, qdd, **kw)
    t_ours = time.perf_counter() - t0

    ref = PinocchioSensor(urdf, "world", arm.joint_names)
    g_s = arm.gravity_in_sensor(np.array([0, 0, -9.81]))
    m = n  # the same states as the kernel: equal work
    # The lean loop: states laid out for Pinocchio beforehand, the loop only calls rnea.
    pm, pd = ref.model, ref.data
    pm.gravity.linear = g_s
    qf = np.tile(pin.neutral(pm), (m, 1))
    vf = np.zeros((m, pm.nv))
    af = np.zeros((m, pm.nv))
    qf[:, ref.iq] = q[:m]
    vf[:, ref.iv] = qd[:m]
    af[:, ref.iv] = qdd[:m]
    rnea = pin.rnea
    for t in range(min(m, 1000)):  # warm-up
        rnea(pm, pd, qf[t], vf[t], af[t])
    t0 = time.perf_counter()
    theirs = np.empty((m, 6))
    for t in range(m):
        theirs[t] = rnea(pm, pd, qf[t], vf[t], af[t])[:6]
    t_pin = time.perf_counter() - t0
    theirs = -theirs
    err = np.abs(ours[:m] - theirs).max()

    dynamics.USE_KERNEL = False
    sensor_wrench(arm, q[:10_000], qd[:10_000], qdd[:10_000], **kw)  # warm-up
    t0 = time.perf_counter()
    theirs_np = sensor_wrench(arm, q, qd, qdd, **kw)
    t_np = (time.perf_counter() - t0) / n * 1e6
    dynamics.USE_KERNEL = True
    err = max(err, np.abs(theirs_np - theirs).max())

    us_ours = t_ours / n * 1e6
    us_pin = t_pin / m * 1e6
    print(f"sensor-frame wrench, 6-joint UR5, {n:,} samples for each method")
    print(f"{'method':<34}{'µs/sample':>12}{'samples/s':>14}{'ratio':>9}")
    print(
        f"{'Pinocchio rnea, per-sample loop':<34}{us_pin:>12.3f}{1e6 / us_pin:>14,.0f}{1.0:>9.2f}"
    )
    print(
        f"{'cs sensor_wrench (numba kernel)':<34}{us_ours:>12.3f}{1e6 / us_ours:>14,.0f}"
        f"{us_pin / us_ours:>9.2f}"
    )
    print(
        f"{'cs numpy fallback (no numba)':<34}{t_np:>12.3f}{1e6 / t_np:>14,.0f}{us_pin / t_np:>9.2f}"
    )
    print(f"first call (JIT compile or cache load): {t_first:.2f} s; numba threads: {threads}")
    print(f"max |difference| = {err:.2e} N / N m")


if __name__ == "__main__":
    main()
