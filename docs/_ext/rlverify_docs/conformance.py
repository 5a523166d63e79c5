"""``.. rlverify-conformance::``: the conformance table, built from ``docs/conformance.json``.

``nox -s conformance`` runs every row of ``tests/conformance/rows.py`` (each library's real code
through :mod:`rlverify.testing.adapters`) and fails when the committed JSON is not what those
versions give; this directive only renders it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective

if TYPE_CHECKING:
    from sphinx.application import Sphinx
    from sphinx.util.typing import ExtensionMetadata

TABLE = "conformance.json"


def _cell(text: str) -> str:
    return text.replace("|", "\\|") if text else ""


def _result(entry: dict[str, Any]) -> str:
    if entry["verdict"] == "agrees":
        return "agrees"
    named = ", ".join(f"``{bug}``" for bug in entry["named"])
    return f"deviates (the kit names {named})" if named else "deviates"


def table_lines(entries: list[dict[str, Any]]) -> list[str]:
    """The entries as a reStructuredText list table."""
    lines = [
        ".. list-table::",
        "   :header-rows: 1",
        "   :widths: 14 26 12 16 32",
        "",
        "   * - Library",
        "     - Component",
        "     - Checked as",
        "     - Result",
        "     - Declared to the check; why",
    ]
    for entry in entries:
        notes = "; ".join(part for part in (entry["declared"], entry["why"]) if part)
        lines += [
            f"   * - {_cell(entry['library'])} {_cell(entry['version'])}",
            f"     - ``{entry['component']}``",
            f"     - {_cell(entry['checked_as'])}",
            f"     - {_result(entry)}",
            f"     - {_cell(notes)}",
        ]
    return lines


class ConformanceTable(SphinxDirective):
    has_content = False
    option_spec: ClassVar[dict[str, Any]] = {}

    def run(self) -> list[nodes.Node]:
        path = Path(self.env.srcdir) / TABLE
        self.env.note_dependency(str(path))
        entries = json.loads(path.read_text(encoding="utf-8"))
        container = nodes.container()
        self.state.nested_parse(StringList(table_lines(entries), str(path)), 0, container)
        return list(container.children)


def setup(app: Sphinx) -> ExtensionMetadata:
    app.add_directive("rlverify-conformance", ConformanceTable)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
