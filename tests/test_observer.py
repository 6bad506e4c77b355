"""The blind observer (control/observer.py): the object's pose from q and q_dot alone."""

import inspect

import numpy as np
import pytest

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.observer import BlindObserver, object_twist
from blindgrasp.control.rotations import rotation_angle_deg
from blindgrasp.sim.backends.paper import PaperBackend
from blindgrasp.sim.explain import declared_knowledge
from blindgrasp.sim.scenario import load_scenario
from tests.observed_runs import observed


def test_on_the_paper_model_the_observer_follows_the_object():
    s = observed("paper-steps", "paper").summary
    assert s["observer_angle_error_deg"] <= 0.1
    assert s["observer_angle_error_deg"] <= 0.05 * s["mismatch_angle_deg"]
    assert s["observer_angle_error_max_deg"] <= 0.2
    assert s["observer_position_error_m"] <= 5e-5


def test_on_mujoco_the_observer_stays_within_a_degree():
    s = observed("paper-steps", "mujoco").summary
    assert s["observer_angle_error_deg"] <= 1.0
    assert s["observer_angle_error_deg"] <= 0.1 * s["mismatch_angle_deg"]  # the estimate beats the virtual frame


def test_the_observer_needs_only_q_and_qd_of_a_recorded_run():
    data = observed("paper-steps", "paper").data
    backend = PaperBackend()
    declared = declared_knowledge("paper", backend.radii, backend.mjcf, data["x"][0], data["R"][0])  # x(0), R(0)
    observer = BlindObserver(backend.controller.kinematics, declared, dt=float(data["t"][1] - data["t"][0]))
    for method, names in ((observer.start, ["q", "qd"]), (observer.advance, ["qs", "qds"])):
        assert list(inspect.signature(method).parameters) == names  # nothing else goes in after the grasp
    x_est, R_est = observer.run(data["q"].copy(), data["qd"].copy())
    np.testing.assert_allclose(x_est, data["x_est"], atol=1e-12)  # what the run recorded, block by block
    np.testing.assert_allclose(R_est, data["R_est"], atol=1e-12)
    assert rotation_angle_deg(R_est[-1] @ data["R"][-1].T) <= 0.1


def test_the_rolling_rows_give_the_true_twist_on_the_true_state():
    """An independent check of the rows: the paper model's true state satisfies (1)-(7) to 1e-8,
    so the rows at the TRUE pose, solved, give the TRUE (v, omega)."""
    backend = PaperBackend()
    scenario = load_scenario("paper-steps")
    backend.apply_scenario(scenario)
    backend.set_targets(scenario.setpoints[1].targets(*backend.grasp_frame))  # the step: everything moves
    backend.step(round(0.05 / backend.dt))
    snap = backend.snapshot()
    tips = backend.controller.kinematics.tips(snap.q)
    declared = declared_knowledge("paper", backend.radii, backend.mjcf, snap.x, snap.R)
    twist = object_twist(tips.x0, tips.jac, tips.jac_angular, snap.qd, snap.x, snap.R, *declared[:6])
    truth = np.concatenate([snap.v, snap.omega])
    assert np.linalg.norm(truth[3:]) > 1e-2  # it turns: the check has something to see
    np.testing.assert_allclose(twist, truth, rtol=0, atol=1e-6 * np.abs(truth).max())


def test_bad_observer_settings_are_refused():
    backend = PaperBackend()
    declared = declared_knowledge("paper", backend.radii, backend.mjcf, np.zeros(3), np.eye(3))
    with pytest.raises(ConfigError, match="step"):
        BlindObserver(backend.controller.kinematics, declared, dt=0.0)
    with pytest.raises(ConfigError, match="contact_depth"):
        BlindObserver(backend.controller.kinematics, declared._replace(contact_depth=2.0), dt=1e-3)
    observer = BlindObserver(backend.controller.kinematics, declared, dt=1e-3)
    with pytest.raises(ConfigError, match="started"):
        observer.advance(np.zeros((2, 13)), np.zeros((2, 13)))
