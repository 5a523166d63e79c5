"""rlverify's Sphinx extension: equation pages from the registry, the API reference from ``__all__``,
math as MathML, and the traceability and completeness checks.

When the build starts, one page per equation of :data:`rlverify.registry.EQUATIONS` is written under
``docs/equations/`` (ignored by git) from the registry and from the tests marked
``@pytest.mark.verifies``, read from their source. Every traceability problem becomes a build warning.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

from docutils import nodes
from docutils.statemachine import StringList
from sphinx import addnodes
from sphinx.directives.other import TocTree
from sphinx.util import logging

if TYPE_CHECKING:
    from docutils.parsers.rst.states import Inliner
    from sphinx.application import Sphinx
    from sphinx.environment import BuildEnvironment
    from sphinx.util.typing import ExtensionMetadata

logger = logging.getLogger(__name__)

_TITLED = re.compile(r"^(.*?)\s*<([^<>]+)>$", re.DOTALL)


def _repository(app: Sphinx) -> Path:
    return Path(app.srcdir).resolve().parent


def write_pages(app: Sphinx) -> None:
    """Write the equation pages (only those whose text changed) and report traceability problems."""
    from rlverify.registry import EQUATIONS
    from rlverify_docs import pages, trace
    from rlverify_docs.tests_ast import read_tests

    root = _repository(app)
    tests = read_tests(root)
    planned = pages.plan(EQUATIONS, tests, pages.read_facts(root))
    folder = Path(app.srcdir) / pages.EQUATIONS_DIR
    folder.mkdir(exist_ok=True)
    wanted = set()
    for page in planned:
        path = Path(app.srcdir) / f"{page.docname}.rst"
        wanted.add(path)
        if not path.exists() or path.read_text(encoding="utf-8") != page.text:
            path.write_text(page.text, encoding="utf-8")
    for stale in folder.glob("*.rst"):
        if stale not in wanted and stale.read_text(encoding="utf-8").startswith(
            pages.GENERATED_MARK
        ):
            stale.unlink()
    repo = trace.Repository(root, docs_dir=Path(app.srcdir).name)
    for problem in trace.find_problems(repo, EQUATIONS, tests):
        logger.warning("traceability: %s", problem, type="rlverify", subtype="traceability")


def _fingerprint(root: Path) -> str:
    """Changes whenever a Python file of the package or the tests changes."""
    digest = hashlib.sha256()
    for folder in ("rlverify", "tests"):
        for path in sorted((root / folder).rglob("*.py")):
            stat = path.stat()
            digest.update(f"{path}:{stat.st_mtime_ns}:{stat.st_size}".encode())
    return digest.hexdigest()


def outdated_by_code(
    app: Sphinx, env: BuildEnvironment, _added: set[str], _changed: set[str], _removed: set[str]
) -> list[str]:
    """Sphinx does not notice that a docstring changed: reread every page that autodoc fills when
    the code or the tests changed since the last build."""
    fingerprint = _fingerprint(_repository(app))
    previous = env.__dict__.get("rlverify_fingerprint")
    env.__dict__["rlverify_fingerprint"] = fingerprint
    if previous == fingerprint:
        return []
    return [name for name in env.found_docs if name.startswith(("api/", "equations/"))]


def link_to_test(
    _name: str,
    rawtext: str,
    text: str,
    _lineno: int,
    _inliner: Inliner,
    _options: dict[str, object] | None = None,
    _content: list[str] | None = None,
) -> tuple[list[nodes.Node], list[nodes.system_message]]:
    """``:test:`tests/equations/test_x.py::test_y``` (or ``title <nodeid>``): a link to where the
    test is shown, on the page of the equation it verifies."""
    from rlverify_docs.pages import label

    match = _TITLED.match(text)
    title, nodeid = (match.group(1), match.group(2)) if match else (None, text)
    nodeid = nodeid.strip()
    shown: nodes.Node = (
        nodes.inline(title, title) if title else nodes.literal(nodeid, nodeid.split("::")[-1])
    )
    reference = addnodes.pending_xref(
        rawtext,
        shown,
        refdomain="std",
        reftype="ref",
        reftarget=label("test", nodeid),
        refexplicit=True,
        refwarn=True,
    )
    return [reference], []


class OptionalTocTree(TocTree):
    """A ``toctree`` that leaves out the entries whose document does not exist (yet), so that a
    page another engineer writes joins the tree the moment it exists, and the build passes before."""

    def run(self) -> list[nodes.Node]:
        here = PurePosixPath(self.env.docname).parent
        kept = []
        for line in self.content:
            entry = line.strip()
            match = _TITLED.match(entry)
            target = match.group(2) if match else entry
            if not entry or "://" in target or entry == "self":
                kept.append(line)
                continue
            docname = str(
                PurePosixPath(target.lstrip("/")) if target.startswith("/") else here / target
            )
            if docname.startswith("./"):
                docname = docname[2:]
            if docname in self.env.found_docs:
                kept.append(line)
        self.content = StringList(kept, items=[("<rlverify-toctree>", i) for i in range(len(kept))])
        return super().run()


def setup(app: Sphinx) -> ExtensionMetadata:
    from rlverify_docs import api, docstrings, mathml

    app.connect("builder-inited", write_pages)
    app.connect("env-get-outdated", outdated_by_code)
    app.add_role("test", link_to_test)
    app.add_directive("rlverify-toctree", OptionalTocTree)
    api.setup(app)
    docstrings.setup(app)
    mathml.setup(app)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
