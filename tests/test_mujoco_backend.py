"""The MuJoCo backend: the soft-fingertip law (squeeze test), the damping realisation, the CLI run."""

import json

import mujoco
import numpy as np
import pytest

from blindgrasp.app.cli import main
from blindgrasp.control import Gains, Terms
from blindgrasp.sim.backends.checks import SimulationDiverged
from blindgrasp.sim.backends.fingertip import K_F
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.recording import SNAPSHOT_COLUMNS
from blindgrasp.sim.run import EXPLAINED, FELT, TRAJECTORY, run_scenario
from blindgrasp.sim.scenario import load_scenario
from blindgrasp.sim.study.squeeze import SQUEEZE_RANGE_N, plot_squeeze, relative_error, squeeze_curve
from tests.conftest import assert_energy_never_rises

SUMMARY_KEYS = {
    "scenario",
    "backend",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
    "steps",
    "final_position_error_m",
    "final_attitude_error",
    "min_grasp_force_N",
    "detached",
    "final_joint_speed_rad_s",
    "final_object_speed_m_s",
    "mismatch_position_m",
    "mismatch_angle_deg",
    "max_slip_m",
    "max_constraint_residual",
    "interrupted",
    "dropped",
    "stop_reason",
    "max_push_N",
    "recovered",
    "tip_through",
    "friction_needed",
    "stop",
    "observer_angle_error_deg",
    "observer_angle_error_max_deg",
    "observer_position_error_m",
    "object_angle_error_deg",
    "object_position_error_m",
    "slip_angle_share_deg",
    "share_deg",
    "roll_m",
    "slip_m",
    "steer",
    # the forces observer's (issue 31: these names are a contract)
    "force_error_normal_rel",
    "force_error_normal_rms_N",
    "force_error_tangential_rms_N",
    "slip_events",
    "slip_detected",
    "slip_detection_delay_s",
    "false_slip_alarms",
}


@pytest.mark.parametrize("offset, bound", [((0.0, 0.0, 0.0), 0.11), ((0.0, 0.003, 0.003), 0.09)])
def test_squeeze_follows_eq9(tmp_path, offset, bound):
    """assets/README.md: within +-11 % of k_f dr^2 over 0.17-1.8 N at the paper posture, +-9 % 3 mm away."""
    curve = squeeze_curve(offset=offset)
    lo, hi = SQUEEZE_RANGE_N
    in_range = (curve[:, 3] >= lo) & (curve[:, 3] <= hi)
    assert in_range.sum() >= 12  # the sweep covers the range for all three fingers
    err = relative_error(curve[in_range])
    assert np.abs(err).max() < bound, f"worst deviation from k_f dr^2: {err[np.abs(err).argmax()]:+.1%}"
    assert plot_squeeze({"paper posture": curve}, tmp_path / "squeeze.png").stat().st_size > 10_000


def test_damping_realised_by_mujoco_equals_the_controllers_torque():
    """MuJoCo applies -C q_dot as joint damping; actuator + damper forces equal the controller's u."""
    backend = MujocoBackend()
    backend.step(400)  # moving: q_dot != 0
    d = backend.data
    mujoco.mj_forward(backend.model, d)
    out = backend.last_output
    assert np.abs(d.qvel[:13]).max() > 1e-3
    applied = d.qfrc_actuator[:13] + d.qfrc_damper[:13]
    np.testing.assert_allclose(applied, out.u, atol=1e-12)
    np.testing.assert_allclose(d.qfrc_damper[:13], -Gains().joint_damping * d.qvel[:13], atol=1e-15)
    backend.set_terms(Terms(u_s=False))  # the damping belongs to u_s: off with it
    assert np.all(backend.model.dof_damping[:13] == 0.0)


def test_the_joint_damping_is_integrated_implicitly():
    """The stiffest mode of the hand (C v = lambda M v, lambda about 1.05e4 1/s) is beyond what an
    explicit step of dt could take (dt lambda > 2: it would ring and grow). MuJoCo's step damps it
    instead (Euler's implicit joint damping, docs/derivations.md): kicked along that mode, the hand
    slows each step and never reverses."""
    backend = MujocoBackend()
    m = backend.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("paper").id)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    M = M[:13, :13]
    rates, modes = np.linalg.eig(np.linalg.solve(M, np.diag(m.dof_damping[:13])))
    k = int(np.argmax(rates.real))
    mode = modes[:, k].real
    assert m.opt.timestep * rates[k].real > 2.0  # an explicit step would ring
    d.qvel[:13] = mode
    speeds = []
    for _ in range(5):
        mujoco.mj_step(m, d)
        speeds.append(mode @ M @ d.qvel[:13] / (mode @ M @ mode))
    assert all(0.0 < b < a for a, b in zip([1.0, *speeds[:-1]], speeds, strict=True)), speeds


