"""The panel's controls, each clicked or edited through a headless viewer as a person would."""

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.tools.viser_client import ViserTestClient
from blindgrasp.app.web.panel.gains import _as_text
from blindgrasp.control import Gains, Targets
from tests.conftest import only_panel, roundtrip, wait_until
from tests.conftest import set_value as _set


def test_apply_home_and_snap_targets(app, viewer):
    loop = app.loop
    grasp = loop.view.grasp_frame
    _set(viewer, "x_d - x_M(0) [mm]", (1.0, 2.0, 0.0))
    _set(viewer, "turn of R~_d [deg]", (0.0, 0.0, 5.0))
    viewer.click(viewer.gui_uuid("Apply target"))
    expected = Targets.from_turn(grasp, [0.001, 0.002, 0.0], [0.0, 0.0, 5.0])
    assert wait_until(lambda: np.allclose(loop.view.settings.targets.x_d, expected.x_d, atol=1e-12))
    np.testing.assert_allclose(loop.view.settings.targets.r_d, expected.r_d, atol=1e-12)
    viewer.click(viewer.gui_uuid("Target = grasp frame"))
    assert wait_until(lambda: np.allclose(loop.view.settings.targets.x_d, grasp[0], atol=1e-15))
    np.testing.assert_allclose(loop.view.settings.targets.r_d, grasp[1], atol=1e-15)
    # Snap: the target becomes the virtual frame the controller sees at that instant.
    loop.submit(cmd.SetTarget(Targets(grasp[0] + [0.0, 0.004, 0.0], grasp[1]), "test"))
    assert wait_until(lambda: loop.view.snapshot.x_m[1] > grasp[0][1] + 0.002)
    viewer.click(viewer.gui_uuid("Pause"))
    snap = roundtrip(app, viewer).snapshot
    assert not loop.view.running
    viewer.click(viewer.gui_uuid("Snap target to current virtual frame"))
    assert roundtrip(app, viewer).target_source == "snap"
    np.testing.assert_allclose(loop.view.settings.targets.x_d, snap.x_m, atol=1e-12)
    np.testing.assert_allclose(loop.view.settings.targets.r_d, snap.r_virtual, atol=1e-12)


def test_a_target_typed_before_the_first_frame_is_kept(app):
    """A viewer types x_d - x_M(0) before the drawing thread has drawn its panel once: that first
    frame, with the target unchanged since the panel was made, leaves the typed value in the box,
    and Apply applies it (the first frame put the target in force back over it: a CI failure)."""
    from blindgrasp.app.web.panel import Shared
    from blindgrasp.app.web.panel.target import TargetFolder

    app.drawer.stop()  # only the views given here are drawn
    client = ViserTestClient(app.server.get_port())
    try:
        client.gui_uuid("Pause")  # the panel is there, never drawn
        panel = only_panel(app)
        folder = next(f for f in panel.folders if isinstance(f, TargetFolder))
        _set(client, "x_d - x_M(0) [mm]", (1.0, 2.0, 0.0))
        assert wait_until(lambda: folder.offset.value == (1.0, 2.0, 0.0))
        view = app.loop.view
        app.events.run(lambda: setattr(panel, "view", view) or folder.update(view, Shared(view, "", "", None, True)))
        assert folder.offset.value == (1.0, 2.0, 0.0)
        client.click(client.gui_uuid("Apply target"))
        expected = Targets.from_turn(view.grasp_frame, [0.001, 0.002, 0.0], [0.0, 0.0, 0.0])
        assert wait_until(lambda: np.allclose(app.loop.view.settings.targets.x_d, expected.x_d, atol=1e-12))
    finally:
        client.close()


def test_a_switch_clicked_before_the_first_frame_stays_as_clicked(app):
    """A viewer switches u_s off before its panel is first drawn, and that first frame shows a view
    from before the click: the box keeps the viewer's value, so the click on again is a change
    viser sends (the first frame showed every switch and put u_s back on: CI lost that click)."""
    from blindgrasp.app.web.panel import Shared
    from blindgrasp.app.web.panel.terms import TermsFolder

    app.drawer.stop()  # only the views given here are drawn
    client = ViserTestClient(app.server.get_port())
    try:
        client.gui_uuid("Pause")  # the panel is there, never drawn
        before = app.loop.view  # u_s on
        panel = only_panel(app)
        folder = next(f for f in panel.folders if isinstance(f, TermsFolder))
        _set(client, "u_s: stable grasping (16)", False)
        assert not roundtrip(app, client).settings.terms.u_s and not folder.terms["u_s"].value
        app.events.run(
            lambda: setattr(panel, "view", before) or folder.update(before, Shared(before, "", "", None, True))
        )
        assert folder.terms["u_s"].value is False
        _set(client, "u_s: stable grasping (16)", True)
        assert roundtrip(app, client).settings.terms.u_s
    finally:
        client.close()


