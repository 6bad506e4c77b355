"""Teleoperation, headless: nudges through the queue, the steering API and its lecture rule, the
gamepad's axis mapping (recorded axes), your steering saved as a scenario that `blindgrasp run`
plays again to 1e-9, and sessions (saved, opened, resumed bit for bit; bad files exit 2)."""

import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.control import Targets
from blindgrasp.control.rotations import rotation_vector
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.scenario import load_scenario, parse_scenario
from tests.conftest import BROWSER_GROUP, only_panel, page_drawn, portrait_of, project, wait_until

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def offset_mm(view) -> np.ndarray:
    return (view.settings.targets.x_d - view.grasp_frame[0]) * 1e3


# -- one live session, steered by every means, shared by the checks below ------------------------------
PAUSES = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5)  # s: where the live run stops for the next input


@pytest.fixture(scope="module")
def steered(tmp_path_factory):
    """A live loop (headless, stepped on the test's thread) on `paper-steps`: its timeline, then a
    person's keys, a gizmo pose, a tap, a gain, a term, the speed; its exact states at PAUSES and
    the steering saved as a scenario."""
    from blindgrasp.app.loop.session import steering_toml

    loop = SimLoop(MujocoBackend(), load_scenario("paper-steps"))
    loop.execute(cmd.RunTimeline())
    inputs = (
        cmd.Nudge(offset=(0.002, 0.0, 0.0)),  # a key, 2 mm along +x (the timeline stops)
        cmd.Nudge(turn=(0.0, 0.0, 5.0)),  # a turn key
        cmd.Tap(force=(0.2, 0.0, 0.0), seconds=0.05),
        cmd.SetGain("K_px", 2.0),
        cmd.SetTerm("u_r", False),
        cmd.SetSpeed(0.5),
    )
    states = []
    for k, pause in enumerate(PAUSES):
        loop.execute(cmd.Step(pause - loop.state.t))
        states.append(loop.state.backend.get_state().copy())
        loop.execute(inputs[k])
    loop.execute(cmd.SetTarget(Targets.from_turn(loop.view.grasp_frame, (0.0, 0.003, 0.001), (0, 0, 0)), "gizmo"))
    loop.execute(cmd.Step(0.3))
    end = loop.state.backend.get_state().copy()
    text, notes = steering_toml(loop.state, "my steering")
    path = tmp_path_factory.mktemp("steering") / "steering.toml"
    path.write_text(text)
    return loop, states, end, path, notes


def test_a_nudge_moves_the_target_in_force_and_is_clamped_as_the_gizmo() -> None:
    loop = SimLoop(MujocoBackend(), load_scenario("hold"), running=False)
    for _ in range(3):
        loop.submit(cmd.Nudge(offset=(0.001, 0.0, 0.0)))  # three quick presses: none is lost
    view = loop.flush()
    assert offset_mm(view) == pytest.approx([3.0, 0.0, 0.0], abs=1e-9)
    assert view.target_source == "keys"
    for _ in range(20):
        loop.submit(cmd.Nudge(offset=(0.002, 0.0, 0.0)))
    assert np.linalg.norm(offset_mm(loop.flush())) == pytest.approx(15.0, abs=1e-9)  # the clamp
    with pytest.raises(Exception, match="nudge offset"):
        cmd.Nudge(offset=(float("nan"), 0.0, 0.0))


def test_the_saved_steering_is_a_scenario_that_run_plays_again_to_1e9(steered, tmp_path) -> None:
    from blindgrasp.app.cli.main import main

    loop, states, end, path, notes = steered
    assert notes == []
    table = tomllib.loads(path.read_text())
    assert {"setpoint", "disturbance", "change"} <= set(table)  # set-points, the tap, the switches
    assert any(c.get("speed") == 0.5 for c in table["change"])
    scenario = parse_scenario(table, str(path))
    assert scenario.duration == pytest.approx(PAUSES[-1] + 0.3)
    out = tmp_path / "run"
    assert main(["run", "--scenario", str(path), "--backend", "mujoco", "--out", str(out), "--no-figures"]) == 0
    # The run's arrays at the pauses and at the end against the live model's exact states.
    data = np.load(out / "trajectory.npz")
    backend = MujocoBackend()
    for t, state in (*zip(PAUSES, states, strict=True), (PAUSES[-1] + 0.3, end)):
        backend.set_state(state)
        live = backend.checked_snapshot()
        k = int(np.argmin(np.abs(data["t"] - t)))
        assert data["t"][k] == pytest.approx(t, abs=1e-9)
        for name in ("q", "x", "x_m"):
            np.testing.assert_allclose(data[name][k], getattr(live, name), rtol=0, atol=1e-9, err_msg=f"{name} at {t}")


