"""The docs site (Sphinx, MyST, furo): `make docs` builds it into docs/_build/html.

Warnings are errors (the Makefile and tests/test_docs.py pass -W): a broken link, a missing
reference or image, or a command-line flag without help fails the build. Math is rendered when the
site is built (KaTeX, run by node), so the pages load no script for it and nothing from outside.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

from sphinx.deprecation import RemovedInSphinx10Warning

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(HERE.parent))  # a clone: `import blindgrasp` finds control/, sim/, app/ beside it

import blindgrasp  # noqa: E402

# sphinx-autodoc-typehints 3.6 calls an API Sphinx 10 removes: not ours to fix, and not a fault of a page.
warnings.filterwarnings("ignore", category=RemovedInSphinx10Warning, module="sphinx_autodoc_typehints")

project = "blindgrasp"
author = "the blindgrasp authors"
copyright = "the blindgrasp authors"  # noqa: A001 (Sphinx's name)
release = version = blindgrasp.__version__

extensions = [
    "myst_parser",  # the pages are Markdown (MyST)
    "sphinx.ext.autodoc",  # the Python API from its docstrings and type hints
    "sphinx.ext.napoleon",  # ... written in Google style
    "sphinx_autodoc_typehints",  # the hints, also those app/api.py imports under TYPE_CHECKING
    "sphinxarg.ext",  # the command line from its argparse parser
    "blindgrasp_docs",  # _ext/: every flag has help; the math rendered by KaTeX at build time
]

# The pages: every .md in docs/ but these (node_modules: KaTeX's npm package, `make docs` installs it).
exclude_patterns = ["_build", "node_modules", "README.md"]
root_doc = "index"
source_suffix = {".md": "markdown"}

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3  # [text](page.md#a-heading) for headings down to ###

# A reference that does not resolve is a warning (an error with -W), type hints included.
nitpicky = True
nitpick_ignore_regex = [
    ("py:class", r"(pathlib|collections\.abc|typing|argparse)\..*"),  # the standard library: no intersphinx offline
    ("py:class", r"(numpy|np)\..*"),
]
# [text](#label) looks in these domains only (sphinx-argparse's domain warns on every target it lacks).
myst_ref_domains = ["std", "py"]

# Single backticks in docstrings are code, as in the rest of the repository's text.
default_role = "literal"

typehints_document_rtype = True
typehints_use_signature = False  # types beside each parameter, the signature kept short
always_use_bars_union = True
autodoc_member_order = "bysource"
autodoc_class_signature = "separated"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

html_math_renderer = "katex_build"  # _ext/blindgrasp_docs.py: node runs KaTeX over every formula
katex_dist = str(HERE / "node_modules" / "katex" / "dist")  # npm ci in docs/ (package-lock.json pins it)

html_theme = "furo"
html_title = f"blindgrasp {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
html_copy_source = False
html_last_updated_fmt = None
pygments_style = "default"
highlight_language = "text"  # a block without a language (argparse's usage) is not lexed as Python
smartquotes = False  # the text as the code and the parser give it (tests/test_docs.py compares the flags' help)
