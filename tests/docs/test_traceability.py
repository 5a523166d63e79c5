"""Traceability between the equation registry, the docs pages and the tests.

The docs build writes one page per registered equation from the registry and from the tests marked
``@pytest.mark.verifies``; these tests check, without Sphinx, that every equation gets a complete page,
that every test a page names exists and runs, and that every equation test is linked to a known
equation. The later tests break a copy of the repository on purpose and watch the check catch it.
"""

from __future__ import annotations

import ast
import dataclasses
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from rlverify_docs import pages, trace
from rlverify_docs.tests_ast import ParsedTest, read_test_file, read_tests

from rlverify.registry import EQUATIONS, get_equation

ROOT = Path(__file__).resolve().parents[2]
EXT = ROOT / "docs" / "_ext"


@pytest.fixture(scope="module")
def repository_tests() -> tuple[ParsedTest, ...]:
    """The repository's tests as the check reads them: parsed once for the tests below that check
    the repository, or a copy of it whose test files they leave as they are (the copy's are these
    files, so reading them again would give the same tests)."""
    return tuple(read_tests(ROOT))


@pytest.mark.slow
def test_every_equation_page_and_test_are_linked(repository_tests: tuple[ParsedTest, ...]) -> None:
    """Every registered equation has a page with both implementations, a property test and a
    cross-check; every test a page names runs; every equation test names a known equation."""
    problems = trace.find_problems(trace.Repository(ROOT), tests=repository_tests)
    assert not problems, "\n".join(problems)


def test_the_check_runs_without_sphinx() -> None:
    """The traceability check imports neither Sphinx nor docutils, so the fast tier needs neither."""
    code = (
        f"import sys; sys.path.insert(0, {str(EXT)!r}); import rlverify_docs.trace; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'sphinx', 'docutils', 'torch'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# --- a copy of the repository to break ------------------------------------------------------


def _copy(tmp_path: Path) -> trace.Repository:
    """The parts of the repository the check reads: the tests, the hand-written docs pages and the
    implementation packages (their ``__all__``)."""
    caches = shutil.ignore_patterns("__pycache__", ".hypothesis")
    shutil.copytree(ROOT / "tests", tmp_path / "tests", ignore=caches)
    # The docs without what the build writes (the equation pages, the HTML) and the extension.
    generated = shutil.ignore_patterns("__pycache__", "_build", "_ext", pages.EQUATIONS_DIR)
    shutil.copytree(ROOT / "docs", tmp_path / "docs", ignore=generated)
    for package in ("reference", "torch"):
        shutil.copytree(ROOT / "rlverify" / package, tmp_path / "rlverify" / package, ignore=caches)
    return trace.Repository(tmp_path)


def _unlink(path: Path, qualname: str) -> None:
    """Delete the ``verifies`` decorators of the function ``qualname`` in ``path``."""
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    doomed: set[int] = set()
    for node in ast.walk(ast.parse("".join(lines))):
        if isinstance(node, ast.FunctionDef) and node.name == qualname.split(".")[-1]:
            for decorator in node.decorator_list:
                if "verifies" in ast.unparse(decorator):
                    end = decorator.end_lineno or decorator.lineno
                    doomed.update(range(decorator.lineno - 1, end))
    assert doomed, f"{qualname} has no verifies decorator in {path}"
    path.write_text("".join(line for i, line in enumerate(lines) if i not in doomed), "utf-8")


def _decorated_test(repo: trace.Repository, name: str) -> str:
    """A test of ``tests/equations/test_<name>.py`` linked by a decorator (not by ``pytestmark``)."""
    path = repo.root / "tests" / "equations" / f"test_{name}.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in tree.body:
        if (
            isinstance(node, ast.FunctionDef)
            and node.name.startswith("test")
            and any("verifies" in ast.unparse(d) for d in node.decorator_list)
        ):
            return node.name
    pytest.skip(f"no test in {path.name} is linked by a decorator")


def _write(repo: trace.Repository, relative: str, source: str) -> None:
    path = repo.root / relative
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(source), encoding="utf-8")


@pytest.mark.slow
def test_a_test_whose_link_is_removed_is_caught(tmp_path: Path) -> None:
    """Removing the ``verifies`` marker of one equation test makes the check name that test."""
    repo = _copy(tmp_path)
    name = _decorated_test(repo, "dqn_td_target")
    _unlink(repo.root / "tests" / "equations" / "test_dqn_td_target.py", name)
    problems = trace.find_problems(repo)
    nodeid = f"tests/equations/test_dqn_td_target.py::{name}"
    assert f"{nodeid} is linked to no equation: mark it " in "\n".join(problems)


