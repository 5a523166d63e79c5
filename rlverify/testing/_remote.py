"""The callable that stands for the user's function in the kit's own search, for ``rlverify check``.

:class:`RemoteFunction` is what :func:`~rlverify.testing.check_equation` calls in the parent. Each
call sends the kit's arguments as plain data (:mod:`rlverify.testing._arguments`), waits for the
child's reply (:mod:`rlverify.testing._child_process`), and gives the kit back what an in-process
call would have left (:mod:`rlverify.testing._replies`). What the child reports about a call is the
child's word (see ``docs/safety.md``); a reply that is not the protocol's ends the check with a
failure.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from rlverify.testing._arguments import Encoder
from rlverify.testing._child_process import Child, ChildEnded, Stop, ended_message
from rlverify.testing._replies import (
    KEPT,
    Reply,
    advance_generators,
    check_same_kind,
    greeting,
    raised_exception,
    warning_category,
)
from rlverify.testing._wire import MAX_TIMES, ProtocolError, read_array

__all__ = ["RemoteFunction"]


class RemoteFunction:
    """Stands for the user's function in the parent: each call is evaluated by the child."""

    def __init__(
        self, child: Child, hello: Any, target: str, deadline: float, torch_used: bool
    ) -> None:
        name, signature = greeting(hello, "function")
        self.child = child
        self.target = target
        self.deadline = deadline
        self.torch_used = torch_used
        self.__name__ = self.__qualname__ = name
        self.history = {}
        if signature is not None:
            self.__signature__ = signature

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        __tracebackhide__ = True
        return self._exchange(1, args, kwargs)[-1]

    def repeat(self, times: int, args: Sequence[Any], kwargs: dict[str, Any]) -> list[Any]:
        """``times`` calls on the same arguments, one after another (the inputs and the
        generators left by each are the next one's), in one exchange with the child: the results
        of all, and what the last left. The kit's repeated calls of a sampler
        (:attr:`~rlverify.registry.Equation.repeated_calls`) judge only these results, so the
        calls between need no reply of their own."""
        __tracebackhide__ = True
        return self._exchange(times, args, kwargs)

    def _exchange(self, times: int, args: Sequence[Any], kwargs: dict[str, Any]) -> list[Any]:
        __tracebackhide__ = True
        if not 1 <= times <= MAX_TIMES:
            raise ValueError(f"times must be 1 to {MAX_TIMES}, got {times!r}")
        number = self.child.calls + 1
        self.child.calls += times
        encoder = Encoder()
        try:
            request = {
                "call": {
                    "id": number,
                    "torch": self.torch_used,
                    "args": [encoder.encode(a) for a in args],
                    "kwargs": {name: encoder.encode(v) for name, v in kwargs.items()},
                    "leaves": encoder.documents,
                }
            }
        except TypeError as unknown:  # an argument the wire does not know: the check's own gap
            raise Stop(f"{unknown}; nothing was judged on it") from None
        if times > 1:
            request["call"]["times"] = times
        calls = f"call {number}" if times == 1 else f"calls {number} to {number + times - 1}"
        try:
            reply = self.child.exchange(request)
            if not isinstance(reply, dict):
                raise ProtocolError("a reply must be an object")
            if reply.get("deadline") is True:
                late = calls if times == 1 else f"one of {calls}"
                raise Stop(
                    f"{late} of {self.target} took more than {self.deadline:g} s (the "
                    f"per-example deadline, --deadline)"
                )
            if "exit" in reply:
                raise Stop(
                    f"{calls} of {self.target} raised {str(reply['exit'])[:500]} instead "
                    f"of returning; a function under check must return its result"
                )
            self._earlier(reply.get("earlier", []))
            self.history[number] = encoder.leaves
            while len(self.history) > KEPT:
                del self.history[next(iter(self.history))]
            advance_generators(reply.get("globals_changed", []))
            caught = reply.get("warnings", [])
            if not isinstance(caught, list):
                raise ProtocolError("warnings must be a list")
            for entry in caught[:20]:
                if not isinstance(entry, list) or len(entry) != 2:
                    raise ProtocolError("a warning must be a category and a message")
                warnings.warn(str(entry[1])[:1000], warning_category(entry[0]), stacklevel=3)
            if "raised" in reply:
                raised = reply["raised"]
                if not isinstance(raised, list) or len(raised) != 2:
                    raise ProtocolError("an exception must be a name and a message")
                error = raised_exception(*raised)
            else:
                return Reply(encoder, reply, self.torch_used).apply(times)
        except ProtocolError as broken:
            raise Stop(
                f"the process running {self.target} sent a reply to {calls} that is not "
                f"the check's protocol ({broken}); the check fails"
            ) from None
        except ChildEnded as ended:
            raise Stop(ended_message(self.target, ended.code, self.child.time_limit)) from None
        raise error

    def _earlier(self, changes: Any) -> None:
        """Write into earlier calls' inputs what the child says this call wrote there."""
        if not isinstance(changes, list):
            raise ProtocolError("earlier calls' changes must be a list")
        for change in changes[:1000]:
            if not (isinstance(change, list) and len(change) == 3):
                raise ProtocolError("a change must be a call, an input and a value")
            call, index, document = change
            leaves = self.history.get(call) if type(call) is int else None
            if leaves is None or type(index) is not int or not 0 <= index < len(leaves):
                raise ProtocolError("a change must name an input of an earlier call")
            value = read_array(document)
            leaf = leaves[index]
            check_same_kind(value, leaf)
            target = leaf if isinstance(leaf, np.ndarray) else leaf.detach().numpy()
            target[...] = value

    history: dict[int, list[Any]]
