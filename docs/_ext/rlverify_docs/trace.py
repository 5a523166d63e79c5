"""Traceability between the registry, the pages and the tests, checked without Sphinx.

A problem is reported when

- a registered equation gets no page, or a page that lacks a part (an implementation, a property, the
  cross-check);
- a page names a test that pytest would not run: a property must be a collected test with a docstring;
- a hand-written page names a test (the ``test`` role) that does not exist or verifies no equation;
- a test is linked to no equation (an unmarked test in ``tests/equations/test_<name>.py``), to an
  unknown one, or through a marker whose names cannot be read from the source.

The docs build reports the same problems as warnings, and ``tests/docs/test_traceability.py`` fails on
them.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rlverify.registry import EQUATIONS, Equation
from rlverify_docs import pages
from rlverify_docs.tests_ast import ParsedTest, read_tests

TEST_ROLE = re.compile(r"(?:\{test\}|:test:)`(?:[^`<]*<)?([^`<>]+)>?`")
"""``{test}`nodeid``` or ``{test}`title <nodeid>``` in MyST, ``:test:`…``` in reStructuredText."""

HAND_WRITTEN_SUFFIXES = (".md", ".rst")


@dataclass(frozen=True)
class Repository:
    """Where the pieces live; the tests point this at a copy."""

    root: Path
    tests_dir: str = "tests"
    docs_dir: str = "docs"

    @property
    def docs(self) -> Path:
        return self.root / self.docs_dir


def _literal_all(path: Path) -> set[str]:
    """The names of a literal ``__all__`` in ``path``, read without importing it."""
    if not path.exists():
        return set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            try:
                return {str(item) for item in ast.literal_eval(node.value)}
            except ValueError:  # computed from the topic modules: see _exported
                return set()
    return set()


def _exported(init: Path) -> set[str]:
    """The names a package exports, read from its ``__init__.py`` without importing it: a literal
    ``__all__``, and the ``__all__`` of every sibling module it star-imports (``from
    rlverify.torch.dqn import *``)."""
    if not init.exists():
        return set()
    names = _literal_all(init)
    for node in ast.parse(init.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.ImportFrom) and any(alias.name == "*" for alias in node.names):
            module = (node.module or "").rpartition(".")[2]
            names |= _literal_all(init.parent / f"{module}.py")
    return names


def _defined(path: Path, qualname: str, parsed: dict[Path, list[ast.stmt]]) -> bool:
    """Whether ``qualname`` (``f`` or ``Class.f``) is a function defined in ``path``; ``parsed``
    keeps each file's statements, so that one call of the caller reads a test file once."""
    if not path.exists():
        return False
    if path not in parsed:
        parsed[path] = ast.parse(path.read_text(encoding="utf-8")).body
    body = parsed[path]
    *owners, name = qualname.split(".")
    for owner in owners:
        classes = [n for n in body if isinstance(n, ast.ClassDef) and n.name == owner]
        if not classes:
            return False
        body = classes[0].body
    return any(
        isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name == name for n in body
    )


def marker_problems(tests: Sequence[ParsedTest], known: Sequence[str], tests_dir: str) -> list[str]:
    """Problems with the links from tests to equations."""
    problems: list[str] = []
    names = set(known)
    for test in tests:
        unknown = [name for name in test.verifies if name not in names]
        if unknown:
            problems.append(
                f"{test.nodeid} verifies unknown equation(s) {', '.join(map(repr, unknown))}; "
                f"known: {', '.join(sorted(names))}"
            )
        problems.extend(
            f"{test.nodeid}: cannot read the equation names of the marker {source!r} from the "
            "source; write them as string literals or module-level string constants"
            for source in test.unreadable
        )
        if (test.verifies or test.unreadable) and not test.collected:
            problems.append(
                f"{test.nodeid} carries @pytest.mark.verifies but pytest does not collect it "
                "(name it test_*, in a test_*.py file, at module level or in a Test* class)"
            )
        if test.verifies and test.collected and not test.statement:
            problems.append(
                f"{test.nodeid} verifies {', '.join(test.verifies)} but has no docstring: its first "
                "line must state the property, the rest derive it from the formula"
            )
        stem = Path(test.path).stem
        in_equation_file = test.path.startswith(f"{tests_dir}/equations/") and (
            stem.removeprefix("test_") in names
        )
        if in_equation_file and test.collected and not test.verifies and not test.unreadable:
            problems.append(
                f"{test.nodeid} is linked to no equation: mark it "
                f'@pytest.mark.verifies("{stem.removeprefix("test_")}")'
            )
    return problems


