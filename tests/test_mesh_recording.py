"""A recording of the UR5 (example-robot-data, STL collision meshes, an F/T link under its base)
whose /robot_description holds the original package:// URIs: `cs localize` works with
--package-path alone, and without it exits 1 naming the URI and the flag.

The log is made here from the model (static pose, gravity from core.dynamics, two pushes on mesh
points whose line of action meets only their own link, sensor noise), not by the simulator.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.core.dynamics import gravity_wrench
from collision_sensing.core.kinematics import forward_kinematics
from collision_sensing.core.surfaces import arm_surfaces, line_hits, sample_surface
from collision_sensing.io.logwrite import write_log

from .cli_run import cs
from .mesh_robots import SENSOR, erd_share, ft_urdf_text
from .test_localize_mesh import mesh_arm

Q = np.array([0.3, -1.1, 1.4, -1.2, -1.5, 0.4])
T0 = 1_700_000_000_000_000_000


def _contacts(arm, rng, links):
    """For each link name, a mesh point and an inward 40 N force whose line meets that link only."""
    surf = arm_surfaces(arm)
    poses = forward_kinematics(arm, Q[None])
    out = []
    for name in links:
        li = arm.link_index(name)
        for _ in range(200):
            _, _, x_l, n_l = sample_surface(surf, 1, rng, links=(li,))
            R, p = poses.R[0, li], poses.p[0, li]
            c, n = R @ x_l[0] + p, R @ n_l[0]
            v = rng.standard_normal(3)
            v -= (v @ n) * n
            d = -np.cos(0.3) * n + np.sin(0.3) * v / np.linalg.norm(v)
            h = line_hits(surf, poses, c[None], d[None])
            hit = np.isfinite(h.lam[0])
            # the line meets this link only, entering it once, at c (λ = 0 with c0 = c)
            if hit.sum() == 1 and hit[li] and h.count[0, li] == 1 and abs(h.lam[0, li]) < 1e-9:
                out.append((li, c, 40.0 * d))
                break
        else:
            raise AssertionError(f"no clean contact found on {name}")
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("rec")
    arm = mesh_arm("ur5", tmp)
    rng = np.random.default_rng(3)
    n = 4000  # 4 s at 1 kHz
    t = T0 + np.arange(n, dtype=np.int64) * 1_000_000
    w = np.repeat(gravity_wrench(arm, Q[None]), n, axis=0)
    truth = []
    for k, (li, c, f) in enumerate(_contacts(arm, rng, ["forearm_link", "upper_arm_link"])):
        sl = slice(1000 + 1500 * k, 1300 + 1500 * k)
        w[sl] += np.concatenate([f, np.cross(c, f)])
        truth.append((arm.link_names[li], c, f))
    w += rng.standard_normal(w.shape) * np.array([0.05] * 3 + [0.002] * 3)
    tj = T0 + np.arange(0, n, 8, dtype=np.int64) * 1_000_000
    log = write_log(
        tmp / "ur5_mesh.mcap",
        "mcap",
        ft_t_ns=t,
        wrench=w,
        ft_frame=SENSOR,
        joint_t_ns=tj,
        joint_names=arm.joint_names,
        joint_position=np.repeat(Q[None], tj.size, axis=0),
        urdf=ft_urdf_text("ur5"),
    )
    np.save(tmp / "truth.npy", np.array([np.concatenate([c, f]) for _, c, f in truth]))
    (tmp / "links.txt").write_text("\n".join(name for name, _, _ in truth))
    return log


def test_package_path_alone(recording: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    assert "package://example-robot-data/" in ft_urdf_text("ur5")
    out = tmp_path / "events.csv"
    code, stdout, err = cs(
        "localize",
        str(recording),
        "--package-path",
        str(erd_share()),
        "--csv",
        str(out),
        "--no-mcap",
        "-q",
    )
    assert code == 0, err
    rows = list(csv.DictReader(out.open()))
    truth = np.load(recording.parent / "truth.npy")
    links = (recording.parent / "links.txt").read_text().split("\n")
    assert [r["link"] for r in rows] == links
    for r, tr in zip(rows, truth, strict=True):
        pt = np.array([float(r[f"point_{a}"]) for a in "xyz"])
        fo = np.array([float(r[f"force_{a}"]) for a in "xyz"])
        assert np.linalg.norm(pt - tr[:3]) < 2e-3
        assert np.linalg.norm(fo - tr[3:]) < 1.0


def test_without_package_path_exit_1_naming_the_uri(recording: Path, monkeypatch) -> None:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    code, _, err = cs("localize", str(recording), "--no-mcap", "-q")
    assert code == 1
    assert "mesh 'package://example-robot-data/robots/ur_description/meshes/ur5/collision/" in err
    assert "--package-path DIR" in err and "Traceback" not in err


def test_event_png_draws_the_meshes(recording: Path, tmp_path: Path) -> None:
    from collision_sensing.app.plots import MAX_DRAWN_TRIANGLES, decimate

    plots = tmp_path / "plots"
    code, _, err = cs("localize", str(recording), "--package-path", str(erd_share()),
                      "--no-mcap", "-q", "--plots", str(plots))  # fmt: skip
    assert code == 0, err
    pngs = sorted(plots.glob("*.event*.png"))
    assert len(pngs) == 2 and all(p.stat().st_size > 20_000 for p in pngs)
    arm = mesh_arm("ur5", tmp_path)
    mesh = next(p.mesh for p in arm.model.links["upper_arm_link"].collisions if p.mesh is not None)
    tri = decimate(mesh.vertices, mesh.faces, 100)
    assert tri.shape == (100, 3, 3)
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    all_tri = mesh.vertices[mesh.faces]
    all_area = np.linalg.norm(
        np.cross(all_tri[:, 1] - all_tri[:, 0], all_tri[:, 2] - all_tri[:, 0]), axis=1
    )
    assert area.min() >= np.sort(all_area)[-100] - 1e-15
    assert mesh.n_triangles > 100 and MAX_DRAWN_TRIANGLES >= 1000


def test_info_lists_collision_geometry(recording: Path, monkeypatch) -> None:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    code, out, err = cs("info", str(recording), "--package-path", str(erd_share()))
    assert code == 0, err
    row = next(ln for ln in out.splitlines() if "upper_arm_link" in ln and "mesh" in ln)
    assert "resolved: 1176 triangles" in row
    assert "ee_link" in out and "size 0.01 x 0.01 x 0.01 m" in out
    assert "collision geometry: 8 elements (7 meshes, 0 not resolved)" in out
    code, out, _ = cs("info", str(recording))
    assert code == 0 and "7 meshes, 7 not resolved" in out and "NOT RESOLVED" in out
    code, _, err = cs("info", str(recording), "--check")
    assert code == 1 and "--package-path DIR" in err
