"""Alignment, joint torques and forward kinematics: today's code against the implementations they
replaced, measured in the same run.

- `align` on 600 s of F/T at 1 kHz with joints (q and logged q̇) and currents at 500 Hz, offset and
  jittered, epoch stamps, as `cs simulate` writes them. Reference: the previous `align` (global
  cubic spline onto the grid, three `savgol_filter` calls, Hermite read-off on float64 epoch stamps),
  kept below. Accuracy: RMS error against the analytic motion, over the analysed samples.
- `joint_torques` on 200k rows and `forward_kinematics` on 100k rows of the paper arm (the sizes
  `pipeline._localise_all` sees on the 600 s benchmark log): numba kernel against the numpy path.

Run: PYTHONPATH=src python benchmarks/bench_align.py [--seconds 600] [--repeat 5]
Timings are wall-clock, best of --repeat; the machine may be shared, so they are noisy.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import savgol_filter

from collision_sensing.core import align as align_mod
from collision_sensing.core import dynamics, kinematics
from collision_sensing.core.align import align, clean_stamps
from collision_sensing.core.dynamics import joint_torques
from collision_sensing.core.kinematics import forward_kinematics
from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import load_urdf
from collision_sensing.robots import builtin_urdf

T0_NS = 1_700_000_000_000_000_000
W = np.array([2 * np.pi * 0.21, 2 * np.pi * 0.37, 2 * np.pi * 0.53])
AMP = np.array([0.6, 0.4, 0.3])


def motion(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = ((t_ns - T0_NS) * 1e-9)[:, None]
    return (
        AMP * np.sin(W * s) + 0.3,
        AMP * W * np.cos(W * s),
        -AMP * W**2 * np.sin(W * s),
    )


def reference_align(ft_t_ns, wrench, joint_t_ns, q, *, qd=None, current_t_ns=None, current=None):  # type: ignore[no-untyped-def]
    """The previous `align` (defaults: 0.161 s window, order 5, 0.1 s gaps), condensed."""
    t, _, _ = clean_stamps(ft_t_ns, wrench, "F/T")
    cols = q.shape[1]
    jv = q if qd is None else np.concatenate([q, qd], axis=1)
    tj, jv, _ = clean_stamps(joint_t_ns, jv, "joints")
    qj, qdj = jv[:, :cols], (None if qd is None else jv[:, cols:])
    grid, h = align_mod._uniform_grid(tj)
    win = max(7, round(0.161 / h) | 1)
    ts, gs = (tj - tj[0]) * 1e-9, (grid - tj[0]) * 1e-9
    q_grid = CubicSpline(ts, qj, axis=0)(gs)

    def sg(v, d):  # type: ignore[no-untyped-def]
        return savgol_filter(v, win, 5, deriv=d, delta=h, axis=0, mode="interp")

    q_s = sg(q_grid, 0)
    if qdj is None:
        qd_s, qdd_s = sg(q_grid, 1), sg(q_grid, 2)
    else:
        qd_grid = CubicSpline(ts, qdj, axis=0)(gs)
        qd_s, qdd_s = sg(qd_grid, 0), sg(qd_grid, 1)
    tg = grid.astype(np.float64)
    tf = np.clip(t, grid[0], grid[-1]).astype(np.float64)
    i0 = np.clip(np.searchsorted(tg, tf, side="right") - 1, 0, grid.size - 2)
    hh = tg[i0 + 1] - tg[i0]
    u = ((tf - tg[i0]) / hh)[:, None]
    hs = (hh * 1e-9)[:, None]
    h00, h10, h01, h11 = (
        2 * u**3 - 3 * u**2 + 1,
        u**3 - 2 * u**2 + u,
        -2 * u**3 + 3 * u**2,
        u**3 - u**2,
    )
    q_ft = h00 * q_s[i0] + h10 * hs * qd_s[i0] + h01 * q_s[i0 + 1] + h11 * hs * qd_s[i0 + 1]
    qd_ft = h00 * qd_s[i0] + h10 * hs * qdd_s[i0] + h01 * qd_s[i0 + 1] + h11 * hs * qdd_s[i0 + 1]
    qdd_ft = (1 - u) * qdd_s[i0] + u * qdd_s[i0 + 1]
    edge_ns = (win // 2) * h * 1e9
    valid = (t >= tj[0] + edge_ns) & (t <= tj[-1] - edge_ns)
    for g in np.flatnonzero(np.diff(tj) > 0.1e9):
        valid &= ~((t > tj[g]) & (t < tj[g + 1]))
    cur = None
    if current is not None and current_t_ns is not None:
        tc, cv, _ = clean_stamps(current_t_ns, current, "currents")
        cur = np.empty((t.size, cv.shape[1]))
        for k in range(cv.shape[1]):
            cur[:, k] = np.interp(t, tc, cv[:, k])
    return t, q_ft, qd_ft, qdd_ft, valid, cur


def best(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    out = fn()  # warm-up: compiled kernels, caches
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(3)
    n_ft, n_j = int(args.seconds * 1000), int(args.seconds * 500)
    t_ft = T0_NS + np.arange(n_ft, dtype=np.int64) * 1_000_000
    t_j = T0_NS + 300_000 + np.arange(n_j, dtype=np.int64) * 2_000_000
    t_j += rng.integers(-20_000, 20_001, n_j)
    t_c = T0_NS + 700_000 + np.arange(n_j, dtype=np.int64) * 2_000_000
    t_c += rng.integers(-20_000, 20_001, n_j)
    q, qd, _ = motion(t_j)
    q += rng.normal(0, 2e-5, q.shape)  # encoder and velocity noise of the simulator's defaults
    qd += rng.normal(0, 2e-3, qd.shape)
    cur = np.sin(motion(t_c)[0]) + rng.normal(0, 0.01, (n_j, 3))
    wrench = rng.normal(0, 0.05, (n_ft, 6))

    def ours(kernel: bool, logged: bool) -> Callable[[], Any]:
        def run() -> Any:
            align_mod.USE_KERNEL = kernel
            a = align(t_ft, wrench, t_j, q, qd=qd if logged else None, current_t_ns=t_c,
                      current=cur)  # fmt: skip
            align_mod.USE_KERNEL = True
            return a.t_ns, a.q, a.qd, a.qdd, a.valid, a.current

        return run

    def ref(logged: bool) -> Callable[[], Any]:
        return lambda: reference_align(t_ft, wrench, t_j, q, qd=qd if logged else None,
                                       current_t_ns=t_c, current=cur)  # fmt: skip

    print(f"align: {n_ft:,} F/T stamps, {n_j:,} joint and current stamps ({args.seconds:.0f} s)")
    print(f"{'method':<44}{'time [s]':>9}{'ratio':>7}{'rms q':>10}{'rms q̇':>10}{'rms q̈':>10}")
    for logged in (True, False):
        rows = [("previous (spline, savgol_filter)", ref(logged)),
                ("align, compiled read-off", ours(True, logged)),
                ("align, numpy fallback", ours(False, logged))]  # fmt: skip
        t_ref = None
        for name, fn in rows:
            t, out = best(fn, args.repeat)
            t_ref = t_ref or t
            tt, qa, qda, qdda, valid, _ = out
            truth = motion(tt)
            rms = [
                np.sqrt(((x - y)[valid] ** 2).mean())
                for x, y in zip((qa, qda, qdda), truth, strict=True)
            ]
            label = f"{name}, {'q̇ logged' if logged else 'q̇ from q'}"
            print(f"{label:<44}{t:>9.3f}{t_ref / t:>7.1f}"
                  f"{rms[0]:>10.2e}{rms[1]:>10.2e}{rms[2]:>10.2e}")  # fmt: skip

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = build_arm(load_urdf(builtin_urdf("paper-arm")), "ft_sensor")
    m = 200_000
    qs = rng.uniform(-np.pi, np.pi, (m, arm.n_joints))
    qds = rng.uniform(-0.5, 0.5, (m, arm.n_joints))
    qdds = rng.uniform(-3, 3, (m, arm.n_joints))
    print(f"\npaper arm, joint_torques on {m:,} rows, forward_kinematics on {m // 2:,} rows")
    print(f"{'method':<44}{'time [s]':>9}{'ratio':>7}{'µs/row':>10}{'max |diff|':>12}")
    for name, mod, fn, rows in (
        ("joint_torques", dynamics, lambda: joint_torques(arm, qs, qds, qdds), m),
        ("forward_kinematics", kinematics, lambda: forward_kinematics(arm, qs[: m // 2]).R, m // 2),
    ):
        mod.USE_KERNEL = False
        t_np, a = best(fn, max(1, args.repeat // 2))
        mod.USE_KERNEL = True
        t_k, b = best(fn, args.repeat)
        err = float(np.abs(a - b).max())
        print(f"{name + ', numpy path':<44}{t_np:>9.3f}{1.0:>7.1f}{t_np / rows * 1e6:>10.3f}")
        print(f"{name + ', numba kernel':<44}{t_k:>9.3f}{t_np / t_k:>7.1f}{t_k / rows * 1e6:>10.3f}"
              f"{err:>12.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
