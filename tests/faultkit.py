"""Helpers for the fault and fuzz tests: damage a log (byte flips, truncation, chunk deletion),
run `cs` on it in-process, and check the outcome (exit 0/1, a short message, no traceback, no
partial output, the input untouched)."""

from __future__ import annotations

import contextlib
import hashlib
import resource
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .cli_run import cs

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0\n"


def sha256_tree(p: Path) -> str:
    """sha256 over a file, or over every file of a directory (names and bytes)."""
    h = hashlib.sha256()
    for f in sorted(p.rglob("*")) if p.is_dir() else [p]:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def mcap_records(data: bytes, op: int) -> list[tuple[int, int]]:
    """(start, end) byte ranges of the top-level MCAP records with opcode `op` (0x06: chunk).

    Walks the records from after the magic; stops at the footer or at the first malformed length.
    """
    out: list[tuple[int, int]] = []
    at = len(MCAP_MAGIC)
    while at + 9 <= len(data):
        code, length = struct.unpack_from("<BQ", data, at)
        end = at + 9 + length
        if end > len(data):
            break
        if code == op:
            out.append((at, end))
        if code == 0x02:  # footer
            break
        at = end
    return out


def ros1_records(data: bytes, op: int) -> list[tuple[int, int]]:
    """(start, end) byte ranges of the top-level ROS 1 bag records with header op `op` (5: chunk)."""
    out: list[tuple[int, int]] = []
    at = len(ROS1_MAGIC)
    while at + 4 <= len(data):
        (hlen,) = struct.unpack_from("<I", data, at)
        h0, h1 = at + 4, at + 4 + hlen
        if h1 + 4 > len(data):
            break
        (dlen,) = struct.unpack_from("<I", data, h1)
        end = h1 + 4 + dlen
        if end > len(data):
            break
        header, code, i = data[h0:h1], None, 0
        while i + 4 <= len(header):
            (flen,) = struct.unpack_from("<I", header, i)
            field = header[i + 4 : i + 4 + flen]
            if field.startswith(b"op="):
                code = field[3]
            i += 4 + flen
        if code == op:
            out.append((at, end))
        at = end
    return out


MUTATIONS = ("flip", "burst", "truncate", "chunk")


def mutate(data: bytes, kind: str, rng: np.random.Generator) -> tuple[bytes, str]:
    """A damaged copy of `data` and a description of the damage, for the failure message.

    flip: 1-8 single bytes XORed with a random non-zero value; burst: 4-64 bytes overwritten with
    random bytes; truncate: cut at a random point; chunk: one or two MCAP chunk records (opcode
    0x06) or ROS 1 chunk records (op=5) cut out, or for other files a random 4 KiB page.
    """
    n = len(data)
    buf = bytearray(data)
    if kind == "flip":
        at = rng.integers(0, n, int(rng.integers(1, 9)))
        for a in at.tolist():
            buf[a] ^= int(rng.integers(1, 256))
        return bytes(buf), f"flip at {sorted(at.tolist())}"
    if kind == "burst":
        w = int(rng.integers(4, 65))
        a = int(rng.integers(0, max(1, n - w)))
        buf[a : a + w] = rng.bytes(w)
        return bytes(buf), f"burst of {w} at {a}"
    if kind == "truncate":
        cut = int(rng.integers(0, n))
        return bytes(buf[:cut]), f"truncate at {cut} of {n}"
    if data.startswith(MCAP_MAGIC):
        recs = mcap_records(data, 0x06)
    elif data.startswith(ROS1_MAGIC):
        recs = ros1_records(data, 5)
    else:  # sqlite3: drop a page
        page = int(rng.integers(0, max(1, n // 4096)))
        return bytes(buf[: page * 4096] + buf[(page + 1) * 4096 :]), f"page {page} cut"
    if not recs:
        return mutate(data, "truncate", rng)
    k = min(len(recs), int(rng.integers(1, 3)))
    pick = sorted(rng.choice(len(recs), k, replace=False).tolist(), reverse=True)
    for i in pick:
        a, b = recs[i]
        del buf[a:b]
    return bytes(buf), f"chunks {sorted(pick)} of {len(recs)} cut"


@dataclass
class Outcome:
    code: int
    stdout: str
    stderr: str

    @property
    def error_lines(self) -> list[str]:
        """stderr without the warning lines: what the error edge printed."""
        return [ln for ln in self.stderr.splitlines() if ln and not ln.startswith("warning:")]


def problems(o: Outcome, *, expect_name: str | None = None) -> list[str]:
    """What is wrong with an outcome of `cs` on bad input (empty: it is clean)."""
    bad = []
    if o.code not in (0, 1):
        bad.append(f"exit {o.code}")
    if "Traceback" in o.stdout + o.stderr:
        bad.append("traceback")
    if "MemoryError" in o.stderr:  # a damaged length taken at its word
        bad.append("MemoryError")
    err = o.error_lines
    if o.code == 1:
        if not err or not err[0].startswith("error: "):
            bad.append(f"no 'error:' line: {o.stderr[-300:]!r}")
        elif len(err) > 2:
            bad.append(f"{len(err)} error lines: {err[:4]}")
        elif expect_name and expect_name not in err[0]:
            bad.append(f"message does not name {expect_name}: {err[0]!r}")
    elif o.code == 0 and err:
        bad.append(f"stderr on success: {err[:3]}")
    return bad


def run_cs(*args: str) -> Outcome:
    """`cs ARGS...` in-process; an exception escaping the entry point is a failed case, not a crash."""
    try:
        code, out, err = cs(*args)
    except BaseException as exc:
        return Outcome(99, "", f"Traceback (escaped): {type(exc).__name__}: {exc}")
    return Outcome(code, out, err)


def leftovers(folder: Path, allowed: set[str]) -> list[str]:
    """Files in `folder` other than the allowed complete outputs (temp files, partial outputs)."""
    return sorted(p.name for p in folder.iterdir() if p.name not in allowed)


@contextlib.contextmanager
def memory_cap(extra_bytes: int = 3 << 30) -> Iterator[None]:
    """Cap this process's address space at its current size plus extra_bytes, for the duration.

    A damaged length taken at its word then raises MemoryError (which the tests flag) instead of
    swapping the machine or calling the OOM killer onto the CI runner.
    """
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/statm") as f:
        vm_bytes = int(f.read().split()[0]) * resource.getpagesize()
    cap = vm_bytes + extra_bytes
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
