"""The simulation thread on its own: speed, pause, divergence, the timeline, the export."""

import io

import numpy as np
import pytest

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.app.loop.status import Code
from blindgrasp.app.web.export import export_arrays, export_names
from blindgrasp.control import Gains, Targets
from blindgrasp.control.gains import clamp_targets
from blindgrasp.control.rotations import rotation_about
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.output.files import csv_bytes
from blindgrasp.sim.scenario import load_scenario
from tests.conftest import wait_until


@pytest.fixture
def loop():
    sim = SimLoop(MujocoBackend(), load_scenario("hold"))
    sim.start()
    yield sim
    sim.stop()


class HandClock:
    """A wall clock a test moves by hand: the pacing is checked exactly, whatever the machine's speed."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize("speed", [0.25, 1.0, 2.0])
def test_runs_at_the_chosen_speed(speed):
    """After each 20 ms of wall time the simulation stands at speed x that (on the 1 ms grid), and
    the real-time factor it reports is the speed; a pause freezes it, and the debt of a machine
    that cannot keep up is not banked."""
    clock = HandClock()
    sim = SimLoop(MujocoBackend(), load_scenario("hold"), clock=clock)
    sim.submit(cmd.SetSpeed(speed))
    sim.tick()
    start = sim.view.t
    for k in range(1, 61):
        clock.now += 0.02
        sim.tick(budget=10.0)
        assert sim.t == pytest.approx(start + speed * 0.02 * k, abs=0.6e-3), k
    sim.publish()
    assert sim.view.rtf == pytest.approx(speed, rel=0.02)
    sim.submit(cmd.Pause())
    sim.tick()
    paused = sim.t
    clock.now += 5.0
    sim.tick()
    sim.publish()
    assert sim.t == paused and not sim.view.running
    sim.submit(cmd.Play())
    sim.tick()
    clock.now += 0.02
    sim.tick(budget=10.0)
    assert sim.t == pytest.approx(paused + speed * 0.02, abs=0.6e-3)  # the pause is not made up for


def test_a_loop_that_cannot_keep_up_does_not_bank_the_debt():
    clock = HandClock()
    sim = SimLoop(MujocoBackend(), load_scenario("hold"), clock=clock)
    sim.tick()
    clock.now += 1.0
    sim.tick(budget=0.0)  # no time to step: a second behind
    behind = sim.t
    assert behind < 0.5
    clock.now += 0.02
    sim.tick(budget=10.0)
    assert sim.t == pytest.approx(behind + 0.02, abs=0.6e-3)  # from where it is, not 1 s of catching up


def test_a_still_loop_publishes_at_the_idle_rate_and_a_command_at_once():
    """On a hand-moved clock, ticks every 5 ms: running, a view every 1/publish_hz; paused with no
    command, IDLE_PUBLISH_HZ views a second (the read-outs' rate: nothing shown is later); a command
    while paused is published within one 1/publish_hz, then the idle rate again."""
    from blindgrasp.app.loop.simloop import IDLE_PUBLISH_HZ

    clock = HandClock()
    sim = SimLoop(MujocoBackend(), load_scenario("hold"), clock=clock)

    def views_in(seconds: float) -> int:
        n0 = sim.publish_count
        for _ in range(round(seconds / 0.005)):
            clock.now += 0.005
            sim.tick(budget=10.0)
        return sim.publish_count - n0

    sim.tick()
    assert views_in(1.0) == pytest.approx(sim.publish_hz, abs=1)  # running
    sim.submit(cmd.Pause())
    views_in(0.5)
    assert views_in(2.0) == pytest.approx(2.0 * IDLE_PUBLISH_HZ, abs=1)  # paused, still
    seq = sim.publish_count
    sim.submit(cmd.SetSpeed(2.0))  # a command while paused: its view within one period
    assert views_in(1.0 / sim.publish_hz + 0.005) >= 1 and sim.view.applied > 0
    assert sim.view.seq > seq and sim.view.speed == 2.0
    assert views_in(2.0) == pytest.approx(2.0 * IDLE_PUBLISH_HZ, abs=1)  # and still again


def test_pause_at_stops_at_its_sample_while_running_paced():
    """PauseAt(t) on a running, paced timeline (a hand-moved clock): the loop pauses at the first
    recorded sample at or after t, says where, and the wall time after it moves nothing."""
    from blindgrasp.app.loop.status import Code

    clock = HandClock()
    sim = SimLoop(MujocoBackend(), load_scenario("paper-steps"), clock=clock)
    sim.submit(cmd.Batch((cmd.RunTimeline(), cmd.PauseAt(0.4))))
    sim.tick()
    while sim.inspect(lambda state: state.running):
        assert sim.t < 0.45, "it ran past its PauseAt"
        clock.now += 0.007
        sim.tick(budget=10.0)
    sim.publish()
    assert 0.4 - 1e-9 <= sim.t < 0.4 + 0.011 and sim.view.status.code is Code.PAUSED_AT
    stopped = sim.t
    clock.now += 1.0
    sim.tick(budget=10.0)
    assert sim.t == stopped


def test_the_thread_runs_and_publishes(loop):
    """The real thread: the simulated time advances and views are published (no rate is judged)."""
    t0, n0 = loop.view.t, loop.publish_count
    assert wait_until(lambda: loop.view.t > t0 + 0.2 and loop.publish_count > n0 + 5)


def test_divergence_pauses_keeps_last_state_and_reset_recovers():
    """On a hand-moved clock (the blocks stepped are the same on any machine: the last good state
    is a checked one, not wherever a loaded machine's pacing ended a block)."""
    clock = HandClock()
    sim = SimLoop(MujocoBackend(), load_scenario("hold"), clock=clock)
    sim.tick()
    sim.execute(cmd.SetGain("f_d", 20.0))  # crushes the fingertips through the object
    for _ in range(100):
        clock.now += 0.01
        sim.tick(budget=10.0)
        if sim.status.code is Code.TIP_THROUGH:
            break
    sim.publish()
    assert sim.view.status.code is Code.TIP_THROUGH
    assert sim.view.status.level == "warning"  # a physical event at the model's limit, not a crash
    assert not sim.view.running
    last = sim.view.snapshot
    failed_at = float(sim.view.status.detail.split("t = ")[1].split(" s")[0])
    assert last.t < failed_at  # the state before the block that went through is kept ...
    assert np.all(np.isfinite(last.x)) and np.all(last.dr < 0.010)  # ... and it is a good one
    sim.execute(cmd.Play())  # refused: the state is bad
    clock.now += 0.05
    sim.tick(budget=10.0)
    assert not sim.running and sim.t == last.t
    sim.execute(cmd.Reset())
    # Reset recovers: the scenario's gains are back (and the status says which), and it plays.
    for _ in range(30):
        clock.now += 0.01
        sim.tick(budget=10.0)
    sim.publish()
    assert sim.view.running and sim.view.t > 0.2
    assert sim.view.settings.gains.f_d == 1.0 and sim.view.status.level != "error"


@pytest.mark.parametrize("model", ["mujoco", "paper"])
def test_a_state_gone_non_finite_is_a_divergence_on_either_model(model):
    """A state that turns to NaN inside the loop's compiled step-and-sample is reported as
    DIVERGED and pauses the loop; no other error escapes tick() (the paper model's degenerate
    virtual frame at NaN tips did, and would have ended the simulation thread)."""
    from blindgrasp.sim.backends import make_models
    from blindgrasp.sim.backends.paper_kernels import V0

    clock = HandClock()
    sim = SimLoop(make_models(model), load_scenario("hold"), clock=clock)
    sim.tick()
    backend = sim.backend
    if model == "paper":
        backend.state[V0 : V0 + 3] = np.nan
    else:
        backend.data.qvel[0] = np.nan
    clock.now += 0.01
    sim.tick(budget=10.0)
    assert sim.status.code is Code.DIVERGED and "NaN/Inf" in sim.status.detail
    assert not sim.running


def test_timeline_runs_the_scenario(loop):
    loop.submit(cmd.LoadScenario(load_scenario("x-step")))
    loop.submit(cmd.SetSpeed(8.0))
    loop.submit(cmd.RunTimeline())
    assert wait_until(lambda: loop.view.t > 1.0)
    x_m0 = loop.view.grasp_frame[0]
    np.testing.assert_allclose(loop.view.settings.targets.x_d, x_m0 + [0.002, 0.0, 0.0])
    assert loop.view.target_source == "timeline" and loop.view.timeline_elapsed is not None


def test_export_while_running_loads_back(loop):
    """The view's recording is frozen: read while the thread records on, it keeps its rows."""
    assert wait_until(lambda: loop.view.t > 0.5)
    view = loop.view
    data = export_arrays(view.recording, export_names(view.snapshots, view.primary))
    assert len(view.recording) == len(data["t"]) and wait_until(lambda: len(loop.view.recording) > len(data["t"]))
    assert len(view.recording.data(names=("t",))["t"]) == len(data["t"])  # the thread went on; the view did not
    n = len(data["t"])
    buf = io.BytesIO()
    np.savez(buf, **data)
    with np.load(io.BytesIO(buf.getvalue())) as npz:
        assert set(npz.files) == set(export_names(view.snapshots, view.primary))
        assert npz["q"].shape == (n, 13) and npz["R"].shape == (n, 3, 3)
        assert npz["f_est"].shape == (n, 3, 3) and npz["cone_use"].shape == npz["slip_flag"].shape == (n, 3)
        assert np.isfinite(npz["f_est"][npz["t"] > 0.1]).all()
        assert np.all(np.diff(npz["t"]) > 0)
    csv = csv_bytes(data, list(data)).decode().splitlines()
    assert csv[0].startswith("t,q_0") and len(csv) == n + 1 and "f_est_00" in csv[0] and "slip_flag_2" in csv[0]


def test_targets_outside_the_workspace_are_clamped():
    backend = MujocoBackend()
    x_m0, r0 = backend.grasp_frame
    far = Targets(x_m0 + [0.0, 0.0, 0.2], rotation_about((1, 0, 0), 80.0) @ r0)
    clamped, note = clamp_targets(far, backend.grasp_frame)
    assert note and "x_d clamped" in note and "R~_d clamped" in note
    assert np.linalg.norm(clamped.x_d - x_m0) == pytest.approx(0.015)
    np.testing.assert_allclose(clamped.x_d - x_m0, [0.0, 0.0, 0.015], atol=1e-15)  # same direction
    turn = clamped.r_d @ r0.T  # 30 deg about the same axis
    np.testing.assert_allclose(turn, rotation_about((1, 0, 0), 30.0), atol=1e-12)
    near = Targets(x_m0 + [0.0, 0.001, 0.0], r0)
    assert clamp_targets(near, backend.grasp_frame) == (near, None)


def test_two_gain_edits_in_one_tick_are_both_applied():
    """Each gain edit is one field, applied on the simulation thread to the gains in force then:
    two quick edits of different gains no longer copy the gains before the other is applied."""
    sim = SimLoop(MujocoBackend(), load_scenario("hold"), running=False)
    sim.submit(cmd.SetGain("f_d", 1.5))
    sim.submit(cmd.SetGain("K_px", [100.0, 120.0, 140.0]))
    sim.tick()
    assert sim.backend.gains == Gains(f_d=1.5, K_px=[100.0, 120.0, 140.0])


def test_the_bench_report_reads_with_missing_figures():
    """A latency nobody could measure is None, and an older results file lacks newer keys: the
    report says n/a for them and prints the rest."""
    from blindgrasp.app.tools.bench import format_report

    text = format_report({"mj_step_us": 10.5, "app_target_latency_ms": None, "mujoco_budget_us_per_step": {"a": 1.0}})
    assert "10.50 us" in text and "a 1.00" in text
    assert "latency n/a ms median" in text
    assert text.count("n/a") > 20  # every other figure


def test_a_sampled_advance_gives_the_rows_of_an_advance_and_a_sample():
    """Lockstep.advance_sampled (the loop's: the last steps and the row in one compiled call)
    against advance() then rows(), on both models, bit for bit: over paper-steps' timeline, whose
    set-point at 1 s lands on the last step of a sample, and a tap that starts and ends inside
    samples, advanced in uneven pieces."""
    from blindgrasp.app.loop.lockstep import Lockstep
    from blindgrasp.sim.backends import make_models

    scenario = load_scenario("paper-steps")
    locks = []
    for _ in range(2):
        models = make_models("both")
        for backend in models.values():
            backend.apply_scenario(scenario)
        lock = Lockstep(models)
        lock.start_timeline(scenario, 0.0)
        locks.append(lock)
    plain, sampled = locks
    pieces = [3, 7, 10, 4, 6, 10, 10, 1, 9]
    events = 0
    for k in range(220):
        units = pieces[k % len(pieces)]
        if k == 40:
            for lock in locks:
                lock.tap(np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0]), 0.0155)
        a = plain.advance(units)
        rows_a = plain.rows()
        b, rows_b = sampled.advance_sampled(units)
        assert a == b and plain.t == sampled.t
        events += a
        for name in rows_a:
            np.testing.assert_array_equal(rows_a[name], rows_b[name], err_msg=f"{name} at t = {plain.t}")
    assert plain.t > 1.0 and events >= 1, "the set-point at 1 s was reached"


