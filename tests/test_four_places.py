"""Adding an equation touches four places; everything else is derived from the registry.

The four parts of an equation are its NumPy reference function, its torch function, its registry
record and its test module ``tests/equations/test_<name>.py``. :func:`missing_parts` says which of
them a registered equation lacks, naming the part; the later tests register a fake equation, take
its parts away one at a time and watch the message name each, and show that the derived pieces (the
package exports, the docs page, the benchmark cases, ``rlverify verify``'s selection, the kit's
diagnosis) pick a registered equation up without being told.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import pkgutil
import re
import sys
import textwrap
import types
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import strategies as st

import rlverify.reference
import rlverify.registry
import rlverify.registry.equations
from rlverify.registry import (
    EQUATIONS,
    Benchmark,
    BugHypothesis,
    Case,
    Equation,
    Symbol,
    UlpTolerance,
)

ROOT = Path(__file__).resolve().parent.parent
EXT = ROOT / "docs" / "_ext"
if str(EXT) not in sys.path:
    sys.path.insert(0, str(EXT))

from rlverify_docs import pages  # noqa: E402 (the docs tooling, importable once EXT is on the path)
from rlverify_docs.tests_ast import read_tests  # noqa: E402

PARTS = ("the reference function", "the torch function", "the registry record", "the test module")


def _exports(package: Any, name: str) -> bool:
    return name in getattr(package, "__all__", ()) and callable(getattr(package, name, None))


def missing_parts(
    equations: Sequence[Equation],
    *,
    reference: Any,
    torch: Any | None,
    root: Path,
) -> list[str]:
    """For every equation, each of its four parts that is missing, by number and name."""
    tests = read_tests(root)
    problems = []
    for equation in equations:
        name = equation.name

        def missing(part: int, detail: str, name: str = name) -> None:
            problems.append(f"{name}: part {part} of 4, {PARTS[part - 1]}, is missing: {detail}")

        if not _exports(reference, name):
            missing(
                1,
                f"rlverify.reference exports no function {name} (define it in a topic module of "
                "rlverify/reference and list it in that module's __all__)",
            )
        if torch is not None and not _exports(torch, name):
            missing(
                2,
                f"rlverify.torch exports no function {name} (define it in a topic module of "
                "rlverify/torch and list it in that module's __all__)",
            )
        # Part 3, the record, checks itself when it is made (Equation.__post_init__).
        path = root / "tests" / "equations" / f"test_{name}.py"
        if not path.exists():
            missing(4, f"there is no {path.relative_to(root).as_posix()}")
            continue
        groups = pages.group_tests(name, tests)
        for kind, found in (
            ("cross-check against the reference (assert_cross_check)", groups.cross_checks),
            ("property test", groups.properties),
            ("bad-input test (pytest.raises)", groups.contracts),
        ):
            if not found:
                missing(4, f"{path.name} has no {kind} marked @pytest.mark.verifies({name!r})")
    return problems


def test_every_registered_equation_has_its_four_parts() -> None:
    """Every equation of the registry has a reference function, a torch function, a complete record
    and a test module with a cross-check, a property and a bad-input test."""
    torch = pytest.importorskip("rlverify.torch")
    assert missing_parts(EQUATIONS, reference=rlverify.reference, torch=torch, root=ROOT) == []


@pytest.mark.parametrize(
    "package", ["rlverify.reference", "rlverify.torch", "rlverify.registry.equations"]
)
def test_every_topic_module_is_gathered(package: str) -> None:
    """Each module of rlverify/reference, rlverify/torch and rlverify/registry/equations is one of
    its package's TOPICS, so what it defines is exported (or registered) without another edit."""
    if package == "rlverify.torch":
        pytest.importorskip("torch")
    module = importlib.import_module(package)
    assert module.__file__ is not None
    found = {
        info.name
        for info in pkgutil.iter_modules([str(Path(module.__file__).parent)])
        if not info.name.startswith("_")
    }
    gathered = {topic.__name__.rpartition(".")[2] for topic in module.TOPICS}
    assert found == gathered, f"{package}: modules not in TOPICS: {sorted(found - gathered)}"


def test_the_exports_are_the_registry() -> None:
    """rlverify.torch exports exactly the registered equations; rlverify.reference exports them
    and its networks (what the DDPG references take), nothing else."""
    torch = pytest.importorskip("rlverify.torch")
    names = {equation.name for equation in EQUATIONS}
    assert set(torch.__all__) == names
    networks = set(rlverify.reference.networks.__all__)
    assert set(rlverify.reference.__all__) == names | networks


# --- a fake equation, registered, its parts taken away one at a time ---------------------------


def _fake_cases() -> st.SearchStrategy[Case]:
    return st.fixed_dictionaries({"x": st.just(np.ones(2))})


FAKE = Equation(
    name="fake_equation",
    title="A fake equation",
    section=None,
    formula="y = 2x",
    symbols=(Symbol("x", "x", "input, [B]"),),
    citation="this test",
    cases=_fake_cases,
    positional=("x",),
    keyword=(),
    tolerance=UlpTolerance(0, lambda case: 1.0, "a doubling is exact."),
    bugs=(BugHypothesis("tripled", "triples", "double", lambda case: [3 * case["x"]]),),
    benchmark=Benchmark(lambda B: {"x": np.ones(B)}),
    oracle=lambda case: [2 * case["x"]],
)

FAKE_TESTS = '''
    import pytest

    from tests.helpers import assert_cross_check

    verifies = pytest.mark.verifies("fake_equation")


    @verifies
    def test_torch_matches_reference() -> None:
        """The torch implementation agrees with the reference."""
        assert_cross_check("fake_equation", "float64")


    @verifies
    def test_doubles() -> None:
        """y = 2x."""


    @verifies
    def test_rejects_bad_input() -> None:
        """Bad input is refused."""
        with pytest.raises(ValueError):
            pass
'''


