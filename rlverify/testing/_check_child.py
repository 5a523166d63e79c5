"""The process in which ``rlverify check`` runs a user's function: it only evaluates.

:func:`rlverify.testing.commands.check_command` starts ``python -m rlverify.testing._check_child``
in a session of its own, with a clean environment, and runs the whole check itself: it draws every
input, sends it here as plain data (:mod:`rlverify.testing._wire`), and judges what comes back.
This process imports the function, and for each request rebuilds the arguments (arrays, tensors,
the kit's networks, generators), calls the function and sends back, as plain data, what the parent
asks of a call: the result, every input's numbers after the call (and whether a torch op wrote into
it), the ``.grad`` the call left, the calls each recording critic saw, the generators' states, the
warnings, and on torch the gradient of the result's first tensor (summed) with respect to each
input that requires one. For ``--update`` each request is a step case instead: the step runs on it
with the kit's networks and optimisers and the run goes back (:mod:`rlverify.testing._child_update`).
Nothing here decides anything: whatever this process sends, or fails to
send, the parent's verdict is made from it, and a reply that is not the protocol's is a failure.

A call that ``sys.exit``\\ s or raises ``SystemExit``/``KeyboardInterrupt`` is reported as such; a
call past the per-example deadline is stopped by SIGALRM and reported; SIGINT is ignored (the
parent handles Ctrl-C and ends this process's session). A watchdog thread ends this process when
the parent has gone.
"""

from __future__ import annotations

import functools
import inspect
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from typing import Any, NoReturn

import numpy as np

from rlverify.testing import _generators as generators
from rlverify.testing._child_arguments import Arguments, leaf_from
from rlverify.testing._child_replies import (
    Writes,
    array_of,
    earlier_changes,
    gradients_of,
    name_torch_dtypes,
    result_document,
)
from rlverify.testing._wire import (
    MAX_MESSAGE,
    MAX_TIMES,
    ProtocolError,
    frame,
    loads,
    write_array,
)


class _Stop(BaseException):
    """Ends the call at once (the deadline's alarm). Not an ``Exception``: a function's own
    ``except Exception`` does not swallow it."""


def describe(error: BaseException) -> str:
    """``SystemExit(0) (sys.exit)``, ``KeyboardInterrupt``, ``RuntimeError: oops``."""
    if isinstance(error, SystemExit):
        return f"SystemExit({error.code!r}) (sys.exit)"
    text = str(error)
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


class _Channel:
    """The two pipes to the parent: requests in, replies out."""

    def __init__(self, requests: int, replies: int) -> None:
        self.requests = requests
        self.replies = replies
        self.lock = threading.Lock()

    def send(self, document: Any) -> None:
        data = frame(document)
        with self.lock:
            view = memoryview(data)
            while view:
                written = os.write(self.replies, view)
                view = view[written:]

    def _read(self, size: int) -> bytes:
        chunks = []
        while size:
            chunk = os.read(self.requests, min(size, 1 << 20))
            if not chunk:
                os._exit(0)  # the parent has gone
            chunks.append(chunk)
            size -= len(chunk)
        return b"".join(chunks)

    def receive(self) -> Any:
        size = int.from_bytes(self._read(8), "big")
        if size > MAX_MESSAGE:
            raise ProtocolError("request over the limit")
        return loads(self._read(size))


def _watch(parent: int) -> None:
    while True:
        time.sleep(0.2)
        if os.getppid() != parent:
            os._exit(3)


