"""Text from files and viewers, made safe for viser's markdown, which renders raw HTML unsanitised:
an `<iframe srcdoc="<script>...">` in a scenario's name or a lesson's text would run script in
every viewer's page. Two ways in:

- `literal(text)`: shown exactly as written (a name, a title, a field of a results.csv): HTML
  characters as entities, markdown punctuation backslash-escaped; `code(text)` the same in a
  code span.
- `lesson_markdown(text)`: a lesson's text and question, whose markdown is meant (emphasis,
  `code`, lists, headings, tables, paragraphs), without what is not: no raw HTML or autolinks
  (`<` is an entity, so no tag can start) and no links or images (`[` is an entity, so no link
  text can start; a bare https:// address is still linked by GFM, which is harmless). Inside a
  code span these two show as the entities they are: write them outside code.
"""

from __future__ import annotations

import re

_ENTITIES = {"<": "&lt;", ">": "&gt;", "&": "&amp;", '"': "&quot;", "'": "&#39;"}
_PUNCTUATION = "!#$%()*+,-./:;=?@[\\]^_`{|}~"


def literal(text: str) -> str:
    """`text` as markdown that shows it literally (no markup of any kind takes effect)."""
    return "".join(_ENTITIES.get(c) or ("\\" + c if c in _PUNCTUATION else c) for c in str(text))


def lesson_markdown(text: str) -> str:
    """A lesson's markdown with raw HTML, autolinks, links and images made plain text."""
    return str(text).replace("<", "&lt;").replace("[", "&#91;")


def code(text: str) -> str:
    """`text` in a code span, literally: on one line, fenced by more backticks than any run of them
    in it (nothing in it ends the span early), and a code span's content is neither markdown nor HTML."""
    text = re.sub(r"\r\n|\r|\n", " ", str(text))
    fence = "`" * (max((len(run) for run in re.findall(r"`+", text)), default=0) + 1)
    return f"{fence} {text} {fence}"
