"""``rlverify check MODULE:ATTR --equation NAME``: the conformance kit from the shell.

``MODULE`` is a dotted module name (importable from the current directory) or the path of a ``.py``
file; ``ATTR`` names the function in it (``Class.method`` works too). Everything a user can get wrong
here (the target, the equation's name) raises :class:`~rlverify.errors.ConfigError`, which the command
line prints as one line.
"""

from __future__ import annotations

import importlib
import importlib.util
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rlverify.errors import ConfigError

if TYPE_CHECKING:
    from rlverify.testing import EquationMismatch, UpdateMismatch

__all__ = ["DEADLINE", "PROGRESS_EVERY", "TIME_LIMIT", "check_command", "load_target"]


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


DEADLINE = 10.0
"""Seconds one call of the function may take (``--deadline``)."""

TIME_LIMIT = 600.0
"""Seconds the whole check may take, the import included (``--time-limit``)."""

PROGRESS_EVERY = 15.0
"""Seconds between two progress lines on stderr."""


def _positive_seconds(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"{name} must be a positive number of seconds, got {value!r}")
    return float(value)


def _target_update(spec: str) -> dict[str, Any]:
    """``tau=0.01,every=2,order=before`` as TargetUpdate's keywords, checked by TargetUpdate."""
    from rlverify.registry.steps.wiring import TargetUpdate

    keywords: dict[str, Any] = {}
    for part in spec.split(","):
        key, equals, value = (x.strip() for x in part.partition("="))
        if not equals or key not in ("tau", "every", "order"):
            raise ConfigError(
                f"--target-update takes tau=..., every=... and order=after|before, comma-separated "
                f"(e.g. tau=0.01 or every=500), got {spec!r}"
            )
        try:
            keywords[key] = {"tau": float, "every": int, "order": str}[key](value)
        except ValueError:
            raise ConfigError(f"--target-update: {key} must be a number, got {value!r}") from None
    try:
        TargetUpdate(**keywords)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"--target-update: {error}") from None
    return keywords


def check_command(
    target: str,
    *,
    equation: str | None = None,
    update: str | None = None,
    backend: str = "torch",
    examples: int | None = None,
    deadline: float = DEADLINE,
    time_limit: float = TIME_LIMIT,
    progress_every: float = PROGRESS_EVERY,
    loss: str = "mse",
    max_grad_norm: float | None = None,
    target_update: str | None = None,
    columns: bool = False,
    flags: str = "bool",
    done_mask: bool = False,
) -> int:
    """Check ``target`` against ``equation`` (a function, :func:`~rlverify.testing.check_equation`)
    or as the update step of ``update`` (:func:`~rlverify.testing.check_update`), print the report,
    return 0 (agrees) or 1 (fails).

    The target is imported and run in a child process (:mod:`rlverify.testing._check_child`) in
    a session of its own, never in this one. This process runs the whole check and decides: for
    ``--equation`` the child only evaluates each call it is sent (:mod:`rlverify.testing._remote`),
    for ``--update`` it only runs the step on each case it is sent
    (:mod:`rlverify.testing._remote_step`), both as plain data, so nothing the function or its
    module does there can turn a failure into a pass. A function or module that exits, raises
    SystemExit or KeyboardInterrupt, crashes the interpreter, or runs past ``deadline`` (one call)
    or ``time_limit`` (the whole check) fails, each with its own message; at the end the child's
    session and every helper it started are killed, and the verdict is printed last. A target that
    cannot be imported (or exits while imported) is a :class:`~rlverify.errors.ConfigError`.
    Ctrl-C ends the child and raises KeyboardInterrupt, which the command line prints as one line.
    """
    if (equation is None) == (update is None):
        raise ConfigError("give one of --equation NAME (a function) and --update ALGO (a step)")
    if update is not None:
        from rlverify.registry.steps.algorithms import STEP_ALGORITHMS

        if update not in STEP_ALGORITHMS:
            raise ConfigError(
                f"--update {update!r} is no step algorithm rlverify knows; known: "
                f"{', '.join(STEP_ALGORITHMS)}"
            )
        if backend != "torch":
            raise ConfigError("--backend numpy applies to --equation: an update step is torch")
        name, kind, examples = update, "update", 100 if examples is None else examples
    else:
        assert equation is not None
        from rlverify.registry import get_equation

        try:
            get_equation(equation)
        except KeyError as error:
            raise ConfigError(error.args[0]) from None
        if backend not in ("torch", "numpy"):
            raise ConfigError(f"backend must be 'torch' or 'numpy', got {backend!r}")
        for option, value, default in (
            ("--loss", loss, "mse"),
            ("--max-grad-norm", max_grad_norm, None),
            ("--target-update", target_update, None),
        ):
            if value != default:
                raise ConfigError(f"{option} applies to --update, not to --equation")
        name, kind, examples = equation, "equation", 200 if examples is None else examples
    options: dict[str, Any] = {
        "conventions": {"columns": columns, "flags": flags, "done_mask": done_mask},
    }
    if kind == "update":
        options |= {"loss": loss, "max_grad_norm": max_grad_norm}
        if target_update is not None:
            options["target_update"] = _target_update(target_update)
    deadline = _positive_seconds("--deadline", deadline)
    time_limit = _positive_seconds("--time-limit", time_limit)
    progress_every = _positive_seconds("progress_every", progress_every)
    if backend == "torch" and importlib.util.find_spec("torch") is None:
        raise ModuleNotFoundError("No module named 'torch'", name="torch")
    against = (
        f"against {name} ({backend}), up to {examples} examples per dtype"
        if kind == "equation"
        else f"as a {name} update step, up to {examples} examples"
    )
    print(f"Checking {target} {against}.\n", flush=True)
    from rlverify.testing._child_process import Child

    child = Child([kind, target, repr(deadline)], time_limit, progress_every)
    try:
        if kind == "update":
            _prepare_update()
        hello = _greeted(child, target, time_limit)
        if kind == "equation":
            code, text = _check_equation(
                child, hello, target, name, backend, examples, deadline, options
            )
        else:
            code, text = _check_update(child, hello, target, name, examples, deadline, options)
    finally:
        # Whatever the function started ends here; what it printed was relayed before.
        child.end()
    # The verdict is this process's own, printed last: nothing of the child's can follow it.
    if text:
        print(text)
    print("\nPASS" if code == 0 else "\nFAIL", flush=True)
    return code


