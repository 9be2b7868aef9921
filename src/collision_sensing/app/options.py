"""What the user chose on the command line, as one value every command builds the same way.

`Options` holds the choices shared by `cs localize`, `cs export`, `cs batch` and `cs calibrate`;
`validate` holds every rule between them (one place, the same for every command), and `settings`
turns the settings file plus the flags into core Settings.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..core.settings import Settings
from ..errors import ConfigError
from .config import package_paths_from_toml, settings_from_toml

#: The localisation solvers `--solver` accepts.
SOLVERS = ("wls", "paper")


@dataclass(frozen=True)
class Options:
    """What the user chose on the command line (None: the default / what the log says)."""

    urdf: str | None = None
    robot: str | None = None
    config: str | None = None
    ft_topic: str | None = None
    joint_topic: str | None = None
    current_topic: str | None = None
    solver: str | None = None
    wrench_sign: float | None = None
    gravity: tuple[float, float, float] | None = None
    calibration: str | None = None
    auto_calibrate: bool = False
    package_path: tuple[str, ...] = ()
    xacro_args: tuple[str, ...] = ()

    def model_options(self) -> dict[str, tuple[str, ...]]:
        """load_arm's mesh and xacro options: --package-path, the settings file's
        [robot] package_path, --xacro-arg."""
        return {
            "package_paths": self.package_path,
            "settings_package_paths": package_paths_from_toml(self.config),
            "xacro_args": self.xacro_args,
        }

    def validate(self) -> Options:
        """self, or ConfigError naming the options that cannot go together or the bad value."""
        if self.urdf is not None and self.robot is not None:
            raise ConfigError("give --urdf or --robot, not both")
        if self.solver is not None and self.solver not in SOLVERS:
            raise ConfigError(f"--solver must be wls or paper, not '{self.solver}'")
        if self.wrench_sign is not None and self.wrench_sign not in (1.0, -1.0):
            raise ConfigError(f"--wrench-sign must be 1 or -1, not {self.wrench_sign:g}.")
        if self.calibration is not None and self.auto_calibrate:
            raise ConfigError("give --calibration or --auto-calibrate, not both")
        for a in self.xacro_args:
            if ":=" not in a or not a.split(":=", 1)[0]:
                raise ConfigError(f"--xacro-arg '{a}' must be name:=value.")
        if self.gravity is not None and len(self.gravity) != 3:
            raise ConfigError("--gravity needs three numbers 'x,y,z' in m/s².")
        return self

    def digest(self) -> str:
        """A short hash of everything here that shapes a log's outputs (the flags, and the
        contents of the --urdf, --config and --calibration files), and of cs's version: two
        runs with the same digest give the same outputs (`cs batch --skip-existing`)."""
        import hashlib
        from dataclasses import asdict
        from pathlib import Path

        from .. import __version__

        h = hashlib.sha256(f"cs {__version__}\n".encode())
        for key, val in sorted(asdict(self).items()):
            h.update(f"{key}={val!r}\n".encode())
            if key in ("urdf", "config", "calibration") and val:
                try:
                    h.update(hashlib.sha256(Path(val).read_bytes()).digest())
                except OSError:
                    h.update(b"unreadable")
        return h.hexdigest()[:16]

    def settings(self) -> Settings:
        """Settings from the file, then the command-line flags on top."""
        s = settings_from_toml(self.config) if self.config else Settings()
        if self.solver is not None:
            s = s.with_values({"solver": self.solver}, origin="--solver")
        if self.wrench_sign is not None:
            s = replace(s, wrench_sign=float(self.wrench_sign))
        if self.gravity is not None:
            gx, gy, gz = self.gravity
            s = replace(s, gravity=(float(gx), float(gy), float(gz)))
        return s


def counted(n: int, noun: str) -> str:
    """'1 collision', '4 collisions', '0 events': a count with its noun in agreement (the one
    rule of every message that counts)."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def parse_gravity(text: str | None) -> tuple[float, float, float] | None:
    """'x,y,z' in m/s² -> a 3-tuple (None stays None); ConfigError for anything else."""
    if text is None:
        return None
    try:
        g = tuple(float(v) for v in text.split(","))
    except ValueError:
        g = ()
    if len(g) != 3:
        raise ConfigError(f"--gravity '{text}' needs three numbers 'x,y,z' in m/s².")
    return (g[0], g[1], g[2])
