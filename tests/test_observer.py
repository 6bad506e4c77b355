"""The blind observer (control/observer.py): the object's pose from q and q_dot alone."""

import inspect

import numpy as np
import pytest

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.observer import BlindObserver, object_twist
from blindgrasp.control.rotations import rotation_angle_deg
from blindgrasp.sim.backends.paper import PaperBackend
from blindgrasp.sim.backends.snapshot import ROW
from blindgrasp.sim.explain import declared_knowledge
from blindgrasp.sim.scenario import load_scenario
from tests.observed_runs import BACKENDS, observed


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
    """Fed the run's recorded q, q_dot (1 kHz) and nothing else, the observer of control/observer.py
    finds what the backend's kernel found at the control rate (5 kHz): they differ by the 1 ms
    step's integration error (Heun's, O(dt^2); 0.023 deg at most, 0.016 at the end, measured),
    bounded here by 0.05 deg and 5 um: the 1 kHz estimate's own error against the truth (0.056 deg,
    2.7 um before the observer moved into the kernels)."""
    data = observed("paper-steps", "paper").data
    backend = PaperBackend()
    declared = declared_knowledge("paper", backend.radii, backend.mjcf, data["x"][0], data["R"][0])  # x(0), R(0)
    observer = BlindObserver(backend.controller.kinematics, declared, dt=float(data["t"][1] - data["t"][0]))
    for method, names in ((observer.start, ["q", "qd"]), (observer.advance, ["qs", "qds"])):
        assert list(inspect.signature(method).parameters) == names  # nothing else goes in after the grasp
    x_est, R_est = observer.run(data["q"].copy(), data["qd"].copy())
    apart = rotation_angle_deg(R_est @ np.swapaxes(data["R_est"], 1, 2))
    assert 0.0 < apart.max() <= 0.05  # different steps: not the same numbers, the same estimate
    assert np.abs(x_est - data["x_est"]).max() <= 5e-6
    assert rotation_angle_deg(R_est[-1] @ data["R"][-1].T) <= 0.1


@pytest.mark.parametrize(("backend_name", "every", "within_deg"), [("paper", 1, 0.1), ("mujoco", 4, 1.0)])
def test_the_kernels_observer_steps_each_control_step(backend_name, every, within_deg):
    """The backend's compiled kernel steps the observer every control step from the q, q_dot the
    controller sees, started at the reset (the grasp): fed those samples (every physics step's
    row, taken at the control steps), BlindObserver gives the same estimate to rounding (1e-12:
    it is the same compiled step, observer_step), and the rows between control steps hold it. (Told
    nothing of slip: BlindObserver has q and q_dot only; tests/test_force_observer.py checks the
    slip-aware step.)"""
    backend = BACKENDS[backend_name](control_every=every)
    backend.set_force_observer(slip_aware=False)
    scenario = load_scenario("paper-steps")
    backend.apply_scenario(scenario)
    first = backend.sample_row()
    backend.set_targets(scenario.setpoints[1].targets(*backend.grasp_frame))  # the step: everything moves
    rows = backend.record(round(0.1 / backend.dt), 1)
    x_row, R_row = rows[:, ROW["x_est"]], rows[:, ROW["R_est"]].reshape(-1, 3, 3)
    np.testing.assert_array_equal(first[ROW["x_est"]], first[ROW["x"]])  # the declared x(0), R(0) at the grasp
    np.testing.assert_array_equal(first[ROW["R_est"]], first[ROW["R"]])
    declared = declared_knowledge(
        backend_name, backend.radii, backend.mjcf, first[ROW["x"]], first[ROW["R"]].reshape(3, 3)
    )
    observer = BlindObserver(backend.controller.kinematics, declared, dt=every * backend.dt)
    observer.start(first[ROW["q"]], first[ROW["qd"]])
    control = rows[every - 1 :: every]  # the rows of the steps the controller (and the observer) ran at
    x_est, R_est = observer.advance(control[:, ROW["q"]], control[:, ROW["qd"]])
    np.testing.assert_allclose(x_est, x_row[every - 1 :: every], rtol=0, atol=1e-12)
    np.testing.assert_allclose(R_est, R_row[every - 1 :: every], rtol=0, atol=1e-12)
    held = np.repeat(x_row[every - 1 :: every], every, axis=0)[: len(rows) - every + 1]
    np.testing.assert_array_equal(x_row[every - 1 :], held)  # between control steps the estimate holds
    moved = rotation_angle_deg(R_row[-1] @ R_row[0].T)
    assert moved > 0.01  # the object turned (the check has something to see) ...
    assert rotation_angle_deg(R_row[-1] @ rows[-1, ROW["R"]].reshape(3, 3).T) < within_deg  # ... and it followed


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
