"""Debian's Chromium, as the tests, the docs' screenshot scripts and the bench drive it (Playwright
with the system browser: these machines cannot download one). The one home of its path and flags.

The flags: headless with software WebGL (SwiftShader: no GPU here), no sandbox (tests run as root
in a container), and none of Chromium's own network traffic (these machines reach no internet: its
background connections would be refused, many at a time).
"""

from __future__ import annotations

from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
)
INSTALL = "`make test` installs it (apt-get install chromium)"


def launch(playwright):
    """A headless Chromium of `playwright` (sync_playwright()'s); AssertionError when it is missing."""
    assert Path(CHROMIUM).exists(), f"Debian's chromium is missing: {INSTALL}"
    return playwright.chromium.launch(executable_path=CHROMIUM, args=list(FLAGS))
