"""What a class and a lab see (issue 33), in Debian's Chromium on the session's shared page
(tests/conftest.py Stage): the object's own error while it is steered, its set-point frame with
the gizmo hidden, the labels apart in every camera preset, a 1-degree turn of a ring, the Time
slider at the present.
"""

import re

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.web.panel.readouts import object_readout
from blindgrasp.app.web.scene import FRAME_COLORS, GOAL_AXES
from blindgrasp.sim.explain import object_goal_of
from tests.conftest import (
    BROWSER_GROUP,
    FRAMES,
    canvas_pixels,
    look_at,
    mouse_drag,
    page_drawn,
    portrait_of,
    project,
    wait_until,
)
from tests.test_page import READ_CHART, open_folder, run_to, tab

pytestmark = BROWSER_GROUP
HEADLINE = re.compile(r"object vs its set-point: ([\d.]+) deg, ([\d.]+) mm")


def panel_text(page) -> str:
    return page.locator(".mantine-Paper-root").first.inner_text()


def test_steering_the_object_headlines_its_error_plots_it_and_shows_its_set_point(stage, tmp_path):
    """Steer: object (estimated): the status line (every tab) gives the object against its
    set-point in deg and mm, as sim/explain.py computes it at the instant shown, with the
    observer's error; the Explain tab plots it; with "Hide gizmo" the amber set-point frame of the
    object is drawn where the object is asked to be."""
    app, page, client = stage.app, stage.page, stage.client
    app.loop.submit(cmd.SetSteer("object"))
    view = run_to(app, 2.5)
    # Back and to the right of the object: its set-point's axes (GOAL_AXES, longer than the true ones)
    # left of the panel.
    look_at(app, client, view.snapshot.x + [0.015, 0.0, 0.0], offset=(0.025, -0.15, 0.075))
    got = object_readout(view)
    words = f"object vs its set-point: {got['angle_deg']:.2f} deg, {got['position_mm']:.2f} mm"
    assert wait_until(lambda: words in panel_text(page)), panel_text(page)[:400]
    assert f"estimated vs true {got['estimate_deg']:.2f} deg" in panel_text(page)
    page.screenshot(path=str(tmp_path / "object_steer.png"))

    tab(page, "Explain")
    (panel,) = app.panels.values()
    (plots,) = [f for f in panel.folders if type(f).__name__ == "PlotsFolder"]
    assert plots.plots["object"].visible
    uuid = plots.plots["object"]._impl.uuid
    page.wait_for_function(
        "u => { const c = window.__viserTestpoints.uplots[u]; return c && c.chart.data[0].length > 10 }", arg=uuid
    )
    *_, drawn = page.evaluate(READ_CHART, uuid)
    assert drawn > 20, f"the object's plot draws {drawn} coloured pixels"
    page.get_by_text("Object vs its set-point (steering the object)").scroll_into_view_if_needed()
    page.screenshot(path=str(tmp_path / "object_plot.png"))

    tab(page, "Setup")
    open_folder(page, "Camera", "Front")
    page.get_by_text("Hide gizmo", exact=True).click()
    assert wait_until(lambda: panel.gizmo_shape == (1.0, True) and panel.gizmo.disable_rotations)
    page_drawn(app, client)
    rgb = canvas_pixels(page, tmp_path / "object_hidden.png")
    box = page.locator("canvas").first.bounding_box()
    x_goal, R_goal = object_goal_of(view.snapshot.x_d, view.snapshot.r_d, view.references[view.primary])
    amber = np.abs(rgb - np.array(FRAME_COLORS["target"]) / 255.0).max(axis=2) < 0.2  # (as lit: 230, 170, 38)
    ys, xs = np.nonzero(amber)
    ends = 0
    for k in range(3):  # the amber end of each axis, past the true frame's (GOAL_AXES: longer)
        at = project(client.camera, x_goal + R_goal[:, k] * GOAL_AXES[0] * 0.92, box)
        ends += int((np.hypot(box["x"] + xs - at[0], box["y"] + ys - at[1]) < 6).sum() >= 2)
    assert ends >= 2, f"the object's set-point frame shows {ends} of its 3 axes' ends"
    page.get_by_text("Hide gizmo", exact=True).click()
    assert wait_until(lambda: panel.gizmo_shape == (1.0, False) and not panel.gizmo.disable_rotations)


