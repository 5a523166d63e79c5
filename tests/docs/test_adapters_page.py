"""The adapters have an API page: every module of rlverify.testing.adapters is on it, and the API
index links it."""

from __future__ import annotations

import pkgutil
from pathlib import Path

import rlverify.testing.adapters as adapters

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_every_adapter_module_has_its_section_on_the_page() -> None:
    """A new library's adapter module without a section would leave its functions undocumented."""
    page = (DOCS / "api" / "adapters.rst").read_text()
    modules = ["rlverify.testing.adapters"] + [
        f"rlverify.testing.adapters.{info.name}"
        for info in pkgutil.iter_modules(adapters.__path__)
        if not info.name.startswith("_")  # a private helper of the adapters has no API
    ]
    missing = [m for m in modules if f".. rlverify-api:: {m}\n" not in page]
    assert not missing
    assert len(modules) >= 5


def test_the_api_index_links_the_page() -> None:
    index = (DOCS / "api" / "index.md").read_text()
    assert "\nadapters\n" in index
