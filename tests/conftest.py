"""Shared fixtures: the models are loaded once per test session."""

import mujoco
import numpy as np
import pytest

from app.viser_client import wait_until  # noqa: F401  (the tests' one polling helper)
from control import BlindController, HandKinematics
from control.paths import HAND_XML

# Table I initial joint angles (index, middle, thumb).
Q_PAPER = np.array([0.0, -0.91, -0.83, 0.25, 0.0, 1.09, 0.95, -0.35, 0.0, 0.0, 2.05, -0.95, -0.35])


@pytest.fixture(scope="session")
def mj_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(HAND_XML))


@pytest.fixture(scope="session")
def kinematics() -> HandKinematics:
    return HandKinematics()


@pytest.fixture(scope="session")
def controller(kinematics) -> BlindController:
    return BlindController(kinematics)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20100503)


def random_grasp_q(rng: np.random.Generator, scale: float = 0.3) -> np.ndarray:
    """A joint configuration near the paper's grasp (tips well apart, frame defined)."""
    return Q_PAPER + rng.uniform(-scale, scale, size=13)


def assert_energy_never_rises(backend, seconds: float, sample_dt: float = 1e-3) -> None:
    """Total energy sampled every sample_dt with the targets held: it may fall, never rise."""
    steps = round(sample_dt / backend.dt)
    energy = [backend.checked_snapshot().energy]
    for _ in range(round(seconds / sample_dt)):
        backend.step(steps)
        energy.append(backend.checked_snapshot().energy)
    rise = np.diff(energy)
    assert rise.max() <= 1e-9 * energy[0], f"energy rose by {rise.max():.2e} J"
    assert energy[-1] < energy[0]


@pytest.fixture
def app():
    """The web app on a free port, MuJoCo backend, the `hold` scenario, its simulation running."""
    from app.server import build_app
    from sim.mujoco_backend import MujocoBackend
    from sim.scenario import load_scenario

    application = build_app(MujocoBackend(), load_scenario("hold"), port=0)
    application.loop.start()
    yield application
    application.stop()