def test_each_camera_preset_on_its_first_click_keeps_the_labels_apart_and_the_axes_ends_drawn(stage, tmp_path):
    """At 4.2 s of paper-steps (past the rotation step: the frames apart, the estimate drawn), each
    of the Camera folder's views, in turn:
    - its first click moves the camera there (as the page reports it) and changes the picture;
    - the true, virtual and estimated frames' labels (LABEL_OFFSETS: up on the screen in every
      preset) do not overlap, their boxes read from the page;
    - the pixels by each true axis's end (its last 3 mm, projected) change when the true frame's
      axes are hidden, so that each end is drawn and not under anything (their ends lie out of the
      object and the tips: tests/test_estimate_view.py). An axis seen end-on (it points at the
      camera), or whose end falls under the side panel, is not looked at; two of three are.
    (Three tests once, each running to its instant and clicking through the presets.)"""
    from blindgrasp.app.web.scene import GRASP_CENTRE, TRUE_AXES, VIEWS
    from tests.test_page import label_boxes

    app, page, client = stage.app, stage.page, stage.client
    snap = run_to(app, 4.2).snapshot
    frame = app.scenes["mujoco"].object_frame
    tab(page, "Setup")
    open_folder(page, "Camera", "Front")
    page_drawn(app, client)
    with stage.sharpened():  # the pictures compared: the axes' ends are a few pixels, judged as a screen draws them
        before = canvas_pixels(page, tmp_path / "first.png")
    presets = ["Front", "Side", "Top", "Three-quarter"]  # the first view is three-quarter: it comes last
    assert sorted(presets) == sorted(VIEWS)
    names = ["true", "virtual", "estimated"]
    for preset in presets:
        page.get_by_role("button", name=preset, exact=True).click()
        eye = GRASP_CENTRE + VIEWS[preset]

        def there(eye=eye) -> bool:  # the browser moved its camera and reported it back
            camera = client.camera
            return np.allclose(camera.look_at, GRASP_CENTRE, atol=1e-3) and np.allclose(camera.position, eye, atol=1e-3)

        assert wait_until(there), f"{preset}: camera at {client.camera.position}, at {client.camera.look_at}"
        boxes = label_boxes(app, client, page, tmp_path, names)
        page.screenshot(path=str(tmp_path / f"labels_{preset}.png"))
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = boxes[a], boxes[b]
                overlap = ax0 <= bx1 and bx0 <= ax1 and ay0 <= by1 and by0 <= ay1
                assert not overlap, f"{preset}: {a!r} {boxes[a]} overlaps {b!r} {boxes[b]}"
        with stage.sharpened():
            app.events.run(setattr, frame, "show_axes", False)
            page_drawn(app, client)
            hidden = canvas_pixels(page, tmp_path / f"axes_hidden_{preset}.png")
            app.events.run(setattr, frame, "show_axes", True)
            page_drawn(app, client)
            shown = canvas_pixels(page, tmp_path / f"axes_{preset}.png")
        assert (np.abs(shown - before).max(axis=2) > 0.05).mean() > 0.01, f"{preset}: the view did not change"
        before = shown
        box = page.locator("canvas").first.bounding_box()
        left_of_panel = page.locator(".mantine-Paper-root").first.bounding_box()["x"] - box["x"] - 4
        ys, xs = np.nonzero(np.abs(shown - hidden).max(axis=2) > 0.2)
        looked = 0
        for k, name in enumerate("xyz"):
            a, b = (
                project(client.camera, snap.x + snap.R[:, k] * length, box) - (box["x"], box["y"])
                for length in (TRUE_AXES[0] - 0.003, TRUE_AXES[0])
            )
            if max(a[0], b[0]) > left_of_panel or np.hypot(*(b - a)) < 3:  # under the panel, or seen end-on
                continue
            looked += 1
            along = np.clip(((np.stack([xs, ys], axis=1) - a) @ (b - a)) / max((b - a) @ (b - a), 1e-9), 0.0, 1.0)
            near = np.hypot(*(np.stack([xs, ys], axis=1) - (a + along[:, None] * (b - a))).T) < 3
            assert near.sum() >= 4, f"{preset}: the true {name} axis's end draws {near.sum()} pixels"
        assert looked >= 2, f"{preset}: {3 - looked} of the true axes' ends under the panel"


