"""The virtual frame (17), (19)-(21): its Jacobians by finite differences, its degeneracies."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from blindgrasp.control import DegenerateGraspError, virtual_frame, virtual_position
from blindgrasp.control.virtual_frame import frame_jacobians
from tests.conftest import Q_PAPER
from tests.finite_differences import jacobian

finite_tips = arrays(np.float64, (3, 3), elements=st.floats(-1.0, 1.0, allow_nan=False))


def test_initial_virtual_frame_matches_hand_model(kinematics):
    x0 = kinematics.tips(Q_PAPER).x0
    np.testing.assert_allclose(virtual_position(x0), (0.0091, 0.0241, 0.0882), atol=1e-4)
    r = virtual_frame(x0).r
    np.testing.assert_allclose(r[:, 0], (-0.999, 0.006, -0.033), atol=1e-3)
    np.testing.assert_allclose(r[:, 1], (0.0, 0.986, 0.166), atol=1e-3)


def test_frame_jacobians_against_central_differences(rng):
    for _ in range(20):
        x0 = rng.normal(scale=0.03, size=(3, 3))
        j_rx, j_ry, j_rz = frame_jacobians(virtual_frame(x0))
        fd = jacobian(lambda xx: virtual_frame(xx).r, x0, h=1e-7)  # (3 row, 3 column, 3 finger, 3 xyz)
        scale = np.abs(fd).max()
        for column, family in enumerate((j_rx, j_ry, j_rz)):
            expected = np.transpose(fd[:, column], (1, 0, 2))  # [finger] d r~_column / d x_0j
            np.testing.assert_allclose(family, expected, atol=1e-6 * scale)
        # Moving all three tips together does not turn the frame.
        for family in (j_rx, j_ry, j_rz):
            np.testing.assert_allclose(family.sum(axis=0), 0.0, atol=1e-9 * np.abs(family).max())


@settings(max_examples=300, deadline=None)
@given(finite_tips)
def test_frame_is_orthonormal_and_right_handed(x0):
    a, b = x0[1] - x0[2], x0[0] - x0[2]
    assume(np.linalg.norm(np.cross(a, b)) > 1e-4 * max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12))
    assume(min(np.linalg.norm(a), np.linalg.norm(b)) > 1e-6)
    r = virtual_frame(x0).r
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
    # r~_Y points from the thumb to the middle finger; r~_Z is normal to the tip plane.
    np.testing.assert_allclose(r[:, 1], a / np.linalg.norm(a), atol=1e-12)
    assert abs(r[:, 2] @ b) < 1e-9 * np.linalg.norm(b)


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-1, 1),
    st.floats(-1, 1),
    arrays(np.float64, 3, elements=st.floats(-1, 1)),
    arrays(np.float64, 3, elements=st.floats(-1, 1)),
)
def test_collinear_tips_raise(s, t, base, direction):
    assume(np.linalg.norm(direction) > 1e-3)
    x0 = np.array([base + s * direction, base + t * direction, base])
    with pytest.raises(DegenerateGraspError):
        virtual_frame(x0)


def test_coincident_and_nonfinite_tips_raise():
    with pytest.raises(DegenerateGraspError, match="coincide"):
        virtual_frame(np.zeros((3, 3)))
    with pytest.raises(DegenerateGraspError, match="finite"):
        virtual_frame(np.array([[np.nan, 0, 0], [0, 1, 0], [0, 0, 1.0]]))