def test_island_discovery_is_off_and_changes_nothing():
    """hand.xml turns MuJoCo's island discovery off (docs/derivations.md: the grasp is one island
    and PGS does not solve by island): a second of paper-steps with it on again gives the same
    arrays, bit for bit."""
    from blindgrasp.sim.run import run_scenario
    from blindgrasp.sim.scenario import load_scenario

    scenario = load_scenario("paper-steps")
    runs = []
    for island in (False, True):
        backend = MujocoBackend()
        assert backend.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ISLAND
        if island:
            backend.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        runs.append(run_scenario(scenario, backend, duration=1.2).data)
    for name in ("q", "qd", "x", "R", "f", "slip", "x_est"):
        np.testing.assert_array_equal(runs[0][name], runs[1][name], err_msg=name)


def test_initial_forces_and_truth():
    backend = MujocoBackend()
    snap = backend.snapshot()
    np.testing.assert_allclose(snap.dr, [5.25e-3, 2.82e-3, 0.19e-3], atol=0.05e-3)
    np.testing.assert_allclose(snap.x, [0.005, 0.025, 0.085])
    assert snap.f[0] > 0.3 and snap.f[1] > 0.1 and np.all(snap.in_contact)
    backend.step(round(0.3 / backend.dt))  # held at the grasp frame: quasi-static, eq. (9) holds
    snap = backend.snapshot()
    np.testing.assert_allclose(snap.f, K_F * snap.dr**2, rtol=0.15)


def test_nan_state_is_reported():
    backend = MujocoBackend()
    backend.data.qvel[3] = np.nan
    with pytest.raises(SimulationDiverged, match="velocity"):
        backend.step(1)


