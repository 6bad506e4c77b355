"""The forces observer (control/force_observer.py): contact forces from q, q_dot and u alone, the
cone use, the slip flags, the blind observer that survives slip, the reflex, and what a run says of
them (sim/forces.py)."""

import inspect

import numpy as np
import pinocchio as pin
import pytest

from blindgrasp.control import Terms
from blindgrasp.control.errors import ConfigError
from blindgrasp.control.force_observer import (
    K_O,
    SLIP_ON,
    Feel,
    ForceObserver,
    check_feel,
    contact_jacobian,
    force_of_torque,
    momentum_terms,
)
from blindgrasp.control.kinematics import FINGER_SLICES, NQ, HandKinematics, joint_frames, tip_poses
from blindgrasp.control.observer import BlindObserver, object_twist, rolling_rows, slip_twist
from blindgrasp.sim.backends.checks import ModelError
from blindgrasp.sim.backends.fingertip import pair_friction
from blindgrasp.sim.backends.hand_dynamics import chain_args, gravity_energy, kinetic_energy
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.backends.paper import PaperBackend
from blindgrasp.sim.explain import declared_knowledge
from blindgrasp.sim.forces import detections, false_alarms, force_errors, force_summary, slip_events, slip_speed
from blindgrasp.sim.run import FELT, RECORDED, run_scenario
from blindgrasp.sim.scenario import load_scenario, parse_scenario
from tests.finite_differences import jacobian
from tests.observed_runs import observed

HAND = HandKinematics()
CHAIN = HAND.chain
GRASP_Q = np.array([0.0, -0.91, -0.83, 0.25, 0.0, 1.09, 0.95, -0.35, 0.0, 0.0, 2.05, -0.95, -0.35])


def _terms(q, qd, gravity=(0.0, 0.0, 0.0)):
    rot, pos = joint_frames(q, *CHAIN[:4])
    return momentum_terms(
        rot, pos, qd, np.asarray(gravity, float), CHAIN.parent, CHAIN.axis, CHAIN.mass, CHAIN.lever, CHAIN.inertia
    )


# -- the hand's equation of motion, (F1): every derivative against finite differences -----------------
def test_the_momentum_is_dT_dqdot_and_C_transpose_qdot_is_dT_dq():
    rng = np.random.default_rng(1)
    inertial = chain_args(CHAIN)
    for _ in range(3):
        q, qd = GRASP_Q + rng.normal(0, 0.3, NQ), rng.normal(0, 2.0, NQ)
        p, dT, g = _terms(q, qd)
        np.testing.assert_allclose(p, jacobian(lambda v: kinetic_energy(q, v, *inertial), qd), rtol=1e-6, atol=1e-10)
        np.testing.assert_allclose(dT, jacobian(lambda x: kinetic_energy(x, qd, *inertial), q), rtol=1e-6, atol=1e-10)
        np.testing.assert_array_equal(g, 0.0)  # weightless
        assert np.abs(dT).max() > 1e-4  # the check has something to see


def test_the_gravity_torque_is_dV_dq():
    gravity = np.array([0.0, -3.0, -9.81])
    q = GRASP_Q + 0.1
    g = _terms(q, np.zeros(NQ), gravity)[2]
    energy = lambda x: gravity_energy(x, gravity, *CHAIN[:4], CHAIN.mass, CHAIN.lever)  # noqa: E731
    np.testing.assert_allclose(g, jacobian(energy, q), rtol=1e-6, atol=1e-10)
    assert np.abs(g).max() > 1e-3


def test_the_momentum_terms_are_pinocchios():
    """p = M q_dot (crba), C^T q_dot (computeCoriolisMatrix), g (computeGeneralizedGravity) to 1e-12."""
    model, data = HAND.model, HAND.data
    gravity = np.array([0.0, 0.0, -9.81])
    model.gravity.linear[:] = gravity
    rng = np.random.default_rng(2)
    q, qd = GRASP_Q + rng.normal(0, 0.2, NQ), rng.normal(0, 1.0, NQ)
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(model, data, q, qd)
    p, dT, g = _terms(q, qd, gravity)
    np.testing.assert_allclose(p, M @ qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dT, C.T @ qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g, pin.computeGeneralizedGravity(model, data, q), rtol=0, atol=1e-12)


