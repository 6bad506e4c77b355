"""The page as a class sees it, in Debian's Chromium at 1400x900 (issue 20): plots that draw in
every mode, camera presets that work on the first click, Live after a replay, labels at their frames.

One browser for the module, one app and page per mode (opened once: software WebGL takes seconds).
"""

import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import PLOT_WINDOW_S
from blindgrasp.app.web.scene import FRAME_COLORS, GRASP_CENTRE, VIEWS, estimate_of
from tests.conftest import settle, wait_until
from tests.test_browser import CHROMIUM, FLAGS, look_at, project

VIEWPORT = {"width": 1400, "height": 900}


class Sessions:
    """An app and its page per mode, made when first asked for; asking for another mode stops the
    one before (the tests are ordered by mode)."""

    def __init__(self, browser) -> None:
        self.browser, self.open = browser, {}

    def get(self, mode: str):
        from blindgrasp.app.web.server import build_app
        from blindgrasp.sim.backends import make_models
        from blindgrasp.sim.scenario import load_scenario

        if mode not in self.open:
            self.close()
            app = build_app(make_models(mode), load_scenario("paper-steps"), port=0)
            app.loop.start()
            page = self.browser.new_page(viewport=VIEWPORT)
            page.set_default_timeout(90_000)  # a loaded 2-core machine renders software WebGL slowly
            page.goto(app.url)
            page.wait_for_selector("canvas", timeout=60_000)
            page.get_by_role("button", name="Step 10 ms", exact=True).wait_for(timeout=60_000)
            settle(page)
            assert wait_until(lambda: len(app.server.get_clients()) == 1 and len(app.panels) == 1, timeout=20)
            client = next(iter(app.server.get_clients().values()))
            assert wait_until(lambda: _has_camera(client), timeout=20)
            self.open[mode] = (app, page, client)
        return self.open[mode]

    def close(self) -> None:
        for app, page, _ in self.open.values():
            page.close()
            app.stop()
        self.open = {}


def _has_camera(client) -> bool:
    try:
        return client.camera.update_timestamp > 0
    except AssertionError:
        return False


@pytest.fixture(scope="module")
def sessions():
    from playwright.sync_api import sync_playwright

    assert Path(CHROMIUM).exists(), "Debian's chromium is missing: `make test` installs it (apt-get install chromium)"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        made = Sessions(browser)
        try:
            yield made
        finally:
            made.close()
            browser.close()


def canvas(page, path: Path) -> np.ndarray:
    page.locator("canvas").first.screenshot(path=str(path))
    return imread(str(path))[..., :3]


def tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def test_each_camera_preset_moves_the_camera_on_its_first_click(sessions, tmp_path):
    app, page, client = sessions.get("mujoco")
    app.loop.submit(cmd.Pause())
    tab(page, "Setup")
    page.get_by_text("Camera", exact=True).click()  # the folder opens
    time.sleep(0.5)
    before = canvas(page, tmp_path / "first.png")
    for k, name in enumerate(["Front", "Side", "Top", "Three-quarter"]):  # the first view is three-quarter
        page.get_by_role("button", name=name, exact=True).click()
        eye = GRASP_CENTRE + VIEWS[name]
        time.sleep(1.0)  # the browser moves its camera and reports it back
        assert np.allclose(client.camera.look_at, GRASP_CENTRE, atol=1e-3), f"{name}: looks at {client.camera.look_at}"
        assert np.allclose(client.camera.position, eye, atol=1e-3), f"{name}: camera at {client.camera.position}"
        after = canvas(page, tmp_path / f"after{k}.png")
        assert (np.abs(after - before).max(axis=2) > 0.05).mean() > 0.01, f"{name}: the view did not change"
        before = after


def test_live_after_a_replay_runs_on(sessions):
    app, page, _ = sessions.get("mujoco")
    app.loop.submit(cmd.Play())
    assert wait_until(lambda: app.loop.view.running and app.loop.view.t > 1.0, timeout=20)
    tab(page, "Time")
    page.get_by_role("button", name="Replay last 5 s (0.25x)", exact=True).click()
    assert wait_until(lambda: app.loop.view.mode == "replay", timeout=5)
    time.sleep(0.5)
    page.get_by_role("button", name="Live", exact=True).click()
    assert wait_until(lambda: app.loop.view.mode == "live", timeout=5)
    t_live = app.loop.view.t
    assert wait_until(lambda: app.loop.view.t > t_live + 0.01, timeout=1.0), "Live left the simulation paused"


