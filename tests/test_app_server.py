"""The web app without a browser: viser on port 0, Python websocket clients speaking its protocol."""

import numpy as np
import pytest

from blindgrasp.app.loop.commands import SetTarget
from blindgrasp.app.loop.status import Code
from blindgrasp.app.tools.viser_client import ViserTestClient
from blindgrasp.app.web.server import PortInUse, check_port_free
from blindgrasp.control import Targets
from tests.conftest import only_panel, roundtrip, wait_until


def test_gizmo_drag_moves_target_and_virtual_frame(app):
    client = ViserTestClient(app.server.get_port())
    try:
        x_m0 = app.loop.view.grasp_frame[0]
        goal = x_m0 + np.array([0.0, 0.003, 0.0])
        assert client.wait_for(lambda: len(client.positions("/virtual_frame")) > 0)
        client.gui_uuid("Pause")  # the viewer's whole panel is built (its gizmo is made last) and wired
        t0 = app.loop.view.t
        client.drag_target(goal)
        applied = wait_until(lambda: np.allclose(app.loop.view.settings.targets.x_d, goal, atol=1e-9))
        view = app.loop.view
        assert applied, f"x_d not applied: {view.settings.targets.x_d} (t {t0} -> {view.t}, {view.status.code})"
        assert app.loop.view.target_source == "gizmo"
        # The published virtual frame moves toward the target (y rises by more than 1.5 mm).
        assert client.wait_for(
            lambda: (p := client.positions("/virtual_frame")) and p[-1][1] > x_m0[1] + 0.0015, timeout=15
        )
    finally:
        client.close()


def test_pause_step_reset_go_through_the_queue(app):
    loop = app.loop
    client = ViserTestClient(app.server.get_port())
    try:
        client.click(client.gui_uuid("Pause"))
        assert wait_until(lambda: not loop.view.running)
        t_paused = loop.flush().t
        for _ in range(3):  # paused means paused: ticks go by, the time stands
            assert loop.flush().t == t_paused and loop.inspect(lambda s: s.backend.time) == pytest.approx(t_paused)
        client.click(client.gui_uuid("Step 10 ms"))
        # One step is 10 ms of simulated time, then the simulation stays paused there.
        assert wait_until(lambda: abs(loop.view.t - (t_paused + 0.01)) < 1e-9)
        loop.flush()
        time_now, dt = loop.inspect(lambda s: (s.backend.time, s.backend.dt))
        assert time_now == pytest.approx(t_paused + 0.01, abs=dt / 2)
        assert not loop.view.running
        client.click(client.gui_uuid("Reset"))
        assert wait_until(lambda: loop.view.t < 0.2 and loop.view.status.code in (Code.RESET, Code.RUNNING))
    finally:
        client.close()


def test_two_clients_share_the_target(app):
    a, b = ViserTestClient(app.server.get_port()), ViserTestClient(app.server.get_port())
    try:
        goal = app.loop.view.grasp_frame[0] + np.array([0.002, 0.0, 0.0])
        assert b.wait_for(lambda: len(b.positions("/virtual_frame")) > 0)
        b.owner("/target")  # b's own gizmo exists
        a.drag_target(goal)
        # b's gizmo follows: the app moves every other viewer's gizmo to the target in force.
        assert b.wait_for(lambda: any(np.allclose(p, goal, atol=1e-6) for p in b.positions("/target")))
        assert wait_until(lambda: np.allclose(app.loop.view.settings.targets.x_d, goal))
    finally:
        a.close()
        b.close()


def test_disconnect_mid_drag_keeps_the_last_target(app):
    client = ViserTestClient(app.server.get_port())
    goal = app.loop.view.grasp_frame[0] + np.array([0.0, 0.0, 0.002])
    client.drag_target(goal, end=False)
    assert wait_until(lambda: np.allclose(app.loop.view.settings.targets.x_d, goal))
    client.close()
    assert wait_until(lambda: not app.panels), "the viewer's leaving was never seen"
    view = app.flush()
    np.testing.assert_allclose(view.settings.targets.x_d, goal)
    assert view.running


