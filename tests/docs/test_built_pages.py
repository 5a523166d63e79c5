"""The built HTML pages: every table a page's source asks for is a real ``<table>``, and no
directive's text leaks onto a page as prose.

A directive that hands reStructuredText to MyST's parser renders its own source as a paragraph
(``.. list-table:: :header-rows: 1`` followed by bullet lists) and ``sphinx-build -W`` says
nothing. These checks read what a reader gets. The pages are read from the folder named by
``RLVERIFY_DOCS_HTML``, which ``nox -s docs`` sets after its build; without it the page checks
are skipped (a stale ``docs/_build`` would judge old pages), and only the checker's own tests
and the conformance table's node tests run.
"""

from __future__ import annotations

import json
import os
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs"
BUILT = os.environ.get("RLVERIFY_DOCS_HTML")

# Text inside these elements is code or machinery, not prose: a code block may show a directive.
_SKIPPED = {"pre", "script", "style", "textarea"}
# reStructuredText directive syntax (``.. name::``), MyST fences (```{name}``) and a list table's
# options as they appear when a directive's text is rendered as a paragraph.
_DIRECTIVE = re.compile(r"(?:^|\s)\.\. [A-Za-z][\w:+-]*::|```\{[\w-]+\}|:header-rows:")
# Constructs in a page's source that render as a table.
_TABLE_DIRECTIVE = re.compile(
    r"^\s*(?:\.\. |(?:`{3,}|:{3,})\{)(list-table|csv-table|table|rlverify-conformance)(?:::|\})",
    re.MULTILINE,
)
_PIPE_SEPARATOR = re.compile(
    r"^\s*\|?(?:\s*:?-{3,}:?\s*\|)+\s*(?::?-{3,}:?)?\s*\|?\s*$", re.MULTILINE
)
_FENCE = re.compile(r"^(`{3,}|~{3,})[^\n]*\n.*?^\1\s*$", re.MULTILINE | re.DOTALL)


class _Page(HTMLParser):
    """The visible prose of a page (outside code blocks and scripts) and its number of tables."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tables = 0
        self._skipping: list[str] = []
        self._text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "table":
            self.tables += 1
        if tag in _SKIPPED:
            self._skipping.append(tag)

    def handle_endtag(self, tag: str) -> None:
        if self._skipping and self._skipping[-1] == tag:
            self._skipping.pop()

    def handle_data(self, data: str) -> None:
        if not self._skipping:
            self._text.append(data)

    @property
    def text(self) -> str:
        return "".join(self._text)


def read_page(html: str) -> _Page:
    page = _Page()
    page.feed(html)
    page.close()
    return page


def expected_tables(source: str) -> int:
    """How many tables a page's source (Markdown or reStructuredText) asks for, outside code."""
    prose = _FENCE.sub("", source) if "```" in source or "~~~" in source else source
    directives = len(_TABLE_DIRECTIVE.findall(source))
    return directives + len(_PIPE_SEPARATOR.findall(prose))


def problems(html: str, source: str | None) -> list[str]:
    """What is wrong with one built page, given the source Sphinx built it from (if any)."""
    page = read_page(html)
    found: list[str] = []
    if "list-table" in page.text:
        found.append("the text 'list-table' is on the page: a list table was not built")
    leaks = sorted({match.group().strip() for match in _DIRECTIVE.finditer(page.text)})
    if leaks:
        found.append(f"directive text on the page as prose: {leaks}")
    wanted = expected_tables(source) if source is not None else 0
    if page.tables < wanted:
        found.append(f"{wanted} table(s) in the source but {page.tables} <table> on the page")
    return found


# The checker itself, on pages made to be wrong: each of these is a way the docs have broken.

_BROKEN_CONFORMANCE = """<html><body><p>The rows:</p>
<p>.. list-table::
:header-rows: 1
:widths: 14 26 12 16 32</p>
<ul class="simple"><li><ul><li><p>Library</p></li></ul></li></ul>
</body></html>"""


