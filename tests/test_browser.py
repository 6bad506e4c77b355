"""A real browser: Debian's chromium, driven by Playwright, against the app (tests/conftest.py's
Stage: one app and one page for the session's browser tests, reset before each).

`make test` installs chromium (apt) when it is missing; without it these tests fail, loudly.
Set BLINDGRASP_SCREENSHOT=path to keep the screenshot (the README's one is made this way).
A mouse drag of the target gizmo is tested once, by a student at the controls (test_student.py).
"""

import os

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.control import Targets
from blindgrasp.control.rotations import quat_to_matrix
from tests.conftest import BROWSER_GROUP, FRAMES, at_dpr, canvas_pixels, look_at, mouse_drag, page_drawn, wait_until
from tests.test_page import run_to

pytestmark = BROWSER_GROUP
RUNNING_VIEWPORT = {"width": 1000, "height": 640}  # the object left of the panel, as at 1400x900


def test_page_renders_moves_and_pauses(stage, tmp_path):
    app, page, client = stage.app, stage.page, stage.client
    stage.reset(scenario="hold")
    keep = os.environ.get("BLINDGRASP_SCREENSHOT")
    if keep:
        stage.sharp()  # for the docs
    else:  # running, the page redraws at the publish rate: software WebGL's cost goes with its pixels
        page.set_viewport_size(RUNNING_VIEWPORT)
    app.loop.submit(cmd.Play())
    page.get_by_role("button", name="Pause", exact=True).wait_for()
    page_drawn(app, client)
    first = canvas_pixels(page, tmp_path / "first.png")
    assert first.std() > 0.02, "the canvas is blank"
    assert len(np.unique((first * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50
    # While the simulation runs, move the target: the hand and the object move on screen.
    x_m0, r0 = app.loop.view.grasp_frame
    app.loop.submit(cmd.SetTarget(Targets(x_m0 + [0.0, 0.004, 0.003], r0), "test"))
    assert wait_until(lambda: app.loop.view.snapshot.x_m[1] > x_m0[1] + 0.002, timeout=60)
    page_drawn(app, client)
    second = canvas_pixels(page, tmp_path / "second.png")
    changed = np.abs(second - first).max(axis=2) > 0.05
    assert changed.mean() > 0.001, "nothing moved on screen while the simulation ran"
    # Pause from the page: the real-time read-out stops and simulated time freezes.
    page.get_by_role("button", name="Pause", exact=True).click()
    page.get_by_role("button", name="Play", exact=True).wait_for()
    t_paused = app.flush().t
    assert not app.loop.view.running
    assert app.flush(whole=True).t == t_paused  # ticks went by, and read-outs were drawn
    # The read-out is a disabled text field: its value turns to "0 (paused)".
    page.wait_for_function("() => [...document.querySelectorAll('input')].some(e => e.value === '0 (paused)')")
    page.screenshot(path=keep or str(tmp_path / "page.png"))


def test_a_person_pushes_the_object_with_the_mouse(stage):
    """The push tool as a person uses it: tick "Push with the mouse" on the page, press the /push
    gizmo's x arrow (the object's own x axis: the gizmo sits on the object's pose) and hold it
    pulled out: the spring pushes the true object along that axis (the loop reports the push),
    and letting go ends it."""
    from blindgrasp.app.web.scene import GIZMO_SCALE

    app, page, client = stage.app, stage.page, stage.client
    stage.reset(scenario="hold")
    app.loop.submit(cmd.Play())
    look_at(app, client, app.loop.view.snapshot.x.copy())
    page.get_by_text("Push with the mouse", exact=True).click()
    (panel,) = app.panels.values()
    (folder,) = [f for f in panel.folders if type(f).__name__ == "PushFolder"]
    assert wait_until(lambda: folder.gizmo is not None and folder.gizmo.visible), "the click did not tick the box"
    page_drawn(app, client)  # the gizmo is on the page, on the object
    x, axis = folder.gizmo.position.copy(), quat_to_matrix(np.asarray(folder.gizmo.wxyz))[:, 0]  # as drawn now
    # On the x arrow beyond the rotation rings (they cross the shaft at about 0.6 of the gizmo's scale).
    mouse_drag(page, client, x + 0.8 * GIZMO_SCALE * axis, x + 1.0 * GIZMO_SCALE * axis, 20.0, hold=True)
    pushed = lambda: float(app.loop.view.snapshot.push[:3] @ axis)  # noqa: E731
    assert wait_until(lambda: pushed() > 0.03), f"no push along the gizmo's x arrow: {app.loop.view}"
    assert app.loop.inspect(lambda state: state.pushing)
    force = app.loop.view.snapshot.push[:3]
    assert np.linalg.norm(force - pushed() * axis) < 0.3 * pushed(), f"the push is not along the arrow: {force}"
    assert wait_until(lambda: (app.loop.view.snapshot.x - x) @ axis > 1e-4), "the object did not move"
    page.mouse.up()
    assert wait_until(lambda: not np.any(app.loop.view.snapshot.push))
    assert not app.loop.inspect(lambda state: state.pushing)
    page.get_by_text("Push with the mouse", exact=True).click()  # off again: the stage is shared
    assert wait_until(lambda: not folder.gizmo.visible)


def test_the_html_replay_plays_offline(browser, tmp_path):
    """`blindgrasp run --html`: the page opens from file://, draws, and shows another instant at
    another position of its own seek control."""
    from blindgrasp.app.cli import main

    page_path = tmp_path / "replay.html"
    argv = ["run", "--scenario", "paper-steps", "--duration", "6.0", "--out", str(tmp_path / "run"), "--no-figures"]
    assert main([*argv, "--html", str(page_path)]) == 0
    assert page_path.stat().st_size < 10e6
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    page.set_default_timeout(120_000)
    try:
        page.goto(at_dpr(page_path.as_uri()))
        page.wait_for_selector("canvas")
        page.locator("button").first.click()  # pause the player
        seek = page.locator("input[type=text]").first

        def at(seconds: float, name: str) -> np.ndarray:
            seek.fill(f"{seconds}")
            seek.press("Enter")
            for _ in range(3):  # the player's own frames: its clock moved to the instant, then drawn
                page.evaluate(FRAMES)
            return canvas_pixels(page, tmp_path / name)

        early, late = at(0.5, "early.png"), at(5.5, "late.png")
    finally:
        page.close()
    assert early.std() > 0.02 and late.std() > 0.02, "the replay's canvas is blank"
    changed = np.abs(late - early).max(axis=2) > 0.05
    assert changed.mean() > 0.0005, "the replay shows the same picture at 0.5 s and 5.5 s"


def test_the_side_by_side_view(stage, tmp_path):
    """MuJoCo and the paper's model in one scene at 4.2 s (past the rotation step): the page draws
    both (the ghost's nodes arrive); from close by, no two of the five frames' labels overlap; and
    the view differs from MuJoCo alone. BLINDGRASP_BOTH_SCREENSHOT=path keeps the screenshot
    (docs/both_view.png is made this way). (The labels were a test of their own, tests/test_page.py.)"""
    from tests.test_page import label_boxes

    app, page, client = stage.app, stage.page, stage.client
    stage.reset(models="both")
    if os.environ.get("BLINDGRASP_BOTH_SCREENSHOT"):
        stage.sharp()  # for the docs
    view = run_to(app, 4.2)  # stepped: a page on two running hands redraws at 50 Hz
    page_drawn(app, client)
    both = canvas_pixels(page, tmp_path / "both.png")
    assert both.std() > 0.02, "the canvas is blank"
    for name in ("/paper/object", "/paper/hand/links", "/paper/object_frame"):
        node = app.server.scene._handle_from_node_name.get(name)
        assert node is not None and node.visible, name
    page.screenshot(path=os.environ.get("BLINDGRASP_BOTH_SCREENSHOT") or str(tmp_path / "page.png"))
    look_at(app, client, view.snapshot.x)
    names = ["true", "virtual", "true (paper)", "virtual (paper)", "estimated"]
    boxes = label_boxes(app, client, page, tmp_path, names)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = boxes[a], boxes[b]
            overlap = ax0 <= bx1 and bx0 <= ax1 and ay0 <= by1 and by0 <= ay1
            assert not overlap, f"{a!r} {boxes[a]} overlaps {b!r} {boxes[b]}"
    page_drawn(app, client)
    both = canvas_pixels(page, tmp_path / "both-close.png")
    app.loop.submit(cmd.SetModels("mujoco"))
    assert wait_until(lambda: list(app.loop.view.snapshots) == ["mujoco"])
    page_drawn(app, client)
    alone = canvas_pixels(page, tmp_path / "alone.png")
    assert (np.abs(alone - both).max(axis=2) > 0.05).mean() > 0.001, "the ghost made no difference on screen"