# -- sessions ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def session_file(tmp_path_factory):
    """paper-steps' timeline run to 1.2 s (a set-point change on the way), saved as a session, and
    the same run that never stopped, on to 2.0 s: its history's states from 1.2 s on."""
    from blindgrasp.app.loop.session import SESSION_SUFFIX, session_bytes

    loop = SimLoop(MujocoBackend(), load_scenario("paper-steps"))
    loop.execute(cmd.RunTimeline())
    loop.execute(cmd.Step(1.2))
    path = tmp_path_factory.mktemp("session") / f"run{SESSION_SUFFIX}"
    path.write_bytes(session_bytes(loop.state))
    loop.execute(cmd.Step(0.8))
    return path, loop.state.recording.data(names=("t", "state"))


@pytest.mark.parametrize("at", [0.5, 1.2])
def test_a_session_opened_and_resumed_runs_on_bit_for_bit(session_file, at) -> None:
    import blindgrasp
    from blindgrasp.app.loop.session import session_models

    path, whole = session_file
    session = blindgrasp.load(path)  # the Python API opens a session file too
    loop = SimLoop(session_models(session), session.scenario(), running=False)
    loop.execute(cmd.OpenSession(session))
    assert loop.view.history == pytest.approx((0.0, 1.2))
    loop.execute(cmd.Scrub(at))
    loop.execute(cmd.ResumeFromHere())
    loop.execute(cmd.Step(2.0 - at))
    mine = loop.state.recording.data(names=("t", "state"))
    assert np.array_equal(mine["t"], whole["t"])
    assert np.array_equal(mine["state"], whole["state"])  # every saved instant, then the resumed ones


def _cli(args, capsys) -> tuple[int, str]:
    from blindgrasp.app.cli.main import main

    code = main(args)
    return code, capsys.readouterr().err


def test_bad_session_files_exit_2_with_one_line(session_file, tmp_path, capsys) -> None:
    """Not a session, truncated anywhere, bytes flipped, another version, a pickle inside: exit 2,
    one line, no traceback, and nothing is run (allow_pickle=False)."""
    import io
    import zipfile

    from blindgrasp.app.loop.session import SESSION_VERSION, SessionError, read_session

    good = session_file[0].read_bytes()
    rng = np.random.default_rng(32)
    cases = {"empty": b"", "text": b"name = 'not a session'\n", "npz-without-meta": _npz(a=np.zeros(3))}
    for k, cut in enumerate(rng.integers(1, len(good) - 1, size=6)):
        cases[f"cut-{k}"] = good[:cut]
    for k in range(6):
        flipped = bytearray(good)
        for i in rng.integers(0, len(good), size=8):
            flipped[i] ^= 0xFF
        cases[f"flipped-{k}"] = bytes(flipped)
    with zipfile.ZipFile(io.BytesIO(good)) as z:
        meta = json.loads(np.load(io.BytesIO(z.read("meta.npy"))).tobytes())
    cases["other-version"] = _npz(meta=_json(meta | {"version": SESSION_VERSION + 1}))
    cases["pickled-column"] = _npz(meta=_json(meta), col_t=np.array([object()], dtype=object))
    for name, data in cases.items():
        path = tmp_path / f"{name}.bgsession"
        path.write_bytes(data)
        with pytest.raises(SessionError):  # each bad file, one error of its own kind
            read_session(path)
    for name in ("text", "cut-0", "other-version", "pickled-column"):
        code, err = _cli(["serve", "--open", str(tmp_path / f"{name}.bgsession"), "--port", "0"], capsys)
        assert code == 2, (name, err)
        assert err.count("\n") == 1 and err.startswith("blindgrasp: error: ") and "Traceback" not in err, err
    assert "version" in _cli(["serve", "--open", str(tmp_path / "other-version.bgsession")], capsys)[1]


def _npz(**arrays) -> bytes:
    import io

    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _json(meta: dict) -> np.ndarray:
    return np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)


