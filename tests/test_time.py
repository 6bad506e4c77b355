"""Time in the app: scrub the history, go live, branch (exactly), replay, and the two defects of
the first version (the demo playing to nobody, the timeline overriding a person's target)."""

import numpy as np
import pytest

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.app.loop.status import Code
from blindgrasp.app.tools.viser_client import ViserTestClient
from blindgrasp.app.web.panel.plots import OFF, plot_data
from blindgrasp.app.web.panel.status import status_markdown
from blindgrasp.app.web.server import build_app
from blindgrasp.sim.backends import make_models
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.scenario import load_scenario
from tests.conftest import roundtrip, wait_until


def test_scrubbing_shows_the_recorded_instant_and_live_returns(app):
    loop = app.loop
    loop.submit(cmd.SetSpeed(4.0))
    assert wait_until(lambda: loop.view.t > 3.0)
    client = ViserTestClient(app.server.get_port())
    try:
        client.send("GuiUpdateMessage", uuid=client.gui_uuid("Time [s]"), updates={"value": 1.0})
        view = roundtrip(app, client)
        assert view.mode == "scrub" and abs(view.shown_t - 1.0) < 1e-9
        recorded = view.recording.row(view.recording.search("t", 1.0 + 1e-9))
        assert abs(recorded["t"] - 1.0) < 1e-9
        # The scene draws the recorded instant: /object_frame at the pose recorded at 1.0 s.
        assert client.wait_for(
            lambda: (p := client.positions("/object_frame")) and np.allclose(p[-1], recorded["x"], atol=1e-6)
        )
        t_present = loop.view.t
        for _ in range(3):  # ticks go by
            assert loop.flush().t == t_present and not loop.view.running  # rewinding pauses the present
        assert loop.view.status.code is Code.SHOWING and loop.view.status.t == pytest.approx(1.0)
        client.click(client.gui_uuid("Live"))
        assert wait_until(lambda: loop.view.mode == "live" and loop.view.running and loop.view.t > t_present + 0.2)
        live_x = loop.view.snapshot.x
        assert client.wait_for(
            lambda: (p := client.positions("/object_frame")) and np.allclose(p[-1], live_x, atol=1e-4)
        )
    finally:
        client.close()


def _tick(loop: SimLoop, *commands) -> None:
    """What the simulation thread does once with these commands: apply them, advance, publish."""
    for command in commands:
        loop.submit(command)
    loop.tick()
    loop.publish()


