"""Every tunable of the pipeline, with its default: the settings file (TOML) maps onto this.

Units are in the names. A None noise level means "estimate it from the log".
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class Settings:
    """Pipeline settings (see the README's settings section for the TOML form)."""

    # measurement model
    wrench_sign: float = 1.0
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    torque_constants: dict[str, float] = field(default_factory=dict)  # joint -> N m per A
    # joints the log lacks that hold still: joint -> position, rad or m ([joints.fixed])
    joints_fixed: dict[str, float] = field(default_factory=dict)
    # /joint_states effort in N m: "link" (link-side joint torque), "motor" (rotor inertia and
    # friction in it), "off" (not used)
    joint_effort: str = "link"
    # noise: 1-sigma per F/T sample (N, N m) and per current sample (A); None = estimate
    noise_force_n: float | None = None
    noise_torque_nm: float | None = None
    noise_current_a: float | None = None
    # alignment: Savitzky-Golay differentiation of q
    derivative_window_s: float = 0.161
    derivative_polyorder: int = 5
    max_joint_gap_s: float = 0.1
    # contacts' onsets and ends are breakpoints of the joint fits (detection on causal fits
    # first); windows there at least derivative_min_half_s, after an end at most growth × the
    # distance to it
    derivative_min_half_s: float = 0.01
    derivative_growth: float = 1.0
    # opt-in for now (issue 14): on by default it broke calibration and cost 4x the pipeline time
    breakpoints: bool = False
    # fit logged q̇ together with q, each weighted by its measured noise (else q̈ from q̇ alone)
    fuse_joint_velocity: bool = False
    # stream time offsets against the F/T stamps (how late, s): "auto" estimates them, a number
    # fixes them ([alignment])
    joint_time_offset_s: float | str = "auto"
    current_time_offset_s: float | str = "auto"
    # offset: robust per-block medians of contact-free residual, interpolated
    offset_window_s: float = 5.0
    # detection: causal, against a local baseline
    detect_window_s: float = 0.002
    baseline_window_s: float = 0.2
    baseline_gap_s: float = 0.01
    false_alarm_per_sample: float = 1e-10
    release_probability: float = 1e-4
    min_duration_s: float = 0.01
    merge_gap_s: float = 0.02
    onset_search_s: float = 0.1
    # localisation
    solver: str = "wls"
    contact_lowpass_hz: float = 50.0
    central_fraction: float = 0.8
    min_force_n: float = 2.0
    # annotated MCAP: /tf at the joint rate, at most this often, Hz
    tf_rate_hz: float = 100.0

    def with_values(self, values: dict[str, Any], *, origin: str = "settings") -> Settings:
        """A copy with `values` applied; ConfigError naming an unknown key or a bad value."""
        known = {f.name: f for f in fields(self)}
        clean: dict[str, Any] = {}
        for key, val in values.items():
            if key not in known:
                raise ConfigError(
                    f"{origin}: unknown setting '{key}' (known: {', '.join(sorted(known))})."
                )
            default = getattr(self, key)
            try:
                if isinstance(default, dict):
                    clean[key] = {str(k): float(v) for k, v in dict(val).items()}
                elif isinstance(default, tuple):
                    clean[key] = tuple(float(v) for v in val)
                    if len(clean[key]) != len(default):
                        raise ValueError(f"needs {len(default)} numbers")
                elif key in ("joint_time_offset_s", "current_time_offset_s"):
                    if isinstance(val, str):
                        if val != "auto":
                            raise ValueError('must be "auto" or a number of seconds')
                        clean[key] = val
                    elif isinstance(val, bool) or not np.isfinite(float(val)):
                        raise ValueError('must be "auto" or a number of seconds')
                    else:
                        clean[key] = float(val)
                elif key == "wrench_sign":
                    if isinstance(val, bool) or float(val) not in (1.0, -1.0):
                        raise ValueError("must be 1 or -1")
                    clean[key] = float(val)
                elif key == "solver":
                    if val not in ("wls", "paper"):
                        raise ValueError("must be 'wls' or 'paper'")
                    clean[key] = str(val)
                elif key == "joint_effort":
                    if val not in ("link", "motor", "off"):
                        raise ValueError("must be 'link', 'motor' or 'off'")
                    clean[key] = str(val)
                elif isinstance(default, int) and not isinstance(default, bool):
                    clean[key] = int(val)
                elif default is None or isinstance(default, float):
                    clean[key] = None if val is None else float(val)
                else:
                    clean[key] = val
            except (TypeError, ValueError) as err:
                raise ConfigError(
                    f"{origin}: setting '{key}' = {val!r} is invalid: {err}."
                ) from None
        return replace(self, **clean)
