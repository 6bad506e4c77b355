"""A real browser: Debian's chromium, driven by Playwright, against the app on a free port.

`make test` installs chromium (apt) when it is missing; without it these tests fail, loudly.
Set BLINDGRASP_SCREENSHOT=path to keep the screenshot (the README's one is made this way).
"""

import os
import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from blindgrasp.app.loop import commands as cmd
from blindgrasp.control import Targets
from blindgrasp.control.rotations import quat_to_matrix
from tests.conftest import settle, wait_until

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


@pytest.fixture
def browser():
    from playwright.sync_api import sync_playwright

    assert Path(CHROMIUM).exists(), "Debian's chromium is missing: `make test` installs it (apt-get install chromium)"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        try:
            yield browser
        finally:
            browser.close()


def canvas_pixels(page, path: Path) -> np.ndarray:
    page.locator("canvas").first.screenshot(path=str(path))
    return imread(str(path))[..., :3]


def new_page(browser, width: int = 1280, height: int = 800):
    """A page whose waits allow for software WebGL on a loaded machine (see `settle`)."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.set_default_timeout(90_000)
    return page


def open_app(browser, app):
    page = new_page(browser)
    page.goto(app.url)
    page.wait_for_selector("canvas", timeout=30_000)
    page.get_by_role("button", name="Step 10 ms", exact=True).wait_for(timeout=30_000)
    settle(page)
    return page


def test_page_renders_moves_and_pauses(app, browser, tmp_path):
    page = open_app(browser, app)
    page.get_by_role("button", name="Pause", exact=True).wait_for(timeout=30_000)
    time.sleep(2.0)  # the scene arrives and draws
    first = canvas_pixels(page, tmp_path / "first.png")
    assert first.std() > 0.02, "the canvas is blank"
    assert len(np.unique((first * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50
    # While the simulation runs, move the target: the hand and the object move on screen.
    x_m0, r0 = app.loop.view.grasp_frame
    app.loop.submit(cmd.SetTarget(Targets(x_m0 + [0.0, 0.004, 0.003], r0), "test"))
    time.sleep(1.5)
    second = canvas_pixels(page, tmp_path / "second.png")
    changed = np.abs(second - first).max(axis=2) > 0.05
    assert changed.mean() > 0.001, "nothing moved on screen while the simulation ran"
    # Pause from the page: the real-time read-out stops and simulated time freezes.
    page.get_by_role("button", name="Pause", exact=True).click()
    page.get_by_role("button", name="Play", exact=True).wait_for(timeout=10_000)
    assert not app.loop.view.running
    t_paused = app.loop.view.t
    time.sleep(0.5)
    assert app.loop.view.t == t_paused
    # The read-out is a disabled text field: its value turns to "0 (paused)".
    page.wait_for_function(
        "() => [...document.querySelectorAll('input')].some(e => e.value === '0 (paused)')", timeout=10_000
    )
    keep = os.environ.get("BLINDGRASP_SCREENSHOT")
    page.screenshot(path=keep or str(tmp_path / "page.png"))


def project(camera, point, box) -> np.ndarray:
    """Page pixel of a world point, from the camera the browser reported (camera-to-world
    rotation, x right, y down, z forward; fov vertical) and the canvas' place on the page."""
    rot = quat_to_matrix(np.asarray(camera.wxyz))
    p = rot.T @ (np.asarray(point) - np.asarray(camera.position))
    focal = 0.5 * box["height"] / np.tan(0.5 * camera.fov)
    return np.array(
        [box["x"] + 0.5 * box["width"] + focal * p[0] / p[2], box["y"] + 0.5 * box["height"] + focal * p[1] / p[2]]
    )


def look_at(client, point) -> None:
    """Put this viewer's camera at a known pose near `point` (from the server), and wait for it."""
    eye = point + np.array([0.02, -0.12, 0.06])
    client.camera.up_direction = (0.0, 0.0, 1.0)
    client.camera.position = eye
    client.camera.look_at = point
    assert wait_until(lambda: np.allclose(client.camera.position, eye, atol=1e-4), timeout=10)


def press_and_drag(page, client, handle, toward, pixels: float) -> None:
    """Press the mouse on the world point `handle` and move it `pixels` along the screen
    direction of `toward` (a second world point), in small steps, as a hand would."""
    box = page.locator("canvas").first.bounding_box()
    start = project(client.camera, handle, box)
    along = project(client.camera, toward, box) - start
    along /= np.linalg.norm(along)
    page.mouse.move(*start)
    time.sleep(0.3)  # hovering the handle
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(*(start + along * pixels * k / 10), steps=2)
        time.sleep(0.03)


def test_a_person_drags_the_gizmo_with_the_mouse(app, browser):
    """A real drag: the camera put at a known pose from the server, a point on the gizmo's x
    arrow projected to pixels, mouse pressed there, moved along the arrow, released: x_d moves
    along x, and only along x."""
    app.loop.submit(cmd.Pause())
    page = open_app(browser, app)
    assert wait_until(lambda: len(app.server.get_clients()) == 1)
    client = next(iter(app.server.get_clients().values()))
    x_d0 = app.loop.view.settings.targets.x_d.copy()
    look_at(client, x_d0)
    time.sleep(0.5)
    from blindgrasp.app.web.scene import GIZMO_SCALE

    press_and_drag(page, client, x_d0 + [0.6 * GIZMO_SCALE, 0.0, 0.0], x_d0 + [0.9 * GIZMO_SCALE, 0.0, 0.0], 30.0)
    page.mouse.up()
    assert wait_until(lambda: app.loop.view.settings.targets.x_d[0] > x_d0[0] + 5e-4, timeout=10), (
        f"x_d did not move: {app.loop.view.settings.targets.x_d - x_d0}"
    )
    moved = app.loop.view.settings.targets.x_d - x_d0
    assert abs(moved[1]) < 0.2 * moved[0] and abs(moved[2]) < 0.2 * moved[0]
    assert app.loop.view.target_source in ("gizmo", "clamped")


