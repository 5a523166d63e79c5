"""The process in which ``rlverify check`` imports and runs a user's function.

:func:`rlverify.testing.commands.check_command` starts ``python -m rlverify.testing._check_child``
and trusts nothing but the verdict this module writes, at the very end, to the file the parent named
(with the parent's token, so that what the function prints cannot pass for one). Whatever the
function does instead of returning, the check ends with a verdict here or without one there; both are
failures:

- ``sys.exit``, ``raise SystemExit`` or ``raise KeyboardInterrupt`` in the function: a failure naming
  the exception (they are not ``Exception``, so the kit's runner would let them through);
- a call that runs past the per-example deadline: SIGALRM stops it, a failure naming the deadline (a
  call that cannot be interrupted, and returns late, fails the same way);
- ``os._exit``, a crash, a signal: no verdict, which the parent reports;
- a hang that nothing here can stop (an import, C code holding the interpreter): the parent's time
  limit ends the process.

SIGINT is ignored here: the parent, in its own session, handles Ctrl-C and ends this process; a
KeyboardInterrupt seen here is one the function raised itself. A watchdog thread prints a progress
line now and then, and ends the process if the parent has gone.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

TOKEN_ENV = "RLVERIFY_CHECK_TOKEN"
"""The environment variable that holds the token the verdict must carry (removed before the
function's module is imported)."""

VERDICT_ENV = "RLVERIFY_CHECK_VERDICT"
"""The environment variable that names the verdict file."""


class _Stop(BaseException):
    """Ends the check at once with a failure. Not an ``Exception``: neither the kit's runner nor
    Hypothesis takes it for one failing example to shrink (which would call the function again)."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


def describe(error: BaseException) -> str:
    """``SystemExit(0) (sys.exit)``, ``KeyboardInterrupt``, ``RuntimeError: oops``."""
    if isinstance(error, SystemExit):
        return f"SystemExit({error.code!r}) (sys.exit)"
    text = str(error)
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


class _State:
    def __init__(self, token: str, verdict: Path) -> None:
        self.token = token
        self.verdict = verdict
        self.phase = "importing"
        self.calls = 0
        self.started = time.monotonic()

    def write(self, **fields: Any) -> None:
        document = {"token": self.token, "phase": self.phase, **fields}
        temporary = self.verdict.with_name(self.verdict.name + ".tmp")
        temporary.write_text(json.dumps(document))
        os.replace(temporary, self.verdict)

    def finish(self, verdict: str, message: str = "") -> NoReturn:
        """Write the verdict and end the process at once (no atexit handler of the function's
        module runs after it, none can change the exit code)."""
        sys.stdout.flush()
        sys.stderr.flush()
        self.phase = "done"
        self.write(verdict=verdict, message=message)
        os._exit(0)


def _watch(state: _State, parent: int, progress_every: float, time_limit: float) -> None:
    """Print a progress line every ``progress_every`` seconds; end the process if the parent is
    gone, or (a backstop) well past the time limit."""
    last = time.monotonic()
    while True:
        time.sleep(min(0.2, progress_every))
        now = time.monotonic()
        if os.getppid() != parent or now - state.started > time_limit + 30:
            os._exit(3)
        if now - last >= progress_every:
            last = now
            doing = "importing" if state.phase == "importing" else f"{state.calls} calls so far"
            print(
                f"rlverify check: {now - state.started:.0f} s, {doing} "
                f"(time limit {time_limit:g} s)",
                file=sys.stderr,
                flush=True,
            )


def guard(
    implementation: Callable[..., Any], deadline: float, state: _State, target: str
) -> Callable[..., Any]:
    """``implementation`` with a deadline on each call, and its exits turned into failures."""

    def expired(signum: int, frame: Any) -> None:
        del signum, frame
        raise _Stop(
            f"call {state.calls} of {target} took more than {deadline:g} s (the per-example "
            f"deadline, --deadline)"
        )

    @functools.wraps(implementation)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        state.calls += 1
        previous = signal.signal(signal.SIGALRM, expired)
        signal.setitimer(signal.ITIMER_REAL, deadline)
        started = time.monotonic()
        try:
            result = implementation(*args, **kwargs)
        except _Stop:
            raise
        except Exception:
            raise  # an ordinary failing example: the kit reports and shrinks it
        except BaseException as error:
            raise _Stop(
                f"call {state.calls} of {target} raised {describe(error)} instead of returning; "
                f"a function under check must return its result"
            ) from None
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        if time.monotonic() - started > deadline:  # C code that the alarm could not interrupt
            expired(signal.SIGALRM, None)
        return result

    return guarded


def main(argv: list[str]) -> NoReturn:
    target, name, backend, examples, deadline, time_limit, progress_every, kind, given = argv
    options = json.loads(given)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    state = _State(os.environ.pop(TOKEN_ENV), Path(os.environ.pop(VERDICT_ENV)))
    state.write()
    threading.Thread(
        target=_watch,
        args=(state, os.getppid(), float(progress_every), float(time_limit)),
        daemon=True,
    ).start()

    from rlverify._extras import missing_dependency
    from rlverify.errors import ConfigError
    from rlverify.testing.commands import load_target

    module = target.rpartition(":")[0]
    try:
        implementation = load_target(target)
    except ConfigError as error:
        state.finish("error", str(error))
    except BaseException as error:  # SystemExit, KeyboardInterrupt: not caught by load_target
        state.finish(
            "error",
            f"importing {module} raised {describe(error)}; a module under check must not end "
            f"the process when imported",
        )
    from rlverify.testing import Conventions, EquationMismatch, TargetUpdate, check_equation

    state.phase = "checking"
    state.write()
    guarded = guard(implementation, float(deadline), state, target)
    conventions = Conventions(**options.pop("conventions"))
    try:
        if kind == "update":
            from rlverify.testing import UpdateMismatch, check_update

            declared = options.pop("target_update", None)
            try:
                report: object = check_update(
                    name,
                    guarded,
                    max_examples=int(examples),
                    conventions=conventions,
                    target_update=None if declared is None else TargetUpdate(**declared),
                    **options,
                )
            except UpdateMismatch as mismatch:
                print(mismatch.report())
                state.finish("mismatch")
        else:
            report = check_equation(
                name,
                guarded,
                backend=backend,  # type: ignore[arg-type]
                max_examples=int(examples),
                conventions=conventions,
            )
    except EquationMismatch as mismatch:
        print(mismatch.report())
        state.finish("mismatch")
    except _Stop as stop:
        state.finish("fail", stop.message)
    except ConfigError as error:
        state.finish("error", str(error))
    except ModuleNotFoundError as error:
        missing = missing_dependency(error, "check")
        if missing is None:
            state.finish("fail", f"the check raised {describe(error)}")
        state.finish("error", str(missing))
    except BaseException as error:  # anything else the check let through: no verdict is a pass
        state.finish("fail", f"the check ended with {describe(error)}")
    print(report)
    state.finish("pass")


if __name__ == "__main__":  # pragma: no cover - run by check_command in a child process
    main(sys.argv[1:])
