"""The compiled finger dynamics against Pinocchio's CRBA, RNEA and potential energy."""

import numpy as np
import pinocchio as pin
import pytest

from blindgrasp.sim.backends.hand_dynamics import bias, chain_args, gravity_energy, kinetic_energy, mass_matrix
from tests.finite_differences import gradient


@pytest.mark.parametrize("g", [(0.0, 0.0, 0.0), (0.0, 0.0, -9.81), (1.0, -2.0, -9.81)])
def test_mass_matrix_and_bias_equal_pinocchio(kinematics, rng, g):
    model, data = kinematics.model, kinematics.data
    args = chain_args(kinematics.chain)
    gravity = np.array(g)
    model.gravity.linear[:] = gravity
    try:
        for _ in range(50):
            q, qd = rng.uniform(-np.pi, np.pi, 13), rng.normal(scale=3.0, size=13)
            np.testing.assert_allclose(mass_matrix(q, *args), pin.crba(model, data, q), atol=1e-12)
            np.testing.assert_allclose(
                bias(q, qd, gravity, *args), pin.rnea(model, data, q, qd, np.zeros(13)), atol=1e-12
            )
            H = mass_matrix(q, *args)
            assert kinetic_energy(q, qd, *args) == pytest.approx(0.5 * qd @ H @ qd, rel=1e-12)
            energy = gravity_energy(q, gravity, *args[:-1])
            assert energy == pytest.approx(pin.computePotentialEnergy(model, data, q), abs=1e-14)
    finally:
        model.gravity.linear[:] = 0.0


def test_gravitys_torque_is_the_gradient_of_its_energy(kinematics, rng):
    args = chain_args(kinematics.chain)
    gravity = np.array([0.0, 0.0, -9.81])
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 13)
        grad = gradient(lambda qq: gravity_energy(qq, gravity, *args[:-1]), q)
        np.testing.assert_allclose(bias(q, np.zeros(13), gravity, *args), grad, atol=1e-8)
