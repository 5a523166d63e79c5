"""What the docs show a terminal printing is what rlverify prints: the command line writes formulas
in Unicode, never as LaTeX source."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.docs.sources import DOCS, doc_sources

PAGES = doc_sources(".md")
_BLOCK = re.compile(r"^```(console|text)\n(.*?)^```", re.MULTILINE | re.DOTALL)
_LATEX = re.compile(r"\\(?:[a-zA-Z]+)\{|\\(?:theta|gamma|tau|alpha|sum|max|min|frac|mathcal)\b")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(DOCS)))
def test_terminal_output_on_a_page_has_no_latex(page: Path) -> None:
    for kind, body in _BLOCK.findall(page.read_text(encoding="utf-8")):
        found = _LATEX.findall(body)
        assert not found, (
            f"a {kind} block of {page.name} shows LaTeX {found}: paste what runs print"
        )
