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
    [robot]            # where package:// mesh URIs are looked for (after --package-path)
    package_path = ["/opt/ros/humble/share", "~/ws/src"]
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
    "noise": {"force_n": "noise_force_n", "ft_force_n": "noise_force_n",
              "torque_nm": "noise_torque_nm", "ft_torque_nm": "noise_torque_nm",
              "current_a": "noise_current_a",
              # joint-encoder noise: recorded by `cs simulate`, not used by the pipeline
              "joint_position_rad": "", "joint_velocity_rad_s": ""},
    "joints": {"fixed": "joints_fixed", "effort": "joint_effort"},  # [joints.fixed] name = position
}
#: Tables that describe a log rather than configure the pipeline (written by `cs simulate`).
INFORMATION_ONLY = ("simulation",)
#: Tables about the robot model (read by `package_paths_from_toml`), not Settings fields.
MODEL_SECTIONS = {"robot": ("package_path",)}


def settings_from_toml(path: str | Path, base: Settings | None = None) -> Settings:
    """Read a settings file; ConfigError naming the file and key when it is malformed."""
    data = read_toml(path, "settings file")
    return settings_from_dict(data, base, origin=str(path))


def settings_from_dict(data: dict[str, Any], base: Settings | None = None,
                       origin: str = "settings") -> Settings:
    """Flatten the TOML sections onto Settings fields and apply them."""
    flat: dict[str, Any] = {}
    for key, val in data.items():
        if key in INFORMATION_ONLY:
            continue
        if key in MODEL_SECTIONS:
            _robot_section(val, origin)
            continue
        if key in SECTION_KEYS and isinstance(val, dict):
            for k, v in val.items():
                if k not in SECTION_KEYS[key]:
                    raise ConfigError(f"{origin}: unknown key '{k}' in [{key}] "
                                      f"(known: {', '.join(SECTION_KEYS[key])}).")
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


def _is_xacro(path: str) -> bool:
    return path.lower().endswith(".xacro")


def _robot_section(val: Any, origin: str) -> tuple[str, ...]:
    """The [robot] table's package_path (list of folders, ~ expanded); ConfigError when malformed."""
    if not isinstance(val, dict):
        raise ConfigError(f"{origin}: [robot] must be a table (package_path = [...]).")
    for k in val:
        if k not in MODEL_SECTIONS["robot"]:
            raise ConfigError(f"{origin}: unknown key '{k}' in [robot] (known: package_path).")
    pp = val.get("package_path", [])
    if isinstance(pp, str):
        pp = [pp]
    if not isinstance(pp, list) or not all(isinstance(p, str) for p in pp):
        raise ConfigError(f"{origin}: [robot] package_path must be a list of folder names.")
    return tuple(str(Path(p).expanduser()) for p in pp)


def package_paths_from_toml(path: str | Path | None) -> tuple[str, ...]:
    """The settings file's [robot] package_path (empty without a file or the key)."""
    if path is None:
        return ()
    data = read_toml(path, "settings file")
    return _robot_section(data.get("robot", {}), str(path))


def load_arm(*, urdf_path: str | None, robot: str | None, urdf_text: str | None,
             sensor_frame: str | None, origin: str, package_paths: tuple[str, ...] = (),
             settings_package_paths: tuple[str, ...] = (),
             xacro_args: tuple[str, ...] = ()) -> Arm:
    """The arm above the sensor: --urdf FILE, else --robot NAME, else the log's robot description.

    sensor_frame is the WrenchStamped frame_id (the sensor link); for a built-in robot an empty one
    falls back to the robot's own sensor link. Mesh collision geometry is resolved and loaded
    (io.meshes) through --package-path, the settings' [robot] package_path, ROS_PACKAGE_PATH,
    AMENT_PREFIX_PATH and the URDF's folder; a mesh that cannot be loaded is a ModelError. A
    .xacro file is expanded first (io.xacro) with xacro_args (name:=value).
    """
    from ..io.meshes import PackageLookup, resolve_meshes

    lookup = PackageLookup.from_env(package_paths, settings_package_paths, urdf_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if urdf_path is not None:
            if _is_xacro(urdf_path):
                from ..io.xacro import expand_xacro

                model = load_urdf(expand_xacro(urdf_path, xacro_args, lookup), origin=urdf_path)
            else:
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
            raise ModelError(f"{origin}: the log has no /robot_description; pass --urdf FILE or "
                             f"--robot NAME ({', '.join(BUILTIN)}).")
    for w in caught:
        warnings.warn(str(w.message), w.category, stacklevel=2)
    model = resolve_meshes(model, lookup, origin=urdf_path or f"{origin} /robot_description")
    sensor = sensor_frame or default_sensor
    if not sensor:
        raise ModelError(f"{origin}: the WrenchStamped frame_id is empty; cannot tell which URDF link "
                         "is the sensor.")
    if sensor not in model.links and default_sensor and sensor_frame:
        sensor = default_sensor  # a built-in model under another frame name
    return build_arm(model, sensor)
