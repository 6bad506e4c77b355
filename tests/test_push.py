"""Pushes the controller cannot see: the wrench, scenario disturbances, taps and the push gizmo."""

import dataclasses
import json

import numpy as np
import pytest

from blindgrasp.app.cli import main
from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.app.loop.status import Code
from blindgrasp.app.web.panel.status import status_text
from blindgrasp.control import BlindController, Targets
from blindgrasp.control.rotations import exp3, log3, rotation_vector
from blindgrasp.sim.backends import make_backend
from blindgrasp.sim.backends.checks import StopReason
from blindgrasp.sim.backends.push import P_SPRING, new_push, push_wrench
from blindgrasp.sim.run import run_scenario
from blindgrasp.sim.scenario import Disturbance, ScenarioError, load_scenario, parse_scenario
from tests.conftest import wait_until


def pushed(force, t=0.3, duration=0.05, seconds=1.0, torque=(0.0, 0.0, 0.0)):
    """`hold` with one disturbance."""
    push = Disturbance(t, duration, np.array(force, float), np.array(torque, float))
    return dataclasses.replace(load_scenario("hold"), duration=seconds, disturbances=(push,))


# -- the wrench -------------------------------------------------------------------------------------
def test_log3_inverts_exp3(rng):
    for w in [
        *rng.normal(size=(20, 3)) * 0.7,
        np.array([1e-9, 0, 0]),
        np.array([0, 0, np.pi - 1e-6]),
        np.array([0.0, 3.14159, 0.0]) / np.sqrt(1.0),
    ]:
        r = exp3(np.asarray(w, float))
        np.testing.assert_allclose(exp3(log3(r)), r, atol=1e-9)
        np.testing.assert_allclose(log3(r), rotation_vector(r), atol=1e-6)


def test_spring_pulls_toward_the_gizmo_and_damps():
    params = new_push()
    out = np.zeros(6)
    x, R = np.array([0.01, 0.02, 0.09]), np.eye(3)
    push_wrench(params, x, R, np.zeros(3), np.zeros(3), out)
    np.testing.assert_array_equal(out, 0.0)  # no push
    params[P_SPRING] = 1.0
    params[6:9] = x + [0.01, 0.0, 0.0]  # the anchor 1 cm along +x
    params[9:18] = exp3(np.array([0.0, 0.0, 0.1])).ravel()  # and turned 0.1 rad about z
    push_wrench(params, x, R, np.zeros(3), np.zeros(3), out)
    np.testing.assert_allclose(out[:3], [0.4, 0.0, 0.0], atol=1e-12)  # 40 N/m x 1 cm
    np.testing.assert_allclose(out[3:], [0.0, 0.0, 0.002], atol=1e-9)  # 0.02 N m/rad x 0.1 rad
    # Damping opposes the object's velocity; omega is given in the object's frame.
    turned = exp3(np.array([0.5, 0.0, 0.0]))
    params[9:18] = turned.ravel()
    params[6:9] = x
    push_wrench(params, x, turned, np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), out)
    np.testing.assert_allclose(out[:3], [-0.05, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[3:], -2e-4 * turned @ [0.0, 0.0, 1.0], atol=1e-12)
    params[0:6] = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]  # the constant part adds
    push_wrench(params, x, turned, np.zeros(3), np.zeros(3), out)
    np.testing.assert_allclose(out, [1.0, 2.0, 3.0, 0.1, 0.2, 0.3], atol=1e-12)


# -- scenario files ------------------------------------------------------------------------------------
BASE = {"name": "x", "duration": 1.0}


@pytest.mark.parametrize(
    "change, field",
    [
        ({"disturbance": {"t": 0.0}}, "disturbance"),
        ({"disturbance": [{"duration": 0.1, "force": [1, 0, 0]}]}, "disturbance[0].t"),
        ({"disturbance": [{"t": 0.1, "force": [1, 0, 0]}]}, "disturbance[0].duration"),
        ({"disturbance": [{"t": 0.1, "duration": 0.0, "force": [1, 0, 0]}]}, "disturbance[0].duration"),
        ({"disturbance": [{"t": 0.1, "duration": 0.1}]}, "disturbance[0]"),
        ({"disturbance": [{"t": 0.1, "duration": 0.1, "force": [1, 0]}]}, "disturbance[0].force"),
        ({"disturbance": [{"t": 0.1, "duration": 0.1, "force": [60, 0, 0]}]}, "disturbance[0].force[0]"),
        ({"disturbance": [{"t": 0.1, "duration": 0.1, "torque": [0, 0, 2.0]}]}, "disturbance[0].torque[2]"),
        ({"disturbance": [{"t": -1, "duration": 0.1, "force": [1, 0, 0]}]}, "disturbance[0].t"),
        ({"disturbance": [{"t": 0.1, "duration": 0.1, "force": [1, 0, 0], "at": [0, 0, 0]}]}, "disturbance[0].at"),
        ({"gravity": [0.0, -9.81]}, "gravity"),
        ({"gravity": [0.0, 0.0, -200.0]}, "gravity[2]"),
        ({"gravity": "down"}, "gravity"),
    ],
)
def test_bad_disturbances_are_named(change, field):
    with pytest.raises(ScenarioError) as err:
        parse_scenario({**BASE, **change}, "my.toml")
    assert f"field '{field}'" in str(err.value) and str(err.value).startswith("my.toml")