def _call(
    implementation: Callable[..., Any], request: dict[str, Any], deadline: float
) -> dict[str, Any]:
    torch_used = request["torch"]
    if torch_used:
        name_torch_dtypes()
    leaves = [leaf_from(document) for document in request["leaves"]]
    arguments = Arguments(leaves)
    args = [arguments.build(node) for node in request["args"]]
    kwargs = {name: arguments.build(node) for name, node in request["kwargs"].items()}
    writes = Writes(leaves) if torch_used else None

    def expired(signum: int, frame: Any) -> None:
        del signum, frame
        raise _Stop

    times = request.get("times", 1)
    if type(times) is not int or not 1 <= times <= MAX_TIMES:
        return {"raised": ["ValueError", f"a call is repeated 1 to {MAX_TIMES} times"]}
    globals_before = generators.states()
    previous = signal.signal(signal.SIGALRM, expired)
    results: list[Any] = []
    reply: dict[str, Any] = {}
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            for _ in range(times):  # the same arguments each time, as the kit's repeated calls
                signal.setitimer(signal.ITIMER_REAL, deadline)
                started = time.monotonic()
                if writes is None:
                    result = implementation(*args, **kwargs)
                else:
                    with writes.mode:
                        result = implementation(*args, **kwargs)
                signal.setitimer(signal.ITIMER_REAL, 0)
                if times > 1:  # as it is now: a later call may write into what this one returned
                    results.append(result_document(result, leaves))
                if time.monotonic() - started > deadline:  # C code the alarm could not interrupt
                    return {"deadline": True}
    except _Stop:
        return {"deadline": True}
    except Exception as error:
        reply = {"raised": [type(error).__name__, str(error)]}
    except BaseException as error:
        return {"exit": describe(error)}
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    reply["warnings"] = [[w.category.__name__, str(w.message)] for w in caught[:20]]
    reply["globals_changed"] = generators.moved(globals_before)
    reply["earlier"] = earlier_changes(int(request.get("id", 0)), leaves)
    if "raised" in reply:
        return reply
    reply["result"] = result_document(result, leaves)
    if times > 1:
        reply["results"] = results[:-1]
    reply["leaves"] = [
        {
            "value": write_array(array_of(leaf)),
            "written": writes is not None and i in writes.written,
            "grad": (
                None
                if getattr(leaf, "grad", None) is None
                else write_array(leaf.grad.detach().cpu().numpy())
            ),
        }
        for i, leaf in enumerate(leaves)
    ]
    reply["records"] = {
        str(key): [
            [None if v is None else write_array(np.asarray(v, dtype=np.float64)) for v in call]
            for call in critic.calls
        ]
        for key, critic in arguments.records.items()
    }
    reply["generators"] = {
        str(key): (
            write_array(generator.get_state().numpy())
            if not isinstance(generator, np.random.Generator)
            else generator.bit_generator.state
        )
        for key, generator in arguments.generators.items()
    }
    if torch_used:
        reply |= gradients_of(result, leaves)
    return reply


def _signature(implementation: Callable[..., Any]) -> list[list[Any]] | None:
    try:
        signature = inspect.signature(implementation)
    except (TypeError, ValueError):
        return None
    return [
        [p.name, int(p.kind), p.default is not inspect.Parameter.empty]
        for p in signature.parameters.values()
    ]


def main(argv: list[str]) -> NoReturn:
    requests, replies, kind, target, deadline = argv
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    channel = _Channel(int(requests), int(replies))
    os.set_inheritable(channel.requests, False)
    os.set_inheritable(channel.replies, False)
    threading.Thread(target=_watch, args=(os.getppid(),), daemon=True).start()

    from rlverify.errors import ConfigError
    from rlverify.testing.commands import load_target

    handler: Callable[..., dict[str, Any]] = _call
    if kind == "update":
        # The kit's runner is imported before the step's module: nothing rests on that (the
        # parent checks and judges what comes back), it keeps honest runs clear of a module's edits.
        from rlverify.testing._child_update import run_update, warm_up

        warm_up()
        handler = run_update
    module = target.rpartition(":")[0]
    try:
        implementation = load_target(target)
    except ConfigError as error:
        channel.send({"import_error": str(error)})
        os._exit(0)
    except BaseException as error:  # SystemExit, KeyboardInterrupt: not caught by load_target
        channel.send(
            {
                "import_error": f"importing {module} raised {describe(error)}; a module under "
                f"check must not end the process when imported"
            }
        )
        os._exit(0)
    name = getattr(implementation, "__name__", type(implementation).__name__)
    channel.send({"hello": {"name": str(name), "signature": _signature(implementation)}})
    handle = functools.partial(handler, implementation, deadline=float(deadline))
    key = "update" if kind == "update" else "call"
    while True:
        request = channel.receive()
        if not isinstance(request, dict) or key not in request:
            os._exit(0)
        reply = handle(request[key])
        sys.stdout.flush()
        sys.stderr.flush()
        channel.send(reply)


if __name__ == "__main__":  # pragma: no cover - run by check_command in a child process
    main(sys.argv[1:])
