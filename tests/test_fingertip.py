"""The soft-fingertip law (8)-(10): Table I's constants, hand-computed values, its energy's derivative."""

import math

import numpy as np
import pytest

from blindgrasp.control.rotations import rotation_about
from blindgrasp.sim.backends.fingertip import (
    B_F_SCALE,
    B_T_SCALE,
    K_F,
    elastic_energy,
    face_geometry,
    normal_damping,
    normal_force,
    torsion_damping,
)
from tests.finite_differences import gradient

R_TIP = 0.010  # m, Table I
HALF = np.array([0.0175, 0.010, 0.0175])  # D_i, W_m = W_t, half height (Table I object)


def test_constants_are_table_1():
    assert K_F == 3.0e4
    assert B_F_SCALE == pytest.approx(1000 * math.pi, rel=1e-15)
    assert B_T_SCALE == pytest.approx(10 * math.pi, rel=1e-15)


def test_force_values_by_hand():
    # docs/derivations.md: 1 N needs a deformation of 5.8 mm (58 % of r).
    assert normal_force(0.0058, 0.0, R_TIP) == pytest.approx(3e4 * 0.0058**2)
    assert 0.99 < normal_force(0.0058, 0.0, R_TIP) < 1.02
    # b_f = 1000 pi (2 r dr - dr^2) / (2 r): at dr = r it is 1000 pi r / 2.
    assert normal_damping(R_TIP, R_TIP) == pytest.approx(1000 * math.pi * R_TIP / 2)
    b_f = 1000 * math.pi * (2 * R_TIP * 0.002 - 0.002**2) / (2 * R_TIP)
    assert normal_force(0.002, 0.01, R_TIP) == pytest.approx(3e4 * 0.002**2 + b_f * 0.01)
    assert torsion_damping(0.002, R_TIP) == pytest.approx(10 * math.pi * (2 * R_TIP * 0.002 - 0.002**2))
    # A gap: the spring pulls (the paper's model would let go) and there is no patch to damp.
    assert normal_force(-0.001, 0.0, R_TIP) == pytest.approx(-3e4 * 1e-6)
    assert normal_damping(-0.001, R_TIP) == 0.0 and torsion_damping(-0.001, R_TIP) == 0.0


def test_elastic_energy_is_the_springs_potential():
    for dr in (0.004, 0.0007, -0.002):
        force = gradient(lambda d: elastic_energy(np.array([d[()], 0.0, 0.0]), bilateral=True), np.array(dr))
        assert force == pytest.approx(K_F * dr * abs(dr), rel=1e-6)
    assert elastic_energy(np.array([-0.002, 0.0, 0.0]), bilateral=False) == 0.0  # MuJoCo's contact only pushes


def test_face_geometry_by_hand():
    """(8) at a turned object: index on +X, middle on +Y, thumb on -Y, each face normal turned with it."""
    x, R = np.array([0.01, 0.02, 0.1]), rotation_about((0, 0, 1), 90.0)  # X face now points along +y
    # Tip centres 1 mm inside each face (dr = 1 mm), and 2 mm off the face centre along the face.
    n = np.array([R[:, 0], R[:, 1], -R[:, 1]])
    depth = np.array([HALF[0], HALF[1], HALF[1]])
    x0 = x + n * (depth + R_TIP - 0.001)[:, None] + R[:, 2] * 0.002
    dr, normals, points = face_geometry(x0, x, R, np.full(3, R_TIP), HALF)
    np.testing.assert_allclose(dr, 0.001, atol=1e-15)
    np.testing.assert_allclose(normals, n, atol=1e-15)
    np.testing.assert_allclose(normals[0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(points, x0 - (R_TIP - 0.001) * n, atol=1e-15)