def test_a_one_degree_turn_is_dragged_on_a_ring(stage, tmp_path):
    """A real mouse drag along the gizmo's ring about z (a quarter circle from its x axis to its y
    axis, 0.65 of its scale: drei's PivotControls) at the default "Ring sensitivity": 10 px turn
    R~_d by about one degree about z, where at sensitivity 1 they were about 4 deg (the issue's
    110 px took 30)."""
    from blindgrasp.app.web.scene import GIZMO_SCALE, RING_SENSITIVITY
    from blindgrasp.control.rotations import rotation_vector

    app, page, client = stage.app, stage.page, stage.client
    (panel,) = app.panels.values()
    view = app.flush()
    x_d, r0 = view.settings.targets.x_d.copy(), view.grasp_frame[1]
    look_at(app, client, x_d, offset=(0.03, -0.08, 0.10))  # above the ring's plane: a wide ellipse
    assert panel.ring == (RING_SENSITIVITY, 0.0)
    radius = 0.65 * GIZMO_SCALE
    on_ring = x_d + radius * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])  # its middle
    along = x_d + radius * np.array([np.cos(np.pi / 4 + 0.1), np.sin(np.pi / 4 + 0.1), 0.0])  # toward y
    mouse_drag(page, client, on_ring, along, 10.0)
    assert wait_until(lambda: not np.allclose(app.loop.view.settings.targets.r_d, r0)), "the ring drag turned nothing"
    roundtrip_view = app.flush()
    turn = np.degrees(rotation_vector(roundtrip_view.settings.targets.r_d @ r0.T))
    page.screenshot(path=str(tmp_path / "ring.png"))
    assert 0.5 < abs(turn[2]) < 2.0 and np.abs(turn[:2]).max() < 0.2, f"the turn is {turn} deg"
    np.testing.assert_allclose(roundtrip_view.settings.targets.x_d, x_d, atol=1e-9)  # no move


def test_notifications_on_a_phone_leave_the_object_in_view(stage, tmp_path):
    """At 390x844 (viser's bottom sheet, the phone's first view) the notifications stand between
    the object and the open sheet (app/web/panel/phone.py): none meets the object's box as
    projected (its eight corners), each is on the screen and above the sheet, and a touch on one
    reaches the scene under it (its close button alone takes it)."""
    from blindgrasp.app.web.panel.phone import SHEET_MAX

    app, page, client = stage.app, stage.page, stage.client
    eye = client.camera.position.copy()
    page.set_viewport_size({"width": 390, "height": 844})
    assert wait_until(lambda: portrait_of(client.camera, 390, 844))
    assert wait_until(lambda: client.camera.position[2] > eye[2] + 0.02)  # the phone's first view (farther back)
    texts = ("the target was clamped to 15 mm from the grasp", "timeline stopped: target set by hand")
    notes = []
    app.events.run(lambda: notes.extend(client.add_notification("blindgrasp", t, auto_close_seconds=60) for t in texts))
    try:
        for text in texts:
            page.get_by_text(text, exact=True).wait_for()
        shown = page.locator(".mantine-Notification-root")

        def boxes() -> list[dict]:
            return [shown.nth(k).bounding_box() for k in range(shown.count())]

        def still() -> bool:  # their slide-in has ended: the same boxes two frames apart
            before = boxes()
            page.evaluate(FRAMES)
            return boxes() == before

        assert wait_until(still)
        page_drawn(app, client)
        page.screenshot(path=str(tmp_path / "phone_notes.png"))
        sheet = page.locator('div.mantine-Paper-root[style*="max-height: 60%"]').bounding_box()
        assert sheet["height"] <= float(SHEET_MAX.rstrip("%")) / 100 * 844 + 1
        snap = app.loop.view.snapshot
        half = np.array([0.0175, 0.010, 0.0175])  # the object's half sizes (assets/hand.xml, object_geom)
        screen = {"x": 0, "y": 0, "width": 390, "height": 844}
        signs = [np.array(s) * 2 - 1 for s in np.ndindex(2, 2, 2)]
        corners = np.array([project(client.camera, snap.x + snap.R @ (half * s), screen) for s in signs])
        u0, v0 = corners.min(axis=0)
        u1, v1 = corners.max(axis=0)
        assert 0 <= u0 and u1 <= 390 and 0 <= v0 and v1 <= sheet["y"], f"the object at {corners}: not in view"
        for box in boxes():
            x0, y0, x1, y1 = box["x"], box["y"], box["x"] + box["width"], box["y"] + box["height"]
            assert not (x0 <= u1 and u0 <= x1 and y0 <= v1 and v0 <= y1), f"a note {box} covers the object"
            assert 0 <= x0 and x1 <= 390 and 0 <= y0 and y1 <= sheet["y"] + 1, f"a note {box} off the scene"
            at = (x0 + 0.5 * (x1 - x0), y0 + 0.5 * (y1 - y0))  # the note's middle: the canvas is what a finger meets
            assert page.evaluate("([x, y]) => document.elementFromPoint(x, y).tagName", at) == "CANVAS", box
    finally:
        app.events.run(lambda: [note.remove() for note in notes])


