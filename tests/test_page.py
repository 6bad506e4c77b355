"""The page as a class sees it, in Debian's Chromium at 1400x900 (issue 20): plots that draw in
every mode, Live after a replay, labels at their frames (the camera presets' first click:
tests/test_truths.py).

On the session's shared page (tests/conftest.py Stage): one app, whose models switch as the page's
own Model choice switches them.
"""

import numpy as np
import pytest

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import PLOT_WINDOW_S
from blindgrasp.app.web.scene import ESTIMATED_AXES, FRAME_COLORS, LABEL_OFFSETS, estimate_of
from tests.conftest import BROWSER_GROUP, FRAMES, canvas_pixels, look_at, page_drawn, project, wait_until

pytestmark = BROWSER_GROUP
canvas = canvas_pixels


def tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def open_folder(page, title: str, inside: str) -> None:
    """The panel's folder `title` open (the shared page may have it open already: a click then
    would close it); `inside` names a button in it."""
    button = page.get_by_role("button", name=inside, exact=True)
    if not button.is_visible():
        page.get_by_text(title, exact=True).click()
    button.wait_for(state="visible")


def run_to(app, t: float, models: str | None = None) -> object:
    """paper-steps' timeline run to simulated time t at once (stepped, not paced), then paused there."""
    app.loop.submit(cmd.Batch((cmd.RunTimeline(), cmd.Pause(), cmd.Step(t))))
    return app.flush(whole=True)


def test_live_after_a_replay_runs_on(stage):
    app, page = stage.app, stage.page
    run_to(app, 1.5)
    # Run on: paper-steps ends at 6 s and pauses there, and the clicks below take seconds of 1x
    # simulation on a loaded machine (once 4.4 s: Live came at 5.9 s, and the scenario's end paused it).
    app.loop.submit(cmd.Batch((cmd.SetRunOn(True), cmd.Play())))
    tab(page, "Time")
    page.get_by_role("button", name="Replay last 5 s (0.25x)", exact=True).click()
    assert wait_until(lambda: app.loop.view.mode == "replay")
    page.get_by_role("button", name="Live", exact=True).click()
    assert wait_until(lambda: app.loop.view.mode == "live")
    t_live = app.loop.view.t
    assert wait_until(lambda: app.loop.view.t > t_live + 0.01), "Live left the simulation paused"


def label_boxes(app, client, page, tmp_path, names) -> dict[str, tuple[float, float, float, float]]:
    """Each label's box on the page (x0, y0, x1, y1). viser draws labels on the canvas, not in the
    DOM: the labels' pixels are those that change when every label is shown (pale boxes), found
    against a frame with none; each connected patch is the label whose frame's origin (projected)
    is nearest. Two labels that overlap make one patch: the second finds none of its own, or the
    patch they share, and their boxes intersect. Two frames drawn in all (software WebGL takes
    seconds a frame with two hands: one frame per label was minutes)."""
    from scipy import ndimage

    labels = {text: handle for scene in app.scenes.values() for text, handle in scene.labels.items()}
    origins = {}  # each label's anchor in the world: its frame's origin and its LABEL_OFFSETS
    for name in names:
        scene = next(sc for sc in app.scenes.values() if name in sc.labels)
        origins[name] = _node_position(scene, name) + LABEL_OFFSETS[name]

    def show(on: bool) -> None:  # (on viser's event loop, as every write)
        for text, handle in labels.items():
            handle.visible = on and text in names

    box = page.locator("canvas").first.bounding_box()
    app.events.run(show, False)
    page_drawn(app, client)
    base = canvas(page, tmp_path / "none.png")
    app.events.run(show, True)
    page_drawn(app, client)
    shown = canvas(page, tmp_path / "all.png")
    app.events.run(lambda: [setattr(h, "visible", True) for h in labels.values()])
    patches, count = ndimage.label((np.abs(shown - base).max(axis=2) > 0.15) & (shown.min(axis=2) > 0.75))
    sizes = ndimage.sum(np.ones_like(patches), patches, index=range(1, count + 1))
    out = {}
    for name in names:
        at = project(client.camera, origins[name], box) - np.array([box["x"], box["y"]])
        best, where = None, np.inf
        for k in range(1, count + 1):
            if sizes[k - 1] <= 10:
                continue  # a few pixels of something else that moved
            ys, xs = np.nonzero(patches == k)
            d = _distance((xs.min(), ys.min(), xs.max(), ys.max()), at)
            if d < where:
                best, where = (xs.min(), ys.min(), xs.max(), ys.max()), d
        assert best is not None, f"the label {name!r} draws nothing"
        x0, y0, x1, y1 = best
        out[name] = (box["x"] + x0, box["y"] + y0, box["x"] + x1, box["y"] + y1)
    return out