# -- the page's keys, buttons and downloads; the steering API (one app, a headless viewer) ----------------
def _command_uuid(viewer, label: str) -> str:
    assert viewer.wait_for(
        lambda: any(m.get("type") == "RegisterCommandMessage" and m["props"]["label"] == label for m in viewer.messages)
    ), f"no command {label!r}"
    return next(
        m["uuid"] for m in viewer.messages if m.get("type") == "RegisterCommandMessage" and m["props"]["label"] == label
    )


def test_keys_buttons_api_and_the_saved_steering_on_a_running_app(app, viewer, monkeypatch) -> None:
    from blindgrasp.app.web.panel.keys import KEYS, MAX_NUDGES_S
    from tests.conftest import roundtrip, set_value

    labels = [m["props"]["label"] for m in viewer.messages if m.get("type") == "RegisterCommandMessage"]
    assert [label for label, _, _ in KEYS] == [
        *(f"Target {s}{a}" for a in "xyz" for s in "+-"),
        *(f"Turn {s}{a}" for a in "xyz" for s in "+-"),
        "Play / pause",
        "Target = grasp frame",
        "Faster",
        "Slower",
    ]
    assert set(labels) >= {label for label, _, _ in KEYS}
    app.loop.submit(cmd.Pause())
    start = offset_mm(app.flush())
    # A key's presses closer than 1 / MAX_NUDGES_S are one step (a held key's repeats are dropped),
    # each key on its own; the viewer's clock moved by hand.
    (nudges,) = [f.nudges for f in only_panel(app).folders if hasattr(f, "nudges")]
    now = [0.0]
    monkeypatch.setattr(nudges, "clock", lambda: now[0])
    for _ in range(3):
        viewer.send("CommandTriggerMessage", uuid=_command_uuid(viewer, "Target +y"))
    viewer.send("CommandTriggerMessage", uuid=_command_uuid(viewer, "Target +x"))  # another key: not held back
    np.testing.assert_allclose(offset_mm(roundtrip(app, viewer)) - start, [1.0, 1.0, 0.0], atol=1e-9)
    now[0] = 0.9 / MAX_NUDGES_S
    viewer.send("CommandTriggerMessage", uuid=_command_uuid(viewer, "Target +y"))
    np.testing.assert_allclose(offset_mm(roundtrip(app, viewer)) - start, [1.0, 1.0, 0.0], atol=1e-9)
    now[0] = 1.0 / MAX_NUDGES_S
    viewer.send("CommandTriggerMessage", uuid=_command_uuid(viewer, "Target +y"))
    np.testing.assert_allclose(offset_mm(roundtrip(app, viewer)) - start, [1.0, 2.0, 0.0], atol=1e-9)
    for t, key in ((100.0, "Target -x"), (100.0, "Target -y"), (101.0, "Target -y")):  # back where it began
        now[0] = t  # (read when the server takes the press: each taken before the clock moves on)
        viewer.send("CommandTriggerMessage", uuid=_command_uuid(viewer, key))
        roundtrip(app, viewer)
    np.testing.assert_allclose(offset_mm(app.flush()), start, atol=1e-9)
    viewer.send("CommandTriggerMessage", uuid=_command_uuid(viewer, "Target +y"))
    view = roundtrip(app, viewer)
    np.testing.assert_allclose(offset_mm(view) - start, [0.0, 1.0, 0.0], atol=1e-9)
    set_value(viewer, "Key turn [deg]", "5")
    viewer.send("CommandTriggerMessage", uuid=_command_uuid(viewer, "Turn +z"))
    before = view.settings.targets.r_d
    view = roundtrip(app, viewer)
    turn = np.degrees(rotation_vector(view.settings.targets.r_d @ before.T))
    np.testing.assert_allclose(turn, [0.0, 0.0, 5.0], atol=1e-9)  # 5 deg about the world's z
    viewer.send("GuiUpdateMessage", uuid=viewer.gui_uuid("Move x_d"), updates={"value": "-z"})  # a button (touch)
    view = roundtrip(app, viewer)
    np.testing.assert_allclose(offset_mm(view) - start, [0.0, 1.0, -1.0], atol=1e-9)
    # The steering API: through the same queue and clamp.
    targets, note = app.steer(x_offset=(0.004, 0.0, 0.0), turn=(0.0, 0.0, 0.0))
    assert note is None and offset_mm(app.flush()) == pytest.approx([4.0, 0.0, 0.0], abs=1e-9)
    app.jog(v=(0.0, 0.05, 0.0), dt=0.1)  # 5 mm along +y
    assert offset_mm(app.flush()) == pytest.approx([4.0, 5.0, 0.0], abs=1e-9)
    assert app.steer(x_offset=(0.02, 0.0, 0.0))[1].startswith("x_d clamped to 15 mm")
    with pytest.raises(Exception, match="finite"):
        app.jog(v=(float("inf"), 0.0, 0.0))
    # "Save my steering as a scenario": a download of a scenario file that holds those set-points.
    viewer.click(viewer.gui_uuid("Save my steering as a scenario"))
    start, got = viewer.wait_for_download(timeout=60)
    assert start is not None and start["filename"] == "my_steering.toml"
    table = tomllib.loads(b"".join(bytes(m["content"]) for m in sorted(got, key=lambda m: m["part_index"])).decode())
    last = parse_scenario(table).setpoints[-1]  # (paused: every input at one instant, the last one holds)
    assert last.t == pytest.approx(app.flush().t) and last.x_offset == pytest.approx([0.015, 0.0, 0.0], abs=1e-12)