def test_the_broken_conformance_page_is_caught() -> None:
    found = problems(_BROKEN_CONFORMANCE, "Intro.\n\n```{rlverify-conformance}\n```\n")
    assert len(found) == 3, found
    assert "list-table" in found[0]
    assert "<table> on the page" in found[2]


def test_a_markdown_table_that_did_not_render_is_caught() -> None:
    source = "| a | b |\n|---|---|\n| 1 | 2 |\n"
    assert problems("<p>| a | b |</p>", source) == [
        "1 table(s) in the source but 0 <table> on the page"
    ]
    assert problems("<table><tr><td>1</td></tr></table>", source) == []


def test_any_leaked_directive_is_caught_but_code_blocks_may_show_one() -> None:
    assert problems("<p>.. note::</p><p>text</p>", None) != []
    assert problems("<p>```{warning}</p>", None) != []
    shown = '<div class="highlight"><pre>.. list-table::\n   :header-rows: 1\n</pre></div>'
    assert problems(shown, None) == []


def test_tables_inside_code_in_the_source_are_not_expected() -> None:
    source = "Run it:\n\n```console\n$ cat report.md\n| a | b |\n|---|---|\n```\n"
    assert expected_tables(source) == 0
    assert expected_tables(".. list-table:: Symbols\n   :header-rows: 1\n") == 1


# The conformance table's directive builds docutils nodes, rendered here without a Sphinx build.


def test_the_conformance_table_is_a_table_with_a_row_per_entry() -> None:
    pytest.importorskip("sphinx")
    from docutils import nodes
    from docutils.core import publish_from_doctree
    from docutils.frontend import get_default_settings
    from docutils.parsers.rst import Parser
    from docutils.utils import new_document
    from docutils.writers.html5_polyglot import Writer
    from rlverify_docs.conformance import HEADER, table_node

    entries = json.loads((DOCS / "conformance.json").read_text("utf-8"))
    table = table_node(entries)
    assert isinstance(table, nodes.table)
    assert len(list(table.findall(nodes.row))) == len(entries) + 1

    document = new_document("conformance", get_default_settings(Parser))
    document += table
    html = publish_from_doctree(document, writer=Writer()).decode("utf-8")
    page = read_page(html)
    assert page.tables == 1
    assert problems(html, "```{rlverify-conformance}\n```\n") == []
    for title in HEADER:
        assert title in page.text
    deviating = next(entry for entry in entries if entry["named"])
    assert f"deviates (the kit names {', '.join(deviating['named'])})" in page.text


# The real build.


def _built_pages() -> list[Path]:
    if BUILT is None:
        return []
    root = Path(BUILT)
    # Highlighted module sources, the indexes and the search page are generated code listings.
    skipped = {"_modules", "_sources", "_static", "_images", "_downloads"}
    return sorted(
        path
        for path in root.rglob("*.html")
        if not skipped & set(path.relative_to(root).parts)
        and path.name not in {"genindex.html", "search.html", "py-modindex.html"}
    )


def _source_of(root: Path, page: Path) -> str | None:
    stem = page.relative_to(root).with_suffix("")
    for suffix in (".md.txt", ".rst.txt"):
        source = root / "_sources" / f"{stem}{suffix}"
        if source.exists():
            return source.read_text("utf-8")
    return None


@pytest.mark.skipif(BUILT is None, reason="set RLVERIFY_DOCS_HTML to a built site (nox -s docs)")
def test_the_build_has_the_pages_that_show_tables() -> None:
    assert BUILT is not None
    names = {str(path.relative_to(BUILT)) for path in _built_pages()}
    assert {"conformance.html", "index.html", "presets.html", "equations/index.html"} <= names


@pytest.mark.skipif(BUILT is None, reason="set RLVERIFY_DOCS_HTML to a built site (nox -s docs)")
@pytest.mark.parametrize(
    "page", _built_pages(), ids=lambda p: str(p.relative_to(BUILT)) if BUILT else str(p)
)
def test_a_built_page_shows_its_tables_and_no_directive_text(page: Path) -> None:
    assert BUILT is not None
    root = Path(BUILT)
    assert problems(page.read_text("utf-8"), _source_of(root, page)) == []
