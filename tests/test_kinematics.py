"""Pinocchio's fingertip kinematics against MuJoCo's and against finite differences."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from control.kinematics import FINGER_SLICES, TIP_SITES
from tests.conftest import Q_PAPER, random_grasp_q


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


def test_tip_jacobian_against_central_differences(kinematics, rng):
    h = 1e-6
    for _ in range(10):
        q = random_grasp_q(rng, 1.0)
        jac = kinematics.tips(q).jac  # (9, 13)
        fd = np.empty((9, 13))
        for k in range(13):
            dq = np.zeros(13)
            dq[k] = h
            fd[:, k] = (kinematics.tips(q + dq).x0 - kinematics.tips(q - dq).x0).ravel() / (2 * h)
        np.testing.assert_allclose(jac, fd, atol=1e-8)
        # Block structure: J_0j lives in the columns of finger j only.
        for j, sl in enumerate(FINGER_SLICES):
            outside = np.delete(jac[3 * j : 3 * j + 3], np.arange(13)[sl], axis=1)
            assert np.all(outside == 0.0)


def test_fast_and_reference_jacobians_agree(kinematics, rng):
    q = random_grasp_q(rng)
    x0, j_lin, _ = kinematics.tip_jacobians(q)
    tips = kinematics.tips(q)
    np.testing.assert_allclose(tips.x0, x0, atol=1e-15)
    for j, sl in enumerate(FINGER_SLICES):
        np.testing.assert_allclose(tips.jac[3 * j : 3 * j + 3, sl], j_lin[j], atol=1e-14)


def test_angular_jacobian_against_central_differences(kinematics, rng):
    """J_Omega_j q_dot_j is the fingertip's angular velocity: compare with log(R(q+h) R(q-h)^T) / 2h."""
    model, data = kinematics.model, kinematics.data
    h = 1e-6

    def tip_rotations(q):
        pin.framesForwardKinematics(model, data, q)
        return [data.oMf[f].rotation.copy() for f in kinematics.frame_ids]

    for _ in range(10):
        q = random_grasp_q(rng, 1.0)
        _, _, j_ang = kinematics.tip_jacobians(q)
        for j, sl in enumerate(FINGER_SLICES):
            for col, k in enumerate(range(sl.start, sl.stop)):
                dq = np.zeros(13)
                dq[k] = h
                r_plus, r_minus = tip_rotations(q + dq)[j], tip_rotations(q - dq)[j]
                omega = pin.log3(r_plus @ r_minus.T) / (2 * h)
                np.testing.assert_allclose(j_ang[j][:, col], omega, atol=1e-8)


def test_radii_from_the_model(kinematics):
    np.testing.assert_allclose(kinematics.radii, [0.010, 0.010, 0.010])


def test_reported_joint_names(kinematics):
    assert kinematics.joint_names[0] == "index_j1" and kinematics.joint_names[-1] == "thumb_j5"
    assert len(kinematics.joint_names) == 13
    with pytest.raises(Exception):
        kinematics.tips(np.zeros(12))
