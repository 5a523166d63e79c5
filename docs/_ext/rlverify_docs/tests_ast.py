"""Find the tests that check an equation by reading the test files, never by importing them.

A test is linked to an equation by ``@pytest.mark.verifies("<name>")`` (one or more names). The marker
may be written out at each test, bound once to a module-level name (``verifies =
pytest.mark.verifies(NAME)`` with ``NAME = "dqn_td_target"``), set for a whole module or class through
``pytestmark``, or put on a class. All of these are read here from the syntax tree.

The first paragraph of a test's docstring states the property; the paragraphs after it derive it.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

MARKER = "verifies"

CROSS_CHECK_CALLS = frozenset({"assert_cross_check", "cross_check"})
"""Calls that make a test the cross-check of its equation against the reference."""


@dataclass(frozen=True)
class ParsedTest:
    """One test function or method, as read from its file."""

    path: str
    """Relative to the repository root, with forward slashes."""
    qualname: str
    """``test_name``, or ``TestClass.test_name`` for a method; what ``:pyobject:`` takes."""
    lineno: int
    docstring: str | None
    verifies: tuple[str, ...]
    """The equation names of every ``verifies`` marker that applies, in order, without repeats."""
    unreadable: tuple[str, ...] = ()
    """Source of ``verifies`` markers whose names could not be read without running the file."""
    collected: bool = True
    """Whether pytest collects it (a ``test*`` function in a ``test_*.py`` file, at module level or
    in a ``Test*`` class without ``__init__``)."""
    runs_cross_check: bool = False
    checks_errors: bool = False
    """Whether it expects an exception (``pytest.raises``): a test of the contract on bad input."""

    @property
    def nodeid(self) -> str:
        return f"{self.path}::{self.qualname.replace('.', '::')}"

    @property
    def paragraphs(self) -> list[str]:
        """The docstring's paragraphs, each joined into one line."""
        if not self.docstring:
            return []
        blocks: list[list[str]] = [[]]
        for line in self.docstring.splitlines():
            if line.strip():
                blocks[-1].append(line.strip())
            elif blocks[-1]:
                blocks.append([])
        return [" ".join(block) for block in blocks if block]

    @property
    def statement(self) -> str:
        """The property the test states: the docstring's first paragraph."""
        paragraphs = self.paragraphs
        return paragraphs[0] if paragraphs else ""

    @property
    def derivation(self) -> list[str]:
        """Why the property follows from the formula: the docstring's other paragraphs."""
        return self.paragraphs[1:]


@dataclass
class _Scope:
    """What is known at module level: string constants and marker aliases."""

    strings: dict[str, tuple[str, ...]] = field(default_factory=dict)
    markers: dict[str, tuple[str, ...]] = field(default_factory=dict)
    unreadable_markers: dict[str, str] = field(default_factory=dict)


def _is_marker_call(node: ast.expr) -> bool:
    """``pytest.mark.verifies(...)`` or ``mark.verifies(...)``."""
    if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
        return False
    func = node.func
    if func.attr != MARKER:
        return False
    owner = func.value
    return (isinstance(owner, ast.Attribute) and owner.attr == "mark") or (
        isinstance(owner, ast.Name) and owner.id == "mark"
    )


def _strings(node: ast.expr, scope: _Scope) -> tuple[str, ...] | None:
    """The strings an expression stands for (a literal, a module constant, a tuple or list of them),
    or None when that cannot be known without running the code."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return (node.value,)
    if isinstance(node, ast.Name) and node.id in scope.strings:
        return scope.strings[node.id]
    if isinstance(node, (ast.Tuple, ast.List)):
        found: list[str] = []
        for element in node.elts:
            inner = _strings(element.value if isinstance(element, ast.Starred) else element, scope)
            if inner is None:
                return None
            found.extend(inner)
        return tuple(found)
    return None


def _marker_names(call: ast.Call, scope: _Scope) -> tuple[str, ...] | None:
    found: list[str] = []
    for argument in call.args:
        inner = _strings(argument.value if isinstance(argument, ast.Starred) else argument, scope)
        if inner is None:
            return None
        found.extend(inner)
    return tuple(found)


def _marks(node: ast.expr, scope: _Scope) -> tuple[list[str], list[str]]:
    """The equation names of the ``verifies`` markers in an expression (a decorator, or the value of
    ``pytestmark``), and the source of those that cannot be read."""
    names: list[str] = []
    unreadable: list[str] = []
    if isinstance(node, ast.Name):
        if node.id in scope.markers:
            names.extend(scope.markers[node.id])
        elif node.id in scope.unreadable_markers:
            unreadable.append(scope.unreadable_markers[node.id])
        elif MARKER in node.id:
            unreadable.append(node.id)
        return names, unreadable
    for inner in ast.walk(node):
        if isinstance(inner, ast.Name) and inner is not node and inner.id in scope.markers:
            names.extend(scope.markers[inner.id])
        elif isinstance(inner, ast.expr) and _is_marker_call(inner):
            assert isinstance(inner, ast.Call)
            read = _marker_names(inner, scope)
            if read is None:
                unreadable.append(ast.unparse(inner))
            else:
                names.extend(read)
    return names, unreadable


def _scope(module: ast.Module) -> _Scope:
    scope = _Scope()
    for statement in module.body:
        if isinstance(statement, ast.Assign) and len(statement.targets) == 1:
            target, value = statement.targets[0], statement.value
        elif isinstance(statement, ast.AnnAssign) and statement.value is not None:
            target, value = statement.target, statement.value
        else:
            continue
        if not isinstance(target, ast.Name) or target.id == "pytestmark":
            continue
        if _is_marker_call(value):
            assert isinstance(value, ast.Call)
            read = _marker_names(value, scope)
            if read is None:
                scope.unreadable_markers[target.id] = ast.unparse(value)
            else:
                scope.markers[target.id] = read
            continue
        strings = _strings(value, scope)
        if strings is not None:
            scope.strings[target.id] = strings
    return scope


def _pytestmark(body: list[ast.stmt], scope: _Scope) -> tuple[list[str], list[str]]:
    names: list[str] = []
    unreadable: list[str] = []
    for statement in body:
        if isinstance(statement, ast.Assign):
            targets = statement.targets
        elif isinstance(statement, ast.AnnAssign) and statement.value is not None:
            targets = [statement.target]
        else:
            continue
        if any(isinstance(t, ast.Name) and t.id == "pytestmark" for t in targets):
            assert statement.value is not None
            found, bad = _marks(statement.value, scope)
            names.extend(found)
            unreadable.extend(bad)
    return names, unreadable


def _calls(function: ast.FunctionDef | ast.AsyncFunctionDef) -> Iterator[str]:
    """The names of the functions and methods that a function's body calls."""
    for node in ast.walk(function):
        if isinstance(node, ast.Call):
            if isinstance(node.func, ast.Name):
                yield node.func.id
            elif isinstance(node.func, ast.Attribute):
                yield node.func.attr