def test_nan_gizmo_pose_is_ignored(app):
    client = ViserTestClient(app.server.get_port())
    try:
        before = app.loop.view.settings.targets
        client.drag_target([float("nan"), 0.0, 0.0])
        client.drag_target([0.0, 0.0, 1e9])  # far outside the workspace: clamped
        assert wait_until(lambda: app.loop.view.target_source == "clamped")
        x_d = app.loop.view.settings.targets.x_d
        assert np.all(np.isfinite(x_d))
        assert np.linalg.norm(x_d - app.loop.view.grasp_frame[0]) == pytest.approx(0.015)
        assert before is not app.loop.view.settings.targets
        assert app.loop.view.running and app.loop.view.status.level != "error"
    finally:
        client.close()


def test_the_gizmo_is_moved_on_viser_s_event_loop(app):
    """The drawing thread hands its writes to viser's event loop: there viser writes a drag's pose
    and runs its callback in one step, and a put-back from another thread fell in between and lost
    the drag (seen under load). With the event loop held, a new target is applied and published
    but no gizmo moves; once it runs, the gizmo is there."""
    import threading

    from blindgrasp.app.web.scene import gizmo_pose

    client = ViserTestClient(app.server.get_port())
    try:
        client.owner("/target")  # the panel and its gizmo are there
        panel = only_panel(app)
        grasp = app.loop.view.grasp_frame
        goal = Targets(grasp[0] + np.array([0.0, 0.003, 0.0]), grasp[1])
        held, release = threading.Event(), threading.Event()

        def hold() -> None:
            held.set()
            release.wait(30.0)

        app.events.call(hold)
        assert held.wait(30.0)
        before = np.array(panel.gizmo.position)
        app.loop.submit(SetTarget(goal, "test"))
        view = app.loop.flush()  # applied and published (the drawing thread now waits on the loop)
        assert np.allclose(view.settings.targets.x_d, goal.x_d)
        np.testing.assert_array_equal(panel.gizmo.position, before)  # nothing written off the event loop
        release.set()
        app.flush()
        np.testing.assert_allclose(panel.gizmo.position, gizmo_pose(goal, grasp[1])[0], atol=1e-12)
    finally:
        release.set()
        client.close()


def test_the_write_check_catches_a_write_off_the_event_loop(app):
    """The check every app of the tests runs under (tests/conftest.py): a write to viser from the
    test's own thread is noted, with where it came from."""
    from blindgrasp.app.web import viser_private

    scene = app.scenes[app.loop.view.primary]
    scene.object.position = (0.0, 0.0, 0.1)  # from this thread, on purpose
    found = viser_private.write_violations()
    assert found and "written from thread 'MainThread'" in found[0] and "test_app_server.py" in found[0]
    app.events.run(lambda: setattr(scene.object, "position", (0.0, 0.0, 0.1)))  # on the loop: fine
    assert viser_private.write_violations() == []


def test_new_client_gets_the_current_state(app):
    goal = app.loop.view.grasp_frame[0] + np.array([0.0, 0.002, 0.002])
    app.loop.submit(SetTarget(Targets(goal, app.loop.view.grasp_frame[1]), "test"))
    assert wait_until(lambda: np.allclose(app.loop.view.settings.targets.x_d, goal))
    late = ViserTestClient(app.server.get_port())
    try:
        assert late.wait_for(lambda: any(np.allclose(p, goal, atol=1e-6) for p in late.positions("/target")))
    finally:
        late.close()


def test_explicit_port_in_use_is_an_error():
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(PortInUse, match=f"--port {port + 1}"):
            check_port_free("127.0.0.1", port)


def test_two_gain_edits_inside_one_tick_are_both_kept():
    """Two quick edits of different gains before the simulation thread drains its queue: each is
    a one-field change applied to the gains in force then, so neither is lost."""
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.scenario import load_scenario

    application = build_app(MujocoBackend(), load_scenario("hold"), port=0)  # its thread is not started
    client = ViserTestClient(application.server.get_port())
    try:
        client.send("GuiUpdateMessage", uuid=client.gui_uuid("f_d [N]"), updates={"value": 1.5})
        client.send("GuiUpdateMessage", uuid=client.gui_uuid("K_px (diag)"), updates={"value": [100.0, 120.0, 140.0]})
        assert wait_until(lambda: application.loop._commands.qsize() == 2)
        application.loop.tick()  # one tick drains both (the thread never started: the test is its owner)
        gains = application.loop.backend.gains
        assert gains.f_d == 1.5 and list(gains.K_px) == [100.0, 120.0, 140.0]
    finally:
        client.close()
        application.stop()


