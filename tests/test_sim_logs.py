"""Every scenario writes all three formats, and they read back with the values written; same seed,
same bytes; the truth CSV and settings TOML beside each log."""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import numpy as np
import pytest
import tomllib
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from collision_sensing.core.types import EVENT_COLUMNS
from collision_sensing.io.open import open_log
from collision_sensing.io.tables import read_events_csv
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import SCENARIOS, TRUTH_EXTRA_COLUMNS, simulate, write_simulation

URDF = builtin_urdf("paper-arm")
NAMES = {"mcap": "log.mcap", "bag": "log.bag", "ros2": "log"}


def _stamp(msg: object) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _read_third_party(path: Path) -> dict[str, list[object]]:
    """topic -> decoded messages, through mcap-ros2-support (MCAP) or rosbags (bags)."""
    out: dict[str, list[object]] = {}
    if path.suffix == ".mcap":
        with path.open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages():
                out.setdefault(channel.topic, []).append(msg)
        return out
    with AnyReader([path]) as reader:
        for con, _, raw in reader.messages():
            out.setdefault(con.topic, []).append(reader.deserialize(raw, con.msgtype))
    return out


def _check_messages(msgs: dict[str, list[object]], sim) -> None:
    rec = sim.recording
    assert [m.data for m in msgs["/robot_description"]] == [URDF]
    ft = msgs["/ft_sensor"]
    np.testing.assert_array_equal([_stamp(m) for m in ft], rec.ft_t_ns)
    assert {m.header.frame_id for m in ft} == {"ft_sensor"}
    w = np.array(
        [
            [
                m.wrench.force.x,
                m.wrench.force.y,
                m.wrench.force.z,
                m.wrench.torque.x,
                m.wrench.torque.y,
                m.wrench.torque.z,
            ]
            for m in ft
        ]
    )
    np.testing.assert_array_equal(w, rec.wrench)
    js = msgs["/joint_states"]
    np.testing.assert_array_equal([_stamp(m) for m in js], rec.joint_t_ns)
    assert {tuple(m.name) for m in js} == {rec.joint_names}
    np.testing.assert_array_equal(np.array([m.position for m in js]), rec.joint_position)
    np.testing.assert_array_equal(np.array([m.velocity for m in js]), rec.joint_velocity)
    cs = msgs["/motor_currents"]
    np.testing.assert_array_equal([_stamp(m) for m in cs], rec.current_t_ns)
    assert {tuple(m.name) for m in cs} == {rec.current_names}
    np.testing.assert_array_equal(np.array([m.effort for m in cs]), rec.current)


def _check_project_reader(path: Path, sim) -> None:
    """Read back with the project's own reader, `open_log`."""
    got, rec = open_log(path), sim.recording
    np.testing.assert_array_equal(got.ft_t_ns, rec.ft_t_ns)
    np.testing.assert_array_equal(got.wrench, rec.wrench)
    assert got.ft_frame == rec.ft_frame
    cols = [got.joint_names.index(n) for n in rec.joint_names]
    np.testing.assert_array_equal(got.joint_t_ns, rec.joint_t_ns)
    np.testing.assert_array_equal(got.joint_position[:, cols], rec.joint_position)
    ccols = [got.current_names.index(n) for n in rec.current_names]
    np.testing.assert_array_equal(got.current_t_ns, rec.current_t_ns)
    np.testing.assert_array_equal(got.current[:, ccols], rec.current)
    np.testing.assert_array_equal(got.joint_velocity[:, cols], rec.joint_velocity)
    assert got.urdf == URDF
    assert got.topics["ft"] == "/ft_sensor"
    assert got.topics["currents"] == "/motor_currents"


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def scenario_sim(request):
    return simulate(request.param, urdf=URDF, sensor_link="ft_sensor", seed=11, duration_s=2.2)


@pytest.mark.parametrize("fmt", ["mcap", "bag", "ros2"])
def test_every_scenario_writes_every_format_and_reads_back(
    scenario_sim, fmt: str, tmp_path: Path
) -> None:
    sim = scenario_sim
    if sim.scenario.name != "no-collision":
        assert len(sim.truth) >= 1
    log, truth, toml = write_simulation(sim, tmp_path / NAMES[fmt], fmt)
    assert truth.name == "log.truth.csv"
    assert toml.name == "log.toml"
    _check_messages(_read_third_party(log), sim)
    _check_project_reader(log, sim)
    with truth.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0].keys() if rows else next(csv.reader(truth.open()))) == (
        *EVENT_COLUMNS,
        *TRUTH_EXTRA_COLUMNS,
    )
    assert len(rows) == len(sim.truth)
    for row, te in zip(rows, sim.truth, strict=True):
        assert row["log"] == log.name
        assert int(row["t_onset"].replace(".", "")) == te.event.t_onset_ns
        assert float(row["force_norm"]) == pytest.approx(te.event.force_norm, rel=1e-9)
    for got, te in zip(read_events_csv(truth), sim.truth, strict=True):
        want = te.event
        assert (got.t_onset_ns, got.t_end_ns, got.t_peak_ns) == (
            want.t_onset_ns, want.t_end_ns, want.t_peak_ns)  # fmt: skip
        assert (got.link, got.frame, got.candidates) == (want.link, want.frame, want.candidates)
        np.testing.assert_allclose(got.point, want.point, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(got.force, want.force, rtol=1e-9)
    settings = tomllib.loads(toml.read_text())
    assert settings["torque_constants"] == sim.torque_constants
    assert settings["noise"]["ft_force_n"] == sim.scenario.sensors.ft_force_sigma_n
    assert settings["simulation"]["seed"] == 11


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(path.rglob("*")) if path.is_dir() else [path]:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("fmt", ["mcap", "bag", "ros2"])
def test_same_seed_same_bytes(fmt: str, tmp_path: Path) -> None:
    digests = []
    for k, seed in enumerate((5, 5, 6)):
        sim = simulate("async", urdf=URDF, sensor_link="ft_sensor", seed=seed, duration_s=2.0)
        d = tmp_path / str(k)
        log, truth, toml = write_simulation(sim, d / NAMES[fmt], fmt)
        digests.append((_digest(log), truth.read_bytes(), toml.read_bytes()))
    assert digests[0] == digests[1]
    assert digests[0][0] != digests[2][0]
    assert digests[0][1] != digests[2][1]