def test_a_person_pushes_the_object_with_the_mouse(app, browser):
    """The push tool as a person uses it: tick "Push with the mouse" on the page, press the /push
    gizmo's x arrow (the object's own x axis: the gizmo sits on the object's pose) and hold it
    pulled out: the spring pushes the true object along that axis (the loop reports the push),
    and letting go ends it."""
    page = open_app(browser, app)
    assert wait_until(lambda: len(app.server.get_clients()) == 1)
    client = next(iter(app.server.get_clients().values()))
    x0, axis = app.loop.view.snapshot.x.copy(), app.loop.view.snapshot.R[:, 0].copy()
    look_at(client, x0)
    page.get_by_text("Push with the mouse", exact=True).click()
    (panel,) = app.panels.values()
    (folder,) = [f for f in panel.folders if type(f).__name__ == "PushFolder"]
    assert wait_until(lambda: folder.gizmo is not None and folder.gizmo.visible), "the click did not tick the box"
    time.sleep(0.8)  # the gizmo arrives in the browser and rests on the object
    from blindgrasp.app.web.scene import GIZMO_SCALE

    x = app.loop.view.snapshot.x.copy()
    press_and_drag(page, client, x + 0.6 * GIZMO_SCALE * axis, x + 0.9 * GIZMO_SCALE * axis, 20.0)  # and hold
    pushed = lambda: float(app.loop.view.snapshot.push[:3] @ axis)  # noqa: E731
    assert wait_until(lambda: app.loop.pushing and pushed() > 0.03, timeout=10), (
        f"no push along the gizmo's x arrow: {app.loop.view.snapshot.push}"
    )
    force = app.loop.view.snapshot.push[:3]
    assert np.linalg.norm(force - pushed() * axis) < 0.3 * pushed(), f"the push is not along the arrow: {force}"
    assert wait_until(lambda: (app.loop.view.snapshot.x - x) @ axis > 1e-4, timeout=10), "the object did not move"
    page.mouse.up()
    assert wait_until(lambda: not app.loop.pushing and not np.any(app.loop.view.snapshot.push), timeout=10)


def test_the_html_replay_plays_offline(browser, tmp_path):
    """`blindgrasp run --html`: the page opens from file://, draws, and shows another instant at
    another position of its own seek control."""
    from blindgrasp.app.cli import main

    page_path = tmp_path / "replay.html"
    assert (
        main(
            [
                "run",
                "--scenario",
                "paper-steps",
                "--duration",
                "6.0",
                "--out",
                str(tmp_path / "run"),
                "--no-figures",
                "--html",
                str(page_path),
            ]
        )
        == 0
    )
    assert page_path.stat().st_size < 10e6
    page = new_page(browser, 1000, 700)
    page.goto(page_path.as_uri())
    page.wait_for_selector("canvas", timeout=30_000)
    settle(page)
    page.locator("button").first.click()  # pause the player
    seek = page.locator("input[type=text]").first

    def at(seconds: float, name: str) -> np.ndarray:
        seek.fill(f"{seconds}")
        seek.press("Enter")
        time.sleep(1.0)
        return canvas_pixels(page, tmp_path / name)

    early, late = at(0.5, "early.png"), at(5.5, "late.png")
    assert early.std() > 0.02 and late.std() > 0.02, "the replay's canvas is blank"
    changed = np.abs(late - early).max(axis=2) > 0.05
    assert changed.mean() > 0.0005, "the replay shows the same picture at 0.5 s and 5.5 s"


def test_the_side_by_side_view(browser, tmp_path):
    """MuJoCo and the paper's model in one scene at the rotation step: the page draws both (the
    ghost's nodes arrive), and the view differs from MuJoCo alone. BLINDGRASP_BOTH_SCREENSHOT=path
    keeps the screenshot (docs/both_view.png is made this way)."""
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends import make_models
    from blindgrasp.sim.scenario import load_scenario

    application = build_app(make_models("both"), load_scenario("paper-steps"), port=0)
    application.loop.start()
    try:
        page = open_app(browser, application)
        application.loop.submit(cmd.RunTimeline())
        application.loop.submit(cmd.SetSpeed(2.0))
        assert wait_until(lambda: application.loop.view.t > 4.1, timeout=60)
        application.loop.submit(cmd.Pause())
        time.sleep(2.0)
        both = canvas_pixels(page, tmp_path / "both.png")
        assert both.std() > 0.02, "the canvas is blank"
        for name in ("/paper/object", "/paper/hand/links", "/paper/object_frame"):
            node = application.server.scene._handle_from_node_name.get(name)
            assert node is not None and node.visible, name
        page.screenshot(path=os.environ.get("BLINDGRASP_BOTH_SCREENSHOT") or str(tmp_path / "page.png"))
        application.loop.submit(cmd.SetModels("mujoco"))
        assert wait_until(lambda: list(application.loop.view.snapshots) == ["mujoco"])
        time.sleep(2.0)
        alone = canvas_pixels(page, tmp_path / "alone.png")
        assert (np.abs(alone - both).max(axis=2) > 0.05).mean() > 0.001, "the ghost made no difference on screen"
    finally:
        application.stop()
