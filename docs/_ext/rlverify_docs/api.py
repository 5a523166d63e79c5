"""The API reference, written from each public module's ``__all__``, and the check that the built docs
document every public symbol.

``.. rlverify-api:: rlverify.reference`` documents the module and every name it exports: a class,
function or value by autodoc; an equation's function by a link to its equation page (where both of its
implementations are documented); a name that only re-exports a deeper module's by a link there. After
reading, the build warns (an error under ``-W``) for every public symbol that no page documents with
a description.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import sys
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any, ClassVar

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx import addnodes
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import make_refnode, nested_parse_with_titles

from rlverify_docs import pages

if TYPE_CHECKING:
    from sphinx.application import Sphinx
    from sphinx.environment import BuildEnvironment

logger = logging.getLogger(__name__)

PUBLIC_MODULES = (
    "rlverify",
    "rlverify.errors",
    "rlverify.registry",
    "rlverify.registry.torch_networks",
    "rlverify.reference",
    "rlverify.torch",
    "rlverify.testing",
    "rlverify.agents",
)
"""The modules whose public symbols must be documented, with every module their ``__all__`` names;
one that does not exist yet is skipped."""

EQUATION_MODULES = ("rlverify.reference", "rlverify.torch")
"""Modules whose equation functions are documented on the equation pages."""

_LONG_VALUE = 80
"""Values whose ``repr`` is longer than this are documented without it."""


def import_public(name: str) -> ModuleType | None:
    """The module, or None when it does not exist (yet)."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as error:
        if error.name is not None and (name == error.name or name.startswith(f"{error.name}.")):
            return None
        raise


