"""The docs site (docs/, Sphinx): built afresh with warnings as errors, opened page by page in
Chromium from file://, and held against the code it documents (the parser's flags, the bench's keys).

`make docs` builds the same site into docs/_build/html; here it is built into a temporary folder, so
that a stale build can never pass. `make test` installs what it needs (the extra blindgrasp[docs],
node and KaTeX, Debian's chromium).
"""

from __future__ import annotations

import argparse
import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PAGES_GROUP

pytestmark = PAGES_GROUP  # (its site is built once, on that worker)
ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
COMMANDS = ("run", "serve", "sweep", "compare", "limits", "bench", "soak")
PAGES = (
    "index",
    "getting-started",
    "page",
    "teaching",
    "diagnosing",
    "pushes",
    "studies",
    "models",
    "time-travel",
    "teleoperation",
    "cli",
    "api",
    "formats",
    "derivations",
    "performance",
    "reliability",
    "contributing",
)


def build(out: Path) -> subprocess.CompletedProcess:
    """sphinx-build with warnings as errors (every warning listed: --keep-going), from scratch."""
    return subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-E", "-b", "html"]
        + ["-d", str(out.parent / "doctrees"), str(DOCS), str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
        cwd=ROOT,
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("docs") / "html"
    done = build(out)
    assert done.returncode == 0, f"the docs build failed (warnings are errors):\n{done.stderr}"
    return out


def soup(path: Path):
    from bs4 import BeautifulSoup  # furo's own dependency: there with the extra blindgrasp[docs]

    return BeautifulSoup(path.read_text(encoding="utf-8"), "html.parser")


def test_the_site_builds_every_page(site):
    for name in PAGES:
        assert (site / f"{name}.html").is_file(), name
    assert (site / "_static" / "katex" / "katex.min.css").is_file()
    assert list((site / "_static" / "katex" / "fonts").glob("KaTeX_Main-Regular.woff2"))
    # Every page is in the navigation: none of docs/*.md is left out.
    assert {p.stem for p in DOCS.glob("*.md")} == set(PAGES)


def test_the_math_is_rendered_at_build_time(site):
    page = soup(site / "derivations.html")
    assert len(page.select("div.math .katex-display")) >= 20  # the display equations, as KaTeX's HTML
    assert len(page.select("span.math .katex")) >= 100
    assert not page.select('script[src*="mathjax"], script[src*="katex"]')  # no script renders it in the page


def test_every_page_loads_offline_with_its_images_and_no_console_error(site, browser):
    """One tab of the session's browser for all pages: each opened from file://, with no request
    leaving the machine, no console error, every image loaded, KaTeX's fonts loaded, and no formula
    left as $...$."""
    pages = sorted(site.glob("*.html"))
    assert len(pages) >= len(PAGES)
    problems: list[str] = []
    # One tab, page after page.
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        shown = {"name": ""}
        page.on("console", lambda m: m.type == "error" and problems.append(f"{shown['name']}: console: {m.text}"))
        page.on("pageerror", lambda e: problems.append(f"{shown['name']}: page error: {e}"))
        page.on("requestfailed", lambda r: problems.append(f"{shown['name']}: failed: {r.url}"))

        def outside(route):
            problems.append(f"{shown['name']}: a request leaves the machine: {route.request.url}")
            route.abort()

        page.route(re.compile(r"^(?!(file|data|about):)"), outside)  # matched in the driver: cheap
        for path in pages:
            name = shown["name"] = path.name
            page.goto(path.as_uri(), wait_until="load")
            page.evaluate("document.fonts.ready")
            broken = page.evaluate(
                "[...document.images].filter(i => !i.complete || i.naturalWidth === 0).map(i => i.src)"
            )
            problems += [f"{name}: image not loaded: {src}" for src in broken]
            fonts = page.evaluate(
                "[...document.fonts].filter(f => f.family.includes('KaTeX')).map(f => [f.family, f.status])"
            )
            problems += [f"{name}: font {family} {status}" for family, status in fonts if status == "error"]
            if page.locator(".katex").count():
                assert any(status == "loaded" for _, status in fonts), f"{name}: KaTeX's fonts did not load"
            text = page.evaluate(
                """[...document.querySelectorAll(`article :is(p, li, td, dd, h1, h2, h3, figcaption)`)]
                   .map(e => { const c = e.cloneNode(true);
                               c.querySelectorAll('code, pre, .katex').forEach(x => x.remove());
                               return c.textContent; })
                   .filter(t => t.includes('$'))"""
            )
            problems += [f"{name}: math left unrendered: {t.strip()[:120]}" for t in text]
    finally:
        page.close()
    assert not problems, "\n".join(problems)


def subcommands() -> dict[str, argparse.ArgumentParser]:
    from blindgrasp.app.cli.main import build_parser

    (sub,) = (a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_flag_of_every_command_is_on_the_command_line_page(site):
    """Each flag as the parser spells it, with its help text word for word, in its command's section."""
    page = soup(site / "cli.html")
    commands = subcommands()
    assert set(COMMANDS) <= set(commands)
    missing = []
    for name, parser in commands.items():
        section = page.find("section", id=f"blindgrasp-{name}")
        if section is None:
            missing.append(f"blindgrasp {name}: no section")
            continue
        shown = {kbd.get_text() for kbd in section.find_all("kbd")}
        words = " ".join(section.get_text().split())
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            for flag in action.option_strings or [action.dest]:
                if flag not in shown:
                    missing.append(f"blindgrasp {name} {flag}")
            if " ".join(action.help.split()) not in words:
                missing.append(f"blindgrasp {name} {action.option_strings or action.dest}: help {action.help!r}")
    assert not missing, "not on the Command line page as the parser gives them:\n" + "\n".join(missing)


def bench_keys() -> set[str]:
    """The keys app/tools/bench.py writes: those of the dicts its bench_* functions return, and
    those run_bench sets on its results."""
    tree = ast.parse((ROOT / "app" / "tools" / "bench.py").read_text(encoding="utf-8"))
    keys = set()
    for fun in tree.body:
        if not (isinstance(fun, ast.FunctionDef) and (fun.name.startswith("bench_") or fun.name == "run_bench")):
            continue
        for node in ast.walk(fun):
            if isinstance(node, ast.Return) and isinstance(node.value, ast.Dict):
                keys |= {k.value for k in node.value.keys if isinstance(k, ast.Constant)}
            if isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Store):
                if isinstance(node.value, ast.Name) and node.value.id == "results":
                    keys.add(node.slice.value)
    return keys


def test_every_bench_key_is_explained_on_the_performance_page(site):
    keys = bench_keys()
    assert {"mujoco_pipeline_rtf", "observer_us", "sweep_overhead", "app_max_speed_both"} <= keys
    shown = {code.get_text() for code in soup(site / "performance.html").find_all("code")}
    assert not sorted(keys - shown), f"bench keys not on the Performance page: {sorted(keys - shown)}"


def test_the_readme_is_short_and_points_into_the_site():
    """At most 150 lines, with links into the site's pages, and every local link of it there."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 150
    for page in ("page", "teaching", "diagnosing", "getting-started"):
        assert f"docs/{page}.md" in readme, page
    assert "make docs" in readme and "docs/_build/html" in readme
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme) + re.findall(r'src="([^"]+)"', readme):
        if "://" not in target:
            assert (ROOT / target).exists(), f"README links to {target}, which is not there"


def test_the_lesson_stills_show_the_estimated_frame():
    """docs/lesson-*.png, remade by docs/make_lesson_screenshots.py since the blind observer's
    frame came to the page: each shows the estimated frame's teal (the legend's dot and the axes)."""
    from matplotlib.image import imread

    from blindgrasp.sim.views import FRAME_COLORS

    teal = np.array(FRAME_COLORS["estimated"]) / 255.0
    stills = sorted(DOCS.glob("lesson-*.png"))
    assert {p.stem for p in stills} == {
        f"lesson-{n}" for n in ("attitude", "blind", "mismatch", "position", "squeeze", "phone")
    }
    for path in stills:
        rgb = imread(str(path))[..., :3]
        shown = int((np.abs(rgb - teal).max(axis=2) < 0.06).sum())
        assert shown > 60, f"{path.name}: {shown} pixels of the estimated frame's colour (made before it was drawn?)"
