"""A student at the controls (issue 21, parts 4-5): names, `Let steer` / `Take back`, phones.

The hall listens on 127.0.0.2 (not one of loopback's trusted names: presenter rules apply). The
presenter is a headless viewer that enters the key; the student is another headless viewer, or
a real Chromium page (its mouse, or its touch in mobile emulation).
"""

import os
from pathlib import Path

import numpy as np
import pytest

from blindgrasp.app.tools.viser_client import ViserTestClient
from blindgrasp.app.web.scene import GIZMO_SCALE, gizmo_pose
from blindgrasp.app.web.server import build_app
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.scenario import load_scenario
from tests.conftest import (
    FRAMES,
    PAGE_DPR,
    PAGES_GROUP,
    SHARP_DPR,
    look_at,
    mouse_drag,
    open_page,
    page_drawn,
    project,
    roundtrip,
    wait_until,
)

KEY = "lecture-42"
HOST = "127.0.0.2"
MARKUP = "<b>Ann</b> *x* [a](b)"  # a name a page must show as it is typed


@pytest.fixture
def hall():
    application = build_app(MujocoBackend(), load_scenario("hold"), host=HOST, port=0, presenter_key=KEY)
    application.loop.start()
    yield application
    application.stop()


def presenter(hall) -> ViserTestClient:
    viewer = ViserTestClient(hall.server.get_port(), host=HOST)
    viewer.send("GuiUpdateMessage", uuid=viewer.gui_uuid("Presenter key"), updates={"value": KEY})
    viewer.click(viewer.gui_uuid("Become presenter"))
    assert wait_until(lambda: viewer.props("Let steer")["visible"] is True)
    return viewer


def markdown(viewer: ViserTestClient) -> list[str]:
    """Every markdown text this viewer's page was sent (made or updated)."""
    with viewer._lock:
        texts = [m.get("props", {}).get("_markdown") or m.get("updates", {}).get("_markdown") for m in viewer.messages]
    return [t for t in texts if isinstance(t, str)]


def option_of(boss: ViserTestClient, name: str) -> str | None:
    """The presenter's Viewer option of the viewer called `name` ("NAME (#id)": picked by its id)."""
    return next((o for o in boss.props("Viewer")["options"] if o.rsplit(" (#", 1)[0] == name), None)


def let_steer(boss: ViserTestClient, name: str) -> None:
    assert wait_until(lambda: option_of(boss, name) is not None), boss.props("Viewer")["options"]
    boss.send("GuiUpdateMessage", uuid=boss.gui_uuid("Viewer"), updates={"value": option_of(boss, name)})
    boss.click(boss.gui_uuid("Let steer"))  # (after the pick: one viewer's messages are handled in order)


def test_let_steer_and_take_back_mid_drag(hall):
    """Handed over, a student's drag moves x_d; taken back mid-drag, their next gizmo message is
    refused and their gizmo is put back at the target; they cannot hand control on; leaving loses it."""
    boss = presenter(hall)
    student = ViserTestClient(hall.server.get_port(), host=HOST)
    try:
        student.send("GuiUpdateMessage", uuid=student.gui_uuid("Your name"), updates={"value": "Bo"})
        assert wait_until(lambda: any("- Bo: watches" in t for t in markdown(boss)))  # the presenter's list, live
        x_d0 = hall.loop.view.settings.targets.x_d.copy()
        student.drag_target(x_d0 + [0.0, 0.002, 0.0])  # a spectator's drag
        np.testing.assert_array_equal(roundtrip(hall, student).settings.targets.x_d, x_d0)

        let_steer(boss, "Bo")
        assert wait_until(lambda: student.props("Reset")["disabled"] is False)
        assert any("let you steer" in n for n in student.notifications())
        assert student.props("Let steer")["visible"] is False and student.props("Take back")["visible"] is False
        student.send("GuiUpdateMessage", uuid=student.gui_uuid("Viewer"), updates={"value": "Bo"})
        student.click(student.gui_uuid("Let steer"))  # a hand-made click: a student cannot hand control on
        first = x_d0 + [0.0, 0.002, 0.0]
        student.drag_target(first, end=False)  # mid-drag ...
        assert wait_until(lambda: np.allclose(hall.loop.view.settings.targets.x_d, first, atol=1e-9))
        sid = hall.access.student
        assert sid is not None and hall.access.name(sid) == "Bo"

        boss.click(boss.gui_uuid("Take back"))  # ... the controls are taken back
        assert wait_until(lambda: hall.access.student is None)
        student.drag_target(first + [0.0, 0.002, 0.0], start=False)  # the same drag's next message
        assert wait_until(lambda: any("took the controls back" in n for n in student.notifications()))
        np.testing.assert_allclose(roundtrip(hall, student).settings.targets.x_d, first, atol=1e-9)
        (panel,) = [p for p in hall.panels.values() if p.client.client_id == sid]
        assert not panel.steering and not panel.dragging
        at, _ = gizmo_pose(hall.loop.view.settings.targets, hall.loop.view.grasp_frame[1])
        np.testing.assert_allclose(panel.gizmo.position, at, atol=1e-9)  # snapped back
        assert wait_until(lambda: np.allclose(student.positions("/target")[-1], at, atol=1e-9))  # on the page too
        assert wait_until(lambda: student.props("Reset")["disabled"] is True)

        let_steer(boss, "Bo")
        assert wait_until(lambda: hall.access.student == sid)
        student.close()  # a student who leaves loses the controls
        assert wait_until(lambda: hall.access.student is None)
        assert wait_until(lambda: not any("- Bo" in t for t in markdown(boss)[-1:]))
    finally:
        student.close()
        boss.close()


