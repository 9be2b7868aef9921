"""How the simulated arm is driven: the controller in the loop and the drive train's physics.

`ControlSettings` is a scenario setting: the mode ("servo": a stiff computed-torque position servo
like a UR's; "impedance": joint impedance with gravity and Coriolis compensation like a Franka's;
"kinematic": the arm follows its trajectory whatever the contacts do, the simulator's old mode), the
gains, and the drive train: reflected rotor inertia, joint friction (Coulomb + viscous +
position-dependent ripple), encoder noise in the controller's feedback, and which torque the
`/joint_states` effort reports. Values left None take the robot's defaults (`ROBOT_DEFAULTS`, by
URDF robot name) or generic ones. `resolve` turns them into per-joint arrays for an arm.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..core.model import Arm
from ..core.types import Array

#: Controller modes.
MODES: tuple[str, ...] = ("servo", "impedance", "kinematic")
#: Which torque `/joint_states` effort reports.
EFFORT_SIDES: tuple[str, ...] = ("link", "motor")

#: Per-robot drive-train defaults (URDF robot name -> field -> per-joint values). rotor_inertia:
#: reflected (gear² × rotor), kg m²; coulomb N m, viscous N m s/rad; stiffness N m/rad, damping
#: N m s/rad (impedance mode). Sizes are typical of each arm class, not measured values.
ROBOT_DEFAULTS: dict[str, dict[str, tuple[float, ...]]] = {
    "paper_arm": {
        "rotor_inertia": (0.04, 0.04, 0.02),
        "coulomb": (0.3, 0.3, 0.2),
        "viscous": (0.1, 0.1, 0.05),
        # Its links are light (joint inertias 0.02-0.5 kg m²): gains scaled so that the 1 kHz
        # zero-order hold stays well inside stability (D·T/M << 2).
        "stiffness": (60.0, 60.0, 30.0),
        "damping": (4.0, 4.0, 2.0),
    },
    "ur5e_like": {
        "rotor_inertia": (0.8, 0.8, 0.5, 0.1, 0.1, 0.1),
        "coulomb": (3.0, 3.0, 2.0, 0.8, 0.8, 0.8),
        "viscous": (1.5, 1.5, 1.0, 0.3, 0.3, 0.3),
        "stiffness": (600.0, 600.0, 600.0, 150.0, 100.0, 50.0),
        "damping": (50.0, 50.0, 40.0, 15.0, 10.0, 5.0),
    },
    "panda": {
        "rotor_inertia": (0.3, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1),
        "coulomb": (0.8, 0.8, 0.6, 0.6, 0.4, 0.3, 0.2),
        "viscous": (0.5, 0.5, 0.4, 0.4, 0.2, 0.2, 0.1),
        # libfranka's joint impedance example.
        "stiffness": (600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0),
        "damping": (50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0),
    },
}
#: Defaults for other robots, per joint.
GENERIC: dict[str, float] = {
    "rotor_inertia": 0.05,
    "coulomb": 0.3,
    "viscous": 0.1,
    "stiffness": 100.0,
    "damping": 6.0,
}


@dataclass(frozen=True)
class ControlSettings:
    """The controller and drive train of a simulated arm (see the module docstring).

    Per-joint fields take a tuple (one value per joint), a single number for every joint, or None
    for the robot's default. bandwidth_rad_s: the servo's closed-loop natural frequency (critically
    damped: Kp = ω², Kd = 2ω on the model-decoupled error). friction_compensation: the fraction of
    the friction model the controller feeds forward (from the desired velocity). friction_scale
    multiplies the Coulomb and viscous terms. ripple_nm (default: ripple_fraction × Coulomb),
    ripple_cycles: a torque ripple A·sin(cycles·q + phase) per joint (cogging-like, position
    dependent). stribeck_rad_s: the Coulomb term is Fc·tanh(q̇ / stribeck_rad_s). The controller
    reads q and q̇ with Gaussian noise of feedback_*_sigma: a servo reads the motor-side encoder,
    whose noise referred to the joint is the gear ratio times finer than the logged joint
    position's (2e-5 rad); that noise moves the arm (the servo's q̈ jitter is about
    ω²·σ_q ⊕ 2ω·σ_q̇, 0.005 rad/s² rms at these defaults, 0.08 rad/s² with 2e-5 rad and
    2e-4 rad/s, which the F/T then feels as 0.2-0.3 N rms on a UR5- or Panda-sized arm).
    effort: "link" (a joint torque sensor's torque: motor torque minus rotor inertia and friction)
    or "motor"; effort_sigma_nm its noise. controller_hz: the zero-order-hold rate; substeps: RK4
    steps per controller period.
    """

    mode: str = "servo"
    bandwidth_rad_s: float = 60.0
    stiffness: tuple[float, ...] | float | None = None
    damping: tuple[float, ...] | float | None = None
    rotor_inertia: tuple[float, ...] | float | None = None
    coulomb: tuple[float, ...] | float | None = None
    viscous: tuple[float, ...] | float | None = None
    friction_scale: float = 1.0
    ripple_fraction: float = 0.1
    ripple_nm: tuple[float, ...] | float | None = None
    ripple_cycles: float = 6.0
    stribeck_rad_s: float = 0.03
    friction_compensation: float = 0.5
    feedback_position_sigma_rad: float = 1e-6
    feedback_velocity_sigma_rad_s: float = 2e-5
    effort: str = "link"
    effort_sigma_nm: float = 0.01
    controller_hz: float = 1000.0
    substeps: int = 2

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(
                f"unknown control mode '{self.mode}'; choose one of {', '.join(MODES)}"
            )
        if self.effort not in EFFORT_SIDES:
            raise ValueError(
                f"effort must be one of {', '.join(EFFORT_SIDES)}, not '{self.effort}'"
            )
        if self.substeps < 1 or self.controller_hz <= 0:
            raise ValueError("substeps must be >= 1 and controller_hz > 0")

    @property
    def closed_loop(self) -> bool:
        """Whether the arm's motion is integrated (servo or impedance), not prescribed."""
        return self.mode != "kinematic"

    @property
    def step_s(self) -> float:
        """Integration step, s."""
        return 1.0 / self.controller_hz / self.substeps

    def with_mode(self, mode: str) -> ControlSettings:
        """The same settings under another controller mode."""
        return replace(self, mode=mode)


@dataclass(frozen=True, eq=False)
class DriveTrain:
    """ControlSettings resolved to per-joint arrays (n,) for one arm."""

    settings: ControlSettings
    rotor_inertia: Array
    coulomb: Array
    viscous: Array
    ripple: Array
    ripple_phase: Array
    stiffness: Array
    damping: Array

    def friction(self, q: Array, qd: Array) -> Array:
        """Motor-side friction torque (..., n) N m at joint values and speeds (..., n); it opposes
        the motion (subtract it from the motor torque)."""
        s = self.settings
        return np.asarray(
            self.coulomb * np.tanh(qd / s.stribeck_rad_s)
            + self.viscous * qd
            + self.ripple * np.sin(s.ripple_cycles * q + self.ripple_phase)
        )


def _per_joint(value: tuple[float, ...] | float | None, key: str, arm: Arm) -> Array:
    n = arm.n_joints
    if value is None:
        robot = ROBOT_DEFAULTS.get(arm.model.name, {})
        if key in robot and len(robot[key]) == n:
            return np.array(robot[key], float)
        return np.full(n, GENERIC[key])
    if np.ndim(value) == 0:
        return np.full(n, float(value))  # type: ignore[arg-type]
    arr = np.asarray(value, float)
    if arr.shape != (n,):
        raise ValueError(f"{key}: {arr.shape[0]} values for {n} joints")
    return arr


def resolve(settings: ControlSettings, arm: Arm) -> DriveTrain:
    """Per-joint drive-train arrays of `settings` for `arm` (robot defaults where None)."""
    n = arm.n_joints
    k = settings.friction_scale
    coulomb = k * _per_joint(settings.coulomb, "coulomb", arm)
    if settings.ripple_nm is None:
        ripple = settings.ripple_fraction * coulomb
    else:
        ripple = _per_joint(settings.ripple_nm, "ripple", arm)
    # A fixed phase per joint (golden-angle spaced): the ripple is a property of the drive.
    phase = np.mod(np.arange(n) * 2.399963, 2 * np.pi)
    return DriveTrain(
        settings,
        rotor_inertia=_per_joint(settings.rotor_inertia, "rotor_inertia", arm),
        coulomb=coulomb,
        viscous=k * _per_joint(settings.viscous, "viscous", arm),
        ripple=ripple,
        ripple_phase=phase,
        stiffness=_per_joint(settings.stiffness, "stiffness", arm),
        damping=_per_joint(settings.damping, "damping", arm),
    )