def label_boxes(app, page, tmp_path, names) -> dict[str, tuple[float, float, float, float]]:
    """Each label's box on the page (x0, y0, x1, y1), found as the pixels that change when it
    alone is shown (viser draws labels on the canvas, not in the DOM)."""
    labels = {text: handle for scene in app.scenes.values() for text, handle in scene.labels.items()}
    for handle in labels.values():
        handle.visible = False
    box = page.locator("canvas").first.bounding_box()
    out = {}
    for name in names:  # a fresh base for each label, once the scene stands still (the camera settled)
        base = canvas(page, tmp_path / f"base-{name}.png")
        for _ in range(20):
            time.sleep(0.4)
            again = canvas(page, tmp_path / f"base-{name}.png")
            still = (np.abs(again - base).max(axis=2) > 0.15).sum() < 20
            base = again
            if still:
                break
        labels[name].visible = True
        time.sleep(0.8)
        shown = canvas(page, tmp_path / f"{name}.png")
        labels[name].visible = False
        time.sleep(0.8)
        after = canvas(page, tmp_path / f"after-{name}.png")
        # The label's own pixels: pale, and unlike the frame before it was shown and the frame after
        # it was hidden again (whatever else changed on the way, the camera settling, the translucent
        # ghost re-sorting, is in one of those two as well).
        changed = (np.abs(shown - base).max(axis=2) > 0.15) & (np.abs(shown - after).max(axis=2) > 0.15)
        ys, xs = np.nonzero(changed & (shown.min(axis=2) > 0.75))
        assert len(xs) > 10, f"the label {name!r} draws nothing"
        out[name] = (box["x"] + xs.min(), box["y"] + ys.min(), box["x"] + xs.max(), box["y"] + ys.max())
    for handle in labels.values():
        handle.visible = True
    return out


def _distance(box, point) -> float:
    x0, y0, x1, y1 = box
    return float(np.hypot(max(x0 - point[0], 0, point[0] - x1), max(y0 - point[1], 0, point[1] - y1)))


def test_the_labels_sit_at_their_frames(sessions, tmp_path):
    app, page, client = sessions.get("mujoco")
    app.loop.submit(cmd.Pause())
    assert wait_until(lambda: not app.loop.view.running)
    snap = app.loop.view.snapshot
    look_at(client, snap.x)
    boxes = label_boxes(app, page, tmp_path, ["true", "virtual"])
    box = page.locator("canvas").first.bounding_box()
    for name, origin in (("true", snap.x), ("virtual", snap.x_m)):
        at = project(client.camera, origin, box)
        assert _distance(boxes[name], at) < 60, f"{name!r} at {boxes[name]}, its frame at {at}"


def test_the_estimated_frame_is_drawn_at_the_estimate(sessions, tmp_path):
    """/estimated_frame: its label by its origin's projection, its axes' colour around it."""
    app, page, client = sessions.get("mujoco")
    app.loop.submit(cmd.Play())
    assert wait_until(lambda: app.loop.view.t > 1.0, timeout=30)
    app.loop.submit(cmd.Pause())
    assert wait_until(lambda: not app.loop.view.running)
    snap = app.loop.view.snapshot
    assert estimate_of(snap) is not None, "no estimate after 1 s"
    look_at(client, snap.x)
    boxes = label_boxes(app, page, tmp_path, ["estimated"])
    box = page.locator("canvas").first.bounding_box()
    at = project(client.camera, snap.x_est, box)
    assert _distance(boxes["estimated"], at) < 60, f"'estimated' at {boxes['estimated']}, its frame at {at}"
    rgb = canvas(page, tmp_path / "estimated.png")
    teal = np.abs(rgb - np.array(FRAME_COLORS["estimated"]) / 255.0).max(axis=2) < 0.1
    ys, xs = np.nonzero(teal)
    near = np.hypot(box["x"] + xs - at[0], box["y"] + ys - at[1]) < 200  # its 28 mm axes, ~0.1 mm a pixel
    assert near.sum() > 30, f"{near.sum()} pixels of the estimate's colour near its origin"