def _implementations(*names: str) -> types.SimpleNamespace:
    def double(x: Any) -> Any:
        return 2 * x

    return types.SimpleNamespace(__all__=list(names), **dict.fromkeys(names, double))


def _repository(tmp_path: Path, tests: str | None = FAKE_TESTS) -> Path:
    folder = tmp_path / "tests" / "equations"
    folder.mkdir(parents=True)
    if tests is not None:
        (folder / "test_fake_equation.py").write_text(textwrap.dedent(tests), "utf-8")
    return tmp_path


def _problems(root: Path, reference: Any = None, torch: Any = None) -> list[str]:
    return missing_parts(
        [*EQUATIONS, FAKE],
        reference=reference or _implementations(*rlverify.reference.__all__, "fake_equation"),
        torch=torch or _implementations(*(e.name for e in EQUATIONS), "fake_equation"),
        root=root,
    )


def _fake_only(problems: list[str]) -> list[str]:
    return [p for p in problems if p.startswith("fake_equation:")]


def test_a_fake_equation_with_all_four_parts_is_complete(tmp_path: Path) -> None:
    """The fake equation, given all four parts, passes the check (the check can pass)."""
    assert _fake_only(_problems(_repository(tmp_path))) == []


def test_a_missing_reference_function_is_named(tmp_path: Path) -> None:
    problems = _fake_only(_problems(_repository(tmp_path), reference=_implementations("other")))
    assert problems == [
        "fake_equation: part 1 of 4, the reference function, is missing: rlverify.reference "
        "exports no function fake_equation (define it in a topic module of rlverify/reference and "
        "list it in that module's __all__)"
    ]


def test_a_missing_torch_function_is_named(tmp_path: Path) -> None:
    problems = _fake_only(_problems(_repository(tmp_path), torch=_implementations("other")))
    assert len(problems) == 1
    assert problems[0].startswith(
        "fake_equation: part 2 of 4, the torch function, is missing: rlverify.torch exports no "
        "function fake_equation"
    )


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"bugs": ()}, "names no bugs for the kit to diagnose (bugs)"),
        ({"benchmark": Benchmark(FAKE.benchmark.case, sizes=())}, "no benchmark sizes"),
        ({"citation": " "}, "has no citation"),
        ({"symbols": ()}, "has no symbols"),
        ({"tolerance": UlpTolerance(0, lambda case: 1.0, "")}, "gives no reason (why)"),
        ({"positional": ("x", "y")}, "no symbol names the argument(s) y"),
    ],
)
def test_an_incomplete_record_is_refused_naming_the_part(
    change: dict[str, Any], named: str
) -> None:
    """A record without one of its parts cannot even be made: the error names the part."""
    with pytest.raises(ValueError, match=r"^equation 'fake_equation': .*" + re.escape(named)):
        dataclasses.replace(FAKE, **change)


def test_a_missing_test_module_is_named(tmp_path: Path) -> None:
    problems = _fake_only(_problems(_repository(tmp_path, tests=None)))
    assert problems == [
        "fake_equation: part 4 of 4, the test module, is missing: there is no "
        "tests/equations/test_fake_equation.py"
    ]


@pytest.mark.parametrize(
    ("removed", "named"),
    [
        ("test_torch_matches_reference", "no cross-check against the reference"),
        ("test_doubles", "no property test"),
        ("test_rejects_bad_input", "no bad-input test"),
    ],
)
def test_a_test_module_without_a_kind_of_test_is_named(
    tmp_path: Path, removed: str, named: str
) -> None:
    """The test module must cross-check, state a property and refuse bad input."""
    kept = FAKE_TESTS.replace(f"def {removed}(", f"def helper_{removed}(")
    problems = _fake_only(_problems(_repository(tmp_path, tests=kept)))
    assert len(problems) == 1
    assert problems[0].startswith("fake_equation: part 4 of 4, the test module, is missing: ")
    assert named in problems[0]


def _benchmarks() -> Any:
    """benchmarks/test_equations.py, which is not a package's module."""
    spec = importlib.util.spec_from_file_location(
        "_rlverify_benchmarks", ROOT / "benchmarks" / "test_equations.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_rest_is_derived_from_the_registration(tmp_path: Path) -> None:
    """Registered, the fake equation gets a docs page, a row in the docs' table of bugs and
    benchmark cases, and the kit checks it and names its bug, without any other edit."""
    root = _repository(tmp_path)
    planned = pages.plan([*EQUATIONS, FAKE], read_tests(root), pages.read_facts(ROOT))
    assert "equations/fake_equation" in {page.docname for page in planned}
    (index,) = [page for page in planned if page.docname == "equations/index"]
    assert "     - ``fake_equation``\n     - ``tripled``" in index.text  # the table of bugs
    ids = [case.id for case in _benchmarks().benchmark_cases([*EQUATIONS, FAKE])]
    assert ids[-3:] == ["fake_equation-1", "fake_equation-64", "fake_equation-1024"]
    original = rlverify.registry._BY_NAME
    rlverify.registry._BY_NAME = {**original, FAKE.name: FAKE}
    try:
        from rlverify.testing import EquationMismatch, check_equation

        assert rlverify.registry.get_equation("fake_equation") is FAKE
        with pytest.raises(EquationMismatch) as caught:
            check_equation("fake_equation", lambda x: 3 * x, backend="numpy", max_examples=5)
        assert caught.value.bugs == ("tripled",)
    finally:
        rlverify.registry._BY_NAME = original
