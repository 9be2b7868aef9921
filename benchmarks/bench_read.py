"""Reading speed and memory: the floor (read + decompress every chunk), a rosbags per-message loop,
and `open_log`, on a generated 600 s, 1 kHz MCAP log (WrenchStamped + 6-joint JointState, zstd).

Run: PYTHONPATH=src python benchmarks/bench_read.py [--seconds 600] [--rate 1000] [--no-rosbags]
Timings are wall-clock, best of --repeat runs; the machine may be shared, so they are noisy.
"""

from __future__ import annotations

import argparse
import gc
import os
import struct
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from collision_sensing.io import mcap_bulk, write_annotated, write_log
from collision_sensing.io.mcap_raw import MAGIC, OP_CHUNK
from collision_sensing.io.open import open_log


def generate(path: Path, seconds: float, rate: float) -> tuple[int, int]:
    """A log with smooth signals plus sensor noise (so zstd sees realistic entropy)."""
    rng = np.random.default_rng(7)
    n = int(seconds * rate)
    t_ns = 1_700_000_000_000_000_000 + (np.arange(n) * (1e9 / rate)).astype(np.int64)
    s = np.arange(n) / rate
    wrench = np.stack([np.sin(0.3 * s + k) * (5 + k) for k in range(6)], axis=1)
    wrench += rng.normal(0, 0.05, wrench.shape)
    q = np.stack([0.8 * np.sin(0.2 * s + 0.5 * k) for k in range(6)], axis=1)
    names = [f"joint_{k + 1}" for k in range(6)]
    jt = t_ns + 250_000 + rng.integers(-20_000, 20_000, n)
    write_log(
        path, "mcap",
        ft_t_ns=t_ns, wrench=wrench, ft_frame="ft_sensor",
        joint_t_ns=np.sort(jt), joint_names=names, joint_position=q,
        joint_velocity=np.gradient(q, axis=0) * rate,
        joint_effort=q * 3 + rng.normal(0, 0.01, q.shape),
    )  # fmt: skip
    return n, n


def floor(path: Path) -> int:
    """Read every top-level record and decompress every chunk; returns the uncompressed bytes."""
    import zstandard

    dctx = zstandard.ZstdDecompressor()
    total = 0
    with open(path, "rb") as f:
        assert f.read(8) == MAGIC
        while True:
            head = f.read(9)
            if len(head) < 9:
                break
            op, ln = struct.unpack("<BQ", head)
            body = f.read(ln)
            if op == OP_CHUNK:
                usize = struct.unpack_from("<Q", body, 16)[0]
                clen = struct.unpack_from("<I", body, 28)[0]
                start = 28 + 4 + clen + 8
                total += len(dctx.decompress(memoryview(body)[start:], max_output_size=usize))
            elif op == 0x0F:
                break
    return total


def rosbags_loop(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The common approach: deserialise every message with rosbags, fill arrays from objects."""
    from rosbags.highlevel import AnyReader

    ft_t: list[int] = []
    ft: list[tuple[float, ...]] = []
    jt: list[int] = []
    jq: list[np.ndarray] = []
    with AnyReader([path]) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            st = msg.header.stamp
            if conn.topic == "/ft_sensor":
                f, m = msg.wrench.force, msg.wrench.torque
                ft_t.append(st.sec * 1_000_000_000 + st.nanosec)
                ft.append((f.x, f.y, f.z, m.x, m.y, m.z))
            elif conn.topic == "/joint_states":
                jt.append(st.sec * 1_000_000_000 + st.nanosec)
                jq.append(np.concatenate([msg.position, msg.velocity, msg.effort]))
    return np.array(ft), np.array(jq)


def best(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        gc.collect()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-rosbags", action="store_true", help="skip the slow per-message loop")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        t0 = time.perf_counter()
        n_ft, n_j = generate(path, args.seconds, args.rate)
        t_gen = time.perf_counter() - t0
        n_msg = n_ft + n_j
        size_mb = os.path.getsize(path) / 1e6
        print(f"log: {args.seconds:g} s at {args.rate:g} Hz, {n_msg} messages "
              f"({n_ft} WrenchStamped + {n_j} JointState, 6 joints), {size_mb:.1f} MB zstd; "
              f"written by write_log in {t_gen:.2f} s")  # fmt: skip

        # Rounds of floor / ours / ours-without-CRC back to back: on a shared machine the load
        # changes between rounds, so the per-round ratio (median) is steadier than min / min.
        def no_crc() -> None:
            mcap_bulk.VERIFY_CRC = False
            try:
                open_log(path)
            finally:
                mcap_bulk.VERIFY_CRC = True

        runs: dict[str, list[float]] = {"floor": [], "ours": [], "nocrc": []}
        for _ in range(args.repeat):
            for key, fn in (("floor", lambda: floor(path)), ("ours", lambda: open_log(path)),
                            ("nocrc", no_crc)):  # fmt: skip
                runs[key].append(best(fn, 1))
        t_floor = min(runs["floor"])
        ratio = {
            k: float(np.median(np.array(v) / np.array(runs["floor"]))) for k, v in runs.items()
        }
        rows = [("floor: read + decompress chunks", "floor")]
        if not args.no_rosbags:
            runs["rosbags"] = [best(lambda: rosbags_loop(path), 1)]
            ratio["rosbags"] = runs["rosbags"][0] / float(np.median(runs["floor"]))
            rows.append(("rosbags AnyReader per-message loop", "rosbags"))
        rows += [
            ("collision_sensing open_log", "ours"),
            ("  same, chunk CRCs not verified", "nocrc"),
        ]
        t_ours = min(runs["ours"])

        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"machine: {os.cpu_count()} cores, load average {load:.2f} (timings scale with it)")
        print(f"\n{'reader':40s} {'best [s]':>9s} {'us/msg':>8s} {'x floor':>8s}  (median ratio)")
        for name, key in rows:
            t = min(runs[key])
            print(f"{name:40s} {t:9.3f} {t / n_msg * 1e6:8.3f} {t / t_floor:8.2f}  "
                  f"({ratio[key]:.2f})")  # fmt: skip

        gc.collect()
        tracemalloc.start()
        rec = open_log(path)
        _cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        arrays = [rec.ft_t_ns, rec.wrench, rec.joint_t_ns, rec.joint_position,
                  rec.joint_velocity, rec.joint_effort]  # fmt: skip
        decoded = sum(a.nbytes for a in arrays if a is not None)
        print(f"\npeak traced memory of open_log: {peak / 1e6:.1f} MB; decoded arrays "
              f"{decoded / 1e6:.1f} MB; ratio {peak / decoded:.2f} (target <= 2)")  # fmt: skip
        print(f"ratio open_log / floor: {t_ours / t_floor:.2f} best/best, {ratio['ours']:.2f} "
              "median per round (target <= 3)")  # fmt: skip

        # Not a target, for the record: the annotated copy (every input record + one
        # /collision/external_wrench message per F/T sample).
        out = Path(tmp) / "annotated.mcap"
        t_ann = best(
            lambda: write_annotated(path, out, ext_t_ns=rec.ft_t_ns, ext_wrench=rec.wrench,
                                    frame=rec.ft_frame, events=[]),
            1,
        )  # fmt: skip
        print(f"write_annotated (copy {n_msg} + {n_ft} new messages): {t_ann:.2f} s "
              f"({t_ann / t_floor:.2f} x floor)")  # fmt: skip


if __name__ == "__main__":
    main()