def _expects_error(function: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any(
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "raises"
        and isinstance(node.func.value, ast.Name)
        and node.func.value.id == "pytest"
        for node in ast.walk(function)
    )


def is_test_file(path: Path) -> bool:
    """pytest's default ``python_files``: ``test_*.py`` and ``*_test.py``."""
    return path.suffix == ".py" and (path.name.startswith("test_") or path.stem.endswith("_test"))


def _dedupe(names: list[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(names))


def read_test_file(path: Path, root: Path) -> list[ParsedTest]:
    """Every function of a test file that is a test or carries a ``verifies`` marker."""
    module = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    relative = path.relative_to(root).as_posix()
    scope = _scope(module)
    module_names, module_unreadable = _pytestmark(module.body, scope)
    collectable_file = is_test_file(path)
    found: list[ParsedTest] = []

    def visit(
        function: ast.FunctionDef | ast.AsyncFunctionDef,
        qualname: str,
        inherited: list[str],
        inherited_unreadable: list[str],
        collectable_position: bool,
    ) -> None:
        names, unreadable = list(inherited), list(inherited_unreadable)
        for decorator in function.decorator_list:
            found_names, bad = _marks(decorator, scope)
            names.extend(found_names)
            unreadable.extend(bad)
        collected = collectable_file and collectable_position and function.name.startswith("test")
        if not (collected or names or unreadable):
            return
        calls = set(_calls(function))
        found.append(
            ParsedTest(
                path=relative,
                qualname=qualname,
                lineno=function.lineno,
                docstring=ast.get_docstring(function),
                verifies=_dedupe(names),
                unreadable=tuple(unreadable),
                collected=collected,
                runs_cross_check=bool(calls & CROSS_CHECK_CALLS),
                checks_errors=_expects_error(function),
            )
        )

    for statement in module.body:
        if isinstance(statement, (ast.FunctionDef, ast.AsyncFunctionDef)):
            visit(statement, statement.name, module_names, module_unreadable, True)
        elif isinstance(statement, ast.ClassDef):
            class_names, class_unreadable = list(module_names), list(module_unreadable)
            for decorator in statement.decorator_list:
                found_names, bad = _marks(decorator, scope)
                class_names.extend(found_names)
                class_unreadable.extend(bad)
            found_names, bad = _pytestmark(statement.body, scope)
            class_names.extend(found_names)
            class_unreadable.extend(bad)
            has_init = any(
                isinstance(s, ast.FunctionDef) and s.name == "__init__" for s in statement.body
            )
            test_class = statement.name.startswith("Test") and not has_init
            for member in statement.body:
                if isinstance(member, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    visit(
                        member,
                        f"{statement.name}.{member.name}",
                        class_names,
                        class_unreadable,
                        test_class,
                    )
    return found


def read_tests(root: Path, tests_dir: str = "tests") -> list[ParsedTest]:
    """Every test (and every function with a ``verifies`` marker) under ``root/tests_dir``, in file
    order, files sorted by path."""
    base = root / tests_dir
    found: list[ParsedTest] = []
    for path in sorted(base.rglob("*.py")):
        if any(part.startswith(".") or part == "__pycache__" for part in path.parts):
            continue
        found.extend(read_test_file(path, root))
    return found