def test_the_servers_own_write_to_a_control_is_not_taken_as_input(app, viewer):
    """viser runs on_update for the server's own writes too, with no client. The panel's callbacks
    ignore those (Folder.on_change): such a write is neither submitted nor answered by putting the
    panel's view back, which could be older than it (the write stays, the loop is untouched)."""
    from blindgrasp.app.web.panel.terms import TermsFolder

    app.drawer.stop()  # only the writes made here
    panel = only_panel(app)
    folder = next(f for f in panel.folders if isinstance(f, TermsFolder))
    box = folder.terms["u_r"]
    assert box.value is True and panel.view.settings.terms.u_r
    app.events.run(panel.show, box, False)
    app.events.barrier()  # the callback viser ran for it has run
    assert box.value is False and app.loop.flush().settings.terms.u_r


def test_the_steer_switch_submits_what_the_targets_steer(app, viewer):
    """Steer: the paper's virtual frame (the default) or the object as the observer estimates it."""
    assert viewer.props("Steer")["options"] == ["virtual frame (the paper's)", "object (estimated)"]
    assert app.loop.view.settings.steer == "virtual"
    _set(viewer, "Steer", "object (estimated)")
    assert wait_until(lambda: app.loop.view.settings.steer == "object")
    _set(viewer, "Steer", "virtual frame (the paper's)")
    assert wait_until(lambda: app.loop.view.settings.steer == "virtual")
    _set(viewer, "Steer", "a made-up choice")  # only a hand-made message sends one: nothing changes
    assert roundtrip(app, viewer).settings.steer == "virtual"


def test_term_switches_and_gravity(app, viewer):
    loop = app.loop

    def damping():
        return loop.inspect(lambda s: s.backend.model.dof_damping[:13].copy())

    _set(viewer, "u_r: virtual attitude (26)", False)
    terms = roundtrip(app, viewer).settings.terms
    assert not terms.u_r and terms.u_s and terms.u_x
    _set(viewer, "u_s: stable grasping (16)", False)
    assert not roundtrip(app, viewer).settings.terms.u_s
    np.testing.assert_array_equal(damping(), 0.0)  # -C q_dot belongs to u_s
    _set(viewer, "u_s: stable grasping (16)", True)
    assert roundtrip(app, viewer).settings.terms.u_s
    np.testing.assert_allclose(damping(), Gains().joint_damping)
    _set(viewer, "Gravity", True)
    assert roundtrip(app, viewer).settings.gravity_on
    np.testing.assert_allclose(loop.inspect(lambda s: s.backend.model.opt.gravity.copy()), [0.0, 0.0, -9.81])
    _set(viewer, "Gravity", False)
    assert not roundtrip(app, viewer).settings.gravity_on


def test_table_1_reset_speed_and_preset(app, viewer):
    loop = app.loop
    _set(viewer, "f_d [N]", 1.7)
    _set(viewer, "C_t [N m s/rad]", "0.02, 0.02, 0.02, 0.01, 0.01")
    assert wait_until(lambda: loop.view.settings.gains.f_d == 1.7 and loop.view.settings.gains.C_t[0] == 0.02)
    viewer.click(viewer.gui_uuid("Reset gains to Table I"))
    assert wait_until(lambda: loop.view.settings.gains == Gains())
    # and the fields show it (written on viser's event loop: Panel.show)
    assert wait_until(lambda: viewer.props("f_d [N]").get("value") == Gains().f_d)
    assert wait_until(lambda: viewer.props("C_t [N m s/rad]").get("value") == _as_text(Gains().C_t))
    _set(viewer, "Speed (x real time)", 2.5)
    assert wait_until(lambda: loop.view.speed == 2.5)
    _set(viewer, "As fast as it can", True)
    assert wait_until(lambda: loop.view.speed == cmd.MAX_SPEED)
    _set(viewer, "As fast as it can", False)
    assert wait_until(lambda: loop.view.speed == 2.5)
    _set(viewer, "Preset", "x-step")
    assert wait_until(lambda: loop.view.scenario is not None and loop.view.scenario.name == "x-step")
    viewer.click(viewer.gui_uuid("Run the scenario's timeline"))
    assert wait_until(lambda: loop.view.timeline_elapsed is not None)


