"""The settings file: the README's documented example parses; errors name the file and key."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from collision_sensing.app.config import settings_from_toml
from collision_sensing.core.settings import Settings
from collision_sensing.errors import ConfigError

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_settings_example_is_valid_and_complete(tmp_path):
    text = README.read_text(encoding="utf-8")
    block = re.search(r"### Settings.*?```toml\n(.*?)```", text, re.S)
    assert block, "README has a ### Settings section with a toml block"
    p = tmp_path / "s.toml"
    p.write_text(block.group(1))
    s = settings_from_toml(p)
    assert s.torque_constants == {"joint1": 4.27, "joint2": 5.91, "joint3": 4.36}
    assert (s.noise_force_n, s.noise_torque_nm, s.noise_current_a) == (0.05, 0.002, 0.01)
    # every default the README shows is the code's default
    d = Settings()
    for key in (
        "false_alarm_per_sample",
        "release_probability",
        "detect_window_s",
        "baseline_window_s",
        "baseline_gap_s",
        "min_duration_s",
        "merge_gap_s",
        "offset_window_s",
        "derivative_window_s",
        "derivative_polyorder",
        "max_joint_gap_s",
        "contact_lowpass_hz",
        "central_fraction",
        "min_force_n",
        "solver",
        "wrench_sign",
        "fuse_joint_velocity",
        "breakpoints",
        "derivative_min_half_s",
        "derivative_growth",
        "joint_effort",
    ):
        assert getattr(s, key) == getattr(d, key), key


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("solver = 'magic'", r"setting 'solver' = 'magic' is invalid: must be 'wls' or 'paper'"),
        ("[detection]\nthreshold = 3", r"unknown setting 'threshold'"),
        ("[noise]\nforce = 1", r"unknown key 'force' in \[noise\]"),
        ("gravity = [0, 1]", r"setting 'gravity' = \[0, 1\] is invalid: needs 3 numbers"),
        ("[torque_constants]\njoint1 = 'x'", r"setting 'torque_constants'"),
        ("wrench_sign = = 1", r"not valid TOML"),
        (
            "[joints]\neffort = 'amps'",
            r"setting 'joint_effort' = 'amps' is invalid: must be 'link'",
        ),
    ],
)
def test_bad_settings_name_the_file_and_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as err:
        settings_from_toml(p)
    assert str(err.value).startswith(str(p))


def test_missing_settings_file():
    with pytest.raises(ConfigError, match=r"nope.toml: cannot read the settings file"):
        settings_from_toml("nope.toml")