@pytest.mark.slow
def test_an_equation_whose_links_are_all_removed_is_caught(tmp_path: Path) -> None:
    """An equation without a linked property test or cross-check is reported, by name."""
    repo = _copy(tmp_path)
    path = repo.root / "tests" / "equations" / "test_dqn_loss.py"
    for test in read_test_file(path, repo.root):
        if "dqn_loss" in test.verifies:
            _unlink(path, test.qualname)
    problems = "\n".join(trace.find_problems(repo))
    assert "equation 'dqn_loss' has no property test" in problems
    assert "no test marked verifies('dqn_loss') runs its cross-check" in problems


@pytest.mark.slow
def test_a_link_to_an_unknown_equation_is_caught(tmp_path: Path) -> None:
    """A test that names an equation the registry does not have is reported, with the name."""
    repo = _copy(tmp_path)
    _write(
        repo,
        "tests/testing/test_typo.py",
        '''
        import pytest

        @pytest.mark.verifies("dqn_td_targt")
        def test_something() -> None:
            """A property."""
        ''',
    )
    problems = "\n".join(trace.find_problems(repo))
    assert "test_typo.py::test_something verifies unknown equation(s) 'dqn_td_targt'" in problems


@pytest.mark.slow
def test_links_that_cannot_be_read_or_do_not_run_are_caught(tmp_path: Path) -> None:
    """A marker whose names need running code, a marked helper pytest never collects, and a marked
    test without a docstring are each reported."""
    repo = _copy(tmp_path)
    _write(
        repo,
        "tests/testing/test_odd.py",
        '''
        import pytest

        def names() -> list[str]:
            return ["dqn_loss"]

        @pytest.mark.verifies(*names())
        def test_computed() -> None:
            """A property."""

        @pytest.mark.verifies("dqn_loss")
        def check_helper() -> None:
            """A property."""

        @pytest.mark.verifies("dqn_loss")
        def test_silent() -> None:
            pass
        ''',
    )
    problems = "\n".join(trace.find_problems(repo))
    assert "test_odd.py::test_computed: cannot read the equation names" in problems
    assert "test_odd.py::check_helper carries @pytest.mark.verifies but pytest does not" in problems
    assert "test_odd.py::test_silent verifies dqn_loss but has no docstring" in problems


@pytest.mark.slow
def test_a_registered_equation_without_a_page_is_caught(
    tmp_path: Path, repository_tests: tuple[ParsedTest, ...]
) -> None:
    """If the plan leaves an equation out, or the equation pages drop out of the toctree, the check
    says so."""
    repo = _copy(tmp_path)
    tests = list(repository_tests)
    planned = pages.plan(EQUATIONS, tests, pages.read_facts(ROOT))
    missing = [p for p in planned if p.equation != "soft_update"]
    assert "equation 'soft_update' is registered but has no page" in "\n".join(
        trace.page_problems(EQUATIONS, missing, repo)
    )
    index = repo.docs / "index.md"
    index.write_text(index.read_text(encoding="utf-8").replace("equations/index", ""), "utf-8")
    problems = trace.find_problems(repo, tests=repository_tests)
    assert "the equation pages would not be reachable" in "\n".join(problems)


@pytest.mark.slow
def test_a_new_equation_without_tests_or_implementations_is_caught(
    tmp_path: Path, repository_tests: tuple[ParsedTest, ...]
) -> None:
    """A record added to the registry gets a page at once, and the check asks for its
    implementations and its tests."""
    repo = _copy(tmp_path)
    extra = dataclasses.replace(get_equation("dqn_td_target"), name="n_step_target")
    problems = "\n".join(trace.find_problems(repo, (*EQUATIONS, extra), repository_tests))
    assert "rlverify.reference does not export n_step_target" in problems
    assert "rlverify.torch does not export n_step_target" in problems
    assert "equation 'n_step_target' has no property test" in problems


@pytest.mark.slow
def test_a_hand_written_page_naming_a_missing_test_is_caught(
    tmp_path: Path, repository_tests: tuple[ParsedTest, ...]
) -> None:
    """A ``{test}`` link on a hand-written page must name a test that exists and verifies an
    equation."""
    repo = _copy(tmp_path)
    (repo.docs / "extra.md").write_text(
        "See {test}`the proof <tests/equations/test_dqn_td_target.py::test_no_such_test>`.\n",
        encoding="utf-8",
    )
    problems = "\n".join(trace.find_problems(repo, tests=repository_tests))
    assert (
        "docs/extra.md names the test tests/equations/test_dqn_td_target.py::test_no_such_test"
        in (problems)
    )


