"""The calibration file (TOML) of `cs calibrate`: `core.calibration.Calibration` written and read
back exactly (every float as its repr)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..core.calibration import Calibration, check_applies
from ..core.model import Arm
from ..core.regressor import N_PARAM, body_inertials
from ..core.types import Array
from ..errors import ConfigError
from .atomic import write_text
from .tomlfile import read_toml

#: Version of the calibration file layout.
FILE_FORMAT = 1


def _arr(v: Any) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.asarray(v, dtype=float).reshape(-1)) + "]"


def _str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def calibration_toml(cal: Calibration) -> str:
    """The calibration file's text (TOML)."""
    status = cal.status()
    lines = [
        "# cs calibration: identified inertial parameters of the arm above the sensor.",
        "# Per body, pi = (m, m*cx, m*cy, m*cz, Ixx, Ixy, Ixz, Iyy, Iyz, Izz) in the body frame (the",
        "# frame of `link`): kg, kg m, kg m^2, the inertia about the frame's origin. mass_kg, com_m",
        "# and inertia_com_kgm2 (Ixx, Ixy, Ixz, Iyy, Iyz, Izz about the CoM) are the same body.",
        "# status per parameter: identified | combination (only together with others) |",
        "# not identified (kept at the URDF's value).",
        f"format = {FILE_FORMAT}",
        f"model_sha256 = {_str(cal.model_sha256)}",
        f"robot = {_str(cal.robot)}",
        f"sensor_link = {_str(cal.sensor_link)}",
        f"logs = [{', '.join(_str(n) for n in cal.logs)}]",
        f"samples = {cal.n_samples}",
        f"identified_combinations = {cal.n_identified}",
        f"identifiable_combinations = {cal.n_structural}",
        f"condition = {cal.condition!r}",
        f"residual_rms_before = {_arr(cal.residual_rms_before)}  # N, N m per axis",
        f"residual_rms_after = {_arr(cal.residual_rms_after)}",
        f"noise_rms = {_arr(cal.noise_rms)}",
        f"notes = [{', '.join(_str(n) for n in cal.notes)}]",
        "# what the data determine: base combinations of parameters (coefficients in SI units)",
        "identified = [",
        *(f"  {_str(c)}," for c in cal.combinations),
        "]",
    ]
    mass, com, I_c = body_inertials(cal.pi)
    for b, link in enumerate(cal.body_links):
        sl = slice(N_PARAM * b, N_PARAM * (b + 1))
        Ic = I_c[b]
        lines += [
            "",
            "[[body]]",
            f"link = {_str(link)}",
            f"links = [{', '.join(_str(n) for n in cal.body_members[b])}]",
            f"pi = {_arr(cal.pi[sl])}",
            f"pi_urdf = {_arr(cal.pi_prior[sl])}",
            f"pi_std = {_arr(cal.pi_std[sl])}",
            f"prior_std = {_arr(cal.prior_std[sl])}",
            f"unidentified_share = {_arr(cal.share_unidentified[sl])}",
            f"status = [{', '.join(_str(x) for x in status[sl])}]",
            f"consistent = {'true' if cal.consistent[b] else 'false'}",
            f"mass_kg = {float(mass[b])!r}",
            f"com_m = {_arr(com[b])}",
            f"inertia_com_kgm2 = {_arr([Ic[0, 0], Ic[0, 1], Ic[0, 2], Ic[1, 1], Ic[1, 2], Ic[2, 2]])}",
        ]
    for name, off in cal.offsets:
        lines += ["", "[[offset]]", f"log = {_str(name)}", f"wrench = {_arr(off)}  # N, N m"]
    return "\n".join(lines) + "\n"


def write_calibration(path: str | Path, cal: Calibration) -> Path:
    """Write the calibration file atomically (io.atomic); returns the path."""
    return write_text(path, calibration_toml(cal))


def read_calibration(path: str | Path) -> Calibration:
    """Read a calibration file; ConfigError naming the file and key when it is malformed."""
    d = read_toml(path, "calibration file")
    try:
        if d.get("format") != FILE_FORMAT:
            raise ConfigError(
                f"{path}: calibration format {d.get('format')!r}, this cs reads {FILE_FORMAT}."
            )
        bodies = d["body"]

        def cat(key: str) -> Array:
            v = np.concatenate([np.asarray(b[key], dtype=float) for b in bodies])
            if v.size != N_PARAM * len(bodies):
                raise ValueError(f"[[body]] {key} needs {N_PARAM} numbers per body")
            return v

        return Calibration(
            model_sha256=str(d["model_sha256"]),
            robot=str(d["robot"]),
            sensor_link=str(d["sensor_link"]),
            body_links=tuple(str(b["link"]) for b in bodies),
            body_members=tuple(tuple(str(x) for x in b["links"]) for b in bodies),
            pi=cat("pi"),
            pi_prior=cat("pi_urdf"),
            pi_std=cat("pi_std"),
            prior_std=cat("prior_std"),
            share_unidentified=cat("unidentified_share"),
            consistent=np.array([bool(b["consistent"]) for b in bodies]),
            offsets=tuple(
                (str(o["log"]), np.asarray(o["wrench"], dtype=float)) for o in d.get("offset", [])
            ),
            residual_rms_before=np.asarray(d["residual_rms_before"], dtype=float),
            residual_rms_after=np.asarray(d["residual_rms_after"], dtype=float),
            noise_rms=np.asarray(d["noise_rms"], dtype=float),
            condition=float(d["condition"]),
            n_identified=int(d["identified_combinations"]),
            n_structural=int(d["identifiable_combinations"]),
            n_samples=int(d["samples"]),
            logs=tuple(str(x) for x in d["logs"]),
            notes=tuple(str(x) for x in d.get("notes", [])),
            combinations=tuple(str(x) for x in d.get("identified", [])),
        )
    except ConfigError:
        raise
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(
            f"{path}: not a cs calibration file ({type(err).__name__}: {err})."
        ) from None


def load_calibration(path: str | Path, arm: Arm) -> Arm:
    """The arm with the calibration in `path` applied; ConfigError when the file was made for
    another URDF (or sensor link), or is malformed."""
    cal = read_calibration(path)
    check_applies(cal, arm, str(path))
    return cal.apply(arm)
