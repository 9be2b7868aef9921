"""The settings file (TOML) and the robot model choice, turned into core Settings and an Arm.

TOML layout (every key optional; see the README for the documented example):

    wrench_sign = 1.0
    gravity = [0.0, 0.0, -9.81]
    solver = "wls"
    [noise]            # 1-sigma per sample
    force_n = 0.05
    torque_nm = 0.002
    current_a = 0.01
    [torque_constants] # joint name -> N m per A
    joint1 = 0.5
    [joints.fixed]     # model joints the log lacks that hold still: name = position (rad, m)
    gripper_joint = 0.0
    [detection]        # any Settings field, e.g.
    false_alarm_per_sample = 1e-10
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from ..core.model import Arm, build_arm
from ..core.settings import Settings
from ..core.urdf import load_urdf, load_urdf_file
from ..errors import ConfigError, ModelError
from ..io.tomlfile import read_toml
from ..robots import BUILTIN, builtin_sensor_link, builtin_urdf

SECTION_KEYS = {
    "noise": {
        "force_n": "noise_force_n",
        "ft_force_n": "noise_force_n",
        "torque_nm": "noise_torque_nm",
        "ft_torque_nm": "noise_torque_nm",
        "current_a": "noise_current_a",
        # joint-encoder noise: recorded by `cs simulate`, not used by the pipeline
        "joint_position_rad": "",
        "joint_velocity_rad_s": "",
    },
    "joints": {"fixed": "joints_fixed", "effort": "joint_effort"},  # [joints.fixed] name = position
}
#: Tables that describe a log rather than configure the pipeline (written by `cs simulate`).
INFORMATION_ONLY = ("simulation",)


def settings_from_toml(path: str | Path, base: Settings | None = None) -> Settings:
    """Read a settings file; ConfigError naming the file and key when it is malformed."""
    data = read_toml(path, "settings file")
    return settings_from_dict(data, base, origin=str(path))


def settings_from_dict(
    data: dict[str, Any], base: Settings | None = None, origin: str = "settings"
) -> Settings:
    """Flatten the TOML sections onto Settings fields and apply them."""
    flat: dict[str, Any] = {}
    for key, val in data.items():
        if key in INFORMATION_ONLY:
            continue
        if key in SECTION_KEYS and isinstance(val, dict):
            for k, v in val.items():
                if k not in SECTION_KEYS[key]:
                    raise ConfigError(
                        f"{origin}: unknown key '{k}' in [{key}] "
                        f"(known: {', '.join(SECTION_KEYS[key])})."
                    )
                if SECTION_KEYS[key][k]:
                    flat[SECTION_KEYS[key][k]] = v
        elif key == "torque_constants":
            if not isinstance(val, dict):
                raise ConfigError(f"{origin}: [torque_constants] must be a table of joint = N m/A.")
            flat[key] = val
        elif isinstance(val, dict):  # free-form sections ([detection], [alignment], ...)
            flat.update(val)
        else:
            flat[key] = val
    return (base or Settings()).with_values(flat, origin=origin)


def load_arm(
    *,
    urdf_path: str | None,
    robot: str | None,
    urdf_text: str | None,
    sensor_frame: str | None,
    origin: str,
) -> Arm:
    """The arm above the sensor: --urdf FILE, else --robot NAME, else the log's robot description.

    sensor_frame is the WrenchStamped frame_id (the sensor link); for a built-in robot an empty one
    falls back to the robot's own sensor link.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if urdf_path is not None:
            model = load_urdf_file(urdf_path)
            default_sensor = None
        elif robot is not None:
            if robot not in BUILTIN:
                raise ModelError(f"unknown robot '{robot}' (built in: {', '.join(BUILTIN)}).")
            model = load_urdf(builtin_urdf(robot), origin=f"--robot {robot}")
            default_sensor = builtin_sensor_link(robot)
        elif urdf_text:
            model = load_urdf(urdf_text, origin=f"{origin} /robot_description")
            default_sensor = None
        else:
            raise ModelError(
                f"{origin}: the log has no /robot_description; pass --urdf FILE or "
                f"--robot NAME ({', '.join(BUILTIN)})."
            )
    for w in caught:
        warnings.warn(str(w.message), w.category, stacklevel=2)
    sensor = sensor_frame or default_sensor
    if not sensor:
        raise ModelError(
            f"{origin}: the WrenchStamped frame_id is empty; cannot tell which URDF link "
            "is the sensor."
        )
    if sensor not in model.links and default_sensor and sensor_frame:
        sensor = default_sensor  # a built-in model under another frame name
    return build_arm(model, sensor)
