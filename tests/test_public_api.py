"""One public name per thing: each public module's ``__all__`` names what it defines, or what a
module below it defines (a package's flat face over its own topic modules), never what a sibling
public module already exports. A re-export shim under a second name fails here."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

_DOCS_API = Path(__file__).parents[1] / "docs" / "_ext" / "rlverify_docs" / "api.py"

_REMOVED = ("rlverify.equations", "rlverify.testing.bugs", "rlverify.testing.torch_networks")
"""Modules that re-exported another public module's names, removed in 0.x (see CHANGELOG.md)."""


def _listed_modules() -> list[str]:
    """``PUBLIC_MODULES`` of the docs' API reference, read from its source (no Sphinx needed): the
    list the docs build holds to "every public symbol is documented"."""
    tree = ast.parse(_DOCS_API.read_text(encoding="utf-8"))
    for node in tree.body:
        if (
            isinstance(node, ast.Assign)
            and isinstance(node.targets[0], ast.Name)
            and node.targets[0].id == "PUBLIC_MODULES"
        ):
            return list(ast.literal_eval(node.value))
    raise AssertionError(f"no PUBLIC_MODULES in {_DOCS_API}")


def _public_modules() -> dict[str, ModuleType]:
    """The listed modules and every module a public ``__all__`` names."""
    found: dict[str, ModuleType] = {}
    pending = _listed_modules()
    while pending:
        name = pending.pop(0)
        if name in found:
            continue
        found[name] = module = importlib.import_module(name)
        for member in module.__all__:
            value = getattr(module, member)
            if isinstance(value, ModuleType):
                pending.append(value.__name__)
    return found


def _related(one: str, other: str) -> bool:
    """Whether one module lies inside the other (or is it)."""
    return one == other or one.startswith(f"{other}.") or other.startswith(f"{one}.")


def _is_scalar(value: Any) -> bool:
    # Equal small scalars and strings may or may not be one object: identity says nothing about them.
    return isinstance(value, (str, bytes, int, float, bool, type(None)))


@pytest.mark.parametrize("name", _REMOVED)
def test_the_removed_shims_are_gone(name: str) -> None:
    """The old second names of the registry's records, bugs and torch networks do not import."""
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(name)


def test_every_public_all_names_existing_attributes_once() -> None:
    pytest.importorskip("torch")
    for name, module in _public_modules().items():
        exported = list(module.__all__)
        assert len(exported) == len(set(exported)), f"{name}.__all__ repeats a name"
        missing = [member for member in exported if not hasattr(module, member)]
        assert not missing, f"{name}.__all__ names what the module lacks: {missing}"


def test_no_object_has_two_unrelated_public_homes() -> None:
    """Two public modules may export one object only where one lies inside the other, as
    ``rlverify`` re-exports ``rlverify.registry.get_equation``; then the docs document it once, in
    the deeper module. Two siblings exporting it (a shim, or a module gathering another public
    module's names) give the reader two names for one thing."""
    pytest.importorskip("torch")
    homes: dict[int, list[str]] = {}
    objects: dict[int, Any] = {}
    for name, module in _public_modules().items():
        for member in module.__all__:
            value = getattr(module, member)
            if _is_scalar(value):
                continue
            objects[id(value)] = value
            homes.setdefault(id(value), []).append(f"{name}.{member}")
    clashes = []
    for key, spelled in sorted(homes.items(), key=lambda item: item[1]):
        modules = [full.rpartition(".")[0] for full in spelled]
        if isinstance(objects[key], ModuleType):
            # A submodule named in a package's __all__ must lie inside it.
            modules.append(objects[key].__name__)
        if any(not _related(a, b) for a in modules for b in modules):
            clashes.append(" and ".join(spelled))
    assert not clashes, "one object under unrelated public names:\n" + "\n".join(clashes)