# --- how markers are read -------------------------------------------------------------------


def test_every_way_of_writing_the_marker_is_read(tmp_path: Path) -> None:
    """Literals, module constants, marker aliases, ``pytestmark``, class decorators and several
    names at once all link a test to its equations."""
    path = tmp_path / "tests" / "test_ways.py"
    path.parent.mkdir()
    path.write_text(
        textwrap.dedent(
            '''
            import pytest
            from pytest import mark

            NAME = "dqn_loss"
            BOTH = ("dqn_td_target", NAME)
            verifies = pytest.mark.verifies(NAME)
            pytestmark = [pytest.mark.slow]

            @pytest.mark.verifies("soft_update")
            def test_literal() -> None:
                """Literal."""

            @verifies
            def test_alias() -> None:
                """Alias."""

            @mark.verifies(*BOTH)
            def test_several() -> None:
                """Several."""

            @pytest.mark.verifies("hard_update")
            class TestGroup:
                pytestmark = pytest.mark.verifies("soft_update")

                def test_method(self) -> None:
                    """Method."""

            def test_plain() -> None:
                """Not linked."""

            def helper() -> None:
                pass
            '''
        ),
        encoding="utf-8",
    )
    found = {t.qualname: t for t in read_test_file(path, tmp_path)}
    assert found["test_literal"].verifies == ("soft_update",)
    assert found["test_alias"].verifies == ("dqn_loss",)
    assert found["test_several"].verifies == ("dqn_td_target", "dqn_loss")
    assert found["TestGroup.test_method"].verifies == ("hard_update", "soft_update")
    assert found["TestGroup.test_method"].nodeid == "tests/test_ways.py::TestGroup::test_method"
    assert found["test_plain"].verifies == ()
    assert "helper" not in found
    assert all(t.collected for t in found.values())


def test_docstring_gives_the_statement_and_the_derivation(tmp_path: Path) -> None:
    """The first paragraph states the property (joined into one line); the rest derives it."""
    path = tmp_path / "test_doc.py"
    path.write_text(
        textwrap.dedent(
            '''
            def test_x() -> None:
                """A transition that did not terminate
                bootstraps.

                Only terminated enters the formula.

                Truncation keeps the bootstrap term.
                """
            '''
        ),
        encoding="utf-8",
    )
    (test,) = read_test_file(path, tmp_path)
    assert test.statement == "A transition that did not terminate bootstraps."
    assert test.derivation == [
        "Only terminated enters the formula.",
        "Truncation keeps the bootstrap term.",
    ]


# --- what a page shows ----------------------------------------------------------------------


def test_a_page_shows_both_formulas_the_erratum_symbols_code_and_tests() -> None:
    """The page of the DQN loss shows the formula as implemented and as printed, the misplaced
    square, the symbol table, both implementations and every linked test by ``:pyobject:``."""
    tests = read_tests(ROOT)
    equation = get_equation("dqn_loss")
    page = pages.render_equation(equation, tests, pages.read_facts(ROOT), primary=set())
    text = page.text
    assert equation.formula in text
    assert equation.handout_formula is not None and equation.handout_formula in text
    assert "misplaced parenthesis" in text
    for symbol in equation.symbols:
        assert f"``{symbol.argument}``" in text
    assert ".. autofunction:: rlverify.reference.dqn_loss" in text
    assert ".. autofunction:: rlverify.torch.dqn_loss" in text
    linked = [t for t in tests if "dqn_loss" in t.verifies]
    assert linked
    for test in linked:
        assert f":pyobject: {test.qualname}" in text
    assert ":lines:" not in text
    assert equation.tolerance.why.split()[0] in text


def test_text_from_docstrings_reads_as_written() -> None:
    """Registry and docstring text is escaped: ``|r|`` is no substitution, ``x_`` no link, ``*`` no
    emphasis unless it wraps a word; literals and emphasis survive."""
    assert pages.escape("|r| + |max Q|") == r"\|r\| \+ \|max Q\|"
    assert pages.escape("a_ b") == r"a\_ b"
    assert pages.escape("2 * 3") == r"2 \* 3"
    assert pages.escape("the ``terminated`` flag") == r"the \ ``terminated``\  flag"
    assert pages.escape("the *online* net") == r"the \ *online*\  net"