def test_the_api_keeps_the_lecture_halls_rule() -> None:
    from types import SimpleNamespace

    from blindgrasp.app.web import teleop
    from blindgrasp.app.web.access import Access

    access = Access("10.0.0.1", presenter_key="a-key-of-ours")
    sent = []
    hall = SimpleNamespace(access=access, loop=SimpleNamespace(submit=sent.append))
    access.admit(7)
    with pytest.raises(teleop.NotSteering):
        teleop.jog(hall, v=(0.01, 0.0, 0.0), viewer=7)  # a spectator
    assert access.promote(7, "a-key-of-ours") == "ok"
    teleop.jog(hall, v=(0.01, 0.0, 0.0), viewer=7)  # now the presenter
    assert sent == [cmd.Nudge(offset=(0.01 * 0.02, 0.0, 0.0), source="api")]


# Axis values recorded from an Xbox-layout pad under pygame (SDL2): at rest (the sticks a little
# off centre, the triggers released at -1), left stick full right, left stick half up with the
# right trigger full, right stick full up with the left shoulder.
RECORDED_AXES = {
    "rest": ([0.0312, -0.0469, -1.0, 0.0078, 0.0391, -1.0], [0] * 11),
    "left right": ([1.0, 0.0156, -1.0, 0.0078, 0.0391, -1.0], [0] * 11),
    "half up, right trigger": ([0.0312, -0.56, -1.0, 0.0078, 0.0391, 1.0], [0] * 11),
    "right up, shoulder": ([0.0312, -0.0469, -1.0, 0.0, -1.0, -1.0], [0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0]),
}


def test_the_gamepads_axes_map_to_a_jog() -> None:
    sys.path.insert(0, str(EXAMPLES))
    try:
        import gamepad_jog as pad
    finally:
        sys.path.remove(str(EXAMPLES))
    jogs = {name: pad.jog_of(axes, buttons) for name, (axes, buttons) in RECORDED_AXES.items()}
    assert jogs["rest"] == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # the dead zone
    assert jogs["left right"] == ((pytest.approx(pad.SPEED_M_S), 0.0, 0.0), (0.0, 0.0, 0.0))
    v, w = jogs["half up, right trigger"]
    assert v[0] == 0.0 and v[1] == pytest.approx(pad.SPEED_M_S * (0.56 - 0.12) / 0.88) and v[2] == pad.SPEED_M_S
    v, w = jogs["right up, shoulder"]
    assert v == (0.0, 0.0, 0.0) and w == (pytest.approx(pad.RATE_DEG_S), 0.0, pad.RATE_DEG_S)


