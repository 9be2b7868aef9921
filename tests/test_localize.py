"""Localisation: noise-free recovery on three arms, link disambiguation, honest uncertainty.

Truth is built here without the solver: points drawn on the primitives and checked against their
analytic equations, wrench (p, c × p), joint torques z_kᵀ((c − o_k) × p) from the joint axes.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.app.paper import PAPER_Q, experiment_points, inward_direction, paper_arm
from collision_sensing.core.kinematics import LinkPoses, forward_kinematics, joint_axes
from collision_sensing.core.localize import (
    default_wrench_cov,
    equivalent_sigma,
    line_of_action,
    localize,
    point_in_link,
)
from collision_sensing.core.model import Arm, build_arm
from collision_sensing.core.surfaces import arm_surfaces, line_hits, sample_surface
from collision_sensing.core.urdf import load_urdf
from collision_sensing.errors import LocalizationError

from .fixtures import UR5, erd_urdf

# Three primitives per moving UR5 link (cylinder with caps, sphere, box), overlapping so that the
# union rule matters: (link, [(kind, xyz, rpy, dims)]).
UR5_PRIMS: dict[str, list[tuple[str, str, str, str]]] = {
    "shoulder_link": [
        ("cylinder", "0 0 0", "0 0 0", 'radius="0.06" length="0.15"'),
        ("sphere", "0 0.07 0", "0 0 0", 'radius="0.07"'),
        ("box", "0 0.12 0", "0 0 0", 'size="0.1 0.06 0.08"'),
    ],
    "upper_arm_link": [
        ("cylinder", "0 0 0.2125", "0 0 0", 'radius="0.05" length="0.35"'),
        ("sphere", "0 0 0", "0 0 0", 'radius="0.065"'),
        ("box", "0 -0.06 0.425", "0 0 0", 'size="0.08 0.08 0.1"'),
    ],
    "forearm_link": [
        ("cylinder", "0 0 0.196", "0 0 0", 'radius="0.04" length="0.3"'),
        ("sphere", "0 0 0", "0 0 0", 'radius="0.05"'),
        ("box", "0 0 0.39", "0 0 0", 'size="0.07 0.07 0.08"'),
    ],
    "wrist_1_link": [
        ("cylinder", "0 0.05 0", "1.5708 0 0", 'radius="0.04" length="0.1"'),
        ("sphere", "0 0 0", "0 0 0", 'radius="0.045"'),
        ("box", "0 0.093 0", "0 0 0", 'size="0.06 0.06 0.06"'),
    ],
    "wrist_2_link": [
        ("cylinder", "0 0 0.047", "0 0 0", 'radius="0.04" length="0.09"'),
        ("sphere", "0 0 0.09465", "0 0 0", 'radius="0.045"'),
        ("box", "0 0 0", "0.3 0 0", 'size="0.06 0.06 0.05"'),
    ],
    "wrist_3_link": [
        ("cylinder", "0 0.04 0", "1.5708 0 0", 'radius="0.035" length="0.08"'),
        ("sphere", "0 0.08 0", "0 0 0", 'radius="0.04"'),
        ("box", "0 0.085 0", "0 0.2 0", 'size="0.05 0.03 0.05"'),
    ],
}


def ur5_with_primitives(text: str) -> str:
    """The UR5 URDF with its mesh collisions dropped and three primitives added per moving link."""
    text = re.sub(r"<collision>.*?</collision>", "", text, flags=re.S)
    for link, prims in UR5_PRIMS.items():
        cols = "".join(
            f'<collision><origin xyz="{xyz}" rpy="{rpy}"/><geometry><{kind} {dims}/></geometry>'
            f"</collision>"
            for kind, xyz, rpy, dims in prims
        )
        text = text.replace(f'<link name="{link}">', f'<link name="{link}">{cols}', 1)
    return text


def six_joint_arm() -> Arm:
    path = erd_urdf(UR5)
    return build_arm(
        load_urdf(ur5_with_primitives(path.read_text()), origin=str(path)), "base_link"
    )


BOXES_AND_SPHERES = """<?xml version="1.0"?>
<robot name="blocks">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="a">
    <inertial><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0.1"/><geometry><box size="0.08 0.08 0.2"/></geometry></collision>
    <collision><origin xyz="0 0 0.2"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="b">
    <inertial><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.15 0 0" rpy="0.3 0 0"/>
      <geometry><box size="0.3 0.06 0.05"/></geometry>
    </collision>
    <collision><origin xyz="0.3 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <joint name="j3" type="revolute"><parent link="b"/><child link="c"/>
    <origin xyz="0.3 0 0"/><axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="c">
    <inertial><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.08 0 0"/><geometry><box size="0.16 0.04 0.04"/></geometry></collision>
    <collision><origin xyz="0.17 0 0.02"/><geometry><sphere radius="0.035"/></geometry></collision>
  </link>