def test_the_contact_jacobian_moves_the_material_point_at_the_contact():
    """J_c,j q_dot is the velocity of the tip's point at p_j = x_0j - rho n (F2), by finite differences
    of that point carried by the fingertip link."""
    q0 = GRASP_Q.copy()
    tips = HAND.tips(q0)
    rots0, centres0 = tip_poses(q0[None], *CHAIN[:6])
    n, rho = np.array([0.3, -0.8, 0.52]) / np.linalg.norm([0.3, -0.8, 0.52]), 0.0072
    for j in range(3):
        point0 = centres0[0, j] - rho * n

        def carried(q, j=j, point0=point0):
            rots, centres = tip_poses(np.asarray(q)[None], *CHAIN[:6])
            return centres[0, j] + rots[0, j] @ rots0[0, j].T @ (point0 - centres0[0, j])

        J = contact_jacobian(tips.jac, tips.jac_angular, j, n, rho)
        np.testing.assert_allclose(J, jacobian(carried, q0)[:, FINGER_SLICES[j]], rtol=0, atol=1e-8)


def test_a_force_comes_back_from_its_joint_torque():
    tips = HAND.tips(GRASP_Q)
    J = contact_jacobian(tips.jac, tips.jac_angular, 2, np.array([0.0, -1.0, 0.0]), 0.008)
    F = np.array([0.1, -0.5, 0.3])
    np.testing.assert_allclose(force_of_torque(J, J.T @ F), F, rtol=1e-12)
    assert np.isnan(force_of_torque(np.zeros((3, 4)), np.ones(4))).all()  # singular: no force, said so


# -- the observer in the kernels against the truth (the goals) ----------------------------------
@pytest.mark.parametrize("backend", ["mujoco", "paper"])
def test_paper_steps_forces_within_three_percent(backend):
    s, data = observed("paper-steps", backend).summary, observed("paper-steps", backend).data
    assert s["force_error_normal_rel"] <= 0.03
    late = data["t"] >= 0.1
    mean_normal = data["f_true"][late][:, :, 0].mean(axis=0).min()
    if backend == "mujoco":  # against MuJoCo's own contact forces
        assert s["force_error_tangential_rms_N"] <= 0.1 * mean_normal
    assert 0.0 < s["force_error_normal_rms_N"] <= 0.03 * data["f_true"][late][:, :, 0].mean()


def test_the_z_tap_slip_is_flagged_within_20_ms():
    s = observed("hard-tap", "mujoco").summary
    assert s["slip_events"] >= 1 and s["slip_detected"] is True
    assert s["slip_detection_delay_s"] <= 0.02
    assert s["false_slip_alarms"] == 0


@pytest.mark.parametrize("scenario", ["paper-steps", "x-step", "tap"])
def test_no_false_alarm(scenario):
    assert observed(scenario, "mujoco").summary["false_slip_alarms"] == 0


@pytest.mark.parametrize("scenario", ["paper-steps", "x-step", "tap", "hard-tap"])
def test_the_papers_model_raises_no_flag_at_all(scenario):
    """Its rolling constraints hold any tangential load: the cone use there is what a mu = 1.5 tip
    would need (above 1 on the hard tap), and no flag goes up."""
    result = observed(scenario, "paper")
    assert not result.data["slip_flag"].any()
    assert result.summary["slip_events"] == 0 and result.summary["false_slip_alarms"] == 0
    assert np.isfinite(result.data["cone_use"][result.data["t"] >= 0.1]).all()


def test_the_observer_survives_the_z_tap_slip():
    aware, rows_only = observed("hard-tap", "mujoco"), observed("hard-tap", "mujoco", slip_aware=False)
    assert rows_only.summary["observer_angle_error_deg"] > 10.0  # the rows alone take the slide for rolling
    assert aware.summary["observer_angle_error_deg"] <= 3.0
    assert aware.summary["observer_angle_error_max_deg"] <= 3.0


