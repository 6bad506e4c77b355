"""A real browser: Debian's chromium, driven by Playwright, against the app on a free port.

`make test` installs chromium (apt) when it is missing; without it this test fails, loudly.
Set BLINDGRASP_SCREENSHOT=path to keep the screenshot (the README's one is made this way).
"""

import os
import shutil
import time
from pathlib import Path

import numpy as np
from matplotlib.image import imread

from control import Targets

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]  # fmt: skip


def canvas_pixels(page, path: Path) -> np.ndarray:
    page.locator("canvas").first.screenshot(path=str(path))
    return imread(str(path))[..., :3]


def test_page_renders_moves_and_pauses(app, tmp_path):
    from playwright.sync_api import sync_playwright

    assert Path(CHROMIUM).exists(), "Debian's chromium is missing: `make test` installs it (apt-get install chromium)"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(app.url)
            page.wait_for_selector("canvas", timeout=30_000)
            page.get_by_role("button", name="Pause").wait_for(timeout=30_000)
            time.sleep(2.0)  # the scene arrives and draws
            first = canvas_pixels(page, tmp_path / "first.png")
            assert first.std() > 0.02, "the canvas is blank"
            assert len(np.unique((first * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50
            # While the simulation runs, move the target: the hand and the object move on screen.
            x_m0, r0 = app.loop.backend.grasp_frame
            app.loop.request_target(Targets(x_m0 + [0.0, 0.004, 0.003], r0), "test")
            time.sleep(1.5)
            second = canvas_pixels(page, tmp_path / "second.png")
            changed = np.abs(second - first).max(axis=2) > 0.05
            assert changed.mean() > 0.001, "nothing moved on screen while the simulation ran"
            # Pause from the page: the real-time read-out stops and simulated time freezes.
            page.get_by_role("button", name="Pause").click()
            page.get_by_role("button", name="Play").wait_for(timeout=10_000)
            assert not app.loop.running
            t_paused = app.loop.backend.time
            time.sleep(0.5)
            assert app.loop.backend.time == t_paused
            # The read-out is a disabled text field: its value turns to "0 (paused)".
            page.wait_for_function(
                "() => [...document.querySelectorAll('input')].some(e => e.value === '0 (paused)')", timeout=10_000
            )
            keep = os.environ.get("BLINDGRASP_SCREENSHOT")
            page.screenshot(path=keep or str(tmp_path / "page.png"))
        finally:
            browser.close()
    assert shutil.which("chromium") is not None