</robot>
"""


def blocks_arm() -> Arm:
    return build_arm(load_urdf(BOXES_AND_SPHERES, origin="blocks"), "base")


def true_joint_torques(
    arm: Arm, poses: LinkPoses, c: np.ndarray, p: np.ndarray, link: np.ndarray
) -> np.ndarray:
    """τ_k = z_kᵀ((c − o_k) × p) for the joints on the path to each sample's link, 0 beyond."""
    z, o = joint_axes(arm, poses)
    tau = np.einsum("tki,tki->tk", z, np.cross(c[:, None] - o, p[:, None]))
    mask = np.zeros((c.shape[0], arm.n_joints), dtype=bool)
    for i in np.unique(link):
        mask[np.ix_(link == i, arm.joints_supporting(int(i)))] = True
    return tau * mask


def random_contacts(
    arm: Arm, n: int, seed: int, max_incidence_deg: float = 70.0, q: np.ndarray | None = None
):
    """n random poses, points on the arm's surface and inward forces of 10-200 N, in S."""
    rng = np.random.default_rng(seed)
    surf = arm_surfaces(arm)
    if q is None:
        q = rng.uniform(-math.pi, math.pi, (n, arm.n_joints))
    poses = forward_kinematics(arm, q)
    link, _, x_l, n_l = sample_surface(surf, n, rng)
    t = np.arange(n)
    c = np.einsum("tij,tj->ti", poses.R[t, link], x_l) + poses.p[t, link]
    nrm = np.einsum("tij,tj->ti", poses.R[t, link], n_l)
    v = rng.standard_normal((n, 3))
    v -= (v * nrm).sum(1, keepdims=True) * nrm
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    ang = np.radians(rng.uniform(0.0, max_incidence_deg, n))
    d = -np.cos(ang)[:, None] * nrm + np.sin(ang)[:, None] * v
    p = rng.uniform(10.0, 200.0, n)[:, None] * d
    return poses, link, c, p, nrm, x_l, n_l


def check_on_primitive_surfaces(arm: Arm, link: np.ndarray, x_l: np.ndarray) -> None:
    """Independent check of the sampled truth: each point satisfies one primitive's equation."""
    on_any = np.zeros(link.shape[0], dtype=bool)
    for i in np.unique(link):
        sel = link == i
        for prim in arm.model.links[arm.link_names[i]].collisions:
            T = prim.T_link_prim
            y = (x_l[sel] - T[:3, 3]) @ T[:3, :3]
            if prim.kind == "sphere":
                ok = np.abs(np.linalg.norm(y, axis=1) - prim.radius) < 1e-12
                if prim.hemisphere:
                    ok &= y[:, 2] >= -1e-12
            elif prim.kind == "cylinder":
                lat = (np.abs(np.hypot(y[:, 0], y[:, 1]) - prim.radius) < 1e-12) & (
                    np.abs(y[:, 2]) <= prim.length / 2 + 1e-12
                )
                cap = (np.abs(np.abs(y[:, 2]) - prim.length / 2) < 1e-12) & (
                    np.hypot(y[:, 0], y[:, 1]) <= prim.radius + 1e-12
                )
                ok = lat | (cap if prim.caps else False)
            else:
                h = prim.size / 2
                inside = (np.abs(y) <= h + 1e-12).all(axis=1)
                face = (np.abs(np.abs(y) - h) < 1e-12).any(axis=1)
                ok = inside & face
            idx = np.flatnonzero(sel)
            on_any[idx[ok]] = True
    assert on_any.all()


