"""Remake the page's screenshots: `python docs/make_screenshots.py [--out docs] [--repo .]`.

Starts `blindgrasp serve` from the checkout `--repo` (paper-steps, on a free loopback port), opens
it in Debian's Chromium (Playwright, 1400x900, software WebGL) and writes:
  screenshot.png   the default view, 3 s into the scenario
  plots.png        the plots (the Explain tab; the Plots folder of older pages)
  both_view.png    MuJoCo and the paper's model side by side, just after the rotation step (t = 4 s)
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

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip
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
    proc = subprocess.Popen([sys.executable, "-m", "blindgrasp", "serve", "--port", str(port), "--backend", backend,
                             "--scenario", "paper-steps"], cwd=repo, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)  # fmt: skip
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
        click_first(page, lambda pg: pg.get_by_role("tab", name="Explain"),
                    lambda pg: pg.get_by_text("Plots (rolling 10 s)", exact=True))  # fmt: skip
        time.sleep(3.0)  # two plot updates (2 Hz)
        page.screenshot(path=str(out / "plots.png"))
    finally:
        proc.terminate()
        proc.wait(10)


def shoot_both(browser, repo: Path, out: Path) -> None:
    proc, url = serve(repo, "both")
    try:
        page = open_page(browser, url)
        # Just past the rotation step at t = 4 s, read from the page's "Simulated time [s]" (3 decimals).
        page.wait_for_function("""() => [...document.querySelectorAll('input')].some(e => e.disabled
            && /^[0-9]+[.][0-9]{3}$/.test(e.value) && parseFloat(e.value) >= 4.3)""")  # fmt: skip
        time.sleep(1.0)
        page.screenshot(path=str(out / "both_view.png"))
    finally:
        proc.terminate()
        proc.wait(10)


def shoot(repo: Path, out: Path, only: tuple[str, ...] = ("mujoco", "both")) -> None:
    from playwright.sync_api import sync_playwright

    out.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        try:
            for name in only:
                {"mujoco": shoot_mujoco, "both": shoot_both}[name](browser, repo, out)
        finally:
            browser.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parent
    parser.add_argument("--out", type=Path, default=here, help="folder for the PNGs (default docs/)")
    parser.add_argument("--repo", type=Path, default=here.parent, help="the checkout whose page is shot")
    parser.add_argument("--only", choices=("mujoco", "both"), help="one page only (default both pages)")
    args = parser.parse_args()
    shoot(args.repo.resolve(), args.out.resolve(), (args.only,) if args.only else ("mujoco", "both"))
    print(f"screenshots in {args.out}")


if __name__ == "__main__":
    main()
