"""Localisation throughput: `wls` and `paper` solvers on the paper arm and a 6-joint arm.

Run as ``PYTHONPATH=src python benchmarks/bench_localize.py [--samples N] [--repeat R]``. Each
sample has its own random pose, a random point on the surface and an inward 10-200 N force, plus
the default sensor noise; forward kinematics is done once beforehand and not timed (localize takes
poses). Prints samples/s per solver with the ratio to the target and to the `paper` solver.
The 6-joint arm is the UR5 of example-robot-data with three primitives per link (a capped
cylinder, a sphere and a box: 6 surface patches per link, 36 in all).
"""

from __future__ import annotations

import os

# One BLAS thread: on a shared 2-core machine a threaded BLAS only contends with itself and with
# the neighbours; the localisation is elementwise numpy anyway.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from collision_sensing.app.paper import paper_arm  # noqa: E402
from collision_sensing.core.kinematics import forward_kinematics, joint_axes  # noqa: E402
from collision_sensing.core.localize import (  # noqa: E402
    default_wrench_cov,
    localize,
    support_mask,
)
from collision_sensing.core.model import Arm, build_arm  # noqa: E402
from collision_sensing.core.surfaces import arm_surfaces, sample_surface  # noqa: E402
from collision_sensing.core.urdf import load_urdf  # noqa: E402


def _erd_robots() -> Path | None:
    """example-robot-data's robots folder, found from the installed pinocchio package (the same
    search as tests/pin_reference.py), never from a versioned path."""
    try:
        import pinocchio
    except ImportError:
        return None
    for up in Path(pinocchio.__file__).resolve().parents:
        cand = up / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if cand.is_dir():
            return cand
    return None


_ERD = _erd_robots()
UR5 = None if _ERD is None else _ERD / "ur_description/urdf/ur5_robot.urdf"

PRIMS = {  # three primitives per moving UR5 link (as in tests/test_localize.py)
    "shoulder_link": [
        '<cylinder radius="0.06" length="0.15"/>',
        "0 0 0",
        "0 0 0",
        '<sphere radius="0.07"/>',
        "0 0.07 0",
        "0 0 0",
        '<box size="0.1 0.06 0.08"/>',
        "0 0.12 0",
        "0 0 0",
    ],
    "upper_arm_link": [
        '<cylinder radius="0.05" length="0.35"/>',
        "0 0 0.2125",
        "0 0 0",
        '<sphere radius="0.065"/>',
        "0 0 0",
        "0 0 0",
        '<box size="0.08 0.08 0.1"/>',
        "0 -0.06 0.425",
        "0 0 0",
    ],
    "forearm_link": [
        '<cylinder radius="0.04" length="0.3"/>',
        "0 0 0.196",
        "0 0 0",
        '<sphere radius="0.05"/>',
        "0 0 0",
        "0 0 0",
        '<box size="0.07 0.07 0.08"/>',
        "0 0 0.39",
        "0 0 0",
    ],
    "wrist_1_link": [
        '<cylinder radius="0.04" length="0.1"/>',
        "0 0.05 0",
        "1.5708 0 0",
        '<sphere radius="0.045"/>',
        "0 0 0",
        "0 0 0",
        '<box size="0.06 0.06 0.06"/>',
        "0 0.093 0",
        "0 0 0",
    ],
    "wrist_2_link": [
        '<cylinder radius="0.04" length="0.09"/>',
        "0 0 0.047",
        "0 0 0",
        '<sphere radius="0.045"/>',
        "0 0 0.09465",
        "0 0 0",
        '<box size="0.06 0.06 0.05"/>',
        "0 0 0",
        "0.3 0 0",
    ],
    "wrist_3_link": [
        '<cylinder radius="0.035" length="0.08"/>',
        "0 0.04 0",
        "1.5708 0 0",
        '<sphere radius="0.04"/>',
        "0 0.08 0",
        "0 0 0",
        '<box size="0.05 0.03 0.05"/>',
        "0 0.085 0",
        "0 0.2 0",
    ],
}