def _recover(arm: Arm, n: int, seed: int, solver: str):
    poses, link, c, p, _, x_l, _ = random_contacts(arm, n, seed)
    check_on_primitive_surfaces(arm, link, x_l)
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    tq = true_joint_torques(arm, poses, c, p, link)
    est = localize(
        arm,
        poses,
        w,
        solver=solver,  # type: ignore[arg-type]
        joint_torque=tq,
        torque_cov=np.eye(arm.n_joints) * 1e-8,
    )
    return est, link, c, p, poses, x_l


@pytest.mark.parametrize("solver", ["wls", "paper"])
@pytest.mark.parametrize("which", ["paper-arm", "ur5-primitives", "boxes-spheres"])
def test_noise_free_recovery_random_points(which: str, solver: str) -> None:
    arm = {"paper-arm": paper_arm, "ur5-primitives": six_joint_arm, "boxes-spheres": blocks_arm}[
        which
    ]()
    est, link, c, p, poses, x_l = _recover(arm, 1600, seed=11, solver=solver)
    assert est.valid.all()
    # Unambiguous samples (the truth is the only entry of its line on a link whose joint torques
    # differ from every other candidate's) must be exact; the others are reported as ambiguous.
    ok = ~est.ambiguous
    assert ok.sum() >= 1000, f"only {ok.sum()} unambiguous samples"
    assert (est.link[ok] == link[ok]).all()
    err = np.linalg.norm(est.point - c, axis=1)
    ferr = np.linalg.norm(est.force - p, axis=1) / np.linalg.norm(p, axis=1)
    assert err[ok].max() < 1e-9
    np.testing.assert_allclose(point_in_link(poses, est.link, est.point)[ok], x_l[ok], atol=1e-9)
    assert ferr[ok].max() < 1e-9
    # Ambiguous ones still hold the truth on the line: the reported candidate on the true link
    # lies on the line of action (it explains the wrench exactly).
    amb = np.flatnonzero(est.ambiguous)
    cand = est.candidate_point[amb, link[amb]]
    assert np.isfinite(cand).all()
    res = np.linalg.norm(np.cross(cand, p[amb]) - np.cross(c[amb], p[amb]), axis=1)
    assert res.max() < 1e-9 * np.linalg.norm(p[amb], axis=1).max()
    # Every sample not recovered exactly is one the wrench cannot identify: its line enters the
    # true link more than once (the truth hides behind an earlier entry), and it is flagged.
    assert (est.link == link).all()
    miss = err > 1e-9
    c0, d, _, _ = line_of_action(np.concatenate([p, np.cross(c, p)], axis=1))
    hits = line_hits(arm_surfaces(arm), poses, c0, d)
    t = np.arange(link.size)
    assert (hits.count[t, link][miss] >= 2).all()
    assert est.ambiguous[miss].all()


@pytest.mark.parametrize("solver", ["wls", "paper"])
def test_noise_free_recovery_experiment1_points(solver: str) -> None:
    arm = paper_arm()
    poses1 = forward_kinematics(arm, np.array([PAPER_Q]))
    rng = np.random.default_rng(3)
    pts, forces, links = [], [], []
    for link, x, n in experiment_points():
        li = arm.link_index(link)
        R, o = poses1.R[0, li], poses1.p[0, li]
        pts.append(R @ x + o)
        forces.append(100.0 * (R @ inward_direction(n, rng)))
        links.append(li)
    c, p, link = np.array(pts), np.array(forces), np.array(links)
    poses = LinkPoses(np.repeat(poses1.R, 10, axis=0), np.repeat(poses1.p, 10, axis=0))
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    for tq in (true_joint_torques(arm, poses, c, p, link), None):
        est = localize(arm, poses, w, solver=solver, joint_torque=tq)  # type: ignore[arg-type]
        assert (est.link == link).all()
        assert np.linalg.norm(est.point - c, axis=1).max() < 1e-9
        assert (np.linalg.norm(est.force - p, axis=1) / 100.0).max() < 1e-9
        assert not est.ambiguous.any()