# Once more on failure: in CI (a software-rendered page on 2 loaded cores) the first chart once
# showed no stroke for the 5 s this test looks; a chart that draws nothing fails twice.
@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize("mode", ["mujoco", "paper", "both"])
def test_each_plot_draws(sessions, mode, tmp_path):
    """After 3 s of the Explain tab every plot shows the last 10 s up to the instant shown (its
    x-range read in the page), has a finite y-range, ticks on both axes, and pixels drawn in the
    series' colours in its canvas; data updates do not rebuild the chart (a user's zoom stays)."""
    app, page, _ = sessions.get(mode)
    app.loop.submit(cmd.Play())
    tab(page, "Explain")
    time.sleep(3.0)
    (panel,) = app.panels.values()
    (folder,) = [f for f in panel.folders if type(f).__name__ == "PlotsFolder"]
    shown = {name: h for name, h in folder.plots.items() if h.visible}
    assert ("models" in shown) == (mode == "both") and len(shown) >= 7
    read = """uuid => { const t = window.__viserTestpoints.uplots[uuid], c = t.chart, x = c.data[0];
                       return [c.scales.x.min, c.scales.x.max, x[0], x[x.length - 1], x.length,
                               c.scales.y.min, c.scales.y.max, c.axes.map(a => (a._splits || []).length),
                               t.createCount]; }"""
    before = {name: page.evaluate(read, h._impl.uuid) for name, h in shown.items()}
    time.sleep(1.5)  # three data updates
    for name, handle in shown.items():
        uuid = handle._impl.uuid
        x0, x1, t0, t1, n, y0, y1, ticks, created = page.evaluate(read, uuid)
        where = f"{mode} {name}"
        assert -PLOT_WINDOW_S - 0.05 <= t0 < t1 and t1 >= -0.1, f"{where}: data from {t0} to {t1}"
        assert abs(x0 - t0) < 0.05 and abs(x1 - t1) < 0.05, f"{where}: x-range {x0, x1}, data {t0, t1}"
        assert n > 10, f"{where}: {n} samples"
        assert np.isfinite([y0, y1]).all() and y0 < y1, f"{where}: y-range {y0, y1}"
        assert min(ticks) > 0, f"{where}: ticks per axis {ticks}"  # axes computed before the chart had a size: none
        assert created == before[name][-1], f"{where}: the chart was made again by a data update"
        element = page.evaluate_handle("uuid => window.__viserTestpoints.uplots[uuid].chart.ctx.canvas", uuid)
        for _ in range(10):  # a chart the tab has just shown may not have drawn yet: look again
            element.as_element().screenshot(path=str(tmp_path / f"{name}.png"))
            rgb = imread(str(tmp_path / f"{name}.png"))[..., :3]
            drawn = int(((rgb.max(axis=2) - rgb.min(axis=2)) > 0.1).sum())  # coloured strokes; axes, text are grey
            if drawn > 20:
                break
            time.sleep(1.0)
        # A chart that draws nothing (a NaN in its data, an x-range away from it) has none; a drawn one hundreds.
        assert drawn > 20, f"{where}: {drawn} coloured pixels"


def test_no_two_labels_overlap_in_both_mode(sessions, tmp_path):
    app, page, client = sessions.get("both")
    assert wait_until(lambda: app.loop.view.t > 4.2, timeout=30)  # past the rotation step
    app.loop.submit(cmd.Pause())
    assert wait_until(lambda: not app.loop.view.running)
    look_at(client, app.loop.view.snapshot.x)
    names = ["true", "virtual", "true (paper)", "virtual (paper)", "estimated"]
    boxes = label_boxes(app, page, tmp_path, names)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = boxes[a], boxes[b]
            overlap = ax0 <= bx1 and bx0 <= ax1 and ay0 <= by1 and by0 <= ay1
            assert not overlap, f"{a!r} {boxes[a]} overlaps {b!r} {boxes[b]}"
