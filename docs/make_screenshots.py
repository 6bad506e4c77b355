"""Remake the page's screenshots: `python docs/make_screenshots.py [--out docs] [--repo .]`.

Starts `blindgrasp serve` from the checkout `--repo` (paper-steps, on a free loopback port), opens
it in Debian's Chromium (Playwright, 1400x900, software WebGL) and writes:
  screenshot.png   the default view, 3 s into the scenario
  plots.png        the plots (the Explain tab; the Plots folder of older pages)
  both_view.png    MuJoCo and the paper's model side by side, just after the rotation step (t = 4 s)
  mismatch_view.png  the true, virtual and estimated frames close up, the face arrows and the
                   per-finger Mismatch read-out (the Explain tab), at t = 5.5 s of paper-steps
viser's "Software WebGL rendering detected" notice is hidden by a script injected into the page:
it says something about this machine, not about the app.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
from pathlib import Path

from blindgrasp.app.tools.browser import launch

VIEWPORT = {"width": 1400, "height": 900}
# Hides any notification that reports software WebGL, whenever it appears.
HIDE_WEBGL_NOTICE = """
new MutationObserver(() => {
  for (const el of document.querySelectorAll('.mantine-Notification-root, [class*="Notification-root"]'))
    if (el.textContent.includes('Software WebGL')) el.style.display = 'none';
}).observe(document, {subtree: true, childList: true});
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(repo: Path, backend: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "blindgrasp",
            "serve",
            "--port",
            str(port),
            "--backend",
            backend,
            "--scenario",
            "paper-steps",
        ],
        cwd=repo,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    for line in proc.stdout:  # "blindgrasp: open http://127.0.0.1:PORT ..." once it listens
        if "open http" in line:
            return proc, f"http://127.0.0.1:{port}"
    raise RuntimeError(f"the server in {repo} did not start")


def open_page(browser, url: str):
    page = browser.new_page(viewport=VIEWPORT)
    page.set_default_timeout(180_000)  # software WebGL on a busy machine is slow
    page.add_init_script(HIDE_WEBGL_NOTICE)
    page.goto(url)
    page.wait_for_selector("canvas", timeout=60_000)
    page.get_by_role("button", name="Step 10 ms", exact=True).wait_for(timeout=60_000)
    return page


def click_first(page, *locators) -> bool:
    for make in locators:
        loc = make(page)
        if loc.count():
            loc.first.click()
            return True
    return False


def shoot_mujoco(browser, repo: Path, out: Path) -> None:
    proc, url = serve(repo, "mujoco")
    try:
        page = open_page(browser, url)
        time.sleep(6.0)  # the scene draws, the scenario runs a few seconds
        page.screenshot(path=str(out / "screenshot.png"))
        click_first(
            page,
            lambda pg: pg.get_by_role("tab", name="Explain"),
            lambda pg: pg.get_by_text("Plots (rolling 10 s)", exact=True),
        )
        time.sleep(3.0)  # two plot updates (2 Hz)
        page.screenshot(path=str(out / "plots.png"))
    finally:
        proc.terminate()
        proc.wait(10)


def wait_sim_time(page, seconds: float) -> None:
    """Until the page's "Simulated time [s]" (3 decimals, a disabled field) reads `seconds` or more."""
    page.wait_for_function(
        """s => [...document.querySelectorAll('input')].some(e => e.disabled
        && /^[0-9]+[.][0-9]{3}$/.test(e.value) && parseFloat(e.value) >= s)""",
        arg=seconds,
    )


def shoot_mismatch(browser, repo: Path, out: Path) -> None:
    proc, url = serve(repo, "mujoco")
    try:
        page = open_page(browser, url)
        wait_sim_time(page, 6.0)
        # Rewind to 5.5 s (the history shows the estimate, the arrows and the read-out of then): type it
        # into the box of the Time tab's slider.
        page.get_by_role("tab", name="Time").click()
        box = page.evaluate_handle("""() => { const label = [...document.querySelectorAll('*')].find(e =>
            e.childElementCount === 0 && e.textContent.trim() === 'Time [s]');
            let row = label; while (row && !row.querySelector('input')) row = row.parentElement;
            return [...row.querySelectorAll('input')].pop(); }""")
        box.as_element().fill("5.5")
        box.as_element().press("Enter")
        time.sleep(1.0)
        canvas = page.locator("canvas").first.bounding_box()
        page.mouse.move(canvas["x"] + 0.5 * canvas["width"], canvas["y"] + 0.5 * canvas["height"])
        for _ in range(3):  # closer: the frames are millimetres apart
            page.mouse.wheel(0, -100)
            time.sleep(0.2)
        page.get_by_role("tab", name="Explain").click()
        time.sleep(3.0)
        page.screenshot(path=str(out / "mismatch_view.png"))
    finally:
        proc.terminate()
        proc.wait(10)


def shoot_both(browser, repo: Path, out: Path) -> None:
    proc, url = serve(repo, "both")
    try:
        page = open_page(browser, url)
        # Just past the rotation step at t = 4 s, read from the page's "Simulated time [s]" (3 decimals).
        wait_sim_time(page, 4.3)
        time.sleep(1.0)
        page.screenshot(path=str(out / "both_view.png"))
    finally:
        proc.terminate()
        proc.wait(10)


PAGES = {"mujoco": shoot_mujoco, "both": shoot_both, "mismatch": shoot_mismatch}


def shoot(repo: Path, out: Path, only: tuple[str, ...] = tuple(PAGES)) -> None:
    from playwright.sync_api import sync_playwright

    out.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = launch(p)
        try:
            for name in only:
                PAGES[name](browser, repo, out)
        finally:
            browser.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parent
    parser.add_argument("--out", type=Path, default=here, help="folder for the PNGs (default docs/)")
    parser.add_argument("--repo", type=Path, default=here.parent, help="the checkout whose page is shot")
    parser.add_argument("--only", choices=tuple(PAGES), help="one page only (default every page)")
    args = parser.parse_args()
    shoot(args.repo.resolve(), args.out.resolve(), (args.only,) if args.only else tuple(PAGES))
    print(f"screenshots in {args.out}")


if __name__ == "__main__":
    main()