def page_problems(
    equations: Sequence[Equation], planned: Sequence[pages.Page], repo: Repository
) -> list[str]:
    """Problems with the pages: a missing page or part, or a named test that pytest would not run."""
    problems: list[str] = []
    by_equation = {page.equation: page for page in planned if page.equation}
    torch_names = _exported(repo.root / "rlverify" / "torch" / "__init__.py")
    reference_names = _exported(repo.root / "rlverify" / "reference" / "__init__.py")
    for equation in equations:
        name = equation.name
        page = by_equation.get(name)
        if page is None:
            problems.append(f"equation {name!r} is registered but has no page")
            continue
        for module, exported in (("reference", reference_names), ("torch", torch_names)):
            if name not in exported:
                problems.append(
                    f"equation {name!r}: rlverify.{module} does not export {name}, so its page "
                    "cannot show that implementation"
                )
            if f".. autofunction:: rlverify.{module}.{name}" not in page.text:
                problems.append(f"the page of {name!r} does not show rlverify.{module}.{name}")
        groups = pages.group_tests(name, page.tests)
        if not groups.properties:
            problems.append(
                f"equation {name!r} has no property test: mark a test that states a property of "
                f'the formula with @pytest.mark.verifies("{name}")'
            )
        if not groups.cross_checks:
            problems.append(
                f"equation {name!r}: no test marked verifies({name!r}) runs its cross-check "
                "against the reference (assert_cross_check or cross_check)"
            )
        if not equation.symbols:
            problems.append(f"equation {name!r} names no symbols: its page has no symbol table")
    parsed: dict[Path, list[ast.stmt]] = {}
    for page in planned:
        for test in page.tests:
            if not _defined(repo.root / test.path, test.qualname, parsed):
                problems.append(f"{page.docname} names {test.nodeid}, which does not exist")
            elif not test.collected or not test.statement:
                problems.append(
                    f"{page.docname} names {test.nodeid}, which pytest does not run or which "
                    "states no property"
                )
    index = [p for p in repo.docs.glob("index.*") if p.suffix in HAND_WRITTEN_SUFFIXES]
    if not any(f"{pages.EQUATIONS_DIR}/index" in p.read_text(encoding="utf-8") for p in index):
        problems.append(
            f"no toctree of {repo.docs_dir}/index links {pages.EQUATIONS_DIR}/index: the equation "
            "pages would not be reachable"
        )
    return problems


def hand_written_pages(repo: Repository) -> list[Path]:
    """The docs pages that people write (not generated, not built)."""
    generated = repo.docs / pages.EQUATIONS_DIR
    found = []
    for path in sorted(repo.docs.rglob("*")):
        if path.suffix not in HAND_WRITTEN_SUFFIXES or not path.is_file():
            continue
        relative = path.relative_to(repo.docs)
        if relative.parts[0].startswith("_") or path.is_relative_to(generated):
            continue
        found.append(path)
    return found


def role_problems(tests: Sequence[ParsedTest], known: Sequence[str], repo: Repository) -> list[str]:
    """Problems with the tests that hand-written pages name through the ``test`` role."""
    by_id = {test.nodeid: test for test in tests}
    problems = []
    for path in hand_written_pages(repo):
        for match in TEST_ROLE.finditer(path.read_text(encoding="utf-8")):
            nodeid = match.group(1).strip()
            where = path.relative_to(repo.root).as_posix()
            test = by_id.get(nodeid)
            if test is None:
                problems.append(f"{where} names the test {nodeid}, which does not exist")
            elif not any(name in known for name in test.verifies) or not test.collected:
                problems.append(f"{where} names the test {nodeid}, which verifies no equation")
    return problems


def find_problems(
    repo: Repository,
    equations: Sequence[Equation] = EQUATIONS,
    tests: Sequence[ParsedTest] | None = None,
) -> list[str]:
    """Every traceability problem of the repository; empty when all is linked."""
    found = read_tests(repo.root, repo.tests_dir) if tests is None else list(tests)
    known = [equation.name for equation in equations]
    planned = pages.plan(equations, found, pages.read_facts(repo.root))
    return [
        *marker_problems(found, known, repo.tests_dir),
        *page_problems(equations, planned, repo),
        *role_problems(found, known, repo),
    ]
