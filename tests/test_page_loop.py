"""The page's buttons on the simulation thread, without a browser (issue 20): Reset reruns the
timeline, `Show the step again`, Live after a replay, "history full" as a note, merged notifications."""

import numpy as np
import pytest

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.app.loop.status import Code
from blindgrasp.app.web.panel.status import status_text
from blindgrasp.app.web.scene import magnified
from blindgrasp.control.rotations import rotation_about, rotation_angle_deg
from blindgrasp.sim.backends import make_backend, make_models
from blindgrasp.sim.scenario import load_scenario
from tests.conftest import wait_until
from tests.test_time import HandClock, _stepped_loop, _tick


def test_reset_reruns_the_timeline_that_was_playing():
    loop = _stepped_loop("mujoco")
    _tick(loop, cmd.Step(1.5))  # past the 1 s set-point
    moved = loop.view.settings.targets.x_d.copy()
    _tick(loop, cmd.Reset(play=False))
    assert loop.view.timeline_elapsed == pytest.approx(0.0) and loop.view.t == 0.0
    _tick(loop, cmd.Step(1.5))
    np.testing.assert_allclose(loop.view.settings.targets.x_d, moved)  # the 1 s step came again


def test_show_the_step_again_replays_the_last_setpoint_change_and_holds():
    clock = [0.0]  # moved by hand: the replay's progress is the clock's, not this machine's speed
    loop = SimLoop(make_models("mujoco"), load_scenario("paper-steps"), running=False, clock=lambda: clock[0])
    loop.submit(cmd.RunTimeline())
    _tick(loop, cmd.Pause())
    _tick(loop, cmd.Step(5.0))  # paper-steps: set-points at 1 s and 4 s
    _tick(loop, cmd.ShowStep(before=0.5, seconds=0.1, speed=1.0))
    assert loop.view.mode == "replay" and loop.view.shown_t == pytest.approx(3.5)
    clock[0] += 0.05
    _tick(loop)
    assert loop.view.mode == "replay" and loop.view.shown_t == pytest.approx(3.55)
    clock[0] += 0.06
    _tick(loop)
    assert loop.view.mode == "scrub" and loop.view.shown_t == pytest.approx(3.6)
    assert loop.status.code is Code.REPLAY_FINISHED
    _tick(loop, cmd.Live())
    assert loop.view.mode == "live" and loop.view.t == pytest.approx(5.0)


def test_live_after_a_replay_runs_if_it_ran():
    clock = HandClock()
    loop = SimLoop(make_backend("mujoco"), load_scenario("hold"), running=True, clock=clock)
    for _ in range(40):
        clock.now += 0.01
        loop.tick(budget=10.0)
    _tick(loop, cmd.Replay(seconds=0.1, speed=4.0))
    clock.now += 0.1 / 4.0 + 0.01  # the replay's wall time, and a little more
    _tick(loop)
    assert loop.status.code is Code.REPLAY_FINISHED
    _tick(loop, cmd.Live())
    assert loop.view.mode == "live" and loop.view.running


def test_a_full_history_is_a_note():
    loop = SimLoop(make_backend("mujoco"), load_scenario("hold"), running=False)
    _tick(loop, cmd.Step(0.3))
    loop.recording.dropped = 1  # as after 3 minutes: the oldest samples go
    _tick(loop, cmd.Play())
    assert wait_until(lambda: (_tick(loop), loop.status.level == "note")[1]), loop.status
    assert loop.status.code is Code.HISTORY_FULL and loop.status.running
    assert status_text(loop.status) == "running; the history keeps the last 3 minutes"


def test_the_magnified_virtual_frame_turns_ten_times_as_far():
    r0, rv0 = rotation_about([0, 0, 1], 30.0), rotation_about([1, 0, 0], 10.0)
    turn = rotation_about([0, 1, 0], 5.0)
    R, rv = turn @ r0, rotation_about([1, 1, 0], 1.0) @ turn @ rv0  # the virtual frame 1 deg further
    shown = magnified(R, r0, rv, rv0)
    assert rotation_angle_deg(shown @ rv0.T @ (R @ r0.T).T) == pytest.approx(10.0, abs=1e-9)


class _Client:
    def __init__(self):
        self.shown = []

    def add_notification(self, title, text, **kwargs):
        self.shown.append(text)


def test_repeated_notifications_merge():
    from blindgrasp.app.web.panel import Panel

    panel = Panel.__new__(Panel)  # only its notifications
    panel.client, panel._notes = _Client(), {}
    for _ in range(6):
        panel.refuse("x_d clamped to 15 mm from x_M(0) (the reachable workspace)")
    panel.refuse("another")
    assert panel.client.shown == ["x_d clamped to 15 mm from x_M(0) (the reachable workspace)", "another"]