@pytest.mark.parametrize(("scenario", "bound"), [("paper-steps", 0.6), ("tap", None), ("x-step", None)])
def test_slip_handling_does_no_harm_where_little_slips(scenario, bound):
    aware = observed(scenario, "mujoco").summary["observer_angle_error_deg"]
    rows_only = observed(scenario, "mujoco", slip_aware=False).summary["observer_angle_error_deg"]
    assert aware <= (rows_only if bound is None else bound)


@pytest.mark.parametrize("scenario", ["paper-steps", "hard-tap"])
def test_on_the_papers_model_the_observer_stays_within_a_hundredth(scenario):
    assert observed(scenario, "paper").summary["observer_angle_error_deg"] <= 0.01


def test_the_forces_need_only_q_qdot_and_u_of_a_recorded_run():
    """Fed a run's recorded q, q_dot and u (1 kHz) and the blind observer's estimate from q, q_dot,
    ForceObserver finds the contact forces the kernels found at 4 kHz, within the 1 ms hold of u
    (the controller's torque changes four times between samples)."""
    data = observed("paper-steps", "mujoco").data
    backend = MujocoBackend()
    assert list(inspect.signature(ForceObserver.run).parameters) == ["self", "qs", "qds", "us", "estimates"]
    dt = float(data["t"][1] - data["t"][0])
    declared = declared_knowledge("mujoco", backend.radii, backend.mjcf, data["x"][0], data["R"][0])
    x_est, R_est = BlindObserver(backend.controller.kinematics, declared, dt).run(data["q"], data["qd"])
    feel = backend.kernel_groups().observer.felt.feel
    observer = ForceObserver(backend.controller.kinematics.chain, declared.known(), feel, dt)
    face, cone, codes = observer.run(data["q"], data["qd"], data["u"], np.hstack([x_est, R_est.reshape(-1, 9)]))
    late = data["t"] >= 0.1
    rel, normal, tangential = force_errors(face[late], data["f_true"][late])
    assert rel <= 0.02 and tangential <= 0.03  # 0.74 %, 13 mN measured (the kernels': 0.40 %, 3 mN)
    apart = np.abs(face[late, :, 0] - data["f_est"][late, :, 0]).max()
    assert 0.0 < apart <= 0.1  # not the same numbers (1 kHz against 4 kHz), the same forces (0.045 N)


# -- the slip-aware step ---------------------------------------------------------------------------------
def test_a_slipping_finger_keeps_the_row_across_its_force_and_euler_fills_the_rest():
    backend = PaperBackend()
    backend.apply_scenario(load_scenario("paper-steps"))
    backend.set_targets(load_scenario("paper-steps").setpoints[1].targets(*backend.grasp_frame))
    backend.step(round(0.05 / backend.dt))
    snap = backend.snapshot()
    tips = backend.controller.kinematics.tips(snap.q)
    known = declared_knowledge("paper", backend.radii, backend.mjcf, snap.x, snap.R).known()
    args = (tips.x0, tips.jac, tips.jac_angular, snap.qd, snap.x, snap.R)
    twist = np.concatenate([snap.v, snap.omega])
    forces = np.array([[0.6, 0.0, 0.0], [0.0, 0.5, 0.2], [0.0, -0.5, 0.1]])
    held = slip_twist(*args, known, np.zeros(3), forces, twist, 2e-4)  # all hold: Euler's rows barely count
    np.testing.assert_allclose(held, object_twist(*args, *known[:6]), rtol=0, atol=1e-5 * np.abs(twist).max())
    A, b = rolling_rows(*args, *known[:6])
    slipped = slip_twist(*args, known, np.array([0.0, 1.0, 0.0]), forces, twist, 2e-4)
    keep = [0, 1, 4, 5]  # index and thumb hold
    np.testing.assert_allclose(A[keep] @ slipped, b[keep], rtol=0, atol=1e-6 * np.abs(b).max())
    t1, t2 = snap.R[:, 0], snap.R[:, 2]  # the middle finger's face tangents (TANGENTS[1] = x, z)
    f1, f2 = forces[1] @ t1, forces[1] @ t2
    across = (-f2 * A[2] + f1 * A[3]) / np.hypot(f1, f2)
    assert across @ slipped == pytest.approx((-f2 * b[2] + f1 * b[3]) / np.hypot(f1, f2), abs=1e-6 * np.abs(b).max())
    assert not np.allclose(slipped, held)  # the row along the force is gone: Euler decides that one
    lost = slip_twist(*args, known, np.array([0.0, 2.0, 2.0]), forces, twist, 2e-4)  # only the index left
    np.testing.assert_allclose(A[:2] @ lost, b[:2], rtol=0, atol=1e-6 * np.abs(b).max())


