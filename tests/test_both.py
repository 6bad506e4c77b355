"""Both dynamics in one scene: MuJoCo and the paper's model in lockstep, the ghost, the trails."""

import numpy as np
import pytest

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.app.tools.viser_client import ViserTestClient
from blindgrasp.app.web.server import build_app
from blindgrasp.sim.backends import make_models
from blindgrasp.sim.scenario import load_scenario
from tests.conftest import wait_until


def _run(models: str, *commands, seconds: float = 1.5) -> SimLoop:
    """paper-steps on a loop stepped by hand (no thread): exact and quick."""
    loop = SimLoop(make_models(models), load_scenario("paper-steps"), running=False)
    for command in (cmd.RunTimeline(), cmd.Pause(), cmd.Step(seconds), *commands):
        loop.submit(command)
    loop.tick()
    loop.publish()
    return loop


def test_lockstep_reproduces_each_model_run_alone():
    """The ghost is the paper backend itself: stepped beside MuJoCo it gives the trajectory it gives
    alone (every state to 1e-9; in fact bit for bit), and so does MuJoCo."""
    both, mujoco, paper = _run("both"), _run("mujoco"), _run("paper")
    pair = both.recording.data(names=("t", "state", "paper:state"))
    alone_m = mujoco.recording.data(names=("t", "state"))
    alone_p = paper.recording.data(names=("t", "state"))
    np.testing.assert_array_equal(pair["t"], alone_m["t"])
    np.testing.assert_allclose(pair["state"], alone_m["state"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(pair["paper:state"], alone_p["state"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(pair["paper:state"], alone_p["state"])
    # Both got the timeline's 3 mm step at 1 s.
    for loop in (both, paper):
        np.testing.assert_allclose(
            loop.models["paper"].targets.x_d, loop.view.grasp_frame[0] + [0, 0.003, 0.003], atol=1e-6
        )


def test_scrub_and_branch_act_on_both():
    loop = _run("both", cmd.Scrub(0.5))
    shown = loop.view.snapshots
    assert set(shown) == {"mujoco", "paper"} and all(s.t == pytest.approx(0.5) for s in shown.values())
    original = loop.recording.data(names=("t", "state", "paper:state"))
    keep = (original["t"] >= 0.5 - 1e-9) & (original["t"] <= 1.5 + 1e-9)
    for command in (cmd.ResumeFromHere(), cmd.Pause(), cmd.Step(1.0)):
        loop.submit(command)
    loop.tick()
    branched = loop.recording.data(names=("t", "state", "paper:state"))
    again = (branched["t"] >= 0.5 - 1e-9) & (branched["t"] <= 1.5 + 1e-9)
    for name in ("state", "paper:state"):
        np.testing.assert_array_equal(branched[name][again], original[name][keep])


def test_the_ghost_is_drawn_and_moves(tmp_path):
    application = build_app(make_models("both"), load_scenario("paper-steps"), port=0)
    application.loop.submit(cmd.RunTimeline())
    application.loop.submit(cmd.SetSpeed(2.0))
    application.loop.start()
    client = ViserTestClient(application.server.get_port())
    try:
        assert wait_until(lambda: application.loop.view.t > 2.5)
        for node in ("/paper/object_frame", "/paper/virtual_frame", "/object_frame", "/virtual_frame"):
            poses = client.positions(node)
            assert len(poses) > 20, node
            assert np.linalg.norm(np.subtract(poses[-1], poses[0])) > 1e-3, f"{node} did not move"
        # The ghost is the paper model's state, and differs from MuJoCo's by a little.
        ghost, real = (
            np.array(client.positions("/paper/object_frame")[-1]),
            np.array(client.positions("/object_frame")[-1]),
        )
        assert 1e-6 < np.linalg.norm(ghost - real) < 2e-3
        # Switching to MuJoCo alone takes the ghost away.
        client.send("GuiUpdateMessage", uuid=client.gui_uuid("Model"), updates={"value": "mujoco"})
        assert wait_until(lambda: list(application.loop.view.snapshots) == ["mujoco"])
        assert wait_until(
            lambda: any(
                m.get("type") == "RemoveSceneNodeMessage" and m.get("name") == "/paper/object"
                for m in list(client.messages)
            )
        )
    finally:
        client.close()
        application.stop()


def test_contact_trails_follow_the_contact_points():
    """The trail on the object is the recorded contact point in the object's frame, and the trail
    on the fingertip the same point in the fingertip's frame: back in the world, they are it."""
    from blindgrasp.control.kinematics import tip_poses

    application = build_app(make_models("both"), load_scenario("paper-steps"), port=0)
    application.loop.submit(cmd.RunTimeline())
    application.loop.submit(cmd.SetSpeed(2.0))
    application.loop.start()
    try:
        assert application.loop.view.display.trails  # on in the side-by-side view
        assert wait_until(lambda: application.loop.view.t > 2.0)
        application.loop.submit(cmd.Pause())
        view = application.flush(whole=True)  # the trails drawn at the instant paused at
        assert not view.running
        for name, scene in application.scenes.items():
            p = "" if name == view.primary else f"{name}:"
            last = view.recording.row(-1)
            x, R, point, q = (last[p + k].astype(float) for k in ("x", "R", "contact_point", "q"))
            rots, centres = tip_poses(q[None], *application.kinematics.chain[:6])
            for j in range(3):
                on_object = scene.trails_object[j].points[-1, 1]  # the newest segment's end
                np.testing.assert_allclose(R @ on_object + x, point[j], atol=2e-6)
                on_tip = scene.trails_tip[j].points[-1, 1]
                np.testing.assert_allclose(rots[0, j] @ on_tip + centres[0, j], point[j], atol=2e-6)
                assert len(scene.trails_object[j].points) > 10
    finally:
        application.stop()