def two_link_case():
    """A force on link 2 of the paper arm whose line of action runs on through link 3 first.

    q bends link 3 back over link 2; the contact is on link 2's far side, the force pointing away
    from link 3 so that the line (extended backwards) enters link 3 before link 2."""
    arm = paper_arm()
    q = np.array([[0.0, 0.0, -2.2]])  # link 3 folded back above link 2
    poses = forward_kinematics(arm, q)
    li2 = arm.link_index("link2")
    R, o = poses.R[0, li2], poses.p[0, li2]
    x = np.array([0.13, 0.0, -0.04])  # underside of link 2 (its frame's -z)
    c = R @ x + o
    p = R @ np.array([0.0, 0.0, 60.0])  # pushing up into link 2, the line continuing upward
    return arm, poses, c[None], p[None], np.array([li2])


def test_two_links_resolved_by_joint_torques_ambiguous_without() -> None:
    arm, poses, c, p, link = two_link_case()
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    est = localize(arm, poses, w)
    cands = np.flatnonzero(np.isfinite(est.candidate_point[0, :, 0]))
    assert {arm.link_names[i] for i in cands} == {"link2", "link3"}
    assert est.ambiguous[0]
    tq = true_joint_torques(arm, poses, c, p, link)
    noisy = tq + np.array([[0.03, -0.02, 0.04]])
    est = localize(arm, poses, w, joint_torque=noisy, torque_cov=np.eye(3) * 0.05**2)
    assert not est.ambiguous[0]
    assert est.link[0] == link[0]
    assert np.linalg.norm(est.point[0] - c[0]) < 1e-9
    # The link-3 candidate predicts torque at joint 3, which the measurement does not show.
    li3 = arm.link_index("link3")
    assert est.candidate_score[0, li3] - est.candidate_score[0, link[0]] > 9.0
    # A torque measurement too noisy to decide is reported as ambiguous.
    est = localize(arm, poses, w, joint_torque=noisy, torque_cov=np.eye(3) * 1e3)
    assert est.ambiguous[0]


def test_two_links_jump_rule() -> None:
    arm, poses, c, p, link = two_link_case()
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    # joints 1-2 jump, joint 3 does not: link 2 (supported by joints 1 and 2 only)
    est = localize(arm, poses, w, joint_jump=np.array([[True, True, False]]))
    assert est.link[0] == link[0]
    assert not est.ambiguous[0]
    est = localize(arm, poses, w, joint_jump=np.array([[True, True, True]]))
    assert est.link[0] == arm.link_index("link3")
    assert not est.ambiguous[0]


def test_uncertainty_is_calibrated() -> None:
    """Over 3000 noisy single-sample trials, the truth is within 2 reported sigmas 90-98 %."""
    arm = paper_arm()
    poses, link, c, p, _, _, _ = random_contacts(arm, 3000, seed=5, max_incidence_deg=60.0)
    p = p / np.linalg.norm(p, axis=1, keepdims=True) * 100.0
    rng = np.random.default_rng(6)
    cov = default_wrench_cov()
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    w = w + rng.standard_normal(w.shape) * np.sqrt(np.diag(cov))
    tq = true_joint_torques(arm, poses, c, p, link) + rng.standard_normal((3000, 3)) * 0.05
    est = localize(arm, poses, w, cov=cov, joint_torque=tq)
    assert (est.link == link).mean() > 0.99
    err_mm = np.linalg.norm(est.point - c, axis=1) * 1000.0
    inside = err_mm <= 2.0 * est.point_std_mm
    assert 0.90 <= inside.mean() <= 0.98, inside.mean()
    fd = est.force / np.linalg.norm(est.force, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip((fd * p).sum(1) / 100.0, -1, 1)))
    assert 0.90 <= (ang <= 2.0 * est.direction_std_deg).mean() <= 0.98
    # the chi-square of a 1-dof fit averages about 1
    assert 0.7 < np.mean(est.residual) < 1.5


