"""`cs simulate` on the command line: formats from suffix or flag, --urdf, usage errors."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from collision_sensing.cli import app as app_module
from collision_sensing.robots import builtin_urdf


def _run(args: list[str]) -> tuple[int, str]:
    res = CliRunner().invoke(app_module.app, args, terminal_width=120)
    return res.exit_code, res.output


@pytest.mark.parametrize(
    ("name", "fmt", "magic"),
    [("a.mcap", None, b"\x89MCAP0\r\n"), ("b.bag", None, b"#ROSBAG V2.0"), ("c", None, None),
     ("d.log", "mcap", b"\x89MCAP0\r\n")],
)  # fmt: skip
def test_format_follows_suffix_or_flag(name: str, fmt: str | None, magic: bytes | None,
                                       tmp_path: Path) -> None:  # fmt: skip
    out = tmp_path / name
    args = ["simulate", str(out), "--scenario", "no-collision", "--duration", "1.5"]
    code, text = _run([*args, *(["--format", fmt] if fmt else [])])
    assert code == 0, text
    assert f"wrote {out} (no-collision, 1.5 s, 0 collisions, seed 0)" in text
    if magic is None:
        assert (out / "metadata.yaml").is_file()
        assert (out / "c.db3").read_bytes().startswith(b"SQLite format 3")
    else:
        assert out.read_bytes().startswith(magic)
    stem = name.split(".")[0]
    assert (tmp_path / f"{stem}.truth.csv").read_text().startswith("event,log,t_onset,")
    assert "[torque_constants]" in (tmp_path / f"{stem}.toml").read_text()


def test_urdf_file_needs_a_sensor_link(tmp_path: Path) -> None:
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(builtin_urdf("paper-arm"))
    code, text = _run(["simulate", str(tmp_path / "x.mcap"), "--urdf", str(urdf)])
    assert code == 2
    assert "--sensor-link is required with --urdf" in text
    out = tmp_path / "y.mcap"
    code, text = _run(["simulate", str(out), "--urdf", str(urdf), "--sensor-link", "ft_sensor",
                       "--duration", "2", "--seed", "4"])  # fmt: skip
    assert code == 0, text
    assert "1 collision," in text  # issue 19: the noun agrees with the count


def test_unknown_robot_and_scenario_are_usage_errors(tmp_path: Path) -> None:
    code, text = _run(["simulate", str(tmp_path / "x.mcap"), "--robot", "nope"])
    assert code == 2
    assert "unknown robot 'nope'" in text
    code, text = _run(["simulate", str(tmp_path / "x.mcap"), "--scenario", "nope"])
    assert code == 2
    assert not (tmp_path / "x.mcap").exists()
