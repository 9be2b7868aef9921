"""A log in time windows gives the same results as one window (issue 16, core/windows.py).

Collisions every ~1.2 s against windows of a few seconds: most window ends fall inside or just
before a contact, which the driver then carries across. The reference is the same log in one
window with the same first pass (the whole-log measurements fixed), so the results must agree to
the bit: the external wrench of every sample, every event field, the events CSV's bytes and every
message of the annotated MCAP.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from collision_sensing.app.options import Options
from collision_sensing.app.process import analyse, analyse_windowed, write_outputs
from collision_sensing.core.model import build_arm
from collision_sensing.core.settings import Settings
from collision_sensing.core.urdf import load_urdf
from collision_sensing.core.windows import assemble, probe_globals, slice_recording, windows
from collision_sensing.io.open import log_span
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.simulate import simulate, write_simulation

URDF = builtin_urdf("paper-arm")


@pytest.fixture(scope="module")
def sim():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate("moving", urdf=URDF, sensor_link="ft_sensor", seed=21, duration_s=40,
                        control="kinematic")  # fmt: skip


def test_small_windows_equal_one_window_to_the_bit(sim):
    rec = sim.recording
    arm = build_arm(load_urdf(URDF), "ft_sensor")
    # short offset blocks: 8 s margins, so that 3 s windows are cheap
    s = Settings(offset_window_s=1.0).with_values({"torque_constants": sim.torque_constants})
    t_lo, t_hi = int(rec.ft_t_ns[0]), int(rec.ft_t_ns[-1])

    def read(lo, hi):
        return slice_recording(rec, lo, hi)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = probe_globals(read, t_lo, t_hi, arm, s, 20.0)
        one = list(windows(read, t_lo, t_hi, arm, s, window_s=np.inf, fixed=g))
        parts = list(windows(read, t_lo, t_hi, arm, s, window_s=3.0, fixed=g))
    assert len(one) == 1 and len(parts) >= 9
    # windows whose nominal 3 s end fell in (or too close before) a contact, carried across
    moved = [p for p in parts[:-1] if p.t_ns[-1] - p.t_ns[0] > 3.0e9]
    assert len(moved) >= 4
    whole, win = assemble(one, arm, g), assemble(parts, arm, g)
    assert len(whole.events) >= 25
    assert np.array_equal(whole.ft_t_ns, win.ft_t_ns)
    assert np.array_equal(whole.ft_t_ns, np.unique(rec.ft_t_ns))
    assert np.array_equal(whole.external, win.external)  # bit for bit, every sample
    assert whole.events == win.events  # every field, exact floats, numbered alike
    assert [e.event for e in win.events] == list(range(1, len(win.events) + 1))
    # the same result as without windows, to well within the events' own uncertainty
    assert np.array_equal(whole.detection.events, win.detection.events)
    truth = [te.event for te in sim.truth]
    found = [min(truth, key=lambda t: abs(t.t_onset_ns - e.t_onset_ns)) for e in win.events]
    assert all(
        abs(f.t_onset_ns - e.t_onset_ns) < 20e6 for f, e in zip(found, win.events, strict=True)
    )


def _messages(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        out = [
            (ch.topic, m.log_time, m.publish_time, bytes(m.data))
            for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)
        ]
    return sorted(out)


def test_annotated_mcap_and_events_csv_identical(sim, tmp_path):
    log = tmp_path / "w.mcap"
    write_simulation(sim, log)
    cfg = tmp_path / "w.toml"
    text = (tmp_path / "w.toml").read_text()
    cfg.write_text(text + "\n[processing]\nwindow_s = 10.0\n\n[detection]\noffset_window_s = 1.0\n")
    opts = Options(config=str(cfg))
    assert log_span(log) is not None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _r1, res_w = analyse(log, opts)  # 40 s > 10 s + margins: windows of 10 s
        _r2, res_1 = analyse_windowed(log, opts, window_s=np.inf)
        a = write_outputs(
            log, res_w, out=tmp_path / "a.mcap", events_csv=tmp_path / "a.csv", opts=opts
        )
        b = write_outputs(
            log, res_1, out=tmp_path / "b.mcap", events_csv=tmp_path / "b.csv", opts=opts
        )
    assert res_w.external_t_ns is not None and len(res_w.events) >= 25
    assert a[1].read_bytes() == b[1].read_bytes()
    ma, mb = _messages(a[0]), _messages(b[0])
    assert len(ma) > 40_000 and ma == mb
    topics = {m[0] for m in ma}
    assert {"/collision/external_wrench", "/collision/events", "/tf"} <= topics


def test_short_log_is_not_windowed(sim, tmp_path):
    # a log within one window (and its margins) takes the whole-log path, as before
    log = tmp_path / "s.mcap"
    short = replace(sim, recording=slice_recording(sim.recording, int(sim.recording.ft_t_ns[0]),
                                                   int(sim.recording.ft_t_ns[0]) + int(20e9)))  # fmt: skip
    write_simulation(short, log)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _r, res = analyse(log, Options(config=str(tmp_path / "s.toml")))
    assert res.external_t_ns is None
