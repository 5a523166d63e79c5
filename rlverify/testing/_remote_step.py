"""The step that stands for the user's update step in the parent, for ``rlverify check --update``.

:class:`RemoteStep` is what :func:`~rlverify.testing.check_update` is given in the parent. It has
the user's step's signature (so the kit reads the same form and checks the same keywords), and
:func:`~rlverify.testing.update.runner.run_step` hands each case to it instead of calling it: the
case goes to the child as plain data (:mod:`rlverify.testing._update_wire`), the child runs the
user's step on it with the kit's networks and optimisers, and sends back what the run did. The
reply is checked against the case before the kit judges it; a reply that is not a run of this
case, a call past the deadline, and a call that ends its process stop the check with a failure.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rlverify.errors import ConfigError
from rlverify.registry.steps.cases import Arrays, StepCase
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.testing._child_process import Child, ChildEnded, Stop, ended_message
from rlverify.testing._replies import greeting
from rlverify.testing._update_wire import case_document, conventions_document, run_from
from rlverify.testing._wire import ProtocolError
from rlverify.testing.conventions import Conventions
from rlverify.testing.update.runner import (
    OptimizerFactory,
    Run,
    SteppedElsewhere,
    _parameters,
    build_networks,
    default_optimizer,
)

__all__ = ["RemoteStep"]


class RemoteStep(SteppedElsewhere):
    """Stands for the user's step in the parent: each case is run by the child."""

    def __init__(self, child: Child, hello: Any, target: str, deadline: float) -> None:
        name, signature = greeting(hello, "step")
        self.child = child
        self.target = target
        self.deadline = deadline
        self.__name__ = self.__qualname__ = name
        if signature is not None:
            self.__signature__ = signature

    def run_case(
        self,
        record: StepAlgorithm,
        case: StepCase,
        *,
        optimizer: OptimizerFactory,
        conventions: Conventions,
        batches: Sequence[Any] | None,
    ) -> Run:
        __tracebackhide__ = True
        if optimizer is not default_optimizer or batches is not None:
            raise ConfigError("a step checked in a child process runs on the kit's own optimisers")
        initial = {
            name: _parameters(module) for name, module in build_networks(record, case).items()
        }
        owned: dict[str, Arrays] = {
            name: [array for network in networks for array in initial[network]]
            for name, networks in record.forms[case.form].optimizers.items()
        }
        first = self.child.calls + 1
        request = {
            "update": {
                "algorithm": record.name,
                "case": case_document(case),
                "conventions": conventions_document(conventions),
            }
        }
        try:
            reply = self.child.exchange(request)
            if not isinstance(reply, dict):
                raise ProtocolError("a reply must be an object")
            if "deadline" in reply:
                raise Stop(
                    f"call {first + self._call(reply['deadline'], case)} of {self.target} took "
                    f"more than {self.deadline:g} s (the per-example deadline, --deadline)"
                )
            if "exit" in reply:
                exited = reply["exit"]
                if not (isinstance(exited, list) and len(exited) == 2):
                    raise ProtocolError("an exit must be a call and what ended it")
                raise Stop(
                    f"call {first + self._call(exited[0], case)} of {self.target} raised "
                    f"{str(exited[1])[:500]} instead of returning; a function under check must "
                    f"return its result"
                )
            run = run_from(reply.get("run"), record, case, initial, owned)
        except ProtocolError as broken:
            raise Stop(
                f"the process running {self.target} sent a reply to call {first} that is not a "
                f"run of the step on the case it was sent ({broken}); the check fails"
            ) from None
        except ChildEnded as ended:
            raise Stop(ended_message(self.target, ended.code, self.child.time_limit)) from None
        self.child.calls += len(run.trajectory.calls)
        return run

    @staticmethod
    def _call(value: Any, case: StepCase) -> int:
        """The call of the case (from 0) that the child names."""
        if type(value) is not int or not 0 <= value < len(case.batches):
            raise ProtocolError("a reply names no call of the case")
        return value
