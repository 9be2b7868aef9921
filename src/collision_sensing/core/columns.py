"""A channel's columns onto the model's joints (mimic and fixed joints included), and the
configured F/T noise: the small mappings the pipeline and the calibration both start from."""

from __future__ import annotations

import numpy as np

from ..errors import MissingJointError
from .model import Arm, follow_mimic
from .settings import Settings
from .types import Array, Recording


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


def joint_positions(rec: Recording, arm: Arm, s: Settings) -> tuple[Array, Array | None, list[str]]:
    """The arm's joint positions (T_j, n) and logged velocities (or None) from the log's joint
    channel: mimic joints follow their leaders (URDF <mimic>), a joint the settings fix
    ([joints.fixed]) holds its value; MissingJointError naming any other joint the log lacks."""
    index = {n: i for i, n in enumerate(rec.joint_names)}
    cols = np.array([index.get(n, -1) for n in arm.joint_names], dtype=np.int64)
    mimic = arm.mimic_leader >= 0
    fixed = np.array([n in s.joints_fixed for n in arm.joint_names], dtype=bool)
    lacking = [
        n for k, n in enumerate(arm.joint_names) if cols[k] < 0 and not mimic[k] and not fixed[k]
    ]
    if lacking:
        raise MissingJointError(
            f"{rec.source}: joint channel has no data for moving joint(s) {', '.join(lacking)} of "
            f"the model; record them, or give each a constant position in the settings "
            f"([joints.fixed] {lacking[0]} = POSITION)."
        )
    cols = np.where(mimic, -1, cols)  # a mimic joint follows its leader, whatever the log says
    q = take_columns(rec.joint_position, cols)
    assert q is not None
    qd = take_columns(rec.joint_velocity, cols)
    held = np.flatnonzero(fixed & (cols < 0))
    for k in held:
        q[:, k] = s.joints_fixed[arm.joint_names[k]]
    notes = []
    if held.size:
        notes.append(
            f"joints: {', '.join(arm.joint_names[k] for k in held)} held at the settings' "
            "[joints.fixed] position(s)"
        )
    q, qd, _ = follow_mimic(arm, q, qd)
    return q, qd, notes