def _node_position(scene, label: str) -> np.ndarray:
    """Where a label's frame is in the world (the label hangs off its frame's node)."""
    frame = {"true": scene.object_frame, "virtual": scene.virtual_frame, "estimated": scene.estimated_frame}
    return np.asarray(frame[label.split(" (")[0]].position, dtype=float)


def _distance(box, point) -> float:
    x0, y0, x1, y1 = box
    return float(np.hypot(max(x0 - point[0], 0, point[0] - x1), max(y0 - point[1], 0, point[1] - y1)))


def test_the_labels_sit_at_their_frames_and_the_estimated_frame_at_the_estimate(stage, tmp_path):
    """At 1 s of paper-steps, the labels' boxes read in one pair of frames: "true" and "virtual"
    by their frames' anchors (a few mm off each origin: LABEL_OFFSETS); /estimated_frame's label by
    its anchor's projection (its origin raised by LABEL_OFFSETS, above the true frame's label), its
    axes' colour around its origin. (Two tests once, each running to 1 s and drawing its own pair.)"""
    app, page, client = stage.app, stage.page, stage.client
    snap = run_to(app, 1.0).snapshot
    assert estimate_of(snap) is not None, "no estimate after 1 s"
    look_at(app, client, snap.x)
    boxes = label_boxes(app, client, page, tmp_path, ["true", "virtual", "estimated"])
    box = page.locator("canvas").first.bounding_box()
    for name, origin in (("true", snap.x), ("virtual", snap.x_m)):
        at = project(client.camera, origin + LABEL_OFFSETS[name], box)  # its anchor: a few mm off its frame
        assert _distance(boxes[name], at) < 60, f"{name!r} at {boxes[name]}, its frame at {at}"
    at = project(client.camera, snap.x_est, box)
    anchor = project(client.camera, snap.x_est + LABEL_OFFSETS["estimated"], box)
    assert _distance(boxes["estimated"], anchor) < 20, f"'estimated' at {boxes['estimated']}, its anchor at {anchor}"
    assert _distance(boxes["estimated"], at) < 90, f"'estimated' at {boxes['estimated']}, its frame at {at}"
    rgb = canvas(page, tmp_path / "estimated.png")
    teal = np.abs(rgb - np.array(FRAME_COLORS["estimated"]) / 255.0).max(axis=2) < 0.1
    ys, xs = np.nonzero(teal)
    # Its axes (ESTIMATED_AXES, ~0.12 mm a pixel here) show past the true ones they lie on, at their ends.
    near = np.hypot(box["x"] + xs - at[0], box["y"] + ys - at[1]) < 1.1 * ESTIMATED_AXES[0] / 1e-4
    assert near.sum() > 30, f"{near.sum()} pixels of the estimate's colour near its origin"


