"""``rlverify check MODULE:ATTR --equation NAME``: the conformance kit from the shell.

``MODULE`` is a dotted module name (importable from the current directory) or the path of a ``.py``
file; ``ATTR`` names the function in it (``Class.method`` works too). Everything a user can get wrong
here (the target, the equation's name) raises :class:`~rlverify.errors.ConfigError`, which the command
line prints as one line.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rlverify.errors import ConfigError

__all__ = ["check_command", "load_target"]


def _import_file(path: Path) -> Any:
    if not path.is_file():
        raise ConfigError(f"no such file: {path}")
    name = f"_rlverify_check_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"cannot import {path}: not a Python source file")
    module = importlib.util.module_from_spec(spec)
    # As `python file.py` would: the file's folder is importable, so its sibling modules are too.
    folder = str(path.resolve().parent)
    if folder not in sys.path:
        sys.path.insert(0, folder)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        del sys.modules[name]
        raise ConfigError(f"importing {path} failed: {type(error).__name__}: {error}") from None
    return module


def _import_module(name: str) -> Any:
    # As `python -m` would: modules in the current directory are importable.
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as error:
        if error.name is not None and name.startswith(error.name):
            raise ConfigError(
                f"no module named {name!r} (give a dotted module importable from here, or a "
                f"path to a .py file)"
            ) from None
        raise ConfigError(f"importing {name} failed: {error}") from None
    except Exception as error:
        raise ConfigError(f"importing {name} failed: {type(error).__name__}: {error}") from None


def load_target(target: str) -> Callable[..., Any]:
    """The function that ``MODULE:ATTR`` names."""
    module_name, colon, attribute = target.rpartition(":")
    if not colon or not module_name or not attribute:
        raise ConfigError(f"expected MODULE:ATTR (e.g. my_dqn.py:td_target), got {target!r}")
    is_path = module_name.endswith(".py") or "/" in module_name or os.sep in module_name
    module = _import_file(Path(module_name)) if is_path else _import_module(module_name)
    value: Any = module
    for part in attribute.split("."):
        if not hasattr(value, part):
            public = sorted(
                n for n, v in vars(module).items() if callable(v) and not n.startswith("_")
            )
            hint = f"; its functions: {', '.join(public)}" if public else ""
            raise ConfigError(f"{module_name} has no attribute {attribute!r}{hint}")
        value = getattr(value, part)
    if not callable(value):
        raise ConfigError(f"{target} is a {type(value).__name__}, not a function")
    result: Callable[..., Any] = value
    return result


def check_command(target: str, *, equation: str, backend: str, examples: int) -> int:
    """Check ``target`` against ``equation``, print the report, return 0 (agrees) or 1 (mismatch)."""
    from rlverify.equations import get_equation
    from rlverify.testing import EquationMismatch, check_equation

    try:
        get_equation(equation)
    except KeyError as error:
        raise ConfigError(error.args[0]) from None
    if backend not in ("torch", "numpy"):
        raise ConfigError(f"backend must be 'torch' or 'numpy', got {backend!r}")
    implementation = load_target(target)
    print(
        f"Checking {target} against {equation} ({backend}), up to {examples} examples per dtype.\n"
    )
    try:
        report = check_equation(
            equation,
            implementation,
            backend=backend,  # type: ignore[arg-type]
            max_examples=examples,
        )
    except EquationMismatch as mismatch:
        print(mismatch.report())
        print("\nFAIL")
        return 1
    print(report)
    print("\nPASS")
    return 0
