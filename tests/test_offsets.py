"""Stream time offsets estimated from the log (core/offsets.py): recovered on a simulated moving
arm whose joint stamps are late (with jitter), 'too little motion' on a static arm, a number in
the settings taken as it is, and the offsets in the annotated MCAP's metadata."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.core.pipeline import (
    joint_columns,
    joint_positions,
    stream_offsets,
    take_columns,
)
from collision_sensing.core.settings import Settings
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.simulate import simulate

from .cli_run import cs


@pytest.fixture(scope="module")
def moving():  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # kinematic mode: the estimator's figures on an arm that does not react (closed loop,
        # issue 14, the 8 ms latency came out 0.55 ms off: for the pipeline's work on it)
        return simulate(
            "moving", urdf=builtin_urdf("paper-arm"), sensor_link="ft_sensor", seed=4, duration_s=16,
            control="kinematic",
        )  # fmt: skip


def _late(rec, lat_s: float, jitter_s: float, seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    jit = rng.normal(scale=jitter_s, size=rec.joint_t_ns.size)
    return replace(rec, joint_t_ns=rec.joint_t_ns + np.round((lat_s + jit) * 1e9).astype(np.int64))


def _offsets(rec, arm, s):  # type: ignore[no-untyped-def]
    q, qd, _ = joint_positions(rec, arm, s)
    cur = take_columns(rec.current, joint_columns(arm, rec.current_names, "currents")[0])
    return stream_offsets(rec, arm, s, q, qd, cur)


@pytest.mark.parametrize("lat_ms", [-20.0, 8.0])
def test_joint_latency_is_recovered_within_its_uncertainty(moving, lat_ms: float) -> None:  # type: ignore[no-untyped-def]
    rec = _late(moving.recording, lat_ms * 1e-3, 0.2e-3, seed=int(lat_ms) + 50)
    j = _offsets(rec, moving.arm, Settings())[0]
    assert j.how == "estimated" and j.stream == "joints"
    err = j.offset_s - lat_ms * 1e-3
    assert abs(err) <= 0.3e-3, (j, err)
    assert abs(err) <= 3 * j.std_s and 0 < j.std_s < 0.3e-3, (j, err)
    assert j.text().startswith(f"joints: stamps {j.offset_s * 1e3:+.3f} ± ")


def test_a_static_arm_has_too_little_motion_and_a_setting_is_taken_as_given() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = simulate(
            "static", urdf=builtin_urdf("paper-arm"), sensor_link="ft_sensor", seed=2, duration_s=6
        )
    offs = _offsets(sim.recording, sim.arm, Settings())
    assert [o.how for o in offs] == ["too little motion", "too little motion"]
    assert all(o.offset_s == 0.0 for o in offs)
    assert offs[0].text().startswith("joints: time offset not estimated (")
    fixed = Settings(joint_time_offset_s=0.004, current_time_offset_s=-0.001)
    offs = _offsets(sim.recording, sim.arm, fixed)
    assert [(o.offset_s, o.how) for o in offs] == [(0.004, "settings"), (-0.001, "settings")]
    with pytest.raises(Exception, match='must be "auto" or a number'):
        Settings().with_values({"joint_time_offset_s": "late"})


def test_offsets_reach_notes_info_and_the_annotated_mcap(moving, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from mcap.reader import make_reader

    from collision_sensing.io import write_log

    r = _late(moving.recording, 0.008, 0.2e-3, seed=7)
    log = write_log(
        tmp_path / "late.mcap",
        "mcap",
        ft_t_ns=r.ft_t_ns,
        wrench=r.wrench,
        ft_frame=r.ft_frame,
        joint_t_ns=r.joint_t_ns,
        joint_names=r.joint_names,
        joint_position=r.joint_position,
        joint_velocity=r.joint_velocity,
        urdf=r.urdf,
    )
    code, out, err = cs("localize", str(log), "-o", str(tmp_path / "o.mcap"), "-q")
    assert code == 0, err
    with open(tmp_path / "o.mcap", "rb") as f:
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    got = meta["collision_sensing/stream_offsets"]
    assert abs(float(got["joints_offset_s"]) - 0.008) <= 0.3e-3
    assert got["joints_offset_how"] == "estimated" and float(got["joints_offset_std_s"]) > 0
    code, out, err = cs("info", str(log), "--check")
    assert code == 0, err
    line = next(ln for ln in out.splitlines() if ln.startswith("time offset of joints: stamps"))
    assert abs(float(line.split()[5]) - 8.0) <= 0.3, line


def test_batch_summary_has_the_offsets_at_the_end(tmp_path: Path) -> None:
    import csv

    from collision_sensing.app.batch import SUMMARY_COLUMNS, LogResult, write_summary

    assert SUMMARY_COLUMNS[:10] == ("log", "format", "duration_s", "samples", "events", "status",
                                    "reason", "seconds", "name", "warnings")  # fmt: skip
    assert SUMMARY_COLUMNS[10:14] == ("joint_offset_ms", "joint_offset_std_ms", "current_offset_ms",
                                      "current_offset_std_ms")  # fmt: skip
    assert SUMMARY_COLUMNS[14:] == ("settings_hash",)  # later extensions append after them
    r = LogResult("a.mcap", "a", offsets_ms=(("joints", 8.01234, 0.125), ("currents", np.nan,
                                                                           np.nan)))  # fmt: skip
    with open(write_summary(tmp_path / "summary.csv", [r]), encoding="utf-8") as f:
        row = next(csv.DictReader(f))
    assert (row["joint_offset_ms"], row["joint_offset_std_ms"]) == ("8.0123", "0.1250")
    assert row["current_offset_ms"] == "" and row["current_offset_std_ms"] == ""