def test_disturbances_and_gravity_vectors_load():
    s = parse_scenario(
        {
            **BASE,
            "gravity": [9.81, 0.0, 0.0],
            "disturbance": [
                {"t": 0.5, "duration": 0.05, "force": [0.3, 0, 0]},
                {"t": 0.7, "duration": 0.1, "torque": [0, 0, 0.003]},
            ],
        }
    )
    assert [d.t for d in s.disturbances] == [0.5, 0.7]
    np.testing.assert_array_equal(s.disturbances[1].wrench, [0, 0, 0, 0, 0, 0.003])
    np.testing.assert_array_equal(s.gravity_vector, [9.81, 0.0, 0.0])
    assert load_scenario("paper-steps").disturbances == ()  # files without it load as before


# -- headless runs -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["mujoco", "paper"])
def test_a_tap_recovers(name):
    """0.3 N for 50 ms along +x: x_M strays 1-2 mm and comes back within 0.5 mm, every finger
    keeps pressing (about 0.45 N at least); the wrench is recorded on exactly the pushed steps."""
    result = run_scenario(pushed([0.3, 0.0, 0.0], t=0.5, seconds=1.5), make_backend(name))
    d, s = result.data, result.summary
    stray = np.linalg.norm(d["x_m"] - d["x_d"], axis=1)
    assert s["recovered"] is True and s["max_push_N"] == pytest.approx(0.3)
    assert 0.8e-3 < stray.max() < 3e-3 and stray[-1] < 0.5e-3, (stray.max(), stray[-1])
    assert d["f"][d["t"] > 0.05].min() > 0.4
    on = np.flatnonzero(d["push"][:, 0] != 0.0)
    # The sample at t reports the push of the step that ended at t: on for t in (0.5, 0.55].
    assert d["t"][on[0]] == pytest.approx(0.501) and d["t"][on[-1]] == pytest.approx(0.55)
    assert len(on) == 50 and np.all(d["push"][on] == [0.3, 0, 0, 0, 0, 0])
    moved = d["x"][on[-1], 0] - d["x"][on[0] - 1, 0]
    assert moved > 1e-4  # the object went along +x


def test_recovered_needs_every_finger_in_contact_and_x_m_back():
    from blindgrasp.sim.run import recovered

    scenario = pushed([0.3, 0.0, 0.0], t=0.1, duration=0.05)
    t = np.arange(0.0, 0.5, 0.01)
    data = {"t": t, "f": np.full((len(t), 3), 0.5), "x_m": np.zeros((len(t), 3)), "x_d": np.zeros((len(t), 3))}
    assert recovered(scenario, data, stopped=False) is True
    data["f"][20, 1] = 0.0  # the middle finger let go once, after the push started
    assert recovered(scenario, data, stopped=False) is False
    data["f"][20, 1] = 0.5
    data["x_m"][-1] = [0.0, 0.0011, 0.0]  # not back within 1 mm
    assert recovered(scenario, data, stopped=False) is False
    data["x_m"][-1] = 0.0
    assert recovered(scenario, data, stopped=True) is False  # the run was cut short
    assert recovered(scenario, {k: v[:15] for k, v in data.items()}, stopped=False) is False  # ended mid-push


def test_no_disturbance_no_verdict():
    s = run_scenario(load_scenario("hold"), make_backend("mujoco"), duration=0.2).summary
    assert s["recovered"] is None and s["max_push_N"] == 0.0 and s["tip_through"] is False


