"""The compiled fingertip kinematics against MuJoCo's sites, Pinocchio's algorithms and finite differences."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from blindgrasp.control.errors import BlindgraspError
from blindgrasp.control.kinematics import FINGER_SLICES, TIP_SITES
from tests.conftest import Q_PAPER, random_grasp_q
from tests.finite_differences import jacobian


def test_tips_equal_mujoco_sites_at_random_configurations(mj_model, kinematics, rng):
    data = mujoco.MjData(mj_model)
    for _ in range(100):
        q = rng.uniform(-np.pi, np.pi, size=13)
        data.qpos[:13] = q
        mujoco.mj_kinematics(mj_model, data)
        expected = np.array([data.site(s).xpos for s in TIP_SITES])
        np.testing.assert_allclose(kinematics.tips(q).x0, expected, atol=1e-9)


def test_tips_at_paper_posture(kinematics):
    np.testing.assert_allclose(kinematics.tips(Q_PAPER).x0[0], (0.0272, 0.0250, 0.0890), atol=1e-4)


def test_compiled_kinematics_equal_pinocchio(kinematics, rng):
    """The compiled pass the controller and the paper backend use, against Pinocchio's own algorithms."""
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, size=13)
        fast, ref = kinematics.tips(q), kinematics.tips_pinocchio(q)
        np.testing.assert_allclose(fast.x0, ref.x0, atol=1e-12)
        np.testing.assert_allclose(fast.jac, ref.jac, atol=1e-12)
        np.testing.assert_allclose(fast.jac_angular, ref.jac_angular, atol=1e-12)


def test_tip_jacobian_against_central_differences(kinematics, rng):
    for _ in range(10):
        q = random_grasp_q(rng, 1.0)
        jac = kinematics.tips(q).jac  # (9, 13)
        fd = jacobian(lambda qq: kinematics.tips(qq).x0.ravel(), q)
        np.testing.assert_allclose(jac, fd, atol=1e-8)
        # Block structure: J_0j lives in the columns of finger j only.
        for j, sl in enumerate(FINGER_SLICES):
            outside = np.delete(jac[3 * j : 3 * j + 3], np.arange(13)[sl], axis=1)
            assert np.all(outside == 0.0)


def test_angular_jacobian_against_central_differences(kinematics, rng):
    """J_Omega_j q_dot_j is the fingertip's angular velocity (the rolling constraints (1)-(7) use it):
    compare each column with log(R(q + h) R(q - h)^T) / 2h of Pinocchio's tip rotations."""
    model, data = kinematics.model, kinematics.data
    h = 1e-6

    def tip_rotations(q):
        pin.framesForwardKinematics(model, data, q)
        return [data.oMf[f].rotation.copy() for f in kinematics.frame_ids]

    for _ in range(10):
        q = random_grasp_q(rng, 1.0)
        j_ang = kinematics.tips(q).jac_angular
        for k in range(13):
            dq = np.zeros(13)
            dq[k] = h
            plus, minus = tip_rotations(q + dq), tip_rotations(q - dq)
            for j in range(3):
                omega = pin.log3(plus[j] @ minus[j].T) / (2 * h)
                np.testing.assert_allclose(j_ang[3 * j : 3 * j + 3, k], omega, atol=1e-8)


def test_radii_from_the_model(kinematics):
    np.testing.assert_allclose(kinematics.radii, [0.010, 0.010, 0.010])


def test_reported_joint_names(kinematics):
    assert kinematics.joint_names[0] == "index_j1" and kinematics.joint_names[-1] == "thumb_j5"
    assert len(kinematics.joint_names) == 13
    with pytest.raises(BlindgraspError, match="13 joint angles"):
        kinematics.tips(np.zeros(12))
