"""The documentation's sources: what a reader sees on the front page and the tutorials index."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from tests.docs.sources import DOCS, doc_sources

# Furo's text column is 46em wide; a code block is set at 81.25% of the text size with 0.875rem of
# padding on each side, and a monospace glyph is about 0.6 of its font size wide: (46 − 1.75) /
# (0.8125 × 0.6) ≈ 90 characters before the block scrolls sideways.
COLUMN = 90


def _sources() -> list[Path]:
    return doc_sources(".md", ".rst")


def _code_blocks(text: str) -> list[list[str]]:
    """The lines of each fenced code block (not directives such as ``{toctree}``)."""
    blocks = re.findall(r"^```([^\n`]*)\n(.*?)^```$", text, flags=re.MULTILINE | re.DOTALL)
    return [body.splitlines() for info, body in blocks if not info.startswith("{")]


def test_the_front_page_code_fits_its_column() -> None:
    blocks = _code_blocks((DOCS / "index.md").read_text("utf-8"))
    assert len(blocks) >= 2, "the 'In one minute' console and Python blocks are missing"
    too_wide = [line for block in blocks for line in block if len(line) > COLUMN]
    assert too_wide == []


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(DOCS)))
def test_no_hidden_comments_in_the_docs_sources(path: Path) -> None:
    """Notes to the team (plans, issue numbers) do not belong in the pages' sources."""
    assert "<!--" not in path.read_text("utf-8")


def test_the_notebooks_page_runs_the_notebooks_that_exist_outside_the_docs_tree() -> None:
    text = (DOCS / "tutorials" / "index.md").read_text("utf-8")
    commands = [
        shlex.split(command)
        for block in _code_blocks(text)
        for command in "\n".join(block).replace("\\\n", " ").splitlines()
        if "nbconvert" in command
    ]
    assert len(commands) == 1, "the notebooks page should say how to execute the notebooks"
    [command] = commands
    assert command[:6] == ["$", "jupyter", "nbconvert", "--to", "notebook", "--execute"]
    output_dir = command[command.index("--output-dir") + 1]
    assert output_dir == "$(mktemp -d)"  # nbconvert would otherwise write beside the original
    [pattern] = [word for word in command if word.endswith(".ipynb")]
    assert sorted(DOCS.parent.glob(pattern)) == sorted(DOCS.glob("tutorials/notebooks/*.ipynb"))
