"""``.. rlverify-conformance::``: the conformance table, built from ``docs/conformance.json``.

``nox -s conformance`` runs every row of ``tests/conformance/rows.py`` (each library's real code
through :mod:`rlverify.testing.adapters`) and fails when the committed JSON is not what those
versions give; this directive only renders it.

The table is built as docutils nodes, not as reStructuredText text: a directive's text handed to
``nested_parse`` on a MyST page is read as Markdown, and a ``list-table`` came out as a paragraph.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from docutils import nodes
from sphinx.util.docutils import SphinxDirective

if TYPE_CHECKING:
    from collections.abc import Sequence

    from sphinx.application import Sphinx
    from sphinx.util.typing import ExtensionMetadata

TABLE = "conformance.json"

HEADER = ("Library", "Component", "Checked as", "Result", "Declared to the check; why")
WIDTHS = (14, 26, 12, 16, 32)


def _result(entry: dict[str, Any]) -> list[nodes.Node]:
    if entry["verdict"] == "agrees":
        return [nodes.Text("agrees")]
    if not entry["named"]:
        return [nodes.Text("deviates")]
    parts: list[nodes.Node] = [nodes.Text("deviates (the kit names ")]
    for i, bug in enumerate(entry["named"]):
        if i:
            parts.append(nodes.Text(", "))
        parts.append(nodes.literal(bug, bug))
    parts.append(nodes.Text(")"))
    return parts


def _row(cells: Sequence[Sequence[nodes.Node]]) -> nodes.row:
    row = nodes.row()
    for content in cells:
        row += nodes.entry("", nodes.paragraph("", "", *content))
    return row


def table_node(entries: list[dict[str, Any]]) -> nodes.table:
    """The entries as a docutils table: one row per entry under :data:`HEADER`."""
    group = nodes.tgroup(cols=len(HEADER))
    for width in WIDTHS:
        group += nodes.colspec(colwidth=width)
    group += nodes.thead("", _row([[nodes.Text(title)] for title in HEADER]))
    body = nodes.tbody()
    for entry in entries:
        notes = "; ".join(part for part in (entry["declared"], entry["why"]) if part)
        body += _row(
            [
                [nodes.Text(f"{entry['library']} {entry['version']}")],
                [nodes.literal(entry["component"], entry["component"])],
                [nodes.Text(entry["checked_as"])],
                _result(entry),
                [nodes.Text(notes)],
            ]
        )
    group += body
    return nodes.table("", group, classes=["rlverify-conformance"])


class ConformanceTable(SphinxDirective):
    has_content = False
    option_spec: ClassVar[dict[str, Any]] = {}

    def run(self) -> list[nodes.Node]:
        path = Path(self.env.srcdir) / TABLE
        self.env.note_dependency(str(path))
        entries = json.loads(path.read_text(encoding="utf-8"))
        return [table_node(entries)]


def setup(app: Sphinx) -> ExtensionMetadata:
    app.add_directive("rlverify-conformance", ConformanceTable)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