def test_with_the_forces_observer_off_nothing_else_changes():
    """The physics never reads the forces observer (with the reflex off, steering the virtual frame): on
    or off, told to the blind observer or not, every array but the observers' is the same, bit for bit;
    not told, the estimate too."""
    scenario = load_scenario("paper-steps")
    runs = {}
    for mode in ((False, True), (True, False), (True, True)):
        backend = MujocoBackend()
        backend.set_force_observer(*mode)
        runs[mode] = run_scenario(scenario, backend, duration=1.5).data
    off, told_nothing, told = runs[(False, True)], runs[(True, False)], runs[(True, True)]
    for name in RECORDED:
        if name in FELT:
            continue
        np.testing.assert_array_equal(off[name], told_nothing[name], err_msg=name)
        if name not in ("x_est", "R_est"):
            np.testing.assert_array_equal(off[name], told[name], err_msg=name)
    assert np.isnan(off["f_est"]).all() and not off["slip_flag"].any() and (off["squeeze"] == 1.0).all()
    assert np.isfinite(told["f_est"][1:]).all()
    assert not np.array_equal(off["x_est"], told["x_est"])  # the slips of the first 20 ms were flagged


# -- the reflex -----------------------------------------------------------------------------------------
def test_the_reflex_holds_the_z_tap():
    plain, reflex = observed("hard-tap", "mujoco"), observed("hard-tap", "mujoco", reflex=True)
    during = lambda r: r.data["slip"][:, 1][-1] - r.data["slip"][:, 1][np.searchsorted(r.data["t"], 0.5)]  # noqa: E731
    assert during(plain) > 2e-3  # the middle tip slides millimetres ...
    assert during(reflex) < 0.05 * during(plain)  # ... and with the reflex a few hundredths of that
    assert reflex.summary["slip_events"] < plain.summary["slip_events"]
    t, squeeze = reflex.data["t"], reflex.data["squeeze"]
    assert (squeeze[t < 0.5] == 1.0).all() and squeeze.max() > 1.5  # it fired at the tap, not before
    assert (plain.data["squeeze"] == 1.0).all()


def test_the_reflex_is_a_term_off_by_default():
    assert Terms().reflex is False
    table = {"name": "r", "duration": 0.1, "terms": {"reflex": True}}
    assert parse_scenario(table).terms.reflex is True
    assert load_scenario("z-tap").terms is None  # the packaged scenarios leave it to the run
    with pytest.raises(ConfigError, match="terms.reflex"):
        parse_scenario({"name": "r", "duration": 0.1, "terms": {"reflex": 1}})


def test_run_reflex_flag(tmp_path):
    from blindgrasp.app.cli import main

    out = tmp_path / "run"
    assert (
        main(["run", "--scenario", "z-tap", "--duration", "0.56", "--reflex", "--no-figures", "--out", str(out)]) == 0
    )
    with np.load(out / "trajectory.npz") as npz:
        assert npz["squeeze"].max() > 1.5 and npz["f_est"].shape == (len(npz["t"]), 3, 3)
        assert npz["cone_use"].shape == npz["slip_flag"].shape == (len(npz["t"]), 3)


# -- what a run says of them (sim/forces.py), on made-up samples ------------------------------------------
def _samples(n=400, dt=1e-3):
    t = np.arange(n) * dt
    return t, np.zeros((n, 3)), np.zeros((n, 3))


def test_a_slip_event_is_faster_than_1_mm_s_for_5_ms():
    t, slip, _ = _samples()
    speed = np.zeros((len(t), 3))
    speed[100:105, 0] = 2e-3  # 5 samples: slid from t[99] to t[104], 5 ms: an event
    speed[200:204, 1] = 5e-3  # 4 ms: not one
    speed[300:310, 2] = 0.9e-3  # too slow
    slip = np.cumsum(speed * 1e-3, axis=0)
    np.testing.assert_allclose(slip_speed(t, slip), speed, atol=1e-12)
    assert slip_events(t, speed) == [(0, pytest.approx(0.099), pytest.approx(0.104))]


