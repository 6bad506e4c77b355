"""The paper's own dynamics: energy, constraints, rest, the object's equations, the CLI."""

import json

import numpy as np
import pinocchio as pin
import pytest

from blindgrasp.app.cli import main
from blindgrasp.control import Terms
from blindgrasp.sim.backends.paper import PaperBackend
from blindgrasp.sim.backends.paper_kernels import NQ, contact_terms, paper_step
from blindgrasp.sim.run import run_scenario
from blindgrasp.sim.scenario import load_scenario
from tests.conftest import assert_energy_never_rises


def test_energy_never_rises_with_constant_targets():
    assert_energy_never_rises(PaperBackend(), seconds=0.5)


def test_rolling_constraints_hold():
    backend = PaperBackend()
    worst = 0.0
    for _ in range(100):
        backend.step(25)
        worst = max(worst, backend.snapshot().constraint_residual)
    assert worst < 1e-8
    assert backend.drift_max < 1e-5  # what the projection had to correct per step
    snap = backend.snapshot()
    assert snap.multipliers.shape == (6,) and np.all(np.isfinite(snap.multipliers))
    # The tangential forces that hold the grasp: not zero, and well below the normal forces.
    assert 1e-4 < np.abs(snap.multipliers).max() < 2.0


def _touching_state(backend: PaperBackend) -> None:
    """Move each finger (Gauss-Newton on its own joints) until its tip just touches its face; then
    set that state, as a restore does (the controller's read-outs at the new posture)."""
    from blindgrasp.control.kinematics import FINGER_SLICES

    for _ in range(30):
        _, (dr, normals, *_rest) = backend.state_terms()
        jl = backend.dyn.tips(backend.q).jac  # the physical hand's tip Jacobians
        for j, sl in enumerate(FINGER_SLICES):
            grad = -normals[j] @ jl[3 * j : 3 * j + 3, sl]  # d dr_j / d q_j
            backend.q[sl] -= dr[j] * grad / (grad @ grad)
    backend.set_state(backend.get_state())


def test_nothing_moves_without_torques_at_zero_deformation():
    """No torque, no deformation, no gravity: no force on anything, so 500 steps move nothing;
    the same state under gravity does move (the steps are taken, and integrate)."""
    backend = PaperBackend(terms=Terms(False, False, False))
    _touching_state(backend)
    np.testing.assert_allclose(backend.snapshot().dr, 0.0, atol=1e-12)
    np.testing.assert_allclose(backend.last_output.u, 0.0, atol=1e-15)  # every term off: no torque
    state, t0 = backend.get_state(), backend.time
    q0, x0, R0 = backend.q.copy(), backend.x.copy(), backend.R.copy()
    backend.step(500)
    assert backend.time == pytest.approx(t0 + 500 * backend.dt)
    assert np.abs(backend.v).max() < 1e-12
    np.testing.assert_allclose(backend.q, q0, atol=1e-12)
    np.testing.assert_allclose(backend.x, x0, atol=1e-14)
    np.testing.assert_allclose(backend.R, R0, atol=1e-14)
    backend.set_state(state)
    backend.set_gravity(True)
    backend.step(500)  # the same posture under its weight: it falls (and the fingers with it)
    assert backend.v[NQ + 2] < -1e-3 and backend.x[2] < x0[2] - 1e-5


def test_object_equations_by_hand():
    """A normal force through the mass centre gives pure translation; off centre, the hand-made torque."""
    backend = PaperBackend()
    x, R = np.array([0.0, 0.0, 0.1]), np.eye(3)
    x0 = np.array([[0.0275 - 0.002, 0.0, 0.1], [0.0, 0.05, 0.1], [0.0, -0.05, 0.1]])  # index 2 mm in, on axis
    jl, ja = np.zeros((9, NQ)), np.zeros((9, NQ))
    dr, normals, points, G, S, A, f, b_t = contact_terms(
        x0, jl, ja, x, R, np.zeros(NQ + 6), backend.radii, backend.half_size
    )
    assert dr[0] == pytest.approx(0.002) and f[0] == pytest.approx(3e4 * 0.002**2)
    wrench = -G[0, NQ:] * f[0]  # the index's force on the object, (force, body-frame torque)
    np.testing.assert_allclose(wrench[:3], [-f[0], 0.0, 0.0])
    np.testing.assert_allclose(wrench[3:], 0.0, atol=1e-18)
    # 5 mm above the centre the same push turns the object: torque (x_0 - x) x (-f n).
    x0[0, 2] += 0.005
    _, _, _, G, _, A, f, _ = contact_terms(x0, jl, ja, x, R, np.zeros(NQ + 6), backend.radii, backend.half_size)
    torque = -G[0, NQ + 3 :] * f[0]
    np.testing.assert_allclose(torque, np.cross(x0[0] - x, [-f[0], 0.0, 0.0]), atol=1e-15)
    # (15) with its typo corrected: lambda_Yi's torque coefficient is (Z_i, 0, -D_i).
    D_i, Z_i = points[0][0] - x[0], x0[0, 2] - x[2]
    np.testing.assert_allclose(A[0, NQ + 3 :], [Z_i, 0.0, -D_i], atol=1e-15)


