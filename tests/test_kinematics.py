"""Forward kinematics in the sensor frame against Pinocchio's frame placements."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from collision_sensing.core.kinematics import com_positions, forward_kinematics, joint_axes
from collision_sensing.core.model import build_arm
from collision_sensing.core.urdf import load_urdf
from collision_sensing.errors import DataError

from .pin_reference import PinocchioSensor
from .test_dynamics import _random_states, _robots


@pytest.fixture(params=["kernel", "numpy"])
def path(request, monkeypatch):
    """Run a test on the compiled kernel and on the numpy fallback."""
    from collision_sensing.core import _ne_kernel, kinematics

    if request.param == "kernel" and _ne_kernel.fk_kernel is None:
        pytest.skip("numba is not installed")
    monkeypatch.setattr(kinematics, "USE_KERNEL", request.param == "kernel")
    return request.param


@pytest.mark.parametrize(("name", "urdf", "sensor"), _robots(), ids=lambda v: str(v)[:12])
def test_link_poses_match_pinocchio(name, urdf, sensor, path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = build_arm(load_urdf(urdf), sensor)
    ref = PinocchioSensor(urdf, sensor, arm.joint_names)
    m, d = ref.model, ref.data
    rng = np.random.default_rng(5)
    q, _, _ = _random_states(arm, 40, rng)
    poses = forward_kinematics(arm, q)
    z, o = joint_axes(arm, poses)
    np.testing.assert_allclose(np.linalg.norm(z, axis=2), 1.0, atol=1e-12)
    for t in range(len(q)):
        qf = pin.neutral(m)
        for k, iq in zip(ref.cols, ref.iq, strict=True):
            qf[iq] = q[t, k]
        pin.framesForwardKinematics(m, d, qf)
        for i, lname in enumerate(arm.link_names[1:], start=1):
            M = d.oMf[m.getFrameId(lname)]
            np.testing.assert_allclose(poses.R[t, i], M.rotation, atol=1e-12)
            np.testing.assert_allclose(poses.p[t, i], M.translation, atol=1e-12)
        for k, jn in enumerate(arm.joint_names):
            Mj = d.oMi[m.getJointId(jn)]
            np.testing.assert_allclose(o[t, k], Mj.translation, atol=1e-12)
    # Whole-arm CoM: mass-weighted body CoMs equal Pinocchio's centre of mass.
    c = com_positions(arm, poses)
    com = (arm.body_mass[None, :, None] * c).sum(axis=1) / arm.total_mass
    qf = pin.neutral(m)
    for k, iq in zip(ref.cols, ref.iq, strict=True):
        qf[iq] = q[-1, k]
    np.testing.assert_allclose(com[-1], pin.centerOfMass(m, d, qf), atol=1e-12)


def test_q_shape_is_checked():
    from collision_sensing.robots import builtin_urdf

    arm = build_arm(load_urdf(builtin_urdf("paper-arm")), "ft_sensor")
    with pytest.raises(
        DataError, match=r"q has shape \(4, 2\); the arm above 'ft_sensor' needs \(T, 3\)"
    ):
        forward_kinematics(arm, np.zeros((4, 2)))
