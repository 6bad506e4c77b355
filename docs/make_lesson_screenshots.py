"""Remake the lessons' stills: `python docs/make_lesson_screenshots.py [--out docs] [--only NAME]`.

Runs the app in this process (MuJoCo, loopback, a free port) with each built-in lesson open, starts
the chapter shown below, waits on the simulation (not the wall clock) for the moment named, and
shoots the page in Debian's Chromium (Playwright, 1400x900, software WebGL) on the Lesson tab:
  lesson-squeeze.png   chapter 1, paused at 1.5 s: the squeeze alone, its pulls drawn at the tips
  lesson-position.png  chapter 2, after the 3 mm step and its replay (the traces of x and x_M)
  lesson-attitude.png  chapter 2, the 1 degree turn, the mismatch magnified ten times
  lesson-mismatch.png  chapter 1, 3 s of creep, magnified
  lesson-blind.png     chapter 1, rewound to 30 ms into the 2 N tap (the orange arrow)
  lesson-phone.png     the Lesson tab at 390x844 (mobile emulation, touch), squeeze chapter 1
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]  # this checkout first, then make_screenshots
from make_screenshots import HIDE_WEBGL_NOTICE, VIEWPORT  # noqa: E402

from blindgrasp.app.tools.browser import launch  # noqa: E402

TAP_SHOWN_S = 0.53  # s: the blind lesson's still, 30 ms into its tap (held: the replay itself is too quick to shoot)
# lesson -> (chapter index, when to shoot: a test of the published view)
SHOTS = {
    "squeeze": (0, lambda v, done: done and not v.running),
    "position": (1, lambda v, done: done),
    "attitude": (1, lambda v, done: done),
    "mismatch": (0, lambda v, done: done and not v.running),
    "blind": (0, lambda v, done: done),  # then rewound to TAP_SHOWN_S
}


def wait(predicate, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError(f"the lesson did not reach the moment to shoot: {predicate.__doc__ or ''}")
        time.sleep(0.01)


def shoot(browser, name: str, out: Path, phone: bool = False) -> Path:
    from blindgrasp.app.lesson.format import load_lesson
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends.mujoco import MujocoBackend

    lesson = load_lesson(name)
    index, moment = SHOTS[name]
    app = build_app(MujocoBackend(), lesson.chapters[index].scenario, port=0)
    app.lesson.open(lesson)
    app.loop.start()
    try:
        if phone:
            page = browser.new_page(
                viewport={"width": 390, "height": 844}, is_mobile=True, has_touch=True, device_scale_factor=2
            )
        else:
            page = browser.new_page(viewport=VIEWPORT)
        page.set_default_timeout(180_000)
        page.add_init_script(HIDE_WEBGL_NOTICE)
        page.goto(app.url)
        page.wait_for_selector("canvas", timeout=120_000)
        page.get_by_text(lesson.chapters[0].title, exact=True).wait_for()
        time.sleep(3.0)  # the scene draws
        app.lesson.go(index)  # the chapter from its start, now that the page shows it
        try:
            wait(lambda: moment(app.loop.view, app.lesson.done))
        except TimeoutError:
            view = app.loop.view
            plan = [step.what for step in app.lesson._plan]
            raise TimeoutError(f"{name}: t = {view.t}, {view.mode}, {view.status}, waiting: {plan}") from None
        if name == "blind":
            from blindgrasp.app.loop import commands as cmd

            app.loop.submit(cmd.Scrub(TAP_SHOWN_S))
            wait(lambda: app.loop.view.mode == "scrub" and abs(app.loop.view.shown_t - TAP_SHOWN_S) < 0.006)
        page.get_by_text(lesson.chapters[index].title, exact=True).wait_for()
        time.sleep(3.0)  # the last frame reaches the page
        path = out / ("lesson-phone.png" if phone else f"lesson-{name}.png")
        page.screenshot(path=str(path))
        page.close()
        return path
    finally:
        app.stop()


def main() -> None:
    from playwright.sync_api import sync_playwright

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE, help="folder for the PNGs (default docs/)")
    parser.add_argument("--only", choices=(*SHOTS, "phone"), help="one still only")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    names = [args.only] if args.only else [*SHOTS, "phone"]
    with sync_playwright() as p:
        browser = launch(p)
        try:
            for name in names:
                print(shoot(browser, "squeeze" if name == "phone" else name, args.out, phone=name == "phone"))
        finally:
            browser.close()


if __name__ == "__main__":
    main()