def test_the_last_pose_of_a_drag_wins_clamped_or_not():
    """One ordered queue (issue 35 item 4): a drag's clamped pose and then its unclamped last pose,
    drained in one tick, leave the target at the last one (a latest-wins slot applied before the
    queue once put the older, clamped pose last: let go at -2 mm y, the target ended at +15 mm x).
    Poses of a drag in a row are merged into the newest; what comes between them keeps its place."""
    sim = SimLoop(MujocoBackend(), load_scenario("hold"), running=False)
    x_m0, r0 = sim.view.grasp_frame
    applied = []
    sim.on_targets(applied.append)
    far = Targets(x_m0 + [0.015, 0.0, 0.0], r0)
    last = Targets(x_m0 + [0.0, -0.002, 0.0], r0)
    sim.submit(cmd.SetTarget(far, "clamped", drag=True))
    sim.submit(cmd.SetTarget(last, "gizmo", drag=True))
    np.testing.assert_allclose(sim.flush().settings.targets.x_d, last.x_d)
    assert len(applied) == 1  # the two poses in a row were one
    # A command between two drag poses: each pose before it is applied, in order.
    sim.submit(cmd.SetTarget(far, "gizmo", drag=True))
    sim.submit(cmd.SetGain("f_d", 1.2))
    sim.submit(cmd.SetTarget(last, "gizmo", drag=True))
    view = sim.flush()
    assert [t.x_d[0] - x_m0[0] for t in applied[1:]] == pytest.approx([0.015, 0.0])
    assert view.settings.gains.f_d == 1.2


