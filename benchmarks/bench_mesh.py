"""Line-mesh queries per second on a link mesh of >= 10k triangles, next to trimesh's own ray query
on the same lines in the same run.

Run as ``PYTHONPATH=src python benchmarks/bench_mesh.py [--lines N] [--repeat R]``. The mesh is the
Panda's link1 visual mesh from example-robot-data (DAE, 12516 triangles; found through the installed
package). Lines pass through random points of the mesh's box in random directions; cs finds every
crossing of each infinite line (core.mesh.line_mesh_hits); trimesh gets the same lines as rays
started outside the box (``ray.intersects_location``, all hits, its default engine: without embree it
manages tens of lines per second, so it gets the first --trimesh-lines of them). Prints lines/s
of both, the ratio, and the hit counts of both (they should agree up to trimesh's edge misses).
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from collision_sensing.core.mesh import build_link_mesh, line_mesh_hits  # noqa: E402
from collision_sensing.io.meshes import read_mesh_file  # noqa: E402

TARGET = 50_000.0


def erd_robots() -> Path:
    import pinocchio

    for up in Path(pinocchio.__file__).resolve().parents:
        cand = up / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if cand.is_dir():
            return cand
    raise SystemExit("example-robot-data is not installed")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=20_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--trimesh-lines", type=int, default=300, help="lines for trimesh (tens per second)"
    )
    ap.add_argument("--mesh", default="panda_description/meshes/visual/link1.dae")
    args = ap.parse_args()
    V, F = read_mesh_file(erd_robots() / args.mesh)
    t0 = time.perf_counter()
    mesh = build_link_mesh([(V, F)])
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    lo, hi = V.min(axis=0), V.max(axis=0)
    p = lo + rng.random((args.lines, 3)) * (hi - lo)
    d = rng.standard_normal((args.lines, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    reach = float(np.linalg.norm(hi - lo))
    line_mesh_hits(mesh, p[:100], d[:100])  # compile / load the cached kernel

    ours, theirs = [], []
    tm = trimesh.Trimesh(V, F, process=False)
    tm.ray.intersects_location(p[:10] - reach * d[:10], d[:10])  # build trimesh's tree
    m = min(args.trimesh_lines, args.lines)
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        h = line_mesh_hits(mesh, p, d)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _loc, idx_ray, _ = tm.ray.intersects_location(
            p[:m] - reach * d[:m], d[:m], multiple_hits=True
        )
        theirs.append(time.perf_counter() - t0)
    n = args.lines
    a, b = n / min(ours), m / min(theirs)
    n_theirs = np.bincount(idx_ray, minlength=m)
    print(
        f"mesh: {args.mesh}, {mesh.n_triangles} triangles (BVH + outward normals {build_s:.2f} s)"
    )
    print(f"lines: {n}, best of {args.repeat}")
    print(f"cs line_mesh_hits      {a:12.0f} lines/s   {a / TARGET:5.2f} x target ({TARGET:.0f})")
    print(f"trimesh ray (same run) {b:12.0f} lines/s   cs / trimesh = {a / b:5.1f}")
    print(f"trimesh timed on the first {m} of the lines (it manages tens per second here)")
    print(
        f"hits on those lines: cs {int(h.n[:m].sum())}, trimesh {int(n_theirs.sum())}; lines "
        f"where the counts differ {int((h.n[:m] != n_theirs).sum())}"
    )
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
