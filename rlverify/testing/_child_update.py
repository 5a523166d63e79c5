"""``rlverify check --update`` in the child: run the user's step on the case the parent sent.

For each request the child rebuilds the :class:`~rlverify.registry.steps.cases.StepCase` and the
batch layout from plain data (:mod:`rlverify.testing._update_wire`), runs the step on it with
:func:`~rlverify.testing.update.runner.run_step` (the kit's networks, optimisers and recording
hooks), and sends the run back as plain data. It judges nothing: the parent checks the reply
against the case and decides. Each call of the step has the per-example deadline (SIGALRM); a
call that exits, raises SystemExit/KeyboardInterrupt or runs past it is reported as such.
"""

from __future__ import annotations

import functools
import signal
import time
from collections.abc import Callable
from typing import Any

from rlverify.registry.steps.algorithms import step_algorithm
from rlverify.testing._check_child import describe
from rlverify.testing._core import single_threaded
from rlverify.testing._update_wire import case_from, conventions_from, run_document
from rlverify.testing.update.runner import run_step

__all__ = ["run_update", "warm_up"]


def warm_up() -> None:
    """Build one optimiser before the step's module is imported: the first one imports torch's
    compiler stack (seconds), which would otherwise land in the first example."""
    import torch

    torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=0.1)


class _Stop(BaseException):
    """The deadline's alarm; not an ``Exception``, so the step's own ``except`` misses it."""


class _Ended(BaseException):
    """A call of the step ended without returning: past the deadline, or by an exit."""

    def __init__(self, reply: dict[str, Any]) -> None:
        super().__init__(reply)
        self.reply = reply


def run_update(
    step: Callable[..., Any], request: dict[str, Any], deadline: float
) -> dict[str, Any]:
    """The reply to one ``update`` request: ``{"run": ...}``, or which call of the case ran past
    the deadline (``{"deadline": call}``) or ended its process (``{"exit": [call, what]}``)."""
    record = step_algorithm(request["algorithm"])
    case = case_from(request["case"])
    conventions = conventions_from(request["conventions"])
    calls = [0]

    def expired(signum: int, frame: Any) -> None:
        del signum, frame
        raise _Stop

    @functools.wraps(step)  # its signature: the runner passes `context` to a step that names it
    def guarded(*args: Any, **kwargs: Any) -> Any:
        call = calls[0]
        calls[0] += 1
        previous = signal.signal(signal.SIGALRM, expired)
        signal.setitimer(signal.ITIMER_REAL, deadline)
        started = time.monotonic()
        try:
            result = step(*args, **kwargs)
        except _Stop:
            raise _Ended({"deadline": call}) from None
        except Exception:
            raise  # the step's own error: the runner records it as the run's crash
        except BaseException as error:
            raise _Ended({"exit": [call, describe(error)]}) from None
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        if time.monotonic() - started > deadline:  # C code that the alarm could not interrupt
            raise _Ended({"deadline": call})
        return result

    try:
        with single_threaded():
            run = run_step(record, case, guarded, conventions=conventions)
    except _Ended as ended:
        return ended.reply
    return {"run": run_document(run)}