def test_a_drawing_error_reaches_the_status_line_and_the_rest_still_draws(app, monkeypatch, caplog):
    """An error while drawing (here: in the plot data, injected) is logged once with its
    traceback and shown on every viewer's status line; the scene goes on being drawn, on the
    drawing thread (the simulation never waits for it)."""
    import blindgrasp.app.web.server as server

    def broken(view, recording):
        raise ValueError("an injected plot bug")

    monkeypatch.setattr(server, "plot_data", broken)
    client = ViserTestClient(app.server.get_port())
    try:

        def status_shown() -> bool:
            with client._lock:  # markdown travels as the prop "_markdown"
                texts = [
                    str({**m.get("props", {}), **m.get("updates", {})}.get("_markdown", "")) for m in client.messages
                ]
            return any("could not be drawn" in t and "an injected plot bug" in t for t in texts)

        assert client.wait_for(status_shown), "the error never reached the status line"
        n = len(client.positions("/virtual_frame"))
        assert client.wait_for(lambda: len(client.positions("/virtual_frame")) > n + 5), "the scene stopped"
        logged = [r for r in caplog.records if "drawing the page failed" in r.getMessage()]
        assert len(logged) == 1 and logged[0].exc_info is not None  # once, with its traceback
        assert app.drawer.drawn > 0
    finally:
        client.close()


def test_a_drag_let_go_inside_the_workspace_after_a_clamped_pose_ends_there(app, viewer):
    """A drag passes beyond the clamp (+30 mm x: clamped to +15 mm) and is let go at -2 mm y: the
    target is the last pose, and the dragger's gizmo shows it (issue 35 item 4: the clamped pose
    went to the queue, the last one to a slot applied before it, and the target ended at +15 mm x)."""
    from blindgrasp.app.web.scene import gizmo_pose

    x_m0, r0 = app.loop.view.grasp_frame
    owner = viewer.owner("/target")
    viewer.send("TransformControlsDragStartMessage", name="/target", owner=owner)
    for position in (x_m0 + [0.030, 0.0, 0.0], x_m0 + [0.0, -0.002, 0.0]):
        viewer.send(
            "TransformControlsUpdateMessage",
            name="/target",
            wxyz=[1.0, 0.0, 0.0, 0.0],
            position=[float(v) for v in position],
            owner=owner,
        )
    viewer.send("TransformControlsDragEndMessage", name="/target", owner=owner)
    view = roundtrip(app, viewer)
    np.testing.assert_allclose(view.settings.targets.x_d, x_m0 + [0.0, -0.002, 0.0], atol=1e-12)
    panel = only_panel(app)
    np.testing.assert_allclose(panel.gizmo.position, gizmo_pose(view.settings.targets, r0)[0], atol=1e-12)


def test_a_paused_app_sends_its_plots_only_when_they_change(app, viewer):
    """Paused, each plot is sent once: frames drawn whole (the plots due) send nothing new until the
    data changes (a step), and then each plot again (uPlot is sent whole arrays: ~0.1 MB/s a viewer,
    and a redraw of every chart on the page, for a still picture)."""
    from blindgrasp.app.loop import commands as cmd

    panel = only_panel(app)
    (folder,) = [f for f in panel.folders if type(f).__name__ == "PlotsFolder"]
    sent: list[str] = []

    class Counted:  # a plot handle that counts what is sent through it
        def __init__(self, name, handle) -> None:
            object.__setattr__(self, "_seen", (name, handle))

        def __getattr__(self, key):
            return getattr(self._seen[1], key)

        def __setattr__(self, key, value) -> None:
            if key == "data":
                sent.append(self._seen[0])
            setattr(self._seen[1], key, value)

    app.loop.submit(cmd.Pause())
    app.flush(whole=True)
    app.events.run(lambda: folder.plots.update({n: Counted(n, h) for n, h in folder.plots.items()}))
    app.loop.submit(cmd.Step(0.05))
    app.flush(whole=True)
    changed = sorted(sent)
    assert len(changed) >= 7, changed  # every plot shown, after the step
    for _ in range(3):
        app.flush(whole=True)
    assert sorted(sent) == changed, "a plot whose data did not change was sent again"
    app.loop.submit(cmd.Step(0.05))
    app.flush(whole=True)
    assert sorted(sent) == sorted(changed * 2)