def test_short_run_writes_every_file(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--scenario", "paper-steps", "--duration", "0.2", "--out", str(out)]) == 0
    with np.load(out / "trajectory.npz") as npz:
        assert set(npz.files) == set(TRAJECTORY + EXPLAINED + FELT)
        n = npz["t"].shape[0]
        assert n == 201
        for key in TRAJECTORY:
            assert npz[key].shape == (n, *SNAPSHOT_COLUMNS[key]), key
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    widths = (1, 13, 13, 3, 9, 3, 9, 3, 9, 3, 3, 13, 6) + (3, 9, 6, 3) + (9, 9, 3, 3, 1)  # TRAJECTORY, EXPLAINED, FELT
    assert header[0] == "t" and "R_22" in header and len(header) == sum(widths)
    # each addition after the first version's columns: push, then the observer's x_est, R_est, roll, slip,
    # then the forces observer's f_est, f_true, cone_use, slip_flag, squeeze
    assert header[-52:-46] == [f"push_{i}" for i in range(6)] and header[-46] == "x_est_0" and header[-26] == "slip_2"
    assert header[-25] == "f_est_00" and header[-7] == "cone_use_0" and header[-2] == "slip_flag_2"
    assert header[-1] == "squeeze"
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == SUMMARY_KEYS
    assert summary["backend"] == "mujoco" and summary["interrupted"] is False
    for name in (
        "fig4_virtual_position",
        "fig5_virtual_frame",
        "fig6_joint_velocities",
        "fig7_object_velocity",
        "fig8_grasp_forces",
        "mismatch",
    ):
        assert (out / f"{name}.png").stat().st_size > 5000


def test_divergence_exits_nonzero_and_keeps_data(tmp_path, capsys):
    """A squeeze far beyond what the fingertip can take pushes a tip through the object."""
    scenario = tmp_path / "crush.toml"
    scenario.write_text('name = "crush"\nduration = 1.0\n[gains]\nf_d = 20.0\n[[setpoint]]\nt = 0.0\n')
    out = tmp_path / "crush"
    code = main(["run", "--scenario", str(scenario), "--out", str(out), "--no-figures"])
    assert code == 3  # the documented status: the run could not go on
    err = capsys.readouterr().err
    assert "fingertip went through the object" in err and "contact law (9)" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["tip_through"] is True and not summary["stop_reason"].startswith("diverged")
    with np.load(out / "trajectory.npz") as npz:
        assert 0 < npz["t"].shape[0] < 1001


def test_bad_scenario_is_a_clean_error(tmp_path, capsys):
    assert main(["run", "--scenario", "no-such-thing", "--out", str(tmp_path)]) == 2
    assert "no such scenario file" in capsys.readouterr().err


@pytest.fixture(scope="module")
def paper_steps():
    return run_scenario(load_scenario("paper-steps"), MujocoBackend())


def test_paper_steps_behaviour(paper_steps):
    s, data = paper_steps.summary, paper_steps.data
    assert paper_steps.error is None
    assert s["min_grasp_force_N"] > 0.1 and not s["detached"]
    assert s["final_position_error_m"] < 1e-3
    assert s["final_attitude_error"] < 0.005
    # 3 s after the step (t = 4 s) at least 80 % of it is done along its direction.
    t = data["t"]
    step = np.array([0.0, 0.003, 0.003])
    k1, k4 = np.searchsorted(t, 1.0), np.searchsorted(t, 4.0) - 1
    done = (data["x_m"][k4] - data["x_m"][k1 - 1]) @ step / (step @ step)
    assert done > 0.8, f"only {done:.0%} of the step done after 3 s"


SUMMARY_TOLERANCES = (
    ("final_position_error_m", 2e-5),
    ("final_attitude_error", 5e-5),
    ("min_grasp_force_N", 0),
    ("mismatch_position_m", 1e-5),
    ("mismatch_angle_deg", 0.05),
)


def test_paper_steps_converges_in_dt(paper_steps):
    """Halving the time step changes no summary figure by more than 5 % (or a tiny absolute amount)."""
    half = run_scenario(load_scenario("paper-steps"), MujocoBackend(dt=MujocoBackend.DEFAULT_DT / 2)).summary
    for key, tol in (*SUMMARY_TOLERANCES, ("max_slip_m", 2e-5)):
        a, b = paper_steps.summary[key], half[key]
        assert abs(a - b) <= max(0.05 * abs(a), tol), f"{key}: {a} at dt, {b} at dt/2"


def test_controller_at_1khz_changes_the_summary_little(paper_steps):
    """--control-every 4 (1 kHz, torque held between): every summary figure within 5 % of the
    controller at every step, except the slip, which is made of two short bursts (README)."""
    slow = run_scenario(load_scenario("paper-steps"), MujocoBackend(control_every=4)).summary
    for key, tol in (*SUMMARY_TOLERANCES, ("final_joint_speed_rad_s", 0)):
        a, b = paper_steps.summary[key], slow[key]
        assert abs(a - b) <= max(0.05 * abs(a), tol), f"{key}: {a} every step, {b} at 1 kHz"
    assert slow["steps"] == paper_steps.summary["steps"]
    # ... and it is a different run: the controller did run at the slower rate.
    assert abs(slow["mismatch_angle_deg"] - paper_steps.summary["mismatch_angle_deg"]) > 1e-6


def test_x_step_is_followed(tmp_path):
    """The x-step scenario's claim: a 2 mm step of x_d along x is done about 99 % 1.5 s after it."""
    result = run_scenario(load_scenario("x-step"), MujocoBackend())
    assert_step_followed(result.data, t_step=0.5, step=(0.002, 0.0, 0.0), after=1.5, band=(0.95, 1.05))


def assert_step_followed(data, t_step, step, after, band) -> None:
    t, step = data["t"], np.asarray(step)
    before, later = np.searchsorted(t, t_step) - 1, np.searchsorted(t, t_step + after)
    done = (data["x_m"][later] - data["x_m"][before]) @ step / (step @ step)
    assert band[0] <= done <= band[1], f"{done:.1%} of the step done {after} s after it"


def test_bench_reports_every_figure():
    """Each figure is what its definition says, whatever the machine's speed: the ratios are made of
    the figures beside them, the counts are the bench's own, the paced app cannot run faster than
    asked nor publish above its 50 Hz, the physics-only figures are the model's, and the report
    shows them. The bench at its smoke size (a fraction of --quick's): what is checked is how the
    figures are made, not how fast (timings are the bench's, not a test's)."""
    from blindgrasp.app.loop.simloop import SAMPLE_DT
    from blindgrasp.app.tools.bench import SMOKE, format_report, run_bench
    from blindgrasp.sim.backends.paper import PaperBackend

    r = json.loads(json.dumps(run_bench(sizes=SMOKE)))  # as `bench --json` prints it
    for key in (
        "mj_step_us",
        "controller_us",
        "mujoco_pipeline_rtf",
        "mujoco_raw_rtf",
        "paper_backend_rtf",
        "app_rtf_two_clients",
        "app_publish_hz",
        "app_bytes_per_s_per_client",
        "observer_us",
        "force_observer_us",
        "sweep_s_per_point_1_worker",
        "run_s_per_point_warm",
    ):
        assert np.isfinite(r[key]) and r[key] > 0, key
    rel = {"rel": 1e-9}
    assert r["controller_to_step_ratio"] == pytest.approx(r["controller_us"] / r["mj_step_us"], **rel)
    dt_us = 1e6 * MujocoBackend.DEFAULT_DT
    assert r["mujoco_pipeline_step_us"] == pytest.approx(dt_us / r["mujoco_pipeline_rtf"], **rel)
    assert r["mujoco_pipeline_to_contact_step_ratio"] == pytest.approx(r["mujoco_pipeline_step_us"] / r["mj_step_us"])
    assert r["mujoco_pipeline_to_step_ratio"] == pytest.approx(r["mujoco_pipeline_step_us"] / r["mujoco_held_step_us"])
    assert r["mujoco_pipeline_to_raw_ratio"] == pytest.approx(r["mujoco_raw_rtf"] / r["mujoco_pipeline_rtf"], **rel)
    budget = r["mujoco_budget_us_per_step"]
    assert budget["mj_step"] == r["mujoco_held_step_us"]
    assert sum(budget.values()) == pytest.approx(r["mujoco_pipeline_step_us"], **rel)  # the parts make the whole
    assert r["force_observer_us"] == budget["force observer (without the tips)"]
    assert r["sweep_points"] == 8  # bench.SWEEP_SPEC: 4 turns x 2 forces
    assert r["sweep_scaling_2_workers"] == pytest.approx(
        r["sweep_s_per_point_1_worker"] / r["sweep_s_per_point_2_workers"], **rel
    )
    assert r["sweep_overhead"] == pytest.approx(r["sweep_s_per_point_1_worker"] / r["run_s_per_point_warm"], **rel)
    # What does not depend on the machine: the keyframe's contacts, the models' own figures.
    assert r["mj_contacts_at_keyframe"] == 3
    assert r["paper_backend_dt"] == PaperBackend().dt and 0.0 < r["paper_backend_drift_max"] < 1e-5
    change = r["control_1khz_summary_change"]
    assert set(change) == {
        "final_position_error_m",
        "final_attitude_error",
        "min_grasp_force_N",
        "mismatch_position_m",
        "mismatch_angle_deg",
        "max_slip_m",
    }
    assert 0.0 < change["mismatch_angle_deg"] < 0.05  # another run (the 1 kHz controller), close to it
    assert r["history_bytes_per_sim_minute"] == r["history_bytes_per_sample"] * round(60.0 / SAMPLE_DT)
    # The paced app at 1x: never faster than asked, never above its publish rate (a slow machine: slower).
    assert r["app_rtf_two_clients"] <= 1.1 and r["app_rtf_both"] <= 1.1 and r["app_publish_hz"] <= 55.0
    assert r["app_max_speed_both"] in (0.0, *SMOKE.speeds)
    # The latencies: of what arrived (on a loaded machine maybe nothing in the bench's few seconds:
    # then no figure, and the report says n/a, rather than a number made up).
    for count, asked, figures in (
        (
            "app_targets_applied",
            None,
            ("app_target_latency_ms", "app_target_latency_p99_ms", "app_target_latency_max_ms"),
        ),
        ("scrubs_drawn", SMOKE.scrubs, ("scrub_latency_ms", "scrub_latency_max_ms")),
    ):
        got, of = map(int, r[count].split("/"))
        assert 0 <= got <= of and of >= 1 and (asked is None or of == asked), (count, r[count])
        values = [r[key] for key in figures]
        if got:
            assert all(np.isfinite(v) and v > 0 for v in values) and values == sorted(values), (figures, values)
        else:
            assert values == [None] * len(values), (figures, values)
    report = format_report(r)
    assert report.count("n/a") == sum(v is None for v in r.values())
    for key in ("mj_step_us", "controller_us", "mujoco_pipeline_rtf", "observer_us", "force_observer_us"):
        assert f"{r[key]:8.2f}" in report, key


def test_energy_never_rises_while_the_target_is_held():
    """Passivity on the MuJoCo backend too: kinetic + k_f dr^3/3 + the controller's potentials."""
    assert_energy_never_rises(MujocoBackend(), seconds=1.0)


def test_slip_is_the_sliding_distance():
    """A hand-made sliding case: the contacts made nearly frictionless and the object pushed up
    along the faces; with no tangential force the tips cannot roll, so every millimetre the contact
    centre travels over its face is sliding, and the slip read-out must add up to that path."""
    backend = MujocoBackend()
    backend.step(400)  # the grasp settles
    start = backend.snapshot()
    backend.model.pair_friction[:, :2] = 1e-4
    backend.data.xfrc_applied[backend.model.body("object").id, 2] = 0.02  # N, up

    def on_face(snap):
        return [snap.R.T @ (snap.contact_point[j] - snap.x) for j in range(3)]

    previous, path, last = on_face(start), np.zeros(3), None
    for _ in range(60):  # 60 ms, while every finger still touches
        backend.step(4)
        snap = backend.snapshot()
        assert np.all(snap.f > 0)
        now = on_face(snap)
        path += [np.linalg.norm(now[j] - previous[j]) for j in range(3)]
        previous, last = now, snap
    slid = last.slip - start.slip
    assert path.min() > 4e-3  # millimetres of sliding, against < 0.6 mm over a whole held run
    np.testing.assert_allclose(slid, path, rtol=0.1)
