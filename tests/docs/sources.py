"""The documentation's source pages, for the tests that read every one of them."""

from __future__ import annotations

import os
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs"


def doc_sources(*suffixes: str) -> list[Path]:
    """Every file under ``docs/`` ending in one of ``suffixes``, sorted, without descending into
    ``docs/_build``: a Sphinx build may be writing there while the tests read the sources."""
    found: list[Path] = []
    for folder, subfolders, files in os.walk(DOCS):
        subfolders[:] = [name for name in subfolders if name != "_build"]
        found += (Path(folder, name) for name in files if name.endswith(suffixes))
    return sorted(found)
