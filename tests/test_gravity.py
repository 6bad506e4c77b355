"""Gravity, which the paper leaves out and the controller does not compensate, on both backends."""

import dataclasses

import numpy as np
import pytest

from blindgrasp.sim.backends import make_backend
from blindgrasp.sim.run import run_scenario
from blindgrasp.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def sagging():
    scenario = dataclasses.replace(load_scenario("hold"), gravity=True)  # 3 s, targets held
    return {name: run_scenario(scenario, make_backend(name)) for name in ("mujoco", "paper")}


def test_gravity_sags_the_grasp_without_dropping_it(sagging):
    """docs/derivations.md (gravity): x_M ends about 22 mm below x_d, the object about 24 mm lower,
    and no finger lets go (smallest force about 0.3 N), on both backends alike."""
    sag = {}
    for name, result in sagging.items():
        d, s = result.data, result.summary
        assert result.error is None and not s["detached"] and s["min_grasp_force_N"] > 0.2, name
        sag[name] = np.linalg.norm(d["x_m"][-1] - d["x_d"][-1])
        assert 0.018 < sag[name] < 0.026, (name, sag[name])
        drop = d["x"][0, 2] - d["x"][-1, 2]
        assert 0.018 < drop < 0.030, (name, drop)
        assert d["x_m"][-1, 2] < d["x_d"][-1, 2] - 0.015  # it sags downwards
    assert abs(sag["mujoco"] - sag["paper"]) < 1e-3


def test_without_gravity_nothing_sags():
    result = run_scenario(load_scenario("hold"), make_backend("mujoco"), duration=1.0)
    assert np.linalg.norm(result.data["x_m"][-1] - result.data["x_d"][-1]) < 1e-3


# -- u_g, the compensation (control/gravity.py) --------------------------------------------------------
def _inertial(chain):
    return (chain.parent, chain.placement_rot, chain.placement_pos, chain.axis, chain.mass, chain.lever)


@pytest.mark.parametrize("g", [(0.0, 0.0, -9.81), (3.0, -2.0, 1.0)])
def test_the_hands_gravity_torque_is_pinocchios_and_the_plants(kinematics, rng, g):
    """g(q) of the controller's model against Pinocchio's computeGeneralizedGravity and against
    the finite-difference gradient of the plant's own gravity energy (sim/backends/hand_dynamics.py)."""
    import pinocchio as pin

    from blindgrasp.control.gravity import hand_gravity
    from blindgrasp.sim.backends.hand_dynamics import chain_args, gravity_energy
    from tests.finite_differences import gradient

    model, data = kinematics.model, kinematics.data
    gravity = np.array(g)
    model.gravity.linear[:] = gravity
    try:
        for _ in range(10):
            q = rng.uniform(-np.pi, np.pi, 13)
            torque, energy = hand_gravity(q, gravity, *_inertial(kinematics.chain))
            np.testing.assert_allclose(torque, pin.computeGeneralizedGravity(model, data, q), atol=1e-12)
            plant = chain_args(kinematics.chain)[:-1]
            np.testing.assert_allclose(torque, gradient(lambda qq: gravity_energy(qq, gravity, *plant), q), atol=1e-8)
            assert energy == pytest.approx(gravity_energy(q, gravity, *plant), abs=1e-15)
    finally:
        model.gravity.linear[:] = 0.0


def test_u_g_is_the_gradient_of_its_potential(controller, kinematics, rng):
    """u_g = -dP_g/dq (finite differences of the potential the controller reports), it pushes the
    object up with a third of its weight per tip, and it is zero when off."""
    from blindgrasp.control import Gains, Targets, Terms
    from tests.conftest import Q_PAPER
    from tests.finite_differences import gradient

    g, m = np.array([0.0, 0.0, -9.81]), 0.05
    only = Terms(u_s=False, u_x=False, u_r=False, u_g=True)
    x0 = kinematics.tips(Q_PAPER).x0
    targets = Targets(x0.mean(0), np.eye(3))
    for _ in range(5):
        q = Q_PAPER + rng.uniform(-0.2, 0.2, 13)
        out = controller(q, np.zeros(13), Gains(), targets, only, g, m)
        grad = gradient(lambda qq: controller(qq, np.zeros(13), Gains(), targets, only, g, m).potential, q)
        np.testing.assert_allclose(out.u, -grad, atol=1e-8)
    hand_only = controller(Q_PAPER, np.zeros(13), Gains(), targets, only, g, 0.0).u
    tips = kinematics.tips(Q_PAPER)
    weight = controller(Q_PAPER, np.zeros(13), Gains(), targets, only, g, m).u - hand_only
    lift = np.tile([0.0, 0.0, m * 9.81 / 3.0], 3)  # each tip pushes the object up with m g / 3
    np.testing.assert_allclose(weight, tips.jac.T @ lift, atol=1e-12)
    off = controller(Q_PAPER, np.zeros(13), Gains(), targets, Terms(u_s=False, u_x=False, u_r=False), g, m)
    np.testing.assert_array_equal(off.u, 0.0)


@pytest.mark.parametrize("name", ["mujoco", "paper"])
def test_energy_never_rises_with_u_g_under_gravity(name):
    """Passivity with the compensation on: it is a gradient, so the total energy (with P_g) of a
    held grasp under gravity can only fall."""
    from blindgrasp.control import Targets, Terms
    from tests.conftest import assert_energy_never_rises

    backend = make_backend(name)
    backend.set_gravity((0.0, 4.0, -9.0))
    backend.set_terms(Terms(u_g=True))
    backend.reset()
    backend.step(round(0.1 / backend.dt))  # past the first settling
    x_m0, r0 = backend.grasp_frame
    backend.set_targets(Targets(x_m0 + [0.0, 0.0, 0.004], r0))  # held from here: the fingers lift it 4 mm
    assert_energy_never_rises(backend, 0.3)


@pytest.fixture(scope="module")
def compensated():
    scenario = dataclasses.replace(load_scenario("gravity-hold"), duration=3.0)
    from blindgrasp.app.api import with_overrides

    return {
        (name, axis): run_scenario(with_overrides(scenario, axis, u_g=True), make_backend(name))
        for name in ("mujoco", "paper")
        for axis in ("-z", "+x", "-y")
    }


def test_u_g_takes_the_sag_away_along_every_axis(compensated):
    """gravity-hold with u_g: x_M stays within 1.5 mm of x_d (22 mm without), on both backends."""
    for key, result in compensated.items():
        d, s = result.data, result.summary
        assert result.error is None and not s["detached"], key
        assert np.linalg.norm(d["x_m"][-1] - d["x_d"][-1]) < 1.5e-3, key