def test_a_batch_applies_every_command_and_reports_the_refused():
    """A Batch applies every command in order; one that is refused is skipped, the rest still
    apply, and the status line says which was refused (it once stopped at its first refusal:
    the speed stayed 2.0 when 0.5 was asked after a refused tap)."""
    sim = SimLoop(MujocoBackend(), load_scenario("hold"), running=False)
    sim.execute(cmd.Step())
    sim.execute(cmd.Scrub(0.0))  # rewound: a tap is refused there
    sim.submit(cmd.Batch((cmd.SetSpeed(2.0), cmd.Tap(force=(0.3, 0.0, 0.0)), cmd.SetSpeed(0.5))))
    view = sim.flush()
    assert view.speed == 0.5
    assert view.status.code is Code.REFUSED and "a tap" in view.status.detail


def test_a_view_drawn_after_a_model_change_is_drawn_from_its_own_recording():
    """The drawing thread draws a view the simulation thread published before it switched models
    (both -> MuJoCo alone): the view carries its own frozen recording and grasp frames, so the
    paper model's trail is still there to draw (reading the loop's new recording raised KeyError
    'paper:q' and left 'the page could not be drawn' on the status line until Reset)."""
    from blindgrasp.app.web.server import trail_window
    from blindgrasp.sim.backends import make_models

    sim = SimLoop(make_models("both"), load_scenario("hold"), running=False, make_models=make_models)
    for _ in range(30):
        sim.execute(cmd.Step())
    both = sim.view
    sim.execute(cmd.SetModels("mujoco"))
    assert list(sim.view.snapshots) == ["mujoco"] and "paper:q" not in sim.view.recording.shapes
    trail = trail_window(both, "paper")  # the old view, after the switch
    assert len(trail["q"]) > 3 and np.all(np.isfinite(trail["q"]))
    assert len(both.recording) == 31 and both.grasp_frames.keys() == {"mujoco", "paper"}