def _greeted(child: Any, target: str, time_limit: float) -> Any:
    """The child's greeting once it has imported the function; a ConfigError where the import
    failed, ended the process or ran past the time limit."""
    from rlverify.testing._child_process import ChildEnded, signal_name
    from rlverify.testing._wire import ProtocolError

    module = target.rpartition(":")[0]
    try:
        hello = child.exchange(None)
    except ChildEnded as ended:
        if ended.code is None:
            raise ConfigError(
                f"importing {module} did not finish within the time limit of {time_limit:g} s "
                f"(--time-limit); nothing was checked"
            ) from None
        code = ended.code
        how = f"was killed by {signal_name(-code)}" if code < 0 else f"exited with code {code}"
        raise ConfigError(
            f"importing {module} ended the process that runs the check ({how}): does the "
            f"module call os._exit, or crash the interpreter? Nothing was checked"
        ) from None
    except ProtocolError as error:
        raise ConfigError(
            f"importing {module}: the process running it broke the protocol ({error})"
        ) from None
    if isinstance(hello, dict) and isinstance(hello.get("import_error"), str):
        raise ConfigError(hello["import_error"][:4000])
    if not isinstance(hello, dict) or "hello" not in hello:
        raise ConfigError(f"importing {module}: the process running it broke the protocol")
    child.importing = False
    return hello["hello"]


def _check_equation(
    child: Any,
    hello: Any,
    target: str,
    name: str,
    backend: str,
    examples: int,
    deadline: float,
    options: dict[str, Any],
) -> tuple[int, str]:
    """Run :func:`~rlverify.testing.check_equation` here, on a stand-in that has the child
    evaluate each call; the exit code and what to print before it."""
    from rlverify.testing import Conventions, EquationMismatch, check_equation
    from rlverify.testing._remote import RemoteFunction
    from rlverify.testing._wire import ProtocolError

    try:
        function = RemoteFunction(child, hello, target, deadline, backend == "torch")
    except ProtocolError as error:
        return 1, f"the process running {target} broke the protocol ({error}); the check fails"
    return _decided(
        lambda: check_equation(
            name,
            function,
            backend=backend,  # type: ignore[arg-type]
            max_examples=examples,
            conventions=Conventions(**options["conventions"]),
        ),
        EquationMismatch,
    )


def _prepare_update() -> None:
    """Import the kit (and torch) here while the child imports the step: each takes seconds, and
    they need not run one after the other."""
    import rlverify.testing.update.check  # noqa: F401


def _check_update(
    child: Any,
    hello: Any,
    target: str,
    name: str,
    examples: int,
    deadline: float,
    options: dict[str, Any],
) -> tuple[int, str]:
    """Run :func:`~rlverify.testing.check_update` here, on a stand-in whose cases the child runs
    (:mod:`rlverify.testing._remote_step`); the exit code and what to print before it."""
    from rlverify.testing import Conventions, TargetUpdate, UpdateMismatch, check_update
    from rlverify.testing._remote_step import RemoteStep
    from rlverify.testing._wire import ProtocolError

    try:
        step = RemoteStep(child, hello, target, deadline)
    except ProtocolError as error:
        return 1, f"the process running {target} broke the protocol ({error}); the check fails"
    declared = options.get("target_update")
    return _decided(
        lambda: check_update(
            name,
            step,
            max_examples=examples,
            loss=options["loss"],
            max_grad_norm=options["max_grad_norm"],
            conventions=Conventions(**options["conventions"]),
            target_update=None if declared is None else TargetUpdate(**declared),
        ),
        UpdateMismatch,
    )


def _decided(
    check: Callable[[], object], mismatch: type[EquationMismatch] | type[UpdateMismatch]
) -> tuple[int, str]:
    """Run ``check`` here, in the parent: the exit code and what to print before it. Only a
    check that returns is a pass; whatever else it lets through is a failure."""
    from rlverify._extras import missing_dependency
    from rlverify.testing._check_child import describe
    from rlverify.testing._child_process import Stop

    try:
        report = check()
    except mismatch as failed:
        return 1, failed.report()
    except Stop as stop:
        return 1, stop.message
    except ConfigError:
        raise
    except ModuleNotFoundError as error:
        missing = missing_dependency(error, "check")
        if missing is None:
            return 1, f"the check raised {describe(error)}"
        raise ConfigError(str(missing)) from None
    except Exception as error:  # anything else the check let through: a failure, never a pass
        return 1, f"the check ended with {describe(error)}"
    return 0, str(report)
