"""A channel's columns onto the model's joints, and the configured F/T noise: the small mappings
the pipeline and the calibration both start from."""

from __future__ import annotations

import numpy as np

from .model import Arm
from .settings import Settings
from .transforms import Array


def joint_columns(arm: Arm, names: tuple[str, ...], what: str) -> tuple[np.ndarray, list[str]]:
    """Column of each arm joint in a channel's names (-1 where absent), and notes on what is missing."""
    index = {n: i for i, n in enumerate(names)}
    cols = np.array([index.get(n, -1) for n in arm.joint_names], dtype=np.int64)
    notes = []
    missing = [n for n, c in zip(arm.joint_names, cols, strict=True) if c < 0]
    if missing:
        notes.append(f"{what}: no data for joint(s) {', '.join(missing)} of the model; taken as 0")
    return cols, notes


def take_columns(x: Array | None, cols: np.ndarray) -> Array | None:
    """Columns `cols` of x (T, m) (-1: a joint the channel lacks, taken as 0), shape (T, len(cols))."""
    if x is None:
        return None
    out = np.zeros((x.shape[0], cols.size))
    ok = cols >= 0
    out[:, ok] = x[:, cols[ok]]
    return out


def noise_cov(settings: Settings) -> Array | None:
    """The configured per-sample F/T noise covariance (6, 6), or None to estimate it."""
    if settings.noise_force_n is None or settings.noise_torque_nm is None:
        return None
    return np.diag([settings.noise_force_n**2] * 3 + [settings.noise_torque_nm**2] * 3)