def test_the_state_is_the_simulation_thread_s_while_it_runs(loop):
    """Ownership, checked: while the thread runs, reading the loop's state from another thread
    raises; the published view, flush() and inspect() are the ways in."""
    from blindgrasp.app.loop.simloop import OwnerError

    with pytest.raises(OwnerError, match="loop.view"):
        _ = loop.recording
    with pytest.raises(OwnerError):
        loop.status = None
    loop.submit(cmd.SetGain("f_d", 1.1))
    assert loop.flush().settings.gains.f_d == 1.1  # a view holding the command, once flush returns
    assert loop.inspect(lambda state: state.backend.gains.f_d) == 1.1
    assert threading_name_of(loop) == "blindgrasp-sim"


def threading_name_of(loop) -> str:
    import threading

    return loop.inspect(lambda state: threading.current_thread().name)


def _situation(**changes):
    from blindgrasp.app.loop.status import Situation

    base = dict(
        t=2.0,
        live=True,
        running=True,
        dropped=False,
        detached=(),
        residual=None,
        timeline=None,
        rtf=1.0,
        speed=1.0,
        history_full=False,
    )
    return Situation(**{**base, **changes})


@pytest.mark.parametrize(
    "current, changes, expected",
    [
        # (the status before, what the models do now, the status after: its code)
        (Code.RUNNING, {}, Code.RUNNING),
        (Code.RUNNING, {"running": False}, Code.PAUSED),
        (Code.RUNNING, {"history_full": True}, Code.HISTORY_FULL),
        (Code.RUNNING, {"detached": ("thumb",)}, Code.DETACHED),
        (Code.RUNNING, {"detached": ("thumb",), "t": 0.01}, Code.RUNNING),  # the grasp still closing
        (Code.RUNNING, {"residual": 0.5}, Code.RESIDUAL),
        (Code.RUNNING, {"residual": 1e-9}, Code.RUNNING),
        (Code.RUNNING, {"timeline": ("paper-steps", 1.0, 6.0)}, Code.SCENARIO_PROGRESS),
        (Code.RUNNING, {"rtf": 0.5}, Code.SLOW),
        (Code.RUNNING, {"rtf": 0.5, "t": 0.5}, Code.RUNNING),  # the first second warms up
        (Code.RUNNING, {"rtf": 0.5, "running": False}, Code.PAUSED),  # paused is not slow
        (Code.DIVERGED, {}, Code.DIVERGED),  # an error stays until a command says otherwise
        (Code.DROPPED, {"dropped": True}, Code.DROPPED),
        (Code.SHOWING, {"live": False}, Code.SHOWING),  # rewound: the models do not speak
        (Code.TAP, {}, Code.TAP),  # an event's line stays ...
        (Code.REFUSED, {}, Code.RUNNING),  # ... a warning passes once the models run on well
        (Code.TIMELINE_STOPPED, {}, Code.TIMELINE_STOPPED),
        (Code.RESET, {}, Code.RUNNING),
        (Code.DETACHED, {}, Code.RUNNING),  # the finger is back
        (Code.DETACHED, {"detached": ("index", "thumb")}, Code.DETACHED),
        (Code.SCENARIO_PROGRESS, {"timeline": ("x-step", 2.0, 3.0), "residual": 0.5}, Code.RESIDUAL),  # a warning first
    ],
)
def test_next_status_is_a_table(current, changes, expected):
    """The status policy (app/loop/status.py next_status), a pure function: what it says after a
    step, for the status before and what the models do now."""
    from blindgrasp.app.loop.status import Status, next_status

    after = next_status(Status(current), _situation(**changes))
    assert after.code is expected
    if expected is Code.DETACHED:
        assert after.names == changes["detached"]
    if expected is Code.SCENARIO_PROGRESS:
        assert (after.name, after.value, after.seconds) == changes["timeline"]