def test_knocking_it_out_of_a_loose_grasp_is_a_drop_not_a_divergence():
    """A 2.3 N sideways tap on a grasp squeezed at f_d = 0.5 N flings the object out, turning.
    The fingertips then sit past the faces' planes without touching anything, and (9)'s spring
    stores nothing there: the energy must not grow, and the run ends as the drop it is (this
    sweep point used to end as "diverged: the energy grows")."""
    from blindgrasp.control import Gains

    s = pushed([-1.9338894578858836, 1.2530809568010897, 0.0], t=0.5, seconds=1.5)
    result = run_scenario(dataclasses.replace(s, gains=Gains(f_d=0.5)), make_backend("mujoco"))
    assert result.error is None and result.dropped and "object dropped" in result.dropped
    after = result.data["t"] > 0.55
    assert np.all(np.diff(result.data["energy"][after]) <= 1e-9)  # no push: passive from here on


def test_pulling_it_out_of_the_grasp_is_a_drop(tmp_path, capsys):
    """3 N upward for 0.2 s (60 times its weight): MuJoCo's fingers lose it, reported as the
    physical event it is, exit 0. The paper's rolling constraints cannot let go: it holds, and
    friction_needed says the friction that would take (MuJoCo's pairs have 1.5)."""
    path = tmp_path / "pull.toml"
    path.write_text('name = "pull"\nduration = 1.0\n[[disturbance]]\nt = 0.3\nduration = 0.2\nforce = [0, 0, 3.0]\n')
    out = tmp_path / "out"
    assert main(["run", "--scenario", str(path), "--backend", "mujoco", "--out", str(out), "--no-figures"]) == 0
    err = capsys.readouterr().err
    assert "object dropped" in err and "a physical event" in err and "diverged" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["dropped"] and s["detached"] and s["recovered"] is False and s["friction_needed"] is None
    assert s["stop"] == "dropped"  # the outcome as a type (StopReason), not words to search
    paper = run_scenario(parse_scenario(__import__("tomllib").loads(path.read_text())), make_backend("paper"))
    assert paper.dropped is None and paper.error is None
    assert paper.stop is StopReason.FINISHED and paper.summary["stop"] == "finished" and not paper.summary["dropped"]
    assert paper.summary["friction_needed"] > 1.5


@pytest.mark.parametrize("name", ["mujoco", "paper"])
def test_a_push_through_the_fingertip_is_reported_as_that(name):
    result = run_scenario(pushed([6.0, 0.0, 0.0], duration=0.2), make_backend(name))
    assert result.error is None and result.dropped is None
    assert "index fingertip went through the object" in result.tip_through
    assert result.stop is StopReason.TIP_THROUGH and result.summary["stop"] == "tip_through"
    assert result.summary["tip_through"] and result.summary["recovered"] is False
    assert result.data["t"][-1] < 0.5  # stopped there


@pytest.mark.parametrize("name", ["mujoco", "paper"])
def test_the_push_never_reaches_the_controller(name, kinematics):
    """Under a push, every recorded torque is the controller's of the recorded q and q_dot alone
    (a fresh controller that is given nothing else reproduces it), while the object did move."""
    backend = make_backend(name)
    result = run_scenario(pushed([0.3, 0.0, 0.3], duration=0.1, seconds=0.6), backend)
    calm = run_scenario(pushed([0.0, 0.0, 0.0], seconds=0.6), make_backend(name))
    d = result.data
    assert np.abs(d["x"][-1] - calm.data["x"][-1]).max() > 1e-4
    fresh = BlindController(kinematics)
    for k in range(0, len(d["t"]), 25):
        u = fresh(d["q"][k], d["qd"][k], backend.gains, Targets(d["x_d"][k], d["r_d"][k]), backend.terms).u
        np.testing.assert_allclose(d["u"][k], u, rtol=1e-12, atol=1e-12)


# -- the app ---------------------------------------------------------------------------------------------
@pytest.fixture
def loop():
    loop = SimLoop(make_backend("mujoco"), load_scenario("hold"), running=False)
    yield loop


def _step(loop, seconds):
    loop.execute(cmd.Step(seconds))
    return loop.view.snapshot


def test_a_tap_in_the_app_lasts_its_50_ms(loop):
    _step(loop, 0.1)
    loop.execute(cmd.Tap(force=(0.0, 0.3, 0.0)))
    assert loop.status.code is Code.TAP and loop.status.t == pytest.approx(0.1)
    assert status_text(loop.status) == "t = 0.100 s: a tap of 0.3 N for 50 ms (the controller is not told)"
    snap = _step(loop, 0.049)
    np.testing.assert_array_equal(snap.push, [0.0, 0.3, 0.0, 0.0, 0.0, 0.0])
    snap = _step(loop, 0.001)
    np.testing.assert_array_equal(snap.push, [0.0, 0.3, 0.0, 0.0, 0.0, 0.0])  # the step that ended at 50 ms
    snap = _step(loop, 0.001)
    np.testing.assert_array_equal(snap.push, 0.0)
    with pytest.raises(Exception, match="tap force"):
        cmd.Tap(force=(60.0, 0.0, 0.0))


