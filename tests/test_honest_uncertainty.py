"""Issue 19, honest uncertainty: the events' sigmas include the model error the log itself
reveals (the contact-free residual, around each event and over the log), and a log whose
residual is many times the sensor noise gets one warning naming cause and remedy.

Truth from the simulator: the "true" robot's masses 10-20 % off the URDF the pipeline is given
(tests/test_calibrate.perturbed_urdf), kinematic and closed-loop (servo) logs.

Measured on 4 seeds each (issue 19 report): the share of position errors within 2 sigma was, on
the model-error log, 100 % before and after; on a closed-loop servo log with the model error and
the reaction-aware fits (issue 14) 96 %; on a clean log the median sigma went 0.052 -> 0.072 mm
(errors 0.038 mm). With the default fits a closed-loop log stays at 62-67 %: its large errors
(7-50 mm on a few contacts) come from the joint fits smearing the arm's reaction inside the
contact, which no contact-free residual shows; see the xfail below.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from collision_sensing.app.evaluate import evaluate
from collision_sensing.core.model import build_arm
from collision_sensing.core.pipeline import RESIDUAL_WARN_RATIO, run
from collision_sensing.core.settings import Settings
from collision_sensing.core.urdf import load_urdf
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import simulate

from .test_calibrate import SENSOR, perturbed_urdf

NOMINAL = builtin_urdf("paper-arm")


def _arm():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_arm(load_urdf(NOMINAL), SENSOR)


def _runs(control: str, model_error: bool, seeds: range, reaction_aware: bool = False):
    """Per seed: (position errors mm, point_std_mm, the notes)."""
    arm = _arm()
    out = []
    for sd in seeds:
        true = perturbed_urdf(NOMINAL, np.random.default_rng(100 + sd)) if model_error else NOMINAL
        sim = simulate("moving", urdf=true, sensor_link=SENSOR, seed=sd, control=control)
        s = Settings(torque_constants=sim.torque_constants, breakpoints=reaction_aware,
                     fuse_joint_velocity=reaction_aware)  # fmt: skip
        res = run(sim.recording, arm, s)
        ev = evaluate(res.events, [t.event for t in sim.truth])
        assert len(ev.matches) == len(sim.truth) and not ev.invented
        err = np.array([m.position_mm for m in ev.matches])
        sig = np.array([m.found.point_std_mm for m in ev.matches])
        out.append((err, sig, res.notes))
    return out


def _coverage(runs) -> float:
    err = np.concatenate([r[0] for r in runs])
    sig = np.concatenate([r[1] for r in runs])
    return float(np.mean(err <= 2.0 * sig))


def _warnings(notes) -> list[str]:
    return [n for n in notes if n.startswith(("model error:", "wrench sign:"))]


def test_model_error_log_sigmas_cover_and_one_warning_names_cause_and_remedy():
    runs = _runs("kinematic", True, range(2))
    cover = _coverage(runs)
    print(f"model-error log: {cover:.0%} of position errors within 2 sigma")
    assert cover >= 0.8
    for _, _, notes in runs:
        w = _warnings(notes)
        assert len(w) == 1, notes
        assert "the contact-free residual is" in w[0] and "x the sensor noise" in w[0]
        ratio = float(w[0].split("residual is ")[1].split("x")[0])
        assert ratio >= RESIDUAL_WARN_RATIO
        assert "cs calibrate" in w[0] and "URDF" in w[0] and "--wrench-sign" in w[0]


def test_closed_loop_log_with_model_error_covers_with_the_reaction_aware_fits():
    runs = _runs("servo", True, range(2), reaction_aware=True)
    cover = _coverage(runs)
    print(f"closed-loop log with model error, reaction-aware fits: {cover:.0%} within 2 sigma")
    assert cover >= 0.8
    assert all(len(_warnings(notes)) == 1 for _, _, notes in runs)


@pytest.mark.xfail(
    strict=True,
    reason="issue 19 not met with the default fits: a closed-loop arm's reaction is smeared by "
    "the joint fits inside the contact, which the contact-free residual does not reveal "
    "(62-67 % within 2 sigma measured); the reaction-aware fits (opt-in, issue 14) reach 92-96 %",
)
def test_closed_loop_log_covers_with_the_default_fits():
    assert _coverage(_runs("servo", False, range(2))) >= 0.8


def test_clean_log_no_warning_and_sigmas_not_inflated_much():
    runs = _runs("kinematic", False, range(2))
    err = np.concatenate([r[0] for r in runs])
    sig = np.concatenate([r[1] for r in runs])
    print(f"clean log: median error {np.median(err):.3f} mm, median sigma {np.median(sig):.3f} mm")
    assert _coverage(runs) >= 0.9
    # honest, not padded: the errors are still a fair share of the sigmas (ratio ~0.5 measured)
    assert np.median(err / sig) > 0.25
    assert all(not _warnings(notes) for _, _, notes in runs)
