"""Simulator sensor-side field effects (sim/sensors.py): streams stamped late with jitter, F/T
drift (ramp, sinusoid, step); the same physics and other draws as without them."""

from __future__ import annotations

import warnings

import numpy as np

from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.sensors import DRIFT_DIRECTION, FtDrift, StreamLatency
from collision_sensing.sim.simulate import settings_toml_text, simulate


def test_latency_and_jitter_of_the_stamps() -> None:
    t = np.arange(20_000, dtype=np.int64) * 2_000_000  # 500 Hz
    late = StreamLatency(0.008, 0.0002).stamp(t, np.random.default_rng(1)) - t
    assert abs(late.mean() - 8e6) < 0.01e6 and abs(late.std() - 0.2e6) < 0.01e6
    assert np.all(np.diff(t + late) > 0)
    assert StreamLatency().stamp(t, np.random.default_rng(1)) is not None
    np.testing.assert_array_equal(StreamLatency(-0.005).stamp(t, np.random.default_rng(1)),
                                  t - 5_000_000)  # fmt: skip


def test_drift_shapes() -> None:
    e = np.array([0.0, 3.0, 6.0, 30.0])
    d = FtDrift(ramp_n_per_s=0.1, sine_n=1.0, sine_period_s=12.0, step_n=2.0,
                step_at_s=5.0).wrench(e)  # fmt: skip
    along = d @ DRIFT_DIRECTION / (DRIFT_DIRECTION @ DRIFT_DIRECTION)
    np.testing.assert_allclose(along, [0.0, 0.3 + 1.0, 0.6 + 0.0 + 2.0, 3.0 + 0.0 + 2.0],
                               atol=1e-12)  # fmt: skip
    assert abs(np.linalg.norm(DRIFT_DIRECTION[:3]) - 1.0) < 1e-12


def test_simulate_with_latency_and_drift_changes_only_the_stamps_and_offset() -> None:
    kw = {"urdf": builtin_urdf("paper-arm"), "sensor_link": "ft_sensor", "seed": 3,
          "duration_s": 2.0, "control": "kinematic"}  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = simulate("static", **kw)
        b = simulate("static", sensors={"joint_latency": StreamLatency(0.008, 0.0002),
                                        "current_latency": StreamLatency(0.003),
                                        "ft_extra_drift": FtDrift(0.5)}, **kw)  # fmt: skip
    ra, rb = a.recording, b.recording
    np.testing.assert_array_equal(ra.joint_position, rb.joint_position)  # same physics, draws
    late = (rb.joint_t_ns - ra.joint_t_ns) * 1e-9
    assert abs(late.mean() - 0.008) < 2e-5 and 1.5e-4 < late.std() < 2.5e-4
    np.testing.assert_array_equal(rb.current_t_ns - ra.current_t_ns, 3_000_000)
    np.testing.assert_array_equal(ra.ft_t_ns, rb.ft_t_ns)
    e = (ra.ft_t_ns - ra.ft_t_ns[0]) * 1e-9
    np.testing.assert_allclose(rb.wrench - ra.wrench, FtDrift(0.5).wrench(e), atol=2e-5)
    text = settings_toml_text(b, "b.mcap")
    assert "joints_latency_s = 0.008" in text and "ft_drift = { ramp_n_per_s = 0.5" in text