def test_dragging_the_push_gizmo_pulls_the_object_and_letting_go_stops(loop):
    x0 = _step(loop, 0.1).x.copy()
    loop.execute(cmd.PushDrag(tuple(x0 + [0.0, 0.0, 0.01]), (1.0, 0.0, 0.0, 0.0)))
    snap = _step(loop, 0.3)
    assert 0.0 < snap.push[2] < 0.4 and snap.x[2] > x0[2] + 1e-3  # pulled up toward the gizmo
    loop.execute(cmd.PushRelease())
    snap = _step(loop, 0.01)
    np.testing.assert_array_equal(snap.push, 0.0)


def test_a_branch_forgets_the_taps_of_the_discarded_future_and_reset_clears(loop):
    _step(loop, 0.2)
    loop.execute(cmd.Tap(force=(0.3, 0.0, 0.0), seconds=1.0))
    _step(loop, 0.3)
    loop.execute(cmd.Scrub(0.1))  # before the tap: a branch from there runs without it
    with pytest.raises(Exception, match="press Live"):
        loop.execute(cmd.Tap(force=(0.3, 0.0, 0.0)))
    loop.execute(cmd.ResumeFromHere())
    loop.execute(cmd.Pause())
    assert np.all(_step(loop, 0.2).push == 0.0)
    loop.execute(cmd.Tap(force=(0.0, 0.0, 0.3), seconds=1.0))
    loop.execute(cmd.PushDrag((0.0, 0.0, 0.1), (1.0, 0.0, 0.0, 0.0)))
    loop.execute(cmd.Reset(play=False))
    assert np.all(_step(loop, 0.05).push == 0.0) and not loop.pushing


def test_scenario_disturbances_run_in_the_app_as_headless(loop):
    """The same disturbance lands on the same step in the app's timeline as in `blindgrasp run`."""
    scenario = pushed([0.3, 0.0, 0.0], t=0.2, seconds=0.5)
    loop.execute(cmd.LoadScenario(scenario))
    loop.execute(cmd.RunTimeline())
    loop.execute(cmd.Pause())
    app_x = _step(loop, 0.4).x
    headless = run_scenario(scenario, make_backend("mujoco"), duration=0.4)
    np.testing.assert_array_equal(app_x, headless.data["x"][-1])


def test_a_timeline_stopped_by_hand_ends_its_disturbance(loop):
    loop.execute(cmd.LoadScenario(pushed([0.3, 0.0, 0.0], t=0.1, duration=1.0, seconds=2.0)))
    loop.execute(cmd.RunTimeline())
    loop.execute(cmd.Pause())
    assert _step(loop, 0.2).push[0] == 0.3
    loop.execute(cmd.SetTarget(Targets(*loop.backend.grasp_frame), "gui"))
    assert np.all(_step(loop, 0.01).push == 0.0)


def test_the_panel_taps_and_the_push_gizmo_pulls(app):
    """Through a viewer, as a person clicks and drags: a tap along +y is recorded; with "Push
    with the mouse" on, dragging /push pulls the object and the arrow shows it; letting go stops."""
    from blindgrasp.app.tools.viser_client import ViserTestClient

    viewer = ViserTestClient(app.server.get_port())
    loop = app.loop
    try:
        viewer.send("GuiUpdateMessage", uuid=viewer.gui_uuid("Tap (50 ms)"), updates={"value": "+y"})
        assert wait_until(lambda: np.any(loop.view.recording.data(-20, names=["push"])["push"][:, 1] == 0.3))
        viewer.send("GuiUpdateMessage", uuid=viewer.gui_uuid("Push with the mouse"), updates={"value": True})
        assert viewer.owner("/push") != ""  # this viewer's own gizmo
        x = loop.view.snapshot.x.copy()
        viewer.drag_target(x + [0.0, 0.0, 0.01], name="/push", end=False)
        assert wait_until(lambda: loop.view.snapshot.push[2] > 0.05)
        assert loop.inspect(lambda state: state.pushing)
        assert wait_until(lambda: loop.view.snapshot.x[2] > x[2] + 1e-3)
        assert wait_until(
            lambda: any(
                m.get("name") == "/push_arrow/tip/label" and " N" in str(m.get("updates", m))
                for m in list(viewer.messages)
            )
        )
        viewer.drag_target(x + [0.0, 0.0, 0.01], name="/push", start=False)
        assert wait_until(lambda: not np.any(loop.view.snapshot.push))
        assert not loop.inspect(lambda state: state.pushing)
    finally:
        viewer.close()
