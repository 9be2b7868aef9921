"""Localisation on mesh collision geometry: the UR5 (STL) and the Panda (mesh URDF) of
example-robot-data, no primitives to fall back on. Truth: points sampled on the mesh surfaces,
inward forces; the wrench and joint torques computed from them (the external-wrench model of
METHOD.md section 2); the solvers must find the link, the point on the mesh and the force."""

from __future__ import annotations

import numpy as np
import pytest

from collision_sensing.app.config import load_arm
from collision_sensing.core.localize import localize
from collision_sensing.core.mesh import closest_points
from collision_sensing.core.surfaces import arm_surfaces

from .mesh_robots import SENSOR, erd_share, ft_urdf_text
from .test_localize import random_contacts, true_joint_torques


def mesh_arm(robot: str, tmp_path):
    urdf = tmp_path / f"{robot}_ft.urdf"  # outside the package: only --package-path finds it
    urdf.write_text(ft_urdf_text(robot))
    return load_arm(
        urdf_path=str(urdf),
        robot=None,
        urdf_text=None,
        sensor_frame=SENSOR,
        origin="test",
        package_paths=(str(erd_share()),),
    )


def joint_samples(arm, n, rng):
    lo = np.where(np.isfinite(arm.joint_lower), arm.joint_lower, -np.pi)
    hi = np.where(np.isfinite(arm.joint_upper), arm.joint_upper, np.pi)
    return lo + rng.random((n, arm.n_joints)) * (hi - lo)


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_mesh_model_loads_every_link(robot: str, tmp_path) -> None:
    arm = mesh_arm(robot, tmp_path)
    surf = arm_surfaces(arm)
    assert all(p == -1 for p in surf.patch_prim[surf.patch_mesh >= 0])
    moving = {arm.link_names[i] for i in arm.joint_link}
    with_mesh = {
        arm.link_names[int(surf.patch_link[k])] for k in np.flatnonzero(surf.patch_mesh >= 0)
    }
    assert moving - {"panda_leftfinger", "panda_rightfinger"} <= with_mesh | {"panda_link8"}
    assert all(m.closed.all() for m in surf.meshes)


@pytest.mark.parametrize("solver", ["wls", "paper"])
@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_noise_free_recovery_on_meshes(robot: str, solver: str, tmp_path) -> None:
    arm = mesh_arm(robot, tmp_path)
    rng = np.random.default_rng(11)
    q = joint_samples(arm, 300, rng)
    poses, link, c, p, nrm, x_l, _ = random_contacts(arm, 300, 5, q=q)
    # the truth lies on the mesh (independent check through the closest-point query)
    surf = arm_surfaces(arm)
    for li in np.unique(link):
        if surf.mesh_patch[li] < 0:  # the UR5's ee_link: a 1 cm box
            continue
        mesh = surf.meshes[int(surf.patch_mesh[surf.mesh_patch[li]])]
        _, _, dist = closest_points(mesh, x_l[link == li])
        assert dist.max() < 1e-12
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    tq = true_joint_torques(arm, poses, c, p, link)
    est = localize(
        arm, poses, w, solver=solver, joint_torque=tq, torque_cov=np.eye(arm.n_joints) * 1e-8
    )
    # Links rigidly attached to each other (the UR5's ee_link box inside wrist_3_link's mesh), or
    # a Panda finger pushed across its slide (no torque on the finger joint), load the same
    # joints: the torques cannot tell them apart, which is reported as ambiguous.
    right = est.link == link
    assert est.valid.all()
    assert (right | est.ambiguous).all()
    for i in np.flatnonzero(~right):
        a = set(arm.joints_supporting(int(link[i])))
        b = set(arm.joints_supporting(int(est.link[i])))
        assert a <= b or b <= a
    assert right.mean() >= 0.95  # the Panda hand and fingers overlap link 7
    # A line that enters the true link twice (concave meshes) has two candidate points the
    # wrench cannot tell apart: the first along the force is reported, marked ambiguous.
    err = np.linalg.norm(est.point - c, axis=1)
    assert (est.ambiguous | (err < 1e-6))[right].all()
    right &= err < 1e-6
    assert right.mean() >= 0.75  # random directions up to 70° off the normal: many re-entries
    c, p, nrm = c[right], p[right], nrm[right]
    est_force, est_normal = est.force[right], est.normal[right]
    assert np.median(err[right]) < 1e-9
    np.testing.assert_allclose(est_force, p, atol=1e-6)
    assert ((est_normal * nrm).sum(axis=1) > 0.999).mean() > 0.97  # edges: either face


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_noisy_recovery_on_meshes(robot: str, tmp_path) -> None:
    """Default sensor noise, 50-200 N: medians within the issue's targets; the uncertainty is
    propagated along the mesh (2-sigma circle coverage near 95 %)."""
    arm = mesh_arm(robot, tmp_path)
    rng = np.random.default_rng(12)
    n = 400
    q = joint_samples(arm, n, rng)
    poses, link, c, p, _, _, _ = random_contacts(arm, n, 6, max_incidence_deg=45.0, q=q)
    p = p / np.linalg.norm(p, axis=1, keepdims=True) * rng.uniform(50, 200, (n, 1))
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    w += rng.standard_normal(w.shape) * np.array([0.05] * 3 + [0.002] * 3)
    tq = true_joint_torques(arm, poses, c, p, link) + rng.standard_normal((n, arm.n_joints)) * 0.05
    est = localize(arm, poses, w, joint_torque=tq)
    right = est.link == link
    assert right.mean() >= 0.95  # Panda: hand, fingers and link 7 overlap (see above)
    err_mm = np.linalg.norm(est.point - c, axis=1)[right] * 1000
    ang = np.degrees(
        np.arccos(
            np.clip(
                (est.force * p).sum(1)
                / np.linalg.norm(est.force, axis=1)
                / np.linalg.norm(p, axis=1),
                -1,
                1,
            )
        )
    )
    size = np.abs(np.linalg.norm(est.force, axis=1) / np.linalg.norm(p, axis=1) - 1) * 100
    assert np.median(err_mm) <= 0.5
    assert np.median(ang) <= 0.3
    assert np.median(size) <= 0.5
    # coverage of the 2-sigma circle where the point is unambiguous (a second entry of the line
    # on the same link is a discrete alternative, outside any local uncertainty)
    clear = ~est.ambiguous[right]
    inside = err_mm[clear] <= 2 * est.point_std_mm[right][clear]
    assert 0.9 <= inside.mean() <= 1.0