def test_one_step_obeys_the_object_equations():
    """One step of the integrator, moving: the object's momentum changes by what (14)-(15) say,
    m dx_dot/dt = -sum_j f_j n_j + m g + A_x^T lambda, I dw/dt + w x I w = torques + A_w^T lambda,
    with the normal forces (9), the torsion (10) and the multipliers the step reports."""
    backend = PaperBackend()
    backend.set_gravity(True)
    backend.step(200)  # under way: velocities and multipliers are not zero
    x0, jl, ja = backend._tips(backend.q)
    v = backend.v.copy()
    dr, normals, points, G, S, A, f, b_t = contact_terms(
        x0, jl, ja, backend.x, backend.R, v, backend.radii, backend.half_size
    )
    m_q = pin.crba(backend.model, backend.data, backend.q)
    h_q = pin.rnea(backend.model, backend.data, backend.q, v[:NQ], np.zeros(NQ))
    dt = backend.dt
    _, _, _, v_new, lam, _ = paper_step(
        backend.q,
        backend.x,
        backend.R,
        v,
        x0,
        jl,
        ja,
        m_q,
        h_q,
        backend.u_explicit,
        backend.damping,
        backend.radii,
        backend.half_size,
        backend.mass,
        backend.inertia,
        backend.gravity,
        dt,
        np.zeros_like(A),
        False,
        np.zeros(6),
    )
    assert np.abs(lam).max() > 1e-3 and np.abs(v[NQ:]).max() > 1e-6
    constraint = A.T @ lam
    contact = -(G.T @ f) - S.T @ (b_t * (S @ v))
    w = v[NQ + 3 :]
    force = contact[NQ : NQ + 3] + backend.mass * backend.gravity + constraint[NQ : NQ + 3]
    np.testing.assert_allclose(backend.mass * (v_new[NQ : NQ + 3] - v[NQ : NQ + 3]) / dt, force, rtol=1e-9, atol=1e-12)
    torque = contact[NQ + 3 :] + constraint[NQ + 3 :] - np.cross(w, backend.inertia * w)
    np.testing.assert_allclose(backend.inertia * (v_new[NQ + 3 :] - w) / dt, torque, rtol=1e-9, atol=1e-14)


def test_paper_steps_on_the_paper_model():
    result = run_scenario(load_scenario("paper-steps"), PaperBackend())
    s = result.summary
    assert result.error is None and not s["detached"]
    assert s["final_position_error_m"] < 1e-3 and s["final_attitude_error"] < 0.005
    assert s["max_constraint_residual"] < 1e-8
    assert 2.0 < s["mismatch_angle_deg"] < 15.0  # the slow creep the controller cannot see


def test_cli_run_and_compare(tmp_path):
    out = tmp_path / "paper"
    assert main(["run", "--backend", "paper", "--duration", "0.3", "--out", str(out), "--no-figures"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == "paper" and summary["max_constraint_residual"] < 1e-8
    cmp = tmp_path / "cmp"
    assert main(["compare", "--scenario", "paper-steps", "--duration", "0.3", "--out", str(cmp)]) == 0
    report = json.loads((cmp / "compare.json").read_text())
    # The band the two models agree within over the grasp's first 0.3 s (README: the largest
    # differences are the initial transient of the forces and, later, the rotation step).
    diff = report["difference"]
    assert diff["x_m"]["max"] < 3e-4 and diff["x"]["max"] < 4e-4, diff
    assert diff["r_virtual"]["max"] < 5e-3 and diff["f"]["rms"] < 0.03 and diff["f"]["max"] < 0.4, diff
    assert 0.0 < diff["R_angle_deg"]["max"] < 2.0 and diff["R_angle_deg"]["final"] <= diff["R_angle_deg"]["max"], diff
    assert set(report["summaries"]) == {"mujoco", "paper"}
    assert (cmp / "fig8_grasp_forces.png").stat().st_size > 5000
