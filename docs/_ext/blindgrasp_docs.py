"""The docs site's own checks and its math (docs/conf.py loads this).

- `module-docstring` shows a module's docstring (the file formats are documented there, at the
  top of the module that reads them), its indented blocks as TOML; `package-layout` lists the
  repository's modules with the first paragraph of each docstring. Both read the code, so the
  pages cannot drift from it.
- Every flag of every subcommand has help: one without it is a warning (an error with -W), so that
  the Command line page, which sphinx-argparse generates from the parser, documents them all.
- The math is rendered while the site is built: every formula of every page goes to one node
  process running KaTeX (docs/package.json pins it; docs/_ext/katex_render.js), and the pages get
  its HTML. KaTeX's stylesheet and woff2 fonts are copied into the site (_static/katex/), so a page
  loads no script for its math and nothing from outside. A formula KaTeX refuses is a warning at
  its line. (sphinxcontrib-katex's prerendering was tried first: its server's start races, seen as
  a ConnectionRefusedError and a node process left holding the build's output open.)
"""

from __future__ import annotations

import argparse
import ast
import html
import importlib
import inspect
import json
import shutil
import subprocess
import tempfile
from pathlib import Path

from docutils import nodes
from pygments.lexers import TOMLLexer
from pygments.token import Error
from sphinx.application import Sphinx
from sphinx.environment import BuildEnvironment
from sphinx.errors import ConfigError, ExtensionError
from sphinx.locale import _
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.math import get_node_equation_number

logger = logging.getLogger(__name__)
RENDER_JS = Path(__file__).with_name("katex_render.js")
ROOT = Path(__file__).resolve().parents[2]  # the repository


# The code's own words -------------------------------------------------------------------------------


def docstring_nodes(text: str) -> list[nodes.Node]:
    """Paragraphs as plain text (no markup is parsed: a docstring cannot break the build) and the
    indented blocks as code, TOML where it lexes as TOML."""
    out: list[nodes.Node] = []
    lines = text.splitlines() + [""]
    prose: list[str] = []
    block: list[str] = []

    def flush_prose() -> None:
        if prose:
            out.append(nodes.paragraph(text=" ".join(line.strip() for line in prose)))
            prose.clear()

    def flush_block() -> None:
        while block and not block[-1].strip():
            block.pop()
        if block:
            code = "\n".join(line[4:] for line in block)
            lexes = not any(token is Error for token, _ in TOMLLexer().get_tokens(code))
            node = nodes.literal_block(code, code)
            node["language"] = "toml" if lexes else "text"
            out.append(node)
            block.clear()

    for line in lines:
        if line.startswith("    ") or (block and not line.strip()):
            flush_prose()
            block.append(line)
        else:
            flush_block()
            if line.strip():
                prose.append(line)
            else:
                flush_prose()
    flush_block()
    flush_prose()
    return out


class ModuleDocstring(SphinxDirective):
    """```{module-docstring} blindgrasp.sim.scenario```: that module's docstring, as it is."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        module = importlib.import_module(self.arguments[0])
        self.env.note_dependency(inspect.getsourcefile(module))
        return docstring_nodes(inspect.getdoc(module) or "")


def first_paragraph(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    return " ".join(doc.split("\n\n")[0].split())


class PackageLayout(SphinxDirective):
    """```{package-layout} control sim app```: each folder's modules and what their docstrings say."""

    required_arguments = 1
    final_argument_whitespace = True

    def run(self) -> list[nodes.Node]:
        out: list[nodes.Node] = []
        for top in self.arguments[0].split():
            for folder in sorted(p.parent for p in (ROOT / top).rglob("__init__.py")):
                rel = folder.relative_to(ROOT).as_posix()
                head = nodes.paragraph()
                head += nodes.literal(text=f"{rel}/")
                summary = first_paragraph(folder / "__init__.py")
                if summary:
                    head += nodes.Text(f": {summary}")
                out.append(head)
                items = nodes.bullet_list()
                for module in sorted(folder.glob("*.py")):
                    if module.name == "__init__.py":
                        continue
                    self.env.note_dependency(str(module))
                    item = nodes.paragraph()
                    item += nodes.literal(text=module.name)
                    summary = first_paragraph(module)
                    if summary:
                        item += nodes.Text(f": {summary}")
                    items += nodes.list_item("", item)
                if len(items):
                    out.append(items)
        return out


def undocumented_flags(parser: argparse.ArgumentParser, prog: str = "blindgrasp") -> list[str]:
    """'prog sub --flag' for every option or positional (-h excepted) that has no help text."""
    missing = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                missing += undocumented_flags(sub, f"{prog} {name}")
        elif not isinstance(action, argparse._HelpAction) and not (action.help or "").strip():
            missing.append(f"{prog} {'/'.join(action.option_strings) or action.dest}")
    return missing