class HandClock:
    """A wall clock a test moves by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _stepped_loop(backend_name: str, clock=None) -> SimLoop:
    """paper-steps on a loop that only moves when told to (no thread): exact and quick."""
    loop = SimLoop(make_models(backend_name), load_scenario("paper-steps"), running=False, clock=clock or HandClock())
    loop.submit(cmd.RunTimeline())
    _tick(loop, cmd.Pause())
    return loop


def _branch(loop: SimLoop, at: float, seconds: float, *edits) -> None:
    """Rewind to `at`, make the edits, resume from there and run `seconds`, paused after."""
    _tick(loop, cmd.Scrub(at), *edits, cmd.ResumeFromHere(), cmd.Pause(), cmd.Step(seconds))


def _states(loop: SimLoop, t0: float, t1: float) -> np.ndarray:
    data = loop.view.recording.data(names=("t", "state"))
    keep = (data["t"] >= t0 - 1e-9) & (data["t"] <= t1 + 1e-9)
    return data["t"][keep], data["state"][keep]


@pytest.mark.parametrize("backend", ["mujoco", "paper"])
def test_a_branch_with_nothing_changed_reproduces_the_run(backend):
    """Restore at t = 0.5 s, run 1 s (across the timeline's 3 mm step at 1 s): every recorded
    state (x, R, q, q_dot and the rest) equals the original's, to 1e-9 (in fact bit for bit)."""
    loop = _stepped_loop(backend)
    _tick(loop, cmd.Step(1.6))
    t_ref, original = _states(loop, 0.5, 1.5)
    _branch(loop, 0.5, 1.0)
    t_new, branched = _states(loop, 0.5, 1.5)
    np.testing.assert_array_equal(t_new, t_ref)
    assert len(t_new) == 101 and loop.view.t == pytest.approx(1.5)
    np.testing.assert_allclose(branched, original, rtol=0, atol=1e-9)  # the bound ...
    np.testing.assert_array_equal(branched, original)  # ... and in fact bit for bit
    assert loop.view.branches == (0.5,) and "branch from t = 0.50 s" in status_markdown(loop.view)
    # The timeline's 1 s set-point was applied again in the branch.
    np.testing.assert_allclose(loop.view.settings.targets.x_d, loop.view.grasp_frame[0] + [0, 0.003, 0.003])


def test_a_branch_with_another_gain_differs():
    loop = _stepped_loop("mujoco")
    _tick(loop, cmd.Step(1.6))
    _, original = _states(loop, 0.5, 1.5)
    # Set while rewound (and kept while the slider moves on): the branch runs with it.
    _branch(loop, 0.5, 1.0, cmd.Scrub(0.8), cmd.SetGain("f_d", 1.5), cmd.Scrub(0.5))
    _, branched = _states(loop, 0.5, 1.5)
    assert loop.backend.gains.f_d == 1.5
    np.testing.assert_array_equal(branched[0], original[0])  # it starts from the same instant
    assert np.abs(branched[-1] - original[-1]).max() > 1e-5  # and goes elsewhere


def test_back_and_replay():
    clock = HandClock()
    loop = _stepped_loop("mujoco", clock)
    _tick(loop, cmd.Step(6.0))
    _tick(loop, cmd.Back(1.0))
    assert loop.view.mode == "scrub" and loop.view.shown_t == pytest.approx(5.0)
    _tick(loop, cmd.Back(1.0))
    assert loop.view.shown_t == pytest.approx(4.0)
    _tick(loop, cmd.Replay(seconds=0.2, speed=0.25))
    assert loop.view.mode == "replay" and loop.view.shown_t == pytest.approx(5.8)
    clock.now += 0.4  # 0.4 s of wall time is 0.1 s of the replay
    _tick(loop)
    assert loop.view.shown_t == pytest.approx(5.9)
    clock.now += 0.39
    _tick(loop)
    assert loop.status.code is Code.REPLAYING
    # The replay ends held at the present, rewound; Live runs on as before the rewind (here: paused).
    clock.now += 0.02
    _tick(loop)
    assert loop.status.code is Code.REPLAY_FINISHED
    assert loop.view.mode == "scrub" and loop.view.shown_t == pytest.approx(6.0) and not loop.view.running
    _tick(loop, cmd.Live())
    assert loop.view.mode == "live" and not loop.view.running


def test_the_plots_mark_the_instant_shown_and_the_branch():
    loop = _stepped_loop("mujoco")
    _tick(loop, cmd.Step(3.0))
    _tick(loop, cmd.Scrub(2.0))
    data = plot_data(loop.view, loop.recording)["fig8"]
    t, shown = data[0], data[-2]  # times relative to the instant shown
    assert loop.view.shown_t == pytest.approx(2.0, abs=0.011)
    assert t[-1] == pytest.approx(0.0, abs=1e-6) and t[0] == pytest.approx(-2.0, abs=0.011)  # the window ends there
    np.testing.assert_allclose(t[shown > 0], [0.0], atol=1e-6)  # one vertical stroke there, off elsewhere
    np.testing.assert_array_equal(shown[t != t[shown > 0][0]], OFF)
    _branch(loop, 2.0, 0.5)
    data = plot_data(loop.view, loop.recording)["fig8"]
    branch = data[-1]
    np.testing.assert_allclose(data[0][branch > 0], [2.0 - loop.view.shown_t], atol=1e-5)


@pytest.mark.parametrize("backend", ["mujoco", "both"])
def test_no_nan_reaches_uplot(backend):
    """uPlot's automatic y-range breaks on a NaN (the chart draws blank), and viser sends every
    series as a float64 array (no null): every value of every plot is finite, markers included."""
    loop = _stepped_loop(backend)
    _tick(loop, cmd.Step(2.0))
    _branch(loop, 1.0, 0.5)
    _tick(loop, cmd.Step(0.5))
    _tick(loop, cmd.Scrub(1.2))
    plots = plot_data(loop.view, loop.recording)
    assert ("models" in plots) == (backend == "both")
    for name, data in plots.items():
        assert len({len(series) for series in data}) == 1, name
        for k, series in enumerate(data):
            assert np.isfinite(series).all(), f"{name}[{k}]: a non-finite value"
        assert (data[-2] > 0).sum() == 1 and (data[-1] > 0).sum() == 1, f"{name}: one shown and one branch mark"


def test_the_scenario_starts_when_the_first_viewer_connects():
    """`serve` holds the initial posture until someone opens the page (the first start compiles
    for seconds: a timeline started with the server played to nobody), later viewers join."""
    application = build_app(MujocoBackend(), load_scenario("paper-steps"), port=0, start_on_first_viewer=True)
    application.loop.start()
    first = second = None
    try:
        for _ in range(5):  # ticks go by: it holds
            view = application.flush()
            assert view.t == 0.0 and view.timeline_elapsed is None and view.status.code is Code.WAITING
        first = ViserTestClient(application.server.get_port())
        assert wait_until(lambda: application.loop.view.timeline_elapsed is not None and application.loop.view.t > 0.3)
        assert application.loop.view.status.name == "paper-steps"
        t_join = application.loop.view.t
        second = ViserTestClient(application.server.get_port())
        second.owner("/target")  # its panel is up
        assert wait_until(lambda: application.loop.view.t > t_join + 0.3)
        assert application.loop.view.timeline_elapsed > t_join  # it joined what runs: nothing restarted
    finally:
        for c in (first, second):
            if c is not None:
                c.close()
        application.stop()


def test_a_target_given_by_hand_stops_the_timeline(app):
    """A drag while the timeline runs takes over: the timeline's next set-point no longer
    overwrites it, and the status line says so."""
    loop = app.loop
    loop.submit(cmd.LoadScenario(load_scenario("paper-steps")))
    loop.submit(cmd.RunTimeline())
    assert wait_until(lambda: loop.view.timeline_elapsed is not None and loop.view.t > 0.2)
    client = ViserTestClient(app.server.get_port())
    try:
        goal = loop.view.grasp_frame[0] + np.array([0.002, 0.0, 0.0])
        client.drag_target(goal)
        assert roundtrip(app, client).status.code is Code.TIMELINE_STOPPED
        loop.submit(cmd.SetSpeed(4.0))
        assert wait_until(lambda: loop.view.t > 1.3)  # past the timeline's 1 s set-point
        np.testing.assert_allclose(loop.view.settings.targets.x_d, goal)
        assert loop.view.timeline_elapsed is None
    finally:
        client.close()


def test_run_writes_a_standalone_replay(tmp_path):
    from blindgrasp.app.cli import main

    page = tmp_path / "replay.html"
    assert (
        main(
            [
                "run",
                "--scenario",
                "paper-steps",
                "--duration",
                "1.0",
                "--out",
                str(tmp_path / "run"),
                "--no-figures",
                "--html",
                str(page),
            ]
        )
        == 0
    )
    html = page.read_text()
    assert html.startswith("<!doctype html>") or html.lower().startswith("<!doctype html>")
    assert "__VISER_EMBED_DATA__" in html and page.stat().st_size < 10e6


def test_the_slider_follows_the_present_typing_stops_it_live_resumes_and_steps_are_fine(app):
    """While live the Time slider's value is the present; a typed time shows that instant and
    stops the following; Live follows again; the Step buttons move the instant shown 10 / 100 ms."""
    loop = app.loop
    client = ViserTestClient(app.server.get_port())
    try:
        slider = client.gui_uuid("Time [s]")

        def follows() -> bool:
            value = client.props("Time [s]").get("value")
            return value is not None and value > 0.6 and abs(value - loop.view.t) < 0.5

        assert client.wait_for(follows), f"the slider reads {client.props('Time [s]').get('value')}"
        client.send("GuiUpdateMessage", uuid=slider, updates={"value": 0.4})
        view = roundtrip(app, client)
        assert view.mode == "scrub" and view.shown_t == pytest.approx(0.4) and not view.running
        for label, shown in (("+10 ms", 0.41), ("+100 ms", 0.51), ("-10 ms", 0.50), ("-100 ms", 0.40)):
            client.send("GuiUpdateMessage", uuid=client.gui_uuid("Step"), updates={"value": label})
            view = roundtrip(app, client)
            assert view.mode == "scrub" and view.shown_t == pytest.approx(shown, abs=1e-6), label
        client.click(client.gui_uuid("Live"))
        assert wait_until(lambda: loop.view.mode == "live" and loop.view.running)
        t_live = loop.view.t
        assert client.wait_for(lambda: client.props("Time [s]").get("value", 0.0) > t_live + 0.1), "no longer follows"
    finally:
        client.close()


@pytest.mark.parametrize("run_on", [False, True])
def test_a_scenario_that_ends_pauses_at_its_end_unless_run_on(run_on):
    """A scenario's timeline that ends pauses the simulation there, its instants in the history
    ("Run on after a scenario" off, the default); on, the simulation runs on."""
    clock = HandClock()
    loop = SimLoop(make_models("mujoco"), load_scenario("tap"), running=False, clock=clock)
    duration = loop.view.scenario.duration
    _tick(loop, cmd.SetRunOn(run_on), cmd.SetSpeed(4.0), cmd.RunTimeline())
    for _ in range(4):
        clock.now += 0.25  # 1 s of simulated time a tick
        _tick(loop)
    view = loop.view
    if run_on:
        assert view.running and view.t > duration + 1.0 and view.run_on
        return
    assert not view.running and view.t == pytest.approx(duration, abs=0.011)
    assert view.status.code is Code.SCENARIO_FINISHED and "paused at its end" in status_markdown(view)
    assert view.history[0] == 0.0 and view.history[1] == pytest.approx(duration, abs=0.011)
    _tick(loop, cmd.Play())  # Play runs on from its end
    clock.now += 0.25
    _tick(loop)
    assert loop.view.running and loop.view.t > duration + 0.5