def test_a_name_is_checked_and_shown_escaped(hall):
    boss = presenter(hall)
    student = ViserTestClient(hall.server.get_port(), host=HOST)
    try:
        box = student.gui_uuid("Your name")
        student.send("GuiUpdateMessage", uuid=box, updates={"value": "x" * 40})
        assert wait_until(lambda: any("at most 24 characters" in n for n in student.notifications()))
        student.send("GuiUpdateMessage", uuid=box, updates={"value": "a\x1bb"})
        assert wait_until(lambda: any("printable" in n for n in student.notifications()))
        assert wait_until(lambda: any("viewer 2: watches" in t for t in markdown(boss)))  # the default name kept
        student.send("GuiUpdateMessage", uuid=box, updates={"value": MARKUP})
        escaped = r"&lt;b&gt;Ann&lt;\/b&gt; \*x\* \[a\]\(b\)"
        assert wait_until(lambda: any(f"- {escaped}: watches" in t for t in markdown(boss)))
        assert not any("<b>" in t for t in markdown(boss) + markdown(student))
    finally:
        student.close()
        boss.close()


def client_of(app, others=()):
    """The server's handle of the one viewer not in `others` (its camera, once it sent one)."""
    assert wait_until(lambda: len([c for c in app.server.get_clients() if c not in others]) == 1, timeout=60)
    (client,) = [c for i, c in app.server.get_clients().items() if i not in others]
    return client


@PAGES_GROUP
def test_a_student_steers_with_the_mouse_only_while_let(hall, browser):
    """A real Chromium page as the student: its name with markup shown as typed; its drag of the
    gizmo's x arrow moves x_d only between `Let steer` and `Take back` (taken back mid-drag), and
    along x only (the one real mouse drag of the target gizmo in the tests)."""
    from blindgrasp.app.loop import commands as cmd

    # Paused: a drag's targets are applied all the same, and a page on a running simulation redraws
    # at the publish rate (1.5 cores of software WebGL at this size, taken from the other tests).
    hall.loop.submit(cmd.Pause())
    boss = presenter(hall)
    boss_id = next(iter(hall.panels))
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    page = open_page(context, hall.url)
    try:
        client = client_of(hall, others=(boss_id,))
        (folder,) = [f for f in hall.panels[client.client_id].folders if hasattr(f, "roster")]
        label = page.locator(f'label[for="{folder.name._impl.uuid}"]')  # viser's label is not tied to its input
        label.locator("xpath=ancestor::*[.//input][1]//input").fill(MARKUP)
        assert wait_until(lambda: hall.access.name(client.client_id) == MARKUP)
        note = page.get_by_text("You are watching as", exact=False)
        assert wait_until(lambda: MARKUP in note.inner_text()), note.inner_text()  # as typed
        assert note.locator("b, a, em").count() == 0  # not bold, no link
        x_d0 = hall.loop.view.settings.targets.x_d.copy()
        look_at(hall, client, x_d0)
        # On the x arrow beyond the rotation rings (they cross the shaft at about 0.6 of the gizmo's scale).
        handle, toward = x_d0 + [0.8 * GIZMO_SCALE, 0.0, 0.0], x_d0 + [1.0 * GIZMO_SCALE, 0.0, 0.0]
        x_d = lambda: hall.loop.view.settings.targets.x_d.copy()  # noqa: E731
        mouse_drag(page, client, handle, toward, 30.0)  # watching: nothing moves
        page.evaluate(FRAMES)
        np.testing.assert_array_equal(hall.flush().settings.targets.x_d, x_d0)

        let_steer(boss, MARKUP)
        page.get_by_text("You steer", exact=False).wait_for()
        page_drawn(hall, client)  # the enabled gizmo is on the page
        end = mouse_drag(page, client, handle, toward, 30.0, hold=True)  # let steer: the drag moves x_d along x ...
        assert wait_until(lambda: x_d()[0] > x_d0[0] + 5e-4), f"x_d did not move: {x_d() - x_d0}"
        moved = x_d() - x_d0
        assert abs(moved[1]) < 0.2 * moved[0] and abs(moved[2]) < 0.2 * moved[0], f"not along x: {moved}"
        boss.click(boss.gui_uuid("Take back"))  # ... until taken back, mid-drag
        assert wait_until(lambda: hall.access.student is None)
        held = roundtrip(hall, boss).settings.targets.x_d.copy()
        for k in range(1, 4):  # the same drag goes on
            page.mouse.move(end[0] + 10 * k, end[1])
        page.mouse.up()
        page.get_by_text("You are watching as", exact=False).wait_for()  # the page says so
        page.evaluate(FRAMES)  # the page's last moves are sent
        np.testing.assert_allclose(hall.flush().settings.targets.x_d, held, atol=1e-12)
    finally:
        context.close()
        boss.close()