def six_joint_arm() -> Arm:
    text = re.sub(r"<collision>.*?</collision>", "", UR5.read_text(), flags=re.S)
    for link, spec in PRIMS.items():
        cols = "".join(
            f'<collision><origin xyz="{spec[i + 1]}" rpy="{spec[i + 2]}"/><geometry>{spec[i]}'
            "</geometry></collision>"
            for i in range(0, 9, 3)
        )
        text = text.replace(f'<link name="{link}">', f'<link name="{link}">{cols}', 1)
    return build_arm(load_urdf(text, origin=str(UR5)), "base_link")


def workload(arm: Arm, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    poses = forward_kinematics(arm, rng.uniform(-math.pi, math.pi, (n, arm.n_joints)))
    link, _, x_l, n_l = sample_surface(arm_surfaces(arm), n, rng)
    t = np.arange(n)
    c = np.einsum("tij,tj->ti", poses.R[t, link], x_l) + poses.p[t, link]
    nrm = np.einsum("tij,tj->ti", poses.R[t, link], n_l)
    v = rng.standard_normal((n, 3))
    v -= (v * nrm).sum(1, keepdims=True) * nrm
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    a = np.radians(rng.uniform(0, 60, n))
    p = rng.uniform(10, 200, n)[:, None] * (-np.cos(a)[:, None] * nrm + np.sin(a)[:, None] * v)
    sig = np.sqrt(np.diag(default_wrench_cov()))
    w = np.concatenate([p, np.cross(c, p)], axis=1) + rng.standard_normal((n, 6)) * sig
    z, o = joint_axes(arm, poses)
    tq = np.einsum("tki,tki->tk", z, np.cross(c[:, None] - o, p[:, None])) * support_mask(arm)[link]
    tq += rng.standard_normal(tq.shape) * 0.05
    return poses, w, tq, link


def rate(arm: Arm, poses, w, tq, solver: str, repeat: int) -> tuple[float, float]:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        est = localize(arm, poses, w, solver=solver, joint_torque=tq)  # type: ignore[arg-type]
        best = min(best, time.perf_counter() - t0)
    return w.shape[0] / best, float(np.mean(est.valid))


def report(name: str, arm: Arm, target: float, n: int, repeat: int) -> None:
    poses, w, tq, _ = workload(arm, n)
    localize(arm, poses, w, joint_torque=tq)  # warm-up (caches, tables)
    for label, torques in (("no joint torques", None), ("with joint torques", tq)):
        r = {s: rate(arm, poses, w, torques, s, repeat)[0] for s in ("wls", "paper")}
        for s in ("wls", "paper"):
            tgt = f"{target:9.0f}" if s == "wls" else f"{'':9s}"
            ratio = f"{r[s] / target:8.2f}" if s == "wls" else f"{'':8s}"
            vs = f"{r['wls'] / r['paper']:9.2f}" if s == "wls" else f"{'1.00':>9s}"
            print(f"{name:38s} {label:19s} {s:6s} {r[s]:10.0f} {tgt} {ratio} {vs}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--allow-missing-ur5", action="store_true")
    args = ap.parse_args()
    cases = [("paper arm (3 joints, 4 patches)", paper_arm(), 100_000.0)]
    if UR5 is not None and UR5.exists():
        cases.append(("UR5, 3 primitives/link (36 patches)", six_joint_arm(), 20_000.0))
    elif not args.allow_missing_ur5:
        raise SystemExit(
            "the 6-joint case needs example-robot-data's UR5 (pip install example-robot-data); "
            "--allow-missing-ur5 runs the paper arm alone"
        )
    else:
        print("(6-joint case skipped: example-robot-data's UR5 not found)")
    print(
        f"{'arm':38s} {'disambiguation':19s} {'solver':6s} {'samples/s':>10s} {'target':>9s} "
        f"{'/target':>8s} {'wls/paper':>9s}"
    )
    for name, arm, target in cases:
        report(name, arm, target, args.samples, args.repeat)
    print(f"(best of {args.repeat} runs of {args.samples} samples; shared machine, timings noisy)")


if __name__ == "__main__":
    main()
