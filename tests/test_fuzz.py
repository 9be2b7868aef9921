"""Seeded fuzzing of the read path through the real entry point: the sample logs (every MCAP, the
ROS 1 bag, the ROS 2 bag directory) with flipped bytes, random truncation and cut-out chunks.

Each case must end with exit 0 or 1, at most a two-line error naming the log, no traceback, no
partial output in the output folder, and the damaged input byte-for-byte as it was.
`cs info` runs on the full sample logs (it is cheap); `cs localize` on short slices of them
written in the same three formats, so that a few hundred cases fit in CI time.
"""

from __future__ import annotations

import shutil
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.io import open_log, write_log

from .faultkit import (
    MUTATIONS,
    SAMPLES,
    leftovers,
    mcap_records,
    memory_cap,
    mutate,
    problems,
    ros1_records,
    run_cs,
    sha256_tree,
)

INFO_LOGS = [
    "paper_static.mcap",
    "paper_moving.mcap",
    "paper_ambiguous.mcap",
    "paper_sliding.mcap",
    "paper_async.bag",
    "paper_moving_ros2",
]
N_INFO = 1800
N_LOCALIZE = 300
# Short slices of three sample logs (name, format, settings, window after the first stamp in s).
SLICES = [
    ("paper_static.mcap", "mcap", "paper_static.toml", (0.7, 1.8)),
    ("paper_async.bag", "ros1", "paper_async.toml", (0.5, 1.6)),
    ("paper_moving_ros2", "ros2", "paper_moving_ros2.toml", (0.5, 1.6)),
]


def _storage(log: Path) -> Path:
    """The file to damage: the log itself, or the .db3 inside a bag directory."""
    return next(log.glob("*.db3")) if log.is_dir() else log


def _slice(src: Path, fmt: str, window: tuple[float, float], out: Path) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = open_log(src)
    t0 = int(rec.ft_t_ns[0])
    lo, hi = t0 + int(window[0] * 1e9), t0 + int(window[1] * 1e9)

    def m(t: np.ndarray) -> np.ndarray:
        return (t >= lo) & (t < hi)

    mf, mj = m(rec.ft_t_ns), m(rec.joint_t_ns)
    cur: dict[str, object] = {}
    if rec.current is not None and rec.current_t_ns is not None:
        mc = m(rec.current_t_ns)
        cur = {"current_t_ns": rec.current_t_ns[mc], "current_names": rec.current_names,
                   "current": rec.current[mc]}  # fmt: skip
    return write_log(
        out, fmt, ft_t_ns=rec.ft_t_ns[mf], wrench=rec.wrench[mf], ft_frame=rec.ft_frame,
        joint_t_ns=rec.joint_t_ns[mj], joint_names=rec.joint_names,
        joint_position=rec.joint_position[mj],
        joint_velocity=None if rec.joint_velocity is None else rec.joint_velocity[mj],
        joint_effort=None if rec.joint_effort is None else rec.joint_effort[mj],
        urdf=rec.urdf, chunk_size=16384, compression="lz4" if fmt == "ros1" else "zstd",
        **cur,  # type: ignore[arg-type]
    )  # fmt: skip


@pytest.fixture(scope="module")
def small_logs(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[Path, Path]]:
    """(log, settings) for the three slices, each with several chunks to cut out."""
    d = tmp_path_factory.mktemp("small")
    out = []
    for name, fmt, toml, window in SLICES:
        target = d / (Path(name).stem + {"mcap": ".mcap", "ros1": ".bag", "ros2": ""}[fmt])
        out.append((_slice(SAMPLES / name, fmt, window, target), SAMPLES / toml))
    return out


def _case(src: Path, kind: str, rng: np.random.Generator, work: Path) -> tuple[Path, str, str]:
    """A damaged copy of log `src` in work/in: (the copy, the damage, sha256 of the copy)."""
    shutil.rmtree(work, ignore_errors=True)
    (work / "out").mkdir(parents=True)
    dst = work / "in" / src.name
    dst.mkdir(parents=True) if src.is_dir() else dst.parent.mkdir()
    if src.is_dir():  # the bag's other files (metadata.yaml) as they are
        for f in src.iterdir():
            if f.suffix != ".db3":
                shutil.copyfile(f, dst / f.name)
    bad, what = mutate(_storage(src).read_bytes(), kind, rng)
    (dst / _storage(src).name if src.is_dir() else dst).write_bytes(bad)
    return dst, what, sha256_tree(dst)


