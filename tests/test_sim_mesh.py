"""The simulator on mesh collision geometry: the UR5 (STL) and the Panda (mesh URDF) of
example-robot-data with an F/T link added, their package:// URIs resolved through --package-path;
closed loop (the servo), static and moving, and lines of action entering two links.

Truth: contacts sampled on the mesh triangles (checked here against the closest-point query and the
line-mesh crossings of core/mesh.py); the estimate must find every collision on the right link
within the issue's medians (issue 20, must-show 1), with issue 14's reaction-aware fits set
explicitly as tests/test_reaction.py does.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from collision_sensing.app.evaluate import evaluate
from collision_sensing.core.mesh import closest_points, line_mesh_hits
from collision_sensing.core.pipeline import run
from collision_sensing.core.settings import Settings
from collision_sensing.sim.geometry import link_meshes
from collision_sensing.sim.simulate import simulate

from .cli_run import cs
from .mesh_robots import SENSOR, erd_share, ft_urdf_text

REACTION = {"breakpoints": True, "fuse_joint_velocity": True, "derivative_window_s": 0.321}
NOISE = {"noise_force_n": 0.05, "noise_torque_nm": 0.002}
FIXED_OFFSETS = {"joint_time_offset_s": 0.0, "current_time_offset_s": 0.0}

#: (robot, scenario, seed): 6 s each, four collisions each
CASES = (
    ("ur5", "static", 1),
    ("ur5", "moving", 2),
    ("panda", "static", 3),
    ("panda", "moving", 4),
    ("ur5", "ambiguous", 5),
)


@pytest.fixture(scope="module")
def sims():
    pkg = (str(erd_share()),)
    return {
        (robot, scen): simulate(
            scen,
            urdf=ft_urdf_text(robot),
            sensor_link=SENSOR,
            seed=seed,
            duration_s=6.0,
            package_paths=pkg,
        )
        for robot, scen, seed in CASES
    }


def test_contacts_lie_on_the_meshes_and_enter_first(sims):
    n_mesh = 0
    for sim in sims.values():
        for c in sim.scenario.contacts:
            lm = link_meshes(sim.arm, c.link)
            if lm is None:  # the UR5's ee_link: a 1 cm box primitive
                continue
            n_mesh += 1
            _, tri, dist = closest_points(lm.mesh, c.point_start[None])
            assert dist[0] < 1e-12
            assert c.direction @ c.normal < -np.cos(np.radians(50.0)) + 1e-12
            # the line of action crosses the mesh at the contact, entering; nothing of the link
            # before it along the force
            h = line_mesh_hits(lm.mesh, c.point_start[None], c.direction[None])
            k = int(np.nanargmin(np.abs(h.lam[0])))
            assert abs(h.lam[0, k]) < 1e-9 and h.entry[0, k]
            assert not (h.entry[0] & (h.lam[0] < -1e-7)).any()
    assert n_mesh >= 18


def test_lines_entering_two_links_occur(sims):
    two = [te for sim in sims.values() for te in sim.truth if te.event.candidates]
    assert len(two) >= 3
    assert all(te.event.ambiguous for te in two)


def test_closed_loop_mesh_collisions_found_on_the_right_link(sims):
    """Every collision found, none invented, right link 100 %, medians <= 0.5 mm, 0.3 deg,
    0.5 % (issue 20, must-show 1)."""
    pos, ang, size, n, n_two = [], [], [], 0, 0
    wrong = []
    for (robot, scen), sim in sims.items():
        if scen == "moving":
            assert np.abs(sim.qdd).max() > 1.0  # the arm moves and reacts
        s = Settings().with_values(
            {**NOISE, **REACTION, **FIXED_OFFSETS, "torque_constants": sim.torque_constants}
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run(sim.recording, sim.arm, s)
        ev = evaluate(res.events, [te.event for te in sim.truth])
        assert not ev.missed and not ev.invented, (robot, scen)
        n += len(ev.matches)
        for m in ev.matches:
            n_two += bool(m.truth.candidates)
            if m.truth.link != m.found.link:
                wrong.append((robot, scen, m.truth.link, m.found.link, m.position_mm))
            pos.append(m.position_mm)
            ang.append(m.direction_deg)
            size.append(abs(m.size_pct))
    print(
        f"\nmesh closed loop: {n} collisions ({n_two} lines into two links), wrong link "
        f"{len(wrong)}; medians {np.median(pos):.3f} mm, {np.median(ang):.3f} deg, "
        f"{np.median(size):.3f} %; max {max(pos):.2f} mm, {max(ang):.2f} deg, {max(size):.2f} %"
    )
    assert n >= 20 and n_two >= 3
    assert not wrong, wrong
    assert np.median(pos) <= 0.5, pos
    assert np.median(ang) <= 0.3, ang
    assert np.median(size) <= 0.5, size


def test_cs_simulate_takes_package_path(tmp_path):
    urdf = tmp_path / "ur5_ft.urdf"  # outside the package: only --package-path finds the meshes
    urdf.write_text(ft_urdf_text("ur5"))
    out = tmp_path / "ur5.mcap"
    base = ["simulate", str(out), "--urdf", str(urdf), "--sensor-link", SENSOR, "--duration", "2"]
    code, _, err = cs(*base)
    assert code == 1 and "package://" in err and "--package-path" in err
    assert not out.exists()
    code, stdout, err = cs(*base, "--package-path", str(erd_share()), "--control", "kinematic")
    assert code == 0, err
    assert "1 collision," in stdout
    truth = (tmp_path / "ur5.truth.csv").read_text().splitlines()
    assert len(truth) == 2