def test_detection_delay_and_false_alarms():
    t, _, flags = _samples()
    speed = np.zeros((len(t), 3))
    speed[100:120, 1] = 0.01
    events = slip_events(t, speed)
    assert detections(t, flags, events) == [None]  # missed
    flags[107:130, 1] = 1.0
    assert detections(t, flags, events) == [pytest.approx(0.008)]  # from t[99]
    flags[90:95, 1] = 1.0  # foreseen: within 20 ms before
    assert detections(t, flags, events) == [pytest.approx(-0.009)]
    assert false_alarms(t, flags, speed) == 0
    flags[300:302, 0] = 1.0  # no slip of that finger anywhere near
    flags[200:203, 1] = 1.0  # the middle slid until t = 0.119: 81 ms before, too far
    assert false_alarms(t, flags, speed) == 2


def test_the_summary_of_a_perfect_and_of_an_absent_estimate():
    t, slip, flags = _samples()
    f_true = np.tile([0.5, 0.1, -0.2], (len(t), 3, 1))
    data = {"t": t, "slip": slip, "slip_flag": flags, "f_true": f_true, "f_est": f_true.copy()}
    s = force_summary(data)
    assert s["force_error_normal_rel"] == 0.0 and s["force_error_tangential_rms_N"] == 0.0
    assert s["slip_events"] == 0 and s["slip_detected"] is None and s["slip_detection_delay_s"] is None
    data["f_est"] = f_true + [0.01, 0.0, 0.03]
    s = force_summary(data)
    assert s["force_error_normal_rel"] == pytest.approx(0.02) and s["force_error_normal_rms_N"] == pytest.approx(0.01)
    assert s["force_error_tangential_rms_N"] == pytest.approx(0.03)
    data["f_est"] = np.full_like(f_true, np.nan)  # the forces observer was off
    assert set(force_summary(data).values()) == {None}


# -- bad input -------------------------------------------------------------------------------------------
def test_bad_settings_are_refused(tmp_path):
    backend = MujocoBackend()
    known = backend.kernel_groups().observer.known
    feel = Feel(pair_friction(backend.mjcf), 1.0, K_O, 1)
    with pytest.raises(ConfigError, match="step"):
        ForceObserver(CHAIN, known, feel, dt=0.0)
    with pytest.raises(ConfigError, match="K_O"):
        check_feel(feel._replace(gain=-1.0))
    with pytest.raises(ConfigError, match="mu"):
        check_feel(feel._replace(mu=np.array([1.5, 0.0, 1.5])))
    with pytest.raises(ConfigError, match="gravity"):
        ForceObserver(CHAIN, known, feel, 1e-3, gravity=(0.0, np.nan, 0.0))
    observer = ForceObserver(CHAIN, known, feel, 1e-3)
    with pytest.raises(ConfigError, match="shape"):
        observer.run(np.zeros((5, NQ)), np.zeros((5, NQ)), np.zeros((4, NQ)), np.zeros((5, 12)))
    with pytest.raises(ConfigError, match="estimates"):
        observer.run(np.zeros((5, NQ)), np.zeros((5, NQ)), np.zeros((5, NQ)), np.zeros((5, 7)))
    bad = tmp_path / "hand.xml"
    bad.write_text(backend.mjcf.read_text().replace('name="contact_thumb"', 'name="contact_other"'))
    with pytest.raises(ModelError, match="contact_thumb"):
        pair_friction(bad)


def test_mu_is_the_mjcfs_pair_friction():
    backend = MujocoBackend()
    np.testing.assert_array_equal(pair_friction(backend.mjcf), backend.model.pair_friction[backend._pairs, 0])
    assert backend.kernel_groups().observer.felt.feel.mu.tolist() == [1.5, 1.5, 1.5]
    assert SLIP_ON < 1.0  # a sliding tip's cone use is 1: the flag must be reachable