def test_equivalent_sigma_definition() -> None:
    """2 σ_eq is the radius holding 95.45 % of the 2-D Gaussian, checked by Monte Carlo."""
    rng = np.random.default_rng(0)
    for s1, s2 in ((1.0, 0.0), (1.0, 0.3), (2.0, 2.0)):
        e = rng.standard_normal((200000, 2)) * [s1, s2]
        sig = float(equivalent_sigma(np.array([s1**2]), np.array([s2**2]))[0])
        frac = (np.linalg.norm(e, axis=1) <= 2 * sig).mean()
        assert abs(frac - 0.9545) < 0.003
    assert float(equivalent_sigma(np.array([1.0]), np.array([0.0]))[0]) == pytest.approx(1.0, 1e-6)


def test_near_miss_line_is_localised() -> None:
    """A grazing force whose noisy line misses the surface still gives the nearest surface point."""
    arm = paper_arm()
    poses = forward_kinematics(arm, np.array([PAPER_Q]))
    li = arm.link_index("link1")
    c = poses.R[0, li] @ np.array([0.04, 0.0, 0.06]) + poses.p[0, li]
    n = poses.R[0, li] @ np.array([1.0, 0.0, 0.0])
    t = poses.R[0, li] @ np.array([0.0, 1.0, 0.0])
    p = 100.0 * t  # grazing: along the surface
    # shift the line outward by 0.05 mm (noise would): it no longer meets the cylinder
    c_line = c + 5e-5 * n
    w = np.concatenate([p, np.cross(c_line, p)])[None]
    est = localize(arm, poses, w)
    assert est.valid[0]
    assert est.near_miss[0]
    assert est.link[0] == li
    # grazing: the slide along the line is barely observable, and the reported sigma says so
    err_mm = np.linalg.norm(est.point[0] - c) * 1000.0
    assert err_mm < 1.0
    assert err_mm < 3.0 * est.point_std_mm[0]


def test_line_of_action_consistency() -> None:
    f = np.array([[0.0, 0.0, 10.0]])
    tau = np.array([[1.0, 2.0, 3.0]])
    c0, d, fn, cons = line_of_action(np.concatenate([f, tau], axis=1))
    assert fn[0] == 10.0
    assert cons[0] == pytest.approx(3.0)
    np.testing.assert_allclose(d[0], [0, 0, 1])
    # c0 × f reproduces the perpendicular part of τ
    np.testing.assert_allclose(np.cross(c0[0], f[0]), [1.0, 2.0, 0.0])


def test_zero_force_is_invalid_and_bad_input_raises() -> None:
    arm = paper_arm()
    poses = forward_kinematics(arm, np.array([PAPER_Q, PAPER_Q]))
    est = localize(arm, poses, np.zeros((2, 6)))
    assert not est.valid.any()
    assert np.isnan(est.point).all()
    w = np.array([[np.nan] * 6, [0.0, 0.0, -50.0, 0.0, 0.0, 0.0]])
    est = localize(arm, poses, w, joint_torque=np.zeros((2, 3)))
    assert not est.valid[0]
    assert np.isnan(est.point[0]).all()
    with pytest.raises(LocalizationError, match=r"wrench_ext has shape \(3, 6\)"):
        localize(arm, poses, np.zeros((3, 6)))
    with pytest.raises(LocalizationError, match="unknown solver"):
        localize(arm, poses, np.zeros((2, 6)), solver="nope")  # type: ignore[arg-type]


