"""Issue 19: mistakes in the inputs are loud. Topics and joints named on the command line or in
the settings must exist (exit 1 listing what exists); a robot model of another robot is refused;
the wrench sign is ±1 and checked against gravity; one channel never fills two roles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from collision_sensing.io import write_log
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import simulate, write_simulation

from .cli_run import cs

STATIC = "sample_logs/paper_static.mcap"


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("flag", ["--current-topic", "--joint-topic", "--ft-topic"])
def test_a_topic_typo_exits_1_listing_the_channels(flag: str, tmp_path: Path) -> None:
    code, _, err = cs("localize", STATIC, flag, "/motor_current", "-o", str(tmp_path / "o.mcap"))
    assert code == 1, err
    line = _one_line(err)
    assert "no channel /motor_current in" in line and f"check {flag}" in line
    assert "/motor_currents (sensor_msgs/msg/JointState)" in line  # what exists
    assert not (tmp_path / "o.mcap").exists()
    # cs info --check: the same check, the same message
    code, _, err = cs("info", STATIC, "--check", flag, "/motor_current")
    assert code == 1 and "no channel /motor_current in" in err


def _currents_only_log(tmp_path: Path) -> Path:
    n = 400
    t = np.arange(n, dtype=np.int64) * 1_000_000
    return write_log(
        tmp_path / "cur.mcap", "mcap", ft_t_ns=t, wrench=np.zeros((n, 6)), ft_frame="ft_sensor",
        joint_t_ns=t[::2], joint_names=["joint1", "joint2", "joint3"],
        joint_position=np.zeros((n // 2, 3)), joint_effort=np.zeros((n // 2, 3)),
        topics={"joints": "/motor_currents"},
    )  # fmt: skip


def test_the_currents_channel_never_fills_the_joints_role_too(tmp_path: Path) -> None:
    log = _currents_only_log(tmp_path)
    code, out, _ = cs("info", str(log))
    assert code == 0
    assert "joints: missing" in out and "motor currents: /motor_currents" in out
    code, _, err = cs("info", str(log), "--check")
    assert code == 1
    line = _one_line(err)
    assert "no JointState channel (joint states)" in line and "/motor_currents" in line
    code, _, err = cs("localize", str(log), "--robot", "paper-arm", "-o", str(tmp_path / "o.mcap"))
    assert code == 1 and "/motor_currents named like motor currents" in _one_line(err)
    # Named on purpose it is the joints, and then not the currents as well.
    code, _, err = cs("info", str(log), "--check", "--joint-topic", "/motor_currents",
                      "--current-topic", "/motor_currents")  # fmt: skip
    assert code == 1 and "is given for two roles" in _one_line(err)
    code, out, _ = cs("info", str(log), "--joint-topic", "/motor_currents")
    assert "joints: /motor_currents" in out and "motor currents: none" in out


def test_too_few_joint_samples_names_the_channel(tmp_path: Path) -> None:
    n = 400
    t = np.arange(n, dtype=np.int64) * 1_000_000
    log = write_log(
        tmp_path / "few.mcap", "mcap", ft_t_ns=t, wrench=np.zeros((n, 6)), ft_frame="ft_sensor",
        joint_t_ns=t[:3], joint_names=["joint1", "joint2", "joint3"],
        joint_position=np.zeros((3, 3)),
    )  # fmt: skip
    code, _, err = cs("localize", str(log), "--robot", "paper-arm", "-o", str(tmp_path / "o.mcap"))
    assert code == 1
    line = _one_line(err)
    assert "the joint channel /joint_states has fewer than four usable samples" in line
    assert "few.mcap" in line


def test_a_model_of_another_robot_is_refused(tmp_path: Path) -> None:
    code, _, err = cs("localize", STATIC, "--robot", "ur5e-like", "-o", str(tmp_path / "o.mcap"))
    assert code == 1
    line = _one_line(err)
    assert "none of the robot model's joints (shoulder_pan_joint" in line
    assert "(it has: joint1, joint2, joint3)" in line and "--robot" in line
    # and the other way round: the paper arm's model on a UR log
    urdf = builtin_urdf("ur5e-like")
    sim = simulate("static", urdf=urdf, sensor_link="ft_sensor", seed=0, duration_s=1.0,
                   control="kinematic")  # fmt: skip
    from dataclasses import replace

    sim = replace(sim, recording=replace(sim.recording, urdf=None))
    log, _, _ = write_simulation(sim, tmp_path / "ur.mcap")
    code, _, err = cs("localize", str(log), "--robot", "paper-arm", "-o", str(tmp_path / "o.mcap"))
    assert code == 1 and "none of the robot model's joints (joint1, joint2, joint3)" in err


@pytest.mark.parametrize("table", ["torque_constants", "joints.fixed"])
def test_settings_naming_a_joint_the_model_lacks_exit_1(table: str, tmp_path: Path) -> None:
    cfg = tmp_path / "s.toml"
    cfg.write_text(f"[{table}]\njoint9 = 4.0\n")
    code, _, err = cs("localize", STATIC, "--config", str(cfg), "-o", str(tmp_path / "o.mcap"))
    assert code == 1
    line = _one_line(err)
    assert (
        f"[{table}] names joint(s) joint9" in line and "its joints: joint1, joint2, joint3" in line
    )


def test_only_plus_or_minus_one_is_a_wrench_sign(tmp_path: Path) -> None:
    # a flag breaking a rule is bad usage (CONTRACT.md: exit 2), as Typer's own checks are
    code, _, err = cs("localize", STATIC, "--wrench-sign", "2", "-o", str(tmp_path / "o.mcap"))
    assert code == 2 and "--wrench-sign must be 1 or -1, not 2" in err
    cfg = tmp_path / "s.toml"
    cfg.write_text("wrench_sign = 2\n")
    code, _, err = cs("localize", STATIC, "--config", str(cfg), "-o", str(tmp_path / "o.mcap"))
    assert code == 1 and "'wrench_sign' = 2" in err and "must be 1 or -1" in err


def test_the_wrong_wrench_sign_is_seen_against_gravity(tmp_path: Path) -> None:
    """paper_static holds still: the mean force is the arm's weight (92 N) plus an offset of a few
    N; with --wrench-sign -1 it points up, and the warning says so, once."""
    code, out, err = cs("localize", STATIC, "--wrench-sign", "-1", "-o", str(tmp_path / "o.mcap"))
    assert code == 0, err
    text = out + err
    assert text.count("wrench sign:") == 1 and "--wrench-sign 1" in text
    assert "model error:" not in text  # one warning, naming the cause
    code, out, err = cs("localize", STATIC, "-o", str(tmp_path / "p.mcap"))
    assert code == 0 and "wrench sign:" not in out + err and "model error:" not in out + err