def public_names(module: ModuleType) -> list[str]:
    """``__all__``; without it, the names that the module's own source defines at top level and
    that do not start with an underscore."""
    exported = getattr(module, "__all__", None)
    if exported is not None:
        return [str(name) for name in exported]
    source = getattr(module, "__file__", None)
    if source is None or not source.endswith(".py"):
        return []
    tree = ast.parse(inspect.getsource(module))
    names: list[str] = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.append(node.name)
        elif isinstance(node, ast.Assign):
            names.extend(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.append(node.target.id)
    return [name for name in dict.fromkeys(names) if not name.startswith("_")]


def _equation_names() -> set[str]:
    from rlverify.registry import equation_names

    return set(equation_names())


@dataclass(frozen=True)
class PublicSymbol:
    module: str
    name: str
    value: Any

    @property
    def fullname(self) -> str:
        return f"{self.module}.{self.name}"


def public_modules() -> list[str]:
    """:data:`PUBLIC_MODULES` that exist, and every module that a public ``__all__`` names."""
    found: list[str] = []
    pending = list(PUBLIC_MODULES)
    while pending:
        name = pending.pop(0)
        module = import_public(name)
        if module is None or name in found:
            continue
        found.append(name)
        for member in public_names(module):
            value = getattr(module, member, None)
            if isinstance(value, ModuleType):
                pending.append(value.__name__)
    return found


def public_symbols() -> Iterator[PublicSymbol]:
    for module_name in public_modules():
        module = import_public(module_name)
        assert module is not None
        for name in public_names(module):
            yield PublicSymbol(module_name, name, getattr(module, name))


def _reexport_of(symbol: PublicSymbol) -> str | None:
    """The full name of the same object where it is documented, if this is a re-export of a deeper
    public module's name, following re-exports of re-exports to the end. A public module re-exports
    only from below itself (``tests/test_public_api.py`` holds every ``__all__`` to that), so each
    object has one page."""
    first = _reexport_once(symbol)
    target = first
    while target is not None:
        module, _, name = target.rpartition(".")
        deeper = _reexport_once(PublicSymbol(module, name, symbol.value))
        if deeper is None:
            return target
        target = deeper
    return first


def _reexport_once(symbol: PublicSymbol) -> str | None:
    if isinstance(symbol.value, (str, bytes, int, float, bool, type(None))):
        return None  # equal scalars may or may not be the same object: say nothing
    for other in public_modules():
        if not other.startswith(f"{symbol.module}."):
            continue
        module = import_public(other)
        if module is None or symbol.name not in public_names(module):
            continue
        if getattr(module, symbol.name) is symbol.value:
            return f"{other}.{symbol.name}"
    return None


def _attribute_doc(symbol: PublicSymbol) -> list[str]:
    """The docstring of a value that a package re-exports from the submodule that assigns it (autodoc
    looks for it in the package's own source only)."""
    from sphinx.errors import PycodeError
    from sphinx.pycode import ModuleAnalyzer

    for name in sorted(sys.modules):
        if not name.startswith(f"{symbol.module}."):
            continue
        if getattr(sys.modules[name], symbol.name, None) is not symbol.value:
            continue
        try:
            docs = ModuleAnalyzer.for_module(name).find_attr_docs()
        except PycodeError:  # no source to read
            continue
        found = docs.get(("", symbol.name))
        if found:
            return [str(line) for line in found]
    return []


def _role(value: Any) -> str:
    if isinstance(value, ModuleType):
        return "mod"
    if typing.get_origin(value) is not None:
        return "data"  # a type alias such as dict[str, Any]: callable, but not a function
    if isinstance(value, type):
        return "exc" if issubclass(value, BaseException) else "class"
    if callable(value):
        return "func"
    return "data"


def _inherited_option(cls: type, exported: list[type]) -> list[str]:
    """``:inherited-members:`` for a class that inherits from a base the page does not document.

    DQN and DDPG get ``learn``, ``predict``, ``save`` and the rest from a private base class; they are
    documented on each class, and members from bases outside rlverify (``ABC``, ``Generic``) are not.
    """
    ours = [b for b in cls.__mro__[1:] if b.__module__.split(".")[0] == "rlverify"]
    if not any(base not in exported for base in ours):
        return []
    foreign = sorted({b.__name__ for b in cls.__mro__[1:] if b not in ours})
    return [f"   :inherited-members: {', '.join(foreign)}"]


def api_lines(module_name: str, exclude: frozenset[str] = frozenset()) -> list[str]:
    """The reStructuredText that documents ``module_name``, less the names in ``exclude`` (which the
    page documents by hand)."""
    module = import_public(module_name)
    if module is None:
        return [
            ".. note::",
            "",
            f"   ``{module_name}`` does not exist yet; its reference appears here when it does.",
            "",
        ]
    lines = [f".. automodule:: {module_name}", ""]
    equations = _equation_names() if module_name in EQUATION_MODULES else set()
    symbols = [
        PublicSymbol(module_name, n, getattr(module, n))
        for n in public_names(module)
        if n not in exclude
    ]
    linked = [s for s in symbols if s.name in equations]
    reexports = [(s, _reexport_of(s)) for s in symbols if s.name not in equations]
    if linked:
        lines += [
            ".. list-table:: The equations, each documented on its page",
            "   :header-rows: 1",
            "   :widths: 40 60",
            "",
            "   * - Function",
            "     - Equation",
        ]
        from rlverify.registry import get_equation

        for symbol in linked:
            title = pages.escape(get_equation(symbol.name).title)
            lines += [
                f"   * - :func:`~{symbol.fullname}`",
                f"     - :ref:`{title} <{pages.equation_label(symbol.name)}>`",
            ]
        lines += [""]
    again = [(s, target) for s, target in reexports if target is not None]
    if again:
        lines += ["Re-exported here for convenience:", ""]
        lines += [f"- :{_role(s.value)}:`{s.name} <{target}>`" for s, target in again]
        lines += [""]
    for symbol, target in reexports:
        if target is not None:
            continue
        kind = _role(symbol.value)
        if kind == "mod":
            lines += [f"- submodule :mod:`{symbol.value.__name__}`", ""]
        elif kind == "exc":
            lines += [f".. autoexception:: {symbol.fullname}", "   :show-inheritance:", ""]
        elif kind == "class":
            lines += [f".. autoclass:: {symbol.fullname}", "   :members:", "   :undoc-members:"]
            lines += _inherited_option(
                symbol.value, exported=[s.value for s in symbols if isinstance(s.value, type)]
            )
            lines += [""]
        elif kind == "func":
            lines += [f".. autofunction:: {symbol.fullname}", ""]
        else:
            lines += [f".. autodata:: {symbol.fullname}"]
            if len(repr(symbol.value)) > _LONG_VALUE:
                lines += ["   :no-value:"]
            lines += [""]
    return lines


class PublicApi(SphinxDirective):
    """``.. rlverify-api:: module``: the module's docstring and every name it exports."""

    required_arguments = 1
    has_content = False
    option_spec: ClassVar[dict[str, Callable[[str], Any]]] = {"exclude": directives.unchanged}

    def run(self) -> list[nodes.Node]:
        exclude = frozenset(self.options.get("exclude", "").replace(",", " ").split())
        content = StringList()
        for line in api_lines(self.arguments[0], exclude):
            content.append(line, "<rlverify-api>")
        container = nodes.Element()
        container.document = self.state.document
        nested_parse_with_titles(self.state, content, container)
        return list(container.children)


# --- the completeness check -----------------------------------------------------------------


def _per_document(env: BuildEnvironment, key: str) -> dict[str, dict[str, bool]]:
    found: dict[str, dict[str, bool]] = env.__dict__.setdefault(key, {})
    return found


def _documented(env: BuildEnvironment) -> dict[str, dict[str, bool]]:
    """Per document, the Python objects it describes and whether each has a description."""
    return _per_document(env, "rlverify_documented")


def _docstrings(env: BuildEnvironment) -> dict[str, dict[str, bool]]:
    """Per document, the objects autodoc documented and whether their docstring had any text."""
    return _per_document(env, "rlverify_docstrings")


def _strategy_of(obj: Any) -> list[str]:
    """For the case strategy of an equation, a description from the registry."""
    from rlverify.registry import EQUATIONS

    for equation in EQUATIONS:
        if equation.cases is obj:
            return [
                f"The Hypothesis strategy of cases of :func:`~rlverify.reference.{equation.name}`: "
                f"a :data:`Case` of its arguments ({', '.join(equation.positional + equation.keyword)})"
                f". See :ref:`{pages.equation_label(equation.name)}` for its cross-check."
            ]
    return []


def fill_docstring(
    app: Sphinx, what: str, name: str, obj: Any, _options: Any, lines: list[str]
) -> None:
    """Supply a docstring where the object has none: a value re-exported by a package gets the
    docstring written where it is assigned; an equation's case strategy is described from the
    registry; otherwise ``rlverify_stand_in_docstrings`` may hold one, until the code has its own."""
    if any(line.strip() for line in lines):
        return
    found: list[str] = []
    if what == "data" and "." in name:
        module, attribute = name.rsplit(".", 1)
        found = _attribute_doc(PublicSymbol(module, attribute, obj))
    if not found and what == "function":
        found = _strategy_of(obj)
    if not found:
        stand_in: dict[str, str] = app.config.rlverify_stand_in_docstrings
        found = stand_in.get(name, "").splitlines()
    lines[:] = found


def record_docstring(
    app: Sphinx, _what: str, name: str, _obj: Any, _options: Any, lines: list[str]
) -> None:
    """Remember whether autodoc found a docstring: the type hints it adds are no description."""
    mine = _docstrings(app.env).setdefault(app.env.docname, {})
    mine[name] = mine.get(name, False) or any(line.strip() for line in lines)


def collect(app: Sphinx, doctree: nodes.document) -> None:
    env = app.env
    from_autodoc = _docstrings(env).get(env.docname, {})
    mine: dict[str, bool] = {}
    for desc in doctree.findall(addnodes.desc):
        if desc.get("domain") != "py":
            continue
        content = [c for c in desc.children if isinstance(c, addnodes.desc_content)]
        written = bool(content and content[0].astext().strip())
        for signature in desc.findall(addnodes.desc_signature):
            module, fullname = signature.get("module"), signature.get("fullname")
            if fullname:
                full = f"{module}.{fullname}" if module else str(fullname)
                described = from_autodoc.get(full, written)
                mine[full] = mine.get(full, False) or described
    _documented(env)[env.docname] = mine


def purge(_app: Sphinx, env: BuildEnvironment, docname: str) -> None:
    _documented(env).pop(docname, None)
    _docstrings(env).pop(docname, None)


def merge(_app: Sphinx, env: BuildEnvironment, docnames: set[str], other: BuildEnvironment) -> None:
    for per_document in (_documented, _docstrings):
        theirs = per_document(other)
        for docname in docnames:
            if docname in theirs:
                per_document(env)[docname] = theirs[docname]


def check(_app: Sphinx, env: BuildEnvironment) -> None:
    """Warn for every public symbol that no page documents with a description."""
    described: dict[str, bool] = {}
    for objects in _documented(env).values():
        for name, has_text in objects.items():
            described[name] = described.get(name, False) or has_text
    modules = set(env.domains.python_domain.modules)
    for symbol in public_symbols():
        if isinstance(symbol.value, ModuleType):
            if symbol.value.__name__ not in modules:
                logger.warning(
                    "public module %s (in %s.__all__) has no page in the API reference",
                    symbol.value.__name__,
                    symbol.module,
                    type="rlverify",
                    subtype="undocumented",
                )
            continue
        names = [symbol.fullname]
        target = _reexport_of(symbol)
        if target is not None:
            names.append(target)
        if not any(name in described for name in names):
            logger.warning(
                "public symbol %s is not documented: add it to the API reference (docs/api/)",
                symbol.fullname,
                type="rlverify",
                subtype="undocumented",
            )
        elif not any(described.get(name) for name in names):
            logger.warning(
                "public symbol %s is documented without a description: give it a docstring",
                symbol.fullname,
                type="rlverify",
                subtype="undocumented",
            )


# --- references to re-exported names ------------------------------------------------------


def _resolve_object(name: str) -> Any:
    """The object a dotted name stands for (a module, then attributes), or None."""
    parts = name.split(".")
    for split in range(len(parts), 0, -1):
        try:
            value: Any = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for attribute in parts[split:]:
            value = getattr(value, attribute, None)
            if value is None:
                return None
        return value
    return None


def resolve_reexport(
    app: Sphinx, env: BuildEnvironment, node: addnodes.pending_xref, contnode: nodes.TextElement
) -> nodes.Element | None:
    """Resolve a Python reference that autodoc or a docstring spells by another name of a
    documented object: the module that defines it (``rlverify.reference.networks.MLP`` for the
    documented ``rlverify.reference.MLP``), a re-export (``rlverify.EQUATIONS``), or the bare name of
    a type alias in an annotation (``Case``)."""
    if node.get("refdomain") != "py":
        return None
    target = str(node.get("reftarget", ""))
    if not target:
        return None
    module = node.get("py:module")
    scopes = [str(module)] if module else []
    owner = _resolve_object(f"{module}.{node.get('py:class')}") if node.get("py:class") else None
    if isinstance(owner, type):
        scopes += [base.__module__ for base in owner.__mro__]
    for spelled in (target, *(f"{scope}.{target}" for scope in scopes)):
        if isinstance(_resolve_object(spelled), typing.TypeVar):
            return contnode  # a type variable has no page: show its name, unlinked
    domain = env.domains.python_domain
    objects = domain.objects
    matches = [name for name in objects if name.endswith(f".{target}")]
    if len(matches) != 1 and target.startswith("rlverify."):
        wanted = _resolve_object(target)
        if wanted is not None and not isinstance(wanted, (str, bytes, int, float, bool)):
            matches = [
                name
                for name in objects
                if name.startswith("rlverify.") and _resolve_object(name) is wanted
            ]
    if len(matches) != 1:
        return None
    entry = objects[matches[0]]
    return make_refnode(
        app.builder, str(node["refdoc"]), entry.docname, entry.node_id, contnode, matches[0]
    )


def setup(app: Sphinx) -> None:
    app.add_directive("rlverify-api", PublicApi)
    app.connect("missing-reference", resolve_reexport)
    app.add_config_value("rlverify_stand_in_docstrings", {}, "env", types=frozenset({dict}))
    app.connect("autodoc-process-docstring", fill_docstring, priority=450)
    app.connect("autodoc-process-docstring", record_docstring, priority=900)
    app.connect("doctree-read", collect)
    app.connect("env-purge-doc", purge)
    app.connect("env-merge-info", merge)
    app.connect("env-check-consistency", check)