def _fuzz(logs: list[Path], n: int, seed: int, work: Path, command) -> tuple[list[str], Counter]:  # type: ignore[no-untyped-def]
    """Run `command(damaged_log, out_dir) -> (Outcome, allowed outputs)` over n damaged cases."""
    rng = np.random.default_rng(seed)
    failures: list[str] = []
    codes: Counter[int] = Counter()
    for case in range(n):
        src = logs[case % len(logs)]
        kind = MUTATIONS[(case // len(logs)) % len(MUTATIONS)]
        dst, what, digest = _case(src, kind, rng, work)
        outcome, allowed = command(dst, work / "out")
        codes[outcome.code] += 1
        bad = problems(outcome, expect_name=src.name)
        if sha256_tree(dst) != digest:
            bad.append("the input changed")
        if extra := leftovers(work / "out", allowed if outcome.code == 0 else set()):
            bad.append(f"left in the output folder: {extra}")
        if extra := leftovers(dst.parent, {src.name}):
            bad.append(f"left beside the input: {extra}")
        if bad:
            failures.append(f"case {case} {src.name} {what}: {bad}")
    return failures, codes


def test_sample_logs_have_chunks_to_cut() -> None:
    # The chunk-deletion mutation must find chunks, or it silently degrades to truncation.
    for name in INFO_LOGS[:4]:
        assert len(mcap_records((SAMPLES / name).read_bytes(), 0x06)) >= 1, name
    assert len(ros1_records((SAMPLES / "paper_async.bag").read_bytes(), 5)) >= 1


def test_small_logs_have_chunks_to_cut(small_logs: list[tuple[Path, Path]]) -> None:
    mcap, bag = small_logs[0][0], small_logs[1][0]
    assert len(mcap_records(mcap.read_bytes(), 0x06)) >= 3
    assert len(ros1_records(bag.read_bytes(), 5)) >= 3


def test_fuzz_info(tmp_path: Path) -> None:
    logs = [SAMPLES / n for n in INFO_LOGS]

    def info(log: Path, _out: Path):  # type: ignore[no-untyped-def]
        return run_cs("info", str(log)), set()

    t0 = time.process_time()
    with memory_cap():
        failures, codes = _fuzz(logs, N_INFO, 20261214, tmp_path / "w", info)
    cpu = time.process_time() - t0
    print(f"cs info fuzz: {N_INFO} cases, {cpu:.1f} s CPU, exit codes {dict(codes)}")
    assert not failures, f"{len(failures)} of {N_INFO} cases failed:\n" + "\n".join(failures[:15])
    # Both outcomes occur: the damage reaches the decoders, not only the magic bytes.
    assert codes[0] > N_INFO // 4 and codes[1] > N_INFO // 20


def test_fuzz_localize(tmp_path: Path, small_logs: list[tuple[Path, Path]]) -> None:
    configs = {log.name: toml for log, toml in small_logs}
    for log, toml in small_logs:  # the intact slices localise and write both outputs
        out = tmp_path / "intact"
        out.mkdir(exist_ok=True)
        o = run_cs("localize", str(log), "-o", str(out / "o.mcap"), "--csv", str(out / "e.csv"),
                   "--config", str(toml), "-q")  # fmt: skip
        assert o.code == 0, o.stderr
        assert sorted(p.name for p in out.iterdir()) == ["e.csv", "o.mcap"]
        shutil.rmtree(out)

    def localize(log: Path, out: Path):  # type: ignore[no-untyped-def]
        o = run_cs("localize", str(log), "-o", str(out / "o.mcap"), "--csv", str(out / "e.csv"),
                   "--config", str(configs[log.name]), "-q")  # fmt: skip
        if o.code == 0:
            assert (out / "o.mcap").stat().st_size > 0 and (out / "e.csv").exists(), log
        return o, {"o.mcap", "e.csv"}

    t0 = time.process_time()
    with memory_cap():
        failures, codes = _fuzz([log for log, _ in small_logs], N_LOCALIZE, 7, tmp_path / "w",
                                localize)  # fmt: skip
    cpu = time.process_time() - t0
    print(f"cs localize fuzz: {N_LOCALIZE} cases, {cpu:.1f} s CPU, exit codes {dict(codes)}")
    assert not failures, f"{len(failures)} of {N_LOCALIZE} failed:\n" + "\n".join(failures[:15])
    assert codes[0] > N_LOCALIZE // 4 and codes[1] > N_LOCALIZE // 20
