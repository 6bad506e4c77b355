"""Remake the teleoperation stills: `python docs/make_teleop_screenshots.py [--out docs]`.

Runs the app in this process (MuJoCo, `hold`, loopback, a free port) and shoots the page in
Debian's Chromium (Playwright, software WebGL):
  teleop-palette.png  1400x900: the command palette (Ctrl+K) filtered to "Target", after three
                      presses of L (x_d 3 mm along +x) and one of Shift+L
  teleop-phone.png    390x844 (mobile emulation, touch): the phone's first view, the sheet open
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]
from make_screenshots import HIDE_WEBGL_NOTICE, VIEWPORT  # noqa: E402

from blindgrasp.app.tools.browser import launch  # noqa: E402

FRAMES = "() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))"


def wait(predicate, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError("the page did not get there")
        time.sleep(0.02)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default=str(HERE))
    out = Path(parser.parse_args().out)
    from playwright.sync_api import sync_playwright

    from blindgrasp.app.loop import commands as cmd
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.scenario import load_scenario

    app = build_app(MujocoBackend(), load_scenario("hold"), port=0)
    app.loop.start()
    try:
        with sync_playwright() as p:
            browser = launch(p)
            page = browser.new_page(viewport=VIEWPORT)
            page.set_default_timeout(180_000)
            page.add_init_script(HIDE_WEBGL_NOTICE)
            page.goto(app.url)
            page.get_by_role("button", name="Step 10 ms", exact=True).wait_for()
            page.wait_for_function("() => !!(window.__viserMutable && window.__viserMutable.scene.environment)")
            page.evaluate(FRAMES)
            app.loop.submit(cmd.Pause())
            box = page.locator("canvas").first.bounding_box()
            page.mouse.click(box["x"] + 60, box["y"] + 60)  # the page focused, as after a click
            x0 = app.flush().settings.targets.x_d.copy()
            for k in range(1, 4):  # (one press at a time: repeats closer than 50 ms are one step)
                page.keyboard.press("l")
                wait(lambda k=k: abs(app.loop.view.settings.targets.x_d[0] - x0[0] - 0.001 * k) < 1e-9)
            page.keyboard.press("Shift+L")
            page.keyboard.press("Control+K")
            page.get_by_placeholder("Search commands...").fill("Target")
            page.evaluate(FRAMES)
            page.screenshot(path=str(out / "teleop-palette.png"))
            page.close()
            phone = browser.new_page(
                viewport={"width": 390, "height": 844}, is_mobile=True, has_touch=True, device_scale_factor=2
            )
            phone.set_default_timeout(180_000)
            phone.add_init_script(HIDE_WEBGL_NOTICE)
            phone.goto(app.url)
            phone.get_by_role("button", name="Step 10 ms", exact=True).wait_for()
            phone.wait_for_function("() => !!(window.__viserMutable && window.__viserMutable.scene.environment)")
            phone.evaluate(FRAMES)
            time.sleep(2.0)  # the framed camera drawn (a docs still: no test waits on this)
            phone.screenshot(path=str(out / "teleop-phone.png"))
            browser.close()
    finally:
        app.stop()
    print(f"wrote {out / 'teleop-palette.png'} and {out / 'teleop-phone.png'}")


if __name__ == "__main__":
    main()