PHONE = {"viewport": {"width": 390, "height": 844}, "device_scale_factor": 1, "is_mobile": True, "has_touch": True}


def touch_drag(page, client, handle, toward, pixels: float) -> None:
    """A finger on the world point `handle`, moved `pixels` towards `toward` and lifted (CDP touch events)."""
    box = page.locator("canvas").first.bounding_box()
    start = project(client.camera, handle, box)
    along = project(client.camera, toward, box) - start
    along /= np.linalg.norm(along)
    cdp = page.context.new_cdp_session(page)

    def touch(kind: str, at) -> None:
        points = [] if kind == "touchEnd" else [{"x": float(at[0]), "y": float(at[1]), "id": 1}]
        cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": points})

    touch("touchStart", start)
    page.evaluate(FRAMES)  # the touch is drawn: the handle under it is picked on the next frame
    for k in range(1, 9):
        touch("touchMove", start + along * pixels * k / 8)
    touch("touchEnd", None)


@PAGES_GROUP
def test_a_finger_drags_the_gizmo_on_a_phone(app, browser, tmp_path):
    """Mobile emulation at 390x844 with touch: the panel is the phone's width and collapses to its
    top bar; a finger on the gizmo's x arrow moves x_d along x."""
    from blindgrasp.app.loop import commands as cmd

    app.loop.submit(cmd.Pause())
    context = browser.new_context(**PHONE)
    keep = os.environ.get("BLINDGRASP_PHONE_SCREENSHOTS")
    page = open_page(context, app.url, dpr=SHARP_DPR if keep else PAGE_DPR)  # sharp for the docs
    try:
        client = client_of(app)
        sheet = page.locator('div.mantine-Paper-root[style*="max-height: 60%"]')  # the bottom sheet
        assert sheet.bounding_box()["width"] == pytest.approx(390, abs=1)  # the phone's width (app/web/panel/phone.py)
        shots = Path(keep) if keep else tmp_path
        page.screenshot(path=str(shots / "phone-steer-open.png"))
        page.get_by_text("blindgrasp", exact=True).first.tap()  # a tap on the sheet's top bar collapses it
        page.get_by_role("button", name="Step 10 ms", exact=True).wait_for(state="hidden", timeout=10_000)
        assert wait_until(lambda: sheet.bounding_box()["height"] < 80)  # after its animation
        x_d0 = app.loop.view.settings.targets.x_d.copy()
        look_at(app, client, x_d0)
        page.screenshot(path=str(shots / "phone-steer-closed.png"))
        touch_drag(page, client, x_d0 + [0.8 * GIZMO_SCALE, 0.0, 0.0], x_d0 + [1.0 * GIZMO_SCALE, 0.0, 0.0], 40.0)
        x_d = lambda: app.loop.view.settings.targets.x_d  # noqa: E731
        assert wait_until(lambda: x_d()[0] > x_d0[0] + 5e-4), f"x_d did not move: {x_d() - x_d0}"
        moved = x_d() - x_d0
        assert abs(moved[1]) < 0.2 * moved[0] and abs(moved[2]) < 0.2 * moved[0]
    finally:
        context.close()