# A chart's title on the page (uPlot's .u-title) as drawn with the mouse on the chart: its text, and
# whether any line of it is cut (under the chart's "Expand plot" button that the hover shows, outside
# the chart's box, or outside an ancestor that clips).
TITLE_CUT = """box => {
    const el = box.querySelector('.u-title'), button = box.querySelector('button');
    const range = document.createRange();
    range.selectNodeContents(el);
    const lines = [...range.getClientRects()], chart = box.getBoundingClientRect();
    const over = (r, b) => r.left < b.right && b.left < r.right && r.top < b.bottom && b.top < r.bottom;
    const outside = (r, b) => r.left < b.left - 1 || r.right > b.right + 1;
    let cut = el.scrollWidth > el.clientWidth + 1 || lines.some(r => outside(r, chart));
    if (button) cut = cut || lines.some(r => over(r, button.getBoundingClientRect()));
    for (let a = el.parentElement; a; a = a.parentElement) {
        if (!/(auto|scroll|hidden|clip)/.test(getComputedStyle(a).overflowX)) continue;
        cut = cut || lines.some(r => outside(r, a.getBoundingClientRect()));
    }
    return [el.textContent, cut, !!button, lines.length]; }"""


def test_every_plot_title_is_whole_with_the_mouse_on_its_chart(stage, tmp_path):
    """Both models and the object steered (every plot shown), at the page's 1400x900 and the
    panel's default width, the mouse on each chart in turn (viser then shows its "Expand plot"
    button in the chart's top right corner): no line of its title is under that button or cut."""
    from blindgrasp.app.web.panel.plots import PLOTS

    app, page = stage.app, stage.page
    stage.reset(models="both")
    app.loop.submit(cmd.SetSteer("object"))
    run_to(app, 1.0)
    tab(page, "Explain")
    (panel,) = app.panels.values()
    (plots,) = [f for f in panel.folders if type(f).__name__ == "PlotsFolder"]
    assert wait_until(lambda: all(h.visible for h in plots.plots.values()))
    charts = page.locator(".uplot-container")
    page.wait_for_function("n => document.querySelectorAll('.uplot .u-title').length >= n", arg=len(PLOTS))
    got = []
    for k in range(charts.count()):
        chart = charts.nth(k)
        chart.scroll_into_view_if_needed()
        chart.hover()
        chart.locator("button").wait_for()
        got.append(chart.evaluate(TITLE_CUT))
        if k == 1:
            page.screenshot(path=str(tmp_path / "title_hovered.png"))
    assert {text for text, *_ in got} == {title for title, *_ in PLOTS.values()}
    assert all(button for _, _, button, _ in got)
    cut = [(text, lines) for text, clipped, _, lines in got if clipped]
    assert not cut, f"titles cut (and their lines): {cut}"
