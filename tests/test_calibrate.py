"""Calibration on simulated logs whose true masses and centres of mass differ from the URDF:
residuals before and after on held-out motion, localisation with the calibrated arm, the file and
its URDF check, auto-calibration, and `cs calibrate`."""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pytest

from collision_sensing.app.evaluate import evaluate
from collision_sensing.core.calibration import (
    auto_calibrate,
    auto_calibrate_message,
    calibrate,
    model_sha256,
    prepare,
)
from collision_sensing.core.dynamics import sensor_wrench
from collision_sensing.core.model import build_arm
from collision_sensing.core.pipeline import run
from collision_sensing.core.regressor import N_PARAM, Segment, identify, pi_from_arm
from collision_sensing.core.settings import Settings
from collision_sensing.core.urdf import load_urdf
from collision_sensing.errors import ConfigError
from collision_sensing.io.calibration import load_calibration, read_calibration, write_calibration
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim import simulate

SENSOR = "ft_sensor"
#: The simulator's F/T noise (sim.sensors.SensorModel defaults), 1-sigma per axis.
NOISE = np.array([0.05] * 3 + [0.002] * 3)
FLANGE_KG = 0.5


def perturbed_urdf(text: str, rng: np.random.Generator) -> str:
    """The "true" robot: every link's mass (and inertia with it) off by 10-20 %, its centre of
    mass moved by 10-20 % of its distance from the link origin, plus a 0.5 kg flange the URDF
    lacks, fixed to link1 off its axis (on the axis its weight would be a pure offset)."""
    root = ET.fromstring(text)
    for link in root.findall("link"):
        inert = link.find("inertial")
        if inert is None:
            continue
        f = float(1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.2))
        mass = inert.find("mass")
        mass.set("value", repr(float(mass.get("value")) * f))
        tensor = inert.find("inertia")
        for k in tensor.attrib:
            tensor.set(k, repr(float(tensor.get(k)) * f))
        origin = inert.find("origin")
        xyz = np.array([float(v) for v in origin.get("xyz").split()])
        d = rng.normal(size=3)
        xyz = xyz + d / np.linalg.norm(d) * rng.uniform(0.1, 0.2) * np.linalg.norm(xyz)
        origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
    flange = ET.SubElement(root, "link", {"name": "flange"})
    inert = ET.SubElement(flange, "inertial")
    ET.SubElement(inert, "origin", {"xyz": "0.03 0.02 0.1", "rpy": "0 0 0"})
    ET.SubElement(inert, "mass", {"value": repr(FLANGE_KG)})
    tensor = {"ixx": "2e-4", "ixy": "0", "ixz": "0", "iyy": "2e-4", "iyz": "0", "izz": "2e-4"}
    ET.SubElement(inert, "inertia", tensor)
    joint = ET.SubElement(root, "joint", {"name": "flange_joint", "type": "fixed"})
    ET.SubElement(joint, "parent", {"link": "link1"})
    ET.SubElement(joint, "child", {"link": "flange"})
    ET.SubElement(joint, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
    return ET.tostring(root, encoding="unicode")


def _arm(text: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_arm(load_urdf(text), SENSOR)


@pytest.fixture(scope="module")
def world():
    """Nominal and true arms, the 60 s contact-free calibration log and its calibration."""
    nominal = builtin_urdf("paper-arm")
    true = perturbed_urdf(nominal, np.random.default_rng(3))
    arm, true_arm = _arm(nominal), _arm(true)
    sim = simulate("no-collision", urdf=true, sensor_link=SENSOR, seed=1, duration_s=60.0,
                   control="kinematic")  # fmt: skip
    cal = calibrate([sim.recording], arm, Settings())
    return {"nominal": nominal, "true": true, "arm": arm, "true_arm": true_arm, "sim": sim,
            "cal": cal}  # fmt: skip


def _residual_rms(rec, arm) -> np.ndarray:
    """Per-axis RMS (6,) of the contact-free residual with `arm`, a constant offset removed."""
    al = prepare(rec, arm, Settings()).aligned
    r = (al.wrench - sensor_wrench(arm, al.q, al.qd, al.qdd))[al.valid]
    r -= np.median(r, axis=0)
    out: np.ndarray = np.sqrt((r**2).mean(axis=0))
    return out


def test_the_true_robot_differs_as_specified(world):
    arm, true_arm = world["arm"], world["true_arm"]
    links = true_arm.body_mass - np.array([0.0, FLANGE_KG, 0.0, 0.0])  # flange on link1
    off = np.abs(links / arm.body_mass - 1.0)
    assert np.all((off >= 0.1 - 1e-9) & (off <= 0.2 + 1e-9))
    moved = np.linalg.norm(true_arm.body_com - arm.body_com, axis=1)
    assert np.all(moved[[0, 2, 3]] >= 0.05 * np.linalg.norm(arm.body_com[[0, 2, 3]], axis=1))


def test_calibration_brings_held_out_residual_to_the_noise(world):
    cal, arm, true_arm = world["cal"], world["arm"], world["true_arm"]
    held = simulate("no-collision", urdf=world["true"], sensor_link=SENSOR, seed=2,
                    duration_s=20.0, control="kinematic").recording  # fmt: skip
    before = _residual_rms(held, arm) / NOISE
    after = _residual_rms(held, cal.apply(arm)) / NOISE
    exact = _residual_rms(held, true_arm) / NOISE
    print("held-out residual / noise: URDF", before.round(2), "calibrated", after.round(2),
          "exact", exact.round(2))  # fmt: skip
    assert before.max() > 10.0  # many times the noise before
    assert np.all(after <= 1.5)
    # In the fitted data too, as the calibration reports it.
    assert np.all(cal.residual_rms_after / NOISE <= 1.5)
    assert np.max(cal.residual_rms_before / NOISE) > 10.0
    assert cal.excites_enough and cal.n_identified == cal.n_structural
    assert cal.consistent.all()


def test_identified_parameters_match_the_true_robot(world):
    cal, true_arm = world["cal"], world["true_arm"]
    pi_true = pi_from_arm(true_arm)
    ident = np.array(cal.status()) == "identified"
    assert ident.sum() >= 8
    # Within 3 sigma, give or take the ~1 % by which q̈ smoothed over 0.5 s underestimates the
    # accelerations (a bias, so outside the reported uncertainty; the held-out residual shows it
    # is immaterial).
    err = np.abs(cal.pi - pi_true)[ident]
    z = (cal.pi - pi_true)[ident] / cal.pi_std[ident]
    print("identified parameters: (estimate - truth) / sigma =", z.round(2))
    assert np.all(err <= 3 * cal.pi_std[ident] + 0.015 * np.abs(pi_true[ident]))
    assert np.median(np.abs(z)) < 2.0
    # The flange's first moment on link1 (about its vertical axis) is recovered.
    link1 = slice(N_PARAM, 2 * N_PARAM)
    assert cal.pi[link1][1] == pytest.approx(pi_true[link1][1], rel=0.02)


def test_localisation_with_the_calibrated_arm_is_as_good_as_with_the_exact_model(world):
    mv = simulate("moving", urdf=world["true"], sensor_link=SENSOR, seed=5, duration_s=12.0,
                  control="kinematic")  # fmt: skip
    truth = [te.event for te in mv.truth]
    s = Settings(torque_constants=mv.torque_constants)
    # --auto-calibrate: fitted on this log's own contact-free samples (its contacts left out).
    auto_arm, auto = auto_calibrate(mv.recording, world["arm"], s)
    assert auto.excites_enough and "contact(s) left out" in " ".join(auto.notes)
    out = {}
    arms = {"exact": world["true_arm"], "calibrated": world["cal"].apply(world["arm"]),
            "auto": auto_arm, "urdf": world["arm"]}  # fmt: skip
    for name, arm in arms.items():
        ev = evaluate(run(mv.recording, arm, s).events, truth)
        assert len(ev.matches) == len(truth) and not ev.invented
        out[name] = (
            np.median([m.position_mm for m in ev.matches]),
            np.median([m.direction_deg for m in ev.matches]),
            sum(m.link_correct for m in ev.matches),
        )
    print("median position mm, direction deg, links right:", out)
    assert out["calibrated"][0] <= 1.5 * out["exact"][0]
    assert out["calibrated"][1] <= 1.5 * out["exact"][1]
    assert out["calibrated"][2] == out["exact"][2] == len(truth)
    assert out["auto"][0] <= 1.5 * out["exact"][0] and out["auto"][2] == len(truth)
    assert out["urdf"][0] > 1.5 * out["exact"][0]  # the test can tell a wrong model


def test_file_round_trip_and_refusal_for_another_urdf(world, tmp_path):
    cal, arm = world["cal"], world["arm"]
    path = tmp_path / "calib.toml"
    write_calibration(path, cal)
    back = read_calibration(path)
    np.testing.assert_array_equal(back.pi, cal.pi)
    np.testing.assert_array_equal(back.pi_std, cal.pi_std)
    assert back.model_sha256 == model_sha256(arm.model) and back.status() == cal.status()
    loaded = load_calibration(path, arm)
    np.testing.assert_allclose(pi_from_arm(loaded), cal.pi, rtol=1e-12, atol=1e-15)
    # Comments and formatting do not make another robot...
    text = world["nominal"].replace("<robot", "<!-- reformatted -->\n<robot", 1)
    load_calibration(path, _arm(text))
    # ... another mass does.
    other = world["nominal"].replace('<mass value="2.71433605"/>', '<mass value="2.8"/>')
    with pytest.raises(ConfigError, match=r"another robot model.*recalibrate"):
        load_calibration(path, _arm(other))
    with pytest.raises(ConfigError, match="another robot model"):
        load_calibration(path, _arm(world["true"]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        on_link0 = build_arm(load_urdf(world["nominal"]), "link0")  # same URDF, another sensor
    with pytest.raises(ConfigError, match="made for the sensor link 'ft_sensor'"):
        load_calibration(path, on_link0)
    bad = tmp_path / "bad.toml"
    bad.write_text('format = 1\nmodel_sha256 = "x"\n')
    with pytest.raises(ConfigError, match=r"bad\.toml: not a cs calibration file"):
        read_calibration(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        read_calibration(tmp_path / "missing.toml")


def test_auto_calibrate_says_when_the_log_does_not_excite_enough(world):
    from collision_sensing.sim.scenarios import T0_NS, Scenario
    from collision_sensing.sim.simulate import run_scenario
    from collision_sensing.sim.trajectory import still

    arm = world["arm"]
    true_arm = world["true_arm"]
    from collision_sensing.sim.control import ControlSettings

    scen = Scenario(
        "static", "still, no contact", 10.0, T0_NS, still(np.array([0.5, -0.4, 0.7])), (),
        control=ControlSettings(mode="kinematic"),
    )  # fmt: skip
    rec = run_scenario(scen, true_arm, world["true"], np.random.default_rng(0)).recording
    out, cal = auto_calibrate(rec, arm)
    assert out is arm and not cal.excites_enough and cal.n_identified == 0
    assert "not auto-calibrated" in auto_calibrate_message(cal)
    assert set(cal.status()) == {"not identified"}
    # A log that moves every joint does.
    out, cal = auto_calibrate(world["sim"].recording, arm)
    assert out is not arm and cal.excites_enough
    assert auto_calibrate_message(cal).startswith("auto-calibrated")


def test_cs_calibrate_cli(world, tmp_path):
    from typer.testing import CliRunner

    from collision_sensing.cli.app import app
    from collision_sensing.sim import write_simulation

    sim = simulate("no-collision", urdf=world["true"], sensor_link=SENSOR, seed=4, duration_s=20.0,
                   control="kinematic")  # fmt: skip
    # The log carries the *true* URDF; the user calibrates the built-in nominal model.
    sim = replace(sim, recording=replace(sim.recording, urdf=None))
    log, _, _ = write_simulation(sim, tmp_path / "free.mcap")
    out = tmp_path / "calib.toml"
    res = CliRunner().invoke(
        app, ["calibrate", str(log), "-o", str(out), "--robot", "paper-arm"],
        env={"COLUMNS": "160"}, catch_exceptions=False,
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "Inertial parameters of 'paper_arm'" in res.output
    assert "identified" in res.output and "Contact-free residual RMS" in res.output
    # The count from an independent derivation: the rank of Pinocchio's base-wrench regressor
    # beside a sensor offset (3 moving bodies x 10 parameters, 19 combinations seen).
    from .pin_reference import base_wrench_rank

    n_base = base_wrench_rank(world["true"], SENSOR)
    assert n_base == 19
    assert f"{n_base} of {n_base} identifiable combinations" in res.output
    assert f"wrote {out}" in res.output
    cal = read_calibration(out)
    assert np.all(cal.residual_rms_after / NOISE <= 1.5)
    assert np.max(cal.residual_rms_before / NOISE) > 10.0
    load_calibration(out, world["arm"])
    assert "link0" not in res.output.split("Contact-free")[0]  # nothing of it moved: not shown
    bad = CliRunner().invoke(app, ["calibrate", str(log), "-o", str(out), "--show", "some"])
    assert bad.exit_code == 2
    # A log that is not there: one line, exit 1 (through the app's error edge).
    from collision_sensing.cli.app import main

    with pytest.raises(SystemExit) as exc:
        main(["calibrate", str(tmp_path / "none.mcap"), "-o", str(out), "--robot", "paper-arm"])
    assert exc.value.code == 1


def test_a_contact_in_a_calibration_log_moves_the_parameters_less_than_their_uncertainty(world):
    from collision_sensing.core.dynamics import contact_wrench
    from collision_sensing.core.kinematics import forward_kinematics

    sim = simulate("no-collision", urdf=world["true"], sensor_link=SENSOR, seed=6, duration_s=20.0,
                   control="kinematic")  # fmt: skip
    rec = sim.recording
    t = (rec.ft_t_ns - rec.ft_t_ns[0]) * 1e-9
    # 80 N on link3's surface, 30 ms ramps and a 0.2 s hold at 10 s, where the true arm is then.
    size = np.interp(t, [10.0, 10.03, 10.23, 10.26], [0.0, 80.0, 80.0, 0.0])
    true_arm = world["true_arm"]
    poses = forward_kinematics(true_arm, sim.q)
    i3 = true_arm.link_index("link3")
    point = poses.R[:, i3] @ np.array([0.1, 0.0, 0.04]) + poses.p[:, i3]
    force = poses.R[:, i3] @ np.array([0.3, 0.2, -1.0]) / np.sqrt(1.13) * size[:, None]
    hit = replace(rec, wrench=rec.wrench + contact_wrench(point, force))
    ref = calibrate([rec], world["arm"])
    fit = calibrate([hit], world["arm"])
    assert "1 detected contact(s) left out of the fit" in fit.notes
    moved = ref.share_unidentified < 0.99
    shift = np.abs(fit.pi - ref.pi)[moved] / ref.pi_std[moved]
    print("contact in the log: largest parameter shift / sigma", shift.max().round(3))
    assert shift.max() < 1.0

    # Nor with detection left out, the robust weights alone keeping the contact out; plain least
    # squares moves by many sigmas.
    def fit_all(r, robust):
        p = prepare(r, world["arm"], Settings())
        use = np.ones(p.aligned.t_ns.size, dtype=bool)
        al = p.aligned
        return identify(world["arm"], [Segment(al.q, al.qd, al.qdd, al.wrench, use & al.valid)],
                        robust=robust)  # fmt: skip

    a, b = fit_all(rec, True), fit_all(hit, True)
    assert (np.abs(b.pi - a.pi)[moved] / a.pi_std[moved]).max() < 1.0
    a, b = fit_all(rec, False), fit_all(hit, False)
    assert (np.abs(b.pi - a.pi)[moved] / a.pi_std[moved]).max() > 5.0


def test_the_determined_combinations_are_the_base_parameters(world):
    cal, true_arm = world["cal"], world["true_arm"]
    ident = cal.identification
    Vi = ident.directions[:, ident.identified]

    def outside(c):  # share of a functional of π (physical coefficients) the data do not see
        a = c * ident.prior_std
        return np.linalg.norm(a - Vi @ (Vi.T @ a)) / np.linalg.norm(a)

    def functional(**terms):
        c = np.zeros(ident.pi.size)
        for key, coef in terms.items():
            body, par = key.split("_")
            c[N_PARAM * int(body) + ("m", "mcx", "mcy", "mcz").index(par)] = coef
        return c

    # link3 hangs 0.2 m out along link2's x: its mass moves with link2 like a point mass there, so
    # only link2.mcx + 0.2 link3.m is seen, not link3.m alone (body 2 is link2, body 3 link3).
    base = functional(**{"2_mcx": 1.0, "3_m": 0.2})
    assert outside(base) < 1e-6
    assert outside(functional(**{"3_m": 1.0})) > 0.1
    assert outside(functional(**{"1_m": 1.0})) > 0.99  # link1 turns about the vertical
    assert outside(functional(**{"3_mcx": 1.0})) < 1e-6
    truth = base @ pi_from_arm(true_arm)
    est, std = base @ cal.pi, np.sqrt(base @ ident.pi_cov @ base)
    assert abs(est - truth) <= 3 * std + 0.01 * abs(truth)
    # The text form says the same, written on the proximal parameter.
    assert len(cal.combinations) == cal.n_identified
    assert any(c.startswith("link2.mcx + 0.2 link3.m = ") for c in cal.combinations)
    assert not any("link0." in c for c in cal.combinations)  # fixed on the sensor: an offset


def test_a_six_joint_arm_calibrates_to_the_exact_model():
    from .fixtures import UR5, erd_urdf
    from .mesh_robots import erd_share

    nominal = erd_urdf(UR5).read_text()
    pkg = (str(erd_share()),)  # the UR5's collision meshes (package://example-robot-data)
    # Every link's mass and inertia 10-20 % off, every CoM 15 % further out plus 1 cm per axis.
    root = ET.fromstring(nominal)
    rng = np.random.default_rng(1)
    for link in root.findall("link"):
        inert = link.find("inertial")
        if inert is None:
            continue
        f = float(1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.2))
        mass = inert.find("mass")
        mass.set("value", repr(float(mass.get("value")) * f))
        tensor = inert.find("inertia")
        for k in tensor.attrib:
            tensor.set(k, repr(float(tensor.get(k)) * f))
        origin = inert.find("origin")
        xyz = np.array([float(v) for v in origin.get("xyz").split()]) * 1.15 + 0.01
        origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
    true = ET.tostring(root, encoding="unicode")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm, true_arm = build_arm(load_urdf(nominal), "world"), build_arm(load_urdf(true), "world")
    assert arm.n_joints == 6
    sim = simulate("no-collision", urdf=true, sensor_link="world", package_paths=pkg, seed=1,
                   duration_s=60.0, control="kinematic")  # fmt: skip
    cal = calibrate([sim.recording], arm)
    assert cal.consistent.all()
    held = simulate("no-collision", urdf=true, sensor_link="world", package_paths=pkg, seed=2,
                    duration_s=10.0, control="kinematic")  # fmt: skip
    before = _residual_rms(held.recording, arm) / NOISE
    after = _residual_rms(held.recording, cal.apply(arm)) / NOISE
    exact = _residual_rms(held.recording, true_arm) / NOISE
    print("UR5 held-out residual / noise: URDF", before.round(2), "calibrated", after.round(2),
          "exact", exact.round(2))  # fmt: skip
    # With this arm's inertias, q̈ noise keeps even the exact model above the F/T noise in two
    # torque axes: the calibrated model must reach the exact model's level.
    assert np.all(after <= 1.1 * exact + 0.1)
    assert np.max(before / exact) > 50.0