# The chart as the page holds it: uPlot's scales and data, its axes' ticks, how often it was made,
# and the pixels of its own canvas drawn in colour (axes and text are grey; a drawn series is not).
READ_CHART = """uuid => { const t = window.__viserTestpoints.uplots[uuid], c = t.chart, x = c.data[0];
    const g = c.ctx, px = g.getImageData(0, 0, g.canvas.width, g.canvas.height).data;
    let coloured = 0;
    for (let i = 0; i < px.length; i += 4) {
        const hi = Math.max(px[i], px[i + 1], px[i + 2]), lo = Math.min(px[i], px[i + 1], px[i + 2]);
        if (px[i + 3] > 0 && hi - lo > 25) coloured++;
    }
    return [c.scales.x.min, c.scales.x.max, x[0], x[x.length - 1], x.length, c.scales.y.min, c.scales.y.max,
            c.axes.map(a => (a._splits || []).length), t.createCount, coloured]; }"""


@pytest.mark.parametrize("mode", ["mujoco", "paper", "both"])
def test_each_plot_draws(stage, mode):
    """With 3 s of paper-steps recorded, every plot of the Explain tab shows the last 10 s up to
    the instant shown (its x-range read in the page), has a finite y-range, ticks on both axes,
    and pixels drawn in the series' colours in its canvas; data updates do not rebuild the chart
    (a user's zoom stays)."""
    app, page = stage.app, stage.page
    stage.reset(models=mode)
    tab(page, "Explain")
    run_to(app, 3.0)
    (panel,) = app.panels.values()
    (folder,) = [f for f in panel.folders if type(f).__name__ == "PlotsFolder"]
    shown = {name: h for name, h in folder.plots.items() if h.visible}
    assert ("models" in shown) == (mode == "both") and len(shown) >= 7
    uuids = {name: h._impl.uuid for name, h in shown.items()}
    arrived = """uuids => uuids.every(u => {
        const c = window.__viserTestpoints.uplots[u]; return c && c.chart.data[0].length > 10 })"""
    page.wait_for_function(arrived, arg=list(uuids.values()))
    before = {name: page.evaluate(READ_CHART, uuid) for name, uuid in uuids.items()}
    app.loop.submit(cmd.Step(0.5))
    app.flush(whole=True)  # one more data update of every plot
    page.wait_for_function(
        "([u, t]) => window.__viserTestpoints.uplots[u].chart.data[0].length != t",
        arg=[uuids["fig8"], before["fig8"][4]],
    )
    for name, uuid in uuids.items():
        x0, x1, t0, t1, n, y0, y1, ticks, created, drawn = page.evaluate(READ_CHART, uuid)
        where = f"{mode} {name}"
        assert -PLOT_WINDOW_S - 0.05 <= t0 < t1 and t1 >= -0.1, f"{where}: data from {t0} to {t1}"
        assert abs(x0 - t0) < 0.05 and abs(x1 - t1) < 0.05, f"{where}: x-range {x0, x1}, data {t0, t1}"
        assert n > 10, f"{where}: {n} samples"
        assert np.isfinite([y0, y1]).all() and y0 < y1, f"{where}: y-range {y0, y1}"
        assert min(ticks) > 0, f"{where}: ticks per axis {ticks}"  # axes computed before the chart had a size: none
        assert created == before[name][-2], f"{where}: the chart was made again by a data update"
        # A chart that draws nothing (a NaN in its data, an x-range away from it) has none; a drawn one hundreds.
        assert drawn > 20, f"{where}: {drawn} coloured pixels"


