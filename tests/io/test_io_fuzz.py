"""Damaged files never escape as a dependency's exception: seeded random corruption of MCAP,
ROS 1 and sqlite3 logs either reads (with warnings) or raises a one-line CollisionSensingError."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.errors import CollisionSensingError
from collision_sensing.io import inspect_log, open_log, write_annotated, write_log


def _log(tmp: Path, fmt: str) -> Path:
    n = 1500
    rng = np.random.default_rng(0)
    t = 10**9 + np.arange(n, dtype=np.int64) * 10**6
    name = {"mcap": "x.mcap", "ros1": "x.bag", "ros2": "bag"}[fmt]
    return write_log(
        tmp / name,
        fmt,
        ft_t_ns=t,
        wrench=rng.normal(size=(n, 6)),
        ft_frame="s",
        joint_t_ns=t,
        joint_names=["a", "b"],
        joint_position=rng.normal(size=(n, 2)),
        urdf="<robot/>",
        chunk_size=8192,
        compression="lz4" if fmt == "ros1" else "zstd",
    )


def _error_of(fn: Callable[[], object]) -> str | None:
    """None when fn succeeds; its message when it raises one of ours (anything else propagates)."""
    try:
        fn()
    except CollisionSensingError as err:
        return str(err)
    return None


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "ros2"])
def test_random_corruption_is_contained(tmp_path: Path, fmt: str) -> None:
    src = _log(tmp_path, fmt)
    target = next(src.glob("*.db3")) if src.is_dir() else src
    data = target.read_bytes()
    rng = np.random.default_rng(42)
    outcomes = {"read": 0, "error": 0}
    for trial in range(25):
        bad = bytearray(data)
        kind = trial % 3
        if kind == 0:  # flip a burst of bytes
            at = int(rng.integers(0, len(bad) - 32))
            bad[at : at + 16] = rng.bytes(16)
        elif kind == 1:  # cut
            bad = bad[: int(rng.integers(1, len(bad)))]
        else:  # scatter single-byte errors
            for at in rng.integers(0, len(bad), 8).tolist():
                bad[at] ^= 0xFF
        target.write_bytes(bytes(bad))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            msg = _error_of(lambda: open_log(src))
            outcomes["error" if msg else "read"] += 1
            msgs = [
                msg,
                _error_of(lambda: inspect_log(src)),
                _error_of(
                    lambda: write_annotated(
                        src,
                        tmp_path / "o.mcap",
                        ext_t_ns=np.zeros(0, np.int64),
                        ext_wrench=np.zeros((0, 6)),
                        frame="s",
                        events=[],
                    )
                ),
            ]
        assert all("\n" not in m for m in msgs if m), msgs
    assert outcomes["read"] > 0
