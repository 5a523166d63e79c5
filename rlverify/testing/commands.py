"""``rlverify check MODULE:ATTR --equation NAME``: the conformance kit from the shell.

``MODULE`` is a dotted module name (importable from the current directory) or the path of a ``.py``
file; ``ATTR`` names the function in it (``Class.method`` works too). Everything a user can get wrong
here (the target, the equation's name) raises :class:`~rlverify.errors.ConfigError`, which the command
line prints as one line.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import json
import math
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from rlverify.errors import ConfigError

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

    The target is imported and run in a child process (:mod:`rlverify.testing._check_child`), and
    only the verdict it writes at the end counts: a function or module that exits, raises
    SystemExit or KeyboardInterrupt, crashes the interpreter, or runs past ``deadline`` (one call)
    or ``time_limit`` (the whole check) fails, each with its own message. A target that cannot be
    imported (or exits while imported) is a :class:`~rlverify.errors.ConfigError`. Ctrl-C ends the
    child and raises KeyboardInterrupt, which the command line prints as one line.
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
        from rlverify.equations import get_equation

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
    argv = [target, name, backend, str(examples), repr(deadline), repr(time_limit)]
    argv += [repr(progress_every), kind, json.dumps(options)]
    verdict, code, phase = _run_child(argv, time_limit)
    if verdict is not None:  # written last, just before the child exits
        if verdict["verdict"] == "error":
            raise ConfigError(verdict["message"])
        if verdict["verdict"] == "pass":
            print("\nPASS")
            return 0
        if verdict["verdict"] == "fail":
            print(f"\n{verdict['message']}")
        print("\nFAIL")
        return 1
    module = target.rpartition(":")[0]
    if code is None:
        if phase == "importing":
            raise ConfigError(
                f"importing {module} did not finish within the time limit of {time_limit:g} s "
                f"(--time-limit); nothing was checked"
            )
        ended = (
            f"the check of {target} did not finish within the time limit of {time_limit:g} s "
            f"(--time-limit); it was stopped"
        )
    else:
        how = f"was killed by {_signal_name(-code)}" if code < 0 else f"exited with code {code}"
        if phase == "importing":
            raise ConfigError(
                f"importing {module} ended the process that runs the check ({how}): does the "
                f"module call os._exit, or crash the interpreter? Nothing was checked"
            )
        ended = (
            f"the process running the check {how} while checking {target}, without a verdict: "
            f"does the function or its module call os._exit, or crash the interpreter?"
        )
    print(f"\n{ended}")
    print("\nFAIL")
    return 1


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _pump(source: IO[str], sink: Callable[[], IO[str]]) -> None:
    """Relay the child's lines. Once the reader of this process's output has gone (``| head``),
    go on reading, writing nothing, so that the child never blocks on a full pipe."""
    writing = True
    for line in source:
        if not writing:
            continue
        try:
            out = sink()
            out.write(line)
            out.flush()
        except BrokenPipeError:
            writing = False


def _run_child(argv: list[str], time_limit: float) -> tuple[dict[str, Any] | None, int | None, str]:
    """Run the check in a child process; its verdict (``None`` without one), exit code (``None``
    when stopped at the time limit) and last phase (``"importing"``, ``"checking"``)."""
    from rlverify.testing._check_child import TOKEN_ENV, VERDICT_ENV

    token = secrets.token_hex(16)
    with tempfile.TemporaryDirectory(prefix="rlverify-check-") as folder:
        verdict_path = Path(folder) / "verdict.json"
        # The child imports this very rlverify, whatever the current directory holds.
        root = str(Path(__file__).resolve().parents[2])
        paths = [root, *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
        environment = {
            **os.environ,
            TOKEN_ENV: token,
            VERDICT_ENV: str(verdict_path),
            "PYTHONPATH": os.pathsep.join(paths),
            "PYTHONUNBUFFERED": "1",
        }
        child = subprocess.Popen(
            [sys.executable, "-m", "rlverify.testing._check_child", *argv],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
            env=environment,
            start_new_session=True,  # Ctrl-C reaches this process only; it ends the child's group
        )
        assert child.stdout is not None
        assert child.stderr is not None
        pumps = [
            threading.Thread(target=_pump, args=(child.stdout, lambda: sys.stdout), daemon=True),
            threading.Thread(target=_pump, args=(child.stderr, lambda: sys.stderr), daemon=True),
        ]
        for pump in pumps:
            pump.start()
        code: int | None = None
        try:
            code = child.wait(timeout=time_limit)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            # Also on Ctrl-C (KeyboardInterrupt goes on up): whatever the function started ends.
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(child.pid, signal.SIGKILL)
            child.wait()
            for pump in pumps:
                pump.join(timeout=2)
            child.stdout.close()
            child.stderr.close()
        try:
            document: dict[str, Any] = json.loads(verdict_path.read_text())
        except (OSError, ValueError):
            return None, code, "importing"
        if not isinstance(document, dict) or document.get("token") != token:
            return None, code, "importing"
        phase = str(document.get("phase"))
        return (document if phase == "done" else None), code, phase