def test_the_felt_forces_beside_the_true_ones_and_the_reflex_switch(stage, tmp_path):
    """Mid z-tap (the middle tip slides, flagged): /contacts_estimated is drawn on the page where
    estimated_force_arrows puts it (the pixels that change when its colour is changed on the page
    lie around each finger's projected arrow, and nowhere else); the Mismatch read-out says the cone
    use; the page's reflex switch reaches the loop. BLINDGRASP_FORCES_SCREENSHOT=path keeps the page
    (docs/forces.png is made this way)."""
    import os

    from blindgrasp.app.web.scene import estimated_force_arrows
    from blindgrasp.sim.views import ESTIMATED_FORCE_COLORS

    app, page, client = stage.app, stage.page, stage.client
    stage.reset(scenario="z-tap")
    tab(page, "Explain")
    snap = run_to(app, 0.515).snapshot
    arrows = estimated_force_arrows(snap)
    assert arrows is not None and snap.slip_flag.any(), f"no estimate or no flag at {snap.t}"
    keep = os.environ.get("BLINDGRASP_FORCES_SCREENSHOT")
    if keep:
        stage.sharp()  # for the docs
    else:  # a smaller page draws faster (software WebGL); the kept picture is the docs' size
        page.set_viewport_size({"width": 900, "height": 600})
    # From above (the arrows lie in the xy-plane), the object left of the panel.
    look_at(app, client, snap.x + [0.012, 0.0, 0.0], offset=(0.0, -0.025, 0.095))
    page.get_by_text("cone use", exact=True).wait_for(state="visible")
    felt = app.scenes["mujoco"].felt

    def painted(rgb) -> np.ndarray:  # the canvas with the estimated arrows in these colours, once still
        app.events.run(lambda: setattr(felt, "colors", np.array(rgb, dtype=np.uint8)))
        page_drawn(app, client)
        # The same picture twice in a row: the camera just moved (look_at, the smaller viewport) and
        # the page may still be easing into it (once the first picture was of another view).
        pictures = [canvas(page, tmp_path / f"forces-{rgb[0][0]}.png")]
        while len(pictures) < 2 or np.abs(pictures[-1] - pictures[-2]).max() > 0.15:
            assert len(pictures) < 30, "the page never stood still"
            page.evaluate(FRAMES)
            pictures.append(canvas(page, tmp_path / f"forces-{rgb[0][0]}.png"))
        return pictures[-1]

    black = painted([(0, 0, 0)] * 3)
    shown = painted(ESTIMATED_FORCE_COLORS)
    again = painted([(0, 0, 0)] * 3)
    box = page.locator("canvas").first.bounding_box()
    # Changed by the colour, both ways; not a pixel that also moved between the two black pictures
    # (software WebGL's edges once shifted by a pixel between pictures of the same paused view).
    moved = np.abs(again - black).max(axis=2) > 0.15
    recoloured = (np.abs(shown - black).max(axis=2) > 0.15) & (np.abs(shown - again).max(axis=2) > 0.15)
    ys, xs = np.nonzero(recoloured & ~moved)
    scene_part = xs < box["width"] - 420  # left of the panel
    ys, xs = ys[scene_part], xs[scene_part]
    pixels = np.stack([xs, ys], axis=1).astype(float)
    near = np.empty((len(pixels), 3), dtype=bool)  # (pixels, fingers): within 30 px of its projected arrow
    for j in range(3):
        a, b = (project(client.camera, point, box) - (box["x"], box["y"]) for point in arrows[j])
        along = np.clip((pixels - a) @ (b - a) / max((b - a) @ (b - a), 1e-9), 0.0, 1.0)
        near[:, j] = np.linalg.norm(pixels - (a + along[:, None] * (b - a)), axis=1) < 30
    assert (near.sum(axis=0) > 15).all(), f"changed pixels by each finger's arrow: {near.sum(axis=0)}"
    assert near.any(axis=1).mean() > 0.9, f"{(~near.any(axis=1)).sum()} of {len(xs)} changed pixels elsewhere"
    if keep:
        page.screenshot(path=keep)
        page.get_by_text("Contact force: estimated vs true", exact=True).scroll_into_view_if_needed()
        page.screenshot(path=keep.replace(".png", "-plot.png"))
    tab(page, "Setup")
    label = page.get_by_text("reflex: squeeze harder near the cone (not the paper's)", exact=True)
    if not label.is_visible():
        page.get_by_text("Terms and display", exact=True).click()
    label.click()
    assert wait_until(lambda: app.loop.view.settings.terms.reflex), "the click did not switch the reflex on"