def test_core_does_not_import_plotting_or_cli() -> None:
    import ast

    root = Path(__file__).resolve().parents[1] / "src" / "collision_sensing" / "core"
    for name in ("surfaces.py", "localize.py"):
        tree = ast.parse((root / name).read_text())
        mods = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        mods += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert not any(
            m.split(".")[0] in ("matplotlib", "typer", "rich") or "cli" in m or m.startswith("io")
            for m in mods
        )


def test_chunking_and_per_sample_covariance_agree() -> None:
    """Chunked processing and a per-sample (T, 6, 6) covariance give the same answers."""
    arm = paper_arm()
    poses, link, c, p, _, _, _ = random_contacts(arm, 700, seed=21, max_incidence_deg=50.0)
    rng = np.random.default_rng(22)
    cov = default_wrench_cov()
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    w += rng.standard_normal(w.shape) * np.sqrt(np.diag(cov))
    tq = true_joint_torques(arm, poses, c, p, link) + rng.standard_normal((700, 3)) * 0.05
    ref = localize(arm, poses, w, cov=cov, joint_torque=tq)
    chunked = localize(arm, poses, w, cov=cov, joint_torque=tq, chunk_size=97)
    per = localize(arm, poses, w, cov=np.broadcast_to(cov, (700, 6, 6)).copy(), joint_torque=tq)
    for est in (chunked, per):
        np.testing.assert_array_equal(est.link, ref.link)
        np.testing.assert_allclose(est.point, ref.point, atol=1e-12)
        np.testing.assert_allclose(est.point_std_mm, ref.point_std_mm, rtol=1e-9)
        np.testing.assert_array_equal(est.ambiguous, ref.ambiguous)
        np.testing.assert_allclose(est.candidate_score, ref.candidate_score, rtol=1e-9)
    # a larger sensor noise widens the reported uncertainty in proportion
    big = localize(arm, poses, w, cov=4.0 * cov, joint_torque=tq)
    np.testing.assert_allclose(big.point_std_mm, 2.0 * ref.point_std_mm, rtol=1e-3)


def test_jump_rule_contradiction_is_ambiguous() -> None:
    """Jumps that no candidate explains are reported as ambiguous, not guessed."""
    arm, poses, c, p, _ = two_link_case()
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    # joint 3 alone: only link 3 is consistent, but joints 1-2 carry the line's moment too and
    # stayed silent
    est = localize(arm, poses, w, joint_jump=np.array([[False, False, True]]))
    assert est.link[0] == arm.link_index("link3")
    assert est.ambiguous[0]
    # no jump at all: every candidate needs some joint to have moved
    est = localize(arm, poses, w, joint_jump=np.array([[False, False, False]]))
    assert est.ambiguous[0]


def test_paper_compatibility_path_is_exact_without_noise() -> None:
    """The six five-of-six solutions (forced past the rank test) agree on the exact contact."""
    from collision_sensing.core.solvers import solve_paper, whitener

    arm = paper_arm()
    poses, link, c, p, _, _, _ = random_contacts(arm, 1200, seed=31, max_incidence_deg=60.0)
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    surf = arm_surfaces(arm)
    c0, d, _, _ = line_of_action(w)
    hits = line_hits(surf, poses, c0, d)
    t = np.arange(1200)
    lam = hits.lam[t, link]
    ok = np.isfinite(lam) & (hits.count[t, link] == 1)
    start = c0 + np.nan_to_num(lam)[:, None] * d
    fit = solve_paper(
        surf,
        poses,
        w,
        link,
        start,
        np.where(ok, hits.patch[t, link], 0),
        whitener(default_wrench_cov()),
        rank_tol=-1.0,
    )
    err = np.linalg.norm(fit.point - c, axis=1)[ok]
    assert ok.sum() > 1000
    assert err.max() < 1e-9
    np.testing.assert_allclose(fit.force[ok], p[ok], atol=1e-9 * 200)
