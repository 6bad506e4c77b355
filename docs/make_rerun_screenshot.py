"""Remake docs/rerun.png: paper-steps recorded with `blindgrasp run --rrd`, opened in Rerun's own web
viewer (served by rerun-sdk's `rerun --web-viewer`, on 127.0.0.1 only) and photographed by Debian's
headless Chromium through Playwright. The viewer draws with WebGL2, here Chromium's software
renderer (SwiftShader): slow, but it draws.

    cd REPO && .venv/bin/python docs/make_rerun_screenshot.py [--out docs/rerun.png] [--rrd FILE]

Needs the extras dev and rerun (`make test` installs both) and /usr/bin/chromium.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from blindgrasp.app.tools.browser import launch

ROOT = Path(__file__).resolve().parents[1]
VIEWPORT = {"width": 1600, "height": 900}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def record(folder: Path) -> Path:
    """paper-steps on MuJoCo, with its .rrd."""
    rrd = folder / "paper-steps.rrd"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "blindgrasp",
            "run",
            "--scenario",
            "paper-steps",
            "--out",
            str(folder),
            "--no-figures",
            "--rrd",
            str(rrd),
        ],
        cwd=ROOT,
        check=True,
    )
    return rrd


def screenshot(rrd: Path, out: Path, settle_s: float) -> None:
    from playwright.sync_api import sync_playwright

    web, grpc = free_port(), free_port()
    with tempfile.TemporaryDirectory() as home:
        # Rerun's analytics off, in a configuration of this run's own (nothing written to the user's).
        env = {**os.environ, "XDG_CONFIG_HOME": home, "XDG_DATA_HOME": home, "XDG_CACHE_HOME": home, "BROWSER": "true"}
        rerun = str(Path(sys.executable).with_name("rerun"))
        subprocess.run([rerun, "analytics", "disable"], env=env, check=True, capture_output=True)
        argv = [
            rerun,
            "--bind",
            "127.0.0.1",
            "--web-viewer",
            "--web-viewer-port",
            str(web),
            "--port",
            str(grpc),
            "--hide-welcome-screen",
            str(rrd),
        ]
        server = subprocess.Popen(
            argv, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        try:
            url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy&renderer=webgl"
            with sync_playwright() as p:
                browser = launch(p)
                try:
                    page = browser.new_page(viewport=VIEWPORT)
                    for _ in range(60):  # the server takes a moment to listen
                        try:
                            page.goto(url, timeout=10_000)
                            break
                        except Exception:
                            time.sleep(0.5)
                    page.wait_for_selector("canvas", timeout=60_000)
                    time.sleep(settle_s)  # the wasm viewer loads, streams the recording and draws
                    page.screenshot(path=str(out))
                finally:
                    browser.close()
        finally:
            os.killpg(server.pid, signal.SIGTERM)
            server.wait(10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "rerun.png")
    parser.add_argument("--rrd", type=Path, help="an existing recording (default: record paper-steps now)")
    parser.add_argument(
        "--settle", type=float, default=60.0, help="seconds to let the viewer draw (default 60: software WebGL is slow)"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rrd = args.rrd or record(Path(tmp))
        screenshot(rrd.resolve(), args.out.resolve(), args.settle)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