def test_display_switches_change_the_shared_scene(app, viewer):
    scene = app.scenes[app.loop.view.primary]
    _set(viewer, "Show F_s / F_x / F_r at the tips", True)
    assert roundtrip(app, viewer).display.forces and scene.term_forces.visible
    _set(viewer, "Show traces of x and x_M", True)
    assert wait_until(lambda: app.loop.view.t > 0.2)  # traces need ten samples
    assert roundtrip(app, viewer).display.traces and scene.traces.visible


def test_the_study_folder_loads_the_worst_point_of_a_sweep(app, viewer, tmp_path):
    from blindgrasp.sim.study.pool import Engine
    from blindgrasp.sim.study.sweep import load_sweep, run_sweep

    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "hold"\nduration = 0.2\n[grid]\n"gains.f_d" = [0.6, 1.4, 1.0]\n')
    run_sweep(load_sweep(spec), tmp_path / "study", Engine(1), figures=False)
    (panel,) = app.panels.values()
    (folder,) = [f for f in panel.folders if type(f).__name__ == "StudyFolder"]
    _set(viewer, "results.csv", str(tmp_path / "nowhere.csv"))
    viewer.click(viewer.gui_uuid("Read the results"))
    roundtrip(app, viewer)
    assert folder.results is None  # refused, with a notification
    _set(viewer, "results.csv", str(tmp_path / "study"))  # the folder will do
    viewer.click(viewer.gui_uuid("Read the results"))
    assert wait_until(lambda: folder.results is not None and len(folder.results.rows) == 3)
    assert folder.results.fields == ["gains.f_d"]
    _set(viewer, "Worst of", "min_grasp_force_N")
    assert wait_until(lambda: folder.point.value == "0000")  # the smallest squeeze, f_d = 0.6
    viewer.click(viewer.gui_uuid("Load this point"))
    assert wait_until(lambda: app.loop.view.scenario is not None and app.loop.view.scenario.name == "hold-0000")
    view = roundtrip(app, viewer)
    assert view.settings.gains.f_d == 0.6 and view.timeline_elapsed is not None  # and it plays
    _set(viewer, "Point", "0001")
    viewer.click(viewer.gui_uuid("Load this point"))
    assert roundtrip(app, viewer).settings.gains.f_d == 1.4


def test_a_lagging_view_puts_no_old_value_back_on_another_switch(app, viewer):
    """A viewer switched u_s off; a view from before the loop applied it arrives with u_r changed
    (another click, a lesson). Showing that view must leave u_s as the viewer set it: put back on,
    the viewer's next click (on again) would be no change to viser, never sent (CI saw this)."""
    import dataclasses

    from blindgrasp.app.web.panel import Shared
    from blindgrasp.app.web.panel.terms import TermsFolder

    app.drawer.stop()  # only the views given here are drawn
    panel = next(iter(app.panels.values()))
    folder = next(f for f in panel.folders if isinstance(f, TermsFolder))
    before = app.loop.view  # u_s and u_r on
    assert before.settings.terms.u_s and before.settings.terms.u_r

    def draw(view) -> None:  # what the drawing does, on the event loop
        panel.view = view
        folder.update(view, Shared(view, "", "", None, True))

    app.events.run(draw, before)
    _set(viewer, "u_s: stable grasping (16)", False)
    roundtrip(app, viewer)
    assert not app.loop.view.settings.terms.u_s and not folder.terms["u_s"].value
    terms = dataclasses.replace(before.settings.terms, u_r=False)
    lagging = dataclasses.replace(before, settings=dataclasses.replace(before.settings, terms=terms))
    app.events.run(draw, lagging)
    assert not folder.terms["u_r"].value  # the view's own change is shown
    assert folder.terms["u_s"].value is False


def test_a_ring_turn_is_scaled_and_snapped():
    """scene.scaled_turn: the turn from the drag's start scaled about its own axis, its angle
    rounded to the snap (Camera: "Ring sensitivity", "Ring snap")."""
    from blindgrasp.app.web.scene import scaled_turn
    from blindgrasp.control.rotations import rotation_about, rotation_vector

    start = rotation_about((1.0, 0.0, 0.0), 5.0)
    shown = rotation_about((0.0, 0.0, 1.0), 4.4) @ start
    for sensitivity, snap, expected in ((0.25, 0.0, 1.1), (0.25, 1.0, 1.0), (1.0, 5.0, 5.0), (1.0, 0.0, 4.4)):
        turn = np.degrees(rotation_vector(scaled_turn(shown, start, sensitivity, snap) @ start.T))
        np.testing.assert_allclose(turn, [0.0, 0.0, expected], atol=1e-9)