# -- in Chromium: real key presses, a spectator's keys, the camera, the phone (the session's one page) -----
@BROWSER_GROUP
def test_keys_steer_in_chromium_and_the_phone_shows_the_whole_object(stage, tmp_path, monkeypatch) -> None:
    """Real key presses on the focused page: L three times moves x_d 3 mm along +x and nothing
    else, Shift+L turns R~_d 1 deg about +x, the camera stays put; a spectator's keys move
    nothing; at 390x844 with touch the first view shows the object's eight corners above the
    panel, and a finger on the gizmo moves x_d."""
    from blindgrasp.app.web.panel.keys import MAX_NUDGES_S
    from blindgrasp.app.web.panel.phone import SHEET_MAX
    from blindgrasp.app.web.scene import GIZMO_SCALE
    from tests.test_student import touch_drag

    app, page, client = stage.app, stage.page, stage.client
    box = page.locator("canvas").first.bounding_box()
    page.mouse.click(box["x"] + 60, box["y"] + 60)  # the page focused, as after a click on the scene (empty: top left)
    view = app.flush()
    start, r0, eye = offset_mm(view), view.settings.targets.r_d, client.camera.position.copy()
    # Presses closer than 1 / MAX_NUDGES_S are one step (a held key's rate), on the server's clock:
    # under two hogs a press, sent once the last was applied, was once taken for a held key's repeat
    # (it can reach the server within 50 ms of the last). Its clock moved by hand instead, ten
    # periods a press.
    (nudges,) = [f.nudges for f in only_panel(app).folders if hasattr(f, "nudges")]
    pressed = [0]
    monkeypatch.setattr(nudges, "clock", lambda: pressed[0] * 10.0 / MAX_NUDGES_S)  # (put back after: the Stage)
    for k in range(1, 4):  # one press at a time
        pressed[0] += 1
        page.keyboard.press("l")
        assert wait_until(lambda k=k: offset_mm(app.loop.view)[0] - start[0] > k - 0.5), f"press {k} did nothing"
    np.testing.assert_allclose(offset_mm(app.flush()) - start, [3.0, 0.0, 0.0], atol=1e-9)
    pressed[0] += 1
    page.keyboard.press("Shift+L")
    assert wait_until(lambda: not np.array_equal(app.loop.view.settings.targets.r_d, r0))
    turn = np.degrees(rotation_vector(app.flush().settings.targets.r_d @ r0.T))
    np.testing.assert_allclose(turn, [1.0, 0.0, 0.0], atol=1e-9)
    page_drawn(app, client)
    np.testing.assert_allclose(client.camera.position, eye, atol=1e-9)  # the keys never moved the camera
    # A spectator (the hall's rule): its commands are disabled, and its keys send nothing.
    panel = only_panel(app)
    app.access.everyone_steers = False
    try:
        app.events.run(panel.set_steering, False)
        page_drawn(app, client)  # the disabled commands have arrived
        before = offset_mm(app.flush())
        page.keyboard.press("l")
        page.keyboard.press("o")
        # The phone: the page made 390x844; its camera message (the new size) comes after anything the
        # key presses sent, so once the server has it, they were handled.
        page.set_viewport_size({"width": 390, "height": 844})
        assert wait_until(lambda: portrait_of(client.camera, 390, 844))
        np.testing.assert_array_equal(offset_mm(app.flush()), before)
    finally:
        app.access.everyone_steers = True
        app.events.run(panel.set_steering, True)
    cdp = page.context.new_cdp_session(page)
    cdp.send("Emulation.setTouchEmulationEnabled", {"enabled": True, "maxTouchPoints": 1})
    assert wait_until(lambda: client.camera.position[2] > eye[2] + 0.02)  # the phone's first view (farther back)
    page_drawn(app, client)
    shot = tmp_path / "phone.png"
    page.screenshot(path=str(shot))
    sheet = page.locator('div.mantine-Paper-root[style*="max-height: 60%"]').bounding_box()
    assert sheet["height"] <= float(SHEET_MAX.rstrip("%")) / 100 * 844 + 1  # the scene keeps the rest
    snap = app.loop.view.snapshot
    half = np.array([0.0175, 0.010, 0.0175])  # the object's half sizes (assets/hand.xml, object_geom)
    corners = [snap.x + snap.R @ (half * np.array(s)) for s in np.ndindex(2, 2, 2) for s in [np.array(s) * 2 - 1]]
    for corner in corners:
        u, v = project(client.camera, corner, {"x": 0, "y": 0, "width": 390, "height": 844})
        assert 0 <= u <= 390 and 0 <= v <= sheet["y"], f"a corner of the object at ({u:.0f}, {v:.0f}): not in view"
    x_d0 = app.flush().settings.targets.x_d.copy()
    touch_drag(page, client, x_d0 + [0.8 * GIZMO_SCALE, 0.0, 0.0], x_d0 + [1.0 * GIZMO_SCALE, 0.0, 0.0], 30.0)
    assert wait_until(lambda: app.loop.view.settings.targets.x_d[0] > x_d0[0] + 5e-4), "the finger moved nothing"
    cdp.send("Emulation.setTouchEmulationEnabled", {"enabled": False})