def check_flags(app: Sphinx) -> None:
    from blindgrasp.app.cli.main import build_parser

    for flag in undocumented_flags(build_parser()):
        logger.warning(f"{flag} has no help: the Command line page would show it undocumented (give it help=...)")


# The math ------------------------------------------------------------------------------------------


def katex_dist(app: Sphinx) -> Path:
    dist = Path(app.config.katex_dist)
    if not (dist / "katex.min.js").is_file():
        raise ConfigError(f"KaTeX is missing from {dist}: `make docs` installs it (npm ci in docs/)")
    return dist


def render(app: Sphinx, formulas: list[tuple[str, bool]]) -> list[dict]:
    """KaTeX's HTML (or its error) for each (latex, display), from one node process."""
    node = shutil.which(app.config.katex_node)
    if node is None:
        raise ConfigError(f"{app.config.katex_node!r} not found: the math is rendered by node (make docs installs it)")
    done = subprocess.run(
        [node, str(RENDER_JS), str(katex_dist(app) / "katex.min.js")],
        input=json.dumps(formulas),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    if done.returncode != 0:
        raise ExtensionError(f"KaTeX (node) failed: {done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout)


def math_nodes(doctree: nodes.document):
    yield from doctree.findall(lambda n: isinstance(n, nodes.math | nodes.math_block))


def render_all(app: Sphinx, env: BuildEnvironment) -> list[str]:
    """After reading: every formula of every page, rendered in one batch (before the pages are written)."""
    cache: dict[tuple[str, bool], dict] = getattr(app, "_katex_cache", {})
    wanted = []
    for docname in sorted(env.found_docs):
        for node in math_nodes(env.get_doctree(docname)):
            key = (node.astext(), isinstance(node, nodes.math_block))
            if key not in cache and key not in wanted:
                wanted.append(key)
    if wanted:
        cache.update(zip(wanted, render(app, wanted), strict=True))
    app._katex_cache = cache  # type: ignore[attr-defined]
    return []


def rendered(self, node: nodes.Element, display: bool) -> str:
    app = self.builder.app
    key = (node.astext(), display)
    cache = getattr(app, "_katex_cache", {})
    if key not in cache:  # math made after reading (none in this site so far): render it alone
        cache[key] = render(app, [key])[0]
        app._katex_cache = cache
    out = cache[key]
    if "error" in out:
        logger.warning(f"KaTeX cannot render {key[0]!r}: {out['error']}", location=node, type="katex")
        return f"<code>{html.escape(key[0])}</code>"
    return out["html"]


def visit_math(self, node: nodes.math) -> None:
    self.body.append(self.starttag(node, "span", "", CLASS="math"))
    self.body.append(rendered(self, node, display=False))
    self.body.append("</span>")
    raise nodes.SkipNode


def visit_math_block(self, node: nodes.math_block) -> None:
    self.body.append(self.starttag(node, "div", CLASS="math"))
    if node.get("number"):
        self.body.append(f'<span class="eqno">({get_node_equation_number(self, node)})')
        self.add_permalink_ref(node, _("Link to this equation"))
        self.body.append("</span>")
    self.body.append(rendered(self, node, display=True))
    self.body.append("</div>\n")
    raise nodes.SkipNode


def copy_katex_assets(app: Sphinx) -> None:
    """KaTeX's stylesheet and the woff2 fonts it names, into this build's _static/katex/."""
    dist = katex_dist(app)
    static = Path(tempfile.mkdtemp(prefix="blindgrasp-docs-katex-"))
    (static / "katex" / "fonts").mkdir(parents=True)
    shutil.copy2(dist / "katex.min.css", static / "katex")
    for font in (dist / "fonts").glob("*.woff2"):
        shutil.copy2(font, static / "katex" / "fonts")
    app.config.html_static_path.append(str(static))
    app.add_css_file("katex/katex.min.css")
    app._katex_static = static  # type: ignore[attr-defined]


def remove_katex_assets(app: Sphinx, exception: BaseException | None) -> None:
    static = getattr(app, "_katex_static", None)
    if static is not None:
        shutil.rmtree(static, ignore_errors=True)


def setup(app: Sphinx) -> dict:
    app.add_config_value("katex_dist", "", "html", str)
    app.add_config_value("katex_node", "node", "html", str)
    app.add_directive("module-docstring", ModuleDocstring)
    app.add_directive("package-layout", PackageLayout)
    app.add_html_math_renderer("katex_build", (visit_math, None), (visit_math_block, None))
    app.connect("builder-inited", check_flags)
    app.connect("builder-inited", copy_katex_assets)
    app.connect("env-updated", render_all)
    app.connect("build-finished", remove_katex_assets)
    return {"parallel_read_safe": True, "parallel_write_safe": False}
