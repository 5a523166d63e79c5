"""The parent side of ``rlverify check``: the child process that runs the user's function, and the
callable that stands for that function in the kit's own search.

:class:`Child` starts :mod:`rlverify.testing._check_child` in a session of its own, relays what it
prints (as it comes, never after the check ends), and at the end kills its session, its process
group and every process that carries the check's marker in its environment: a helper the function
started, even in a session of its own, does not outlive the check. No read ever blocks: every pipe
is read with ``select`` and a timeout, so a grandchild that holds one open cannot keep the check
waiting.

:class:`RemoteFunction` is what :func:`~rlverify.testing.check_equation` calls in the parent. Each
call sends the kit's arguments as plain data, waits for the reply, and gives the kit back what an
in-process call would have left: the result, each input's numbers after the call, its ``.grad``,
the recording critics' calls, the generators' states, the warnings, and on torch a result whose
gradient (of its first tensor's sum, all the kit ever asks for) is the child's. What the child
reports about a call is the child's word (see ``docs/safety.md``); a reply that is not the
protocol's ends the check with a failure.
"""

from __future__ import annotations

import builtins
import codecs
import contextlib
import inspect
import os
import random
import secrets
import select
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rlverify.testing._wire import (
    MAX_MESSAGE,
    ProtocolError,
    Unreadable,
    frame,
    loads,
    read_array,
    write_array,
)

__all__ = [
    "KEPT",
    "MARKER_ENV",
    "Child",
    "ChildEnded",
    "ProtocolError",
    "Relay",
    "RemoteFunction",
    "Stop",
    "ended_message",
    "signal_name",
]

MARKER_ENV = "RLVERIFY_CHECK_SESSION"
"""The variable that marks the child's environment, and so its helpers', to find them at the end
(a marker, not a secret: knowing it changes no verdict)."""


class Stop(BaseException):
    """Ends the check at once with a failure. Not an ``Exception``: neither the kit's runner nor
    Hypothesis takes it for one failing example to shrink (which would call the function again)."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class ChildEnded(Exception):
    """The child exited (``code``) or ran past the time limit (``code`` is None) without a reply."""

    def __init__(self, code: int | None) -> None:
        super().__init__(code)
        self.code = code


def signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class Relay:
    """Relays what the child prints to one of this process's streams. Once the reader of that
    stream has gone (``| head``), it goes on reading, writing nothing, so that the child never
    blocks on a full pipe."""

    def __init__(self, sink: Callable[[], Any]) -> None:
        self.sink = sink
        self.decoder = codecs.getincrementaldecoder("utf-8")("replace")
        self.writing = True

    def feed(self, fd: int) -> None:
        """Relay what ``fd`` (non-blocking) holds now; at its end, mark it :attr:`closed`."""
        with contextlib.suppress(BlockingIOError, OSError):
            while chunk := os.read(fd, 65536):
                self.write(self.decoder.decode(chunk))
            self.closed = True

    closed = False
    """The pipe has ended (no process holds its other end): no longer waited on."""

    def write(self, text: str) -> None:
        if not self.writing or not text:
            return
        try:
            out = self.sink()
            out.write(text)
            out.flush()
        except BrokenPipeError:
            self.writing = False


class Child:
    """The process that runs the function, and the pipes to it."""

    def __init__(
        self, argv: list[str], time_limit: float, progress_every: float, *, counting: bool = True
    ) -> None:
        self.time_limit = time_limit
        self.counting = counting
        self.progress_every = progress_every
        self.marker = secrets.token_hex(16)
        self.calls = 0
        self.importing = True
        requests_read, self.requests = os.pipe()
        self.replies, replies_write = os.pipe()
        # The child imports this very rlverify, whatever the current directory holds.
        root = str(Path(__file__).resolve().parents[2])
        paths = [root, *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
        environment = {
            name: value
            for name, value in os.environ.items()
            if not name.startswith("RLVERIFY_CHECK")
        }
        environment |= {
            MARKER_ENV: self.marker,
            "PYTHONPATH": os.pathsep.join(paths),
            "PYTHONUNBUFFERED": "1",
        }
        try:
            self.process = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "rlverify.testing._check_child",
                    str(requests_read),
                    str(replies_write),
                    *argv,
                ],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                pass_fds=(requests_read, replies_write),
                env=environment,
                start_new_session=True,  # Ctrl-C reaches this process only; it ends the session
            )
        finally:
            os.close(requests_read)
            os.close(replies_write)
        assert self.process.stdout is not None
        assert self.process.stderr is not None
        self.outputs = {
            self.process.stdout.fileno(): Relay(lambda: sys.stdout),
            self.process.stderr.fileno(): Relay(lambda: sys.stderr),
        }
        for fd in (self.replies, self.requests, *self.outputs):
            os.set_blocking(fd, False)
        self.buffer = bytearray()
        self.started = time.monotonic()
        self.last_progress = self.started
        self.ended = False

    # the time limit

    def left(self) -> float:
        return self.started + self.time_limit - time.monotonic()

    def _progress(self) -> None:
        now = time.monotonic()
        if now - self.last_progress < self.progress_every:
            return
        self.last_progress = now
        if self.importing:
            doing = "importing"
        else:
            doing = f"{self.calls} calls so far" if self.counting else "checking"
        self.outputs[self.process.stderr.fileno()].write(  # type: ignore[union-attr]
            f"rlverify check: {now - self.started:.0f} s, {doing} "
            f"(time limit {self.time_limit:g} s)\n"
        )

    # the pipes

    def _relay(self, fd: int) -> None:
        self.outputs[fd].feed(fd)

    def _wait(self) -> None:
        """Wait up to 0.1 s for the child: relay its output, take in its replies, send what is
        left of the request (:attr:`pending`)."""
        readable = [fd for fd, relay in self.outputs.items() if not relay.closed]
        if not self.replies_closed:
            readable.append(self.replies)
        if not readable and not self.pending:
            time.sleep(0.1)
            self._progress()
            return
        writable = [self.requests] if self.pending else []
        ready, can_write, _ = select.select(readable, writable, [], 0.1)
        for fd in ready:
            if fd == self.replies:
                with contextlib.suppress(BlockingIOError, OSError):
                    while chunk := os.read(fd, 1 << 20):
                        self.buffer += chunk
                        if len(self.buffer) > MAX_MESSAGE + 8:
                            raise ProtocolError("a reply over the limit")
                    self.replies_closed = True
            else:
                self._relay(fd)
        if can_write and self.pending:
            try:
                sent = os.write(self.requests, self.pending)
            except (BlockingIOError, BrokenPipeError):
                sent = 0
            self.pending = self.pending[sent:]
        self._progress()

    pending: bytes = b""
    replies_closed = False

    def _message(self) -> Any | None:
        if len(self.buffer) < 8:
            return None
        size = int.from_bytes(self.buffer[:8], "big")
        if size > MAX_MESSAGE:
            raise ProtocolError("a reply over the limit")
        if len(self.buffer) < 8 + size:
            return None
        body = bytes(self.buffer[8 : 8 + size])
        del self.buffer[: 8 + size]
        return loads(body)

    def exchange(self, request: Any | None) -> Any:
        """Send ``request`` (if any) and return the next reply. Raises :class:`ChildEnded` when
        the child exits without one or the time limit passes."""
        if request is not None:
            self.pending = frame(request)
        while True:
            message = self._message()
            if message is not None:
                return message
            if self.left() <= 0:
                raise ChildEnded(None)
            code = self.process.poll()
            if code is not None:
                # what it wrote before it exited is in the pipes already
                self._drain()
                message = self._message()
                if message is not None:
                    return message
                raise ChildEnded(code)
            self._wait()

    def _drain(self) -> None:
        for fd in self.outputs:
            self._relay(fd)
        with contextlib.suppress(BlockingIOError, OSError):
            while chunk := os.read(self.replies, 1 << 20):
                self.buffer += chunk
                if len(self.buffer) > MAX_MESSAGE + 8:
                    break

    # the end

    def end(self) -> int | None:
        """Kill the child, everything in its session and process group, and every process that
        carries its marker; relay what they printed before; close the pipes. The child's exit
        code (None if it was killed here)."""
        if self.ended:
            return self.process.returncode
        self.ended = True
        code = self.process.poll()
        for _ in range(20):
            if not self._kill_round():
                break
        self.process.wait()
        self._drain()
        for fd in (self.replies, self.requests):
            with contextlib.suppress(OSError):
                os.close(fd)
        assert self.process.stdout is not None
        assert self.process.stderr is not None
        self.process.stdout.close()
        self.process.stderr.close()
        return code

    def _kill_round(self) -> bool:
        """One sweep; whether it found a process to kill. The processes are found before the
        child is killed: its descendants are known by their parent until it dies."""
        found = _marked(self.process.pid, self.marker)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.process.pid, signal.SIGKILL)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            self.process.kill()
        for pid in found:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        return bool(found)


def _marked(child: int, marker: str) -> list[int]:
    """The processes that descend from ``child``, share its session or process group, or carry
    the marker in their environment (Linux's ``/proc``; elsewhere none are found, and the kill of
    the process group is all)."""
    needle = f"{MARKER_ENV}={marker}".encode()
    me = os.getpid()
    try:
        entries = [int(entry) for entry in os.listdir("/proc") if entry.isdigit()]
    except OSError:
        return []
    parents: dict[int, int] = {}
    found: set[int] = set()
    for pid in entries:
        if pid in (me, child):
            continue
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
            state, parent, group, sid = fields[0], int(fields[1]), int(fields[2]), int(fields[3])
        except (OSError, ValueError, IndexError):
            continue
        if state == "Z":
            continue
        parents[pid] = parent
        if child in (group, sid):
            found.add(pid)
            continue
        try:
            environ = Path(f"/proc/{pid}/environ").read_bytes()
        except OSError:
            continue
        if needle in environ.split(b"\0"):
            found.add(pid)
    for pid in parents:
        ancestor, steps = parents.get(pid), 0
        while ancestor is not None and ancestor > 1 and steps < 64:
            if ancestor == child or ancestor in found:
                found.add(pid)
                break
            ancestor, steps = parents.get(ancestor), steps + 1
    return sorted(found)


# Arguments out.


class _Encoder:
    """The kit's arguments for one call as plain data; the leaves (arrays, tensors, parameters)
    are numbered, and so are the recording critics and the generators."""

    def __init__(self) -> None:
        self.leaves: list[Any] = []
        self.documents: list[dict[str, Any]] = []
        self.numbers: dict[int, int] = {}
        self.records: list[Any] = []
        self.generators: list[Any] = []

    def leaf(self, value: Any) -> int:
        if id(value) in self.numbers:
            return self.numbers[id(value)]
        if isinstance(value, np.ndarray):
            document = {"kind": "ndarray", **write_array(value)}
        else:
            import torch

            kind = "parameter" if isinstance(value, torch.nn.Parameter) else "tensor"
            document = {
                "kind": kind,
                "requires_grad": bool(value.requires_grad),
                **write_array(value.detach().cpu().numpy()),
            }
        self.numbers[id(value)] = len(self.leaves)
        self.leaves.append(value)
        self.documents.append(document)
        return self.numbers[id(value)]

    def encode(self, value: Any) -> Any:
        from rlverify.reference.networks import MLP, GaussianActor, MLPActor, MLPCritic
        from rlverify.testing.recording import RecordingNumpyCritic, is_tensor

        if value is None or isinstance(value, (bool, int, float, str)):
            return value
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, np.ndarray) or is_tensor(value):
            return {"t": "leaf", "id": self.leaf(value)}
        if isinstance(value, (list, tuple)):
            kind = "list" if isinstance(value, list) else "tuple"
            return {"t": kind, "items": [self.encode(item) for item in value]}
        if isinstance(value, np.random.Generator):
            self.generators.append(value)
            return {
                "t": "numpy_generator",
                "id": len(self.generators) - 1,
                "bit_generator": type(value.bit_generator).__name__,
                "state": value.bit_generator.state,
            }
        if isinstance(value, RecordingNumpyCritic):
            self.records.append(value)
            return {
                "t": "np_recording_critic",
                "id": len(self.records) - 1,
                "critic": self.encode(value.critic),
                "column": value.column,
            }
        if isinstance(value, MLP):
            return {
                "t": "np_mlp",
                "weights": [self.encode(w) for w in value.weights],
                "biases": [self.encode(b) for b in value.biases],
                "hidden": value.hidden_activation,
                "output": value.output_activation,
            }
        if isinstance(value, MLPActor):
            return {"t": "np_actor", "network": self.encode(value.network)}
        if isinstance(value, MLPCritic):
            return {
                "t": "np_critic",
                "network": self.encode(value.network),
                "state_features": value.state_features,
            }
        if isinstance(value, GaussianActor):
            return {
                "t": "np_gaussian_actor",
                "network": self.encode(value.network),
                "low": value.log_std_min,
                "high": value.log_std_max,
            }
        import torch

        if isinstance(value, torch.Generator):
            self.generators.append(value)
            return {
                "t": "torch_generator",
                "id": len(self.generators) - 1,
                "state": write_array(value.get_state().numpy()),
            }
        if isinstance(value, torch.nn.Module):
            return {"t": "module", **self.module(value)}
        raise TypeError(f"rlverify check cannot send a {type(value).__name__} to the child")

    def module(self, value: Any) -> dict[str, Any]:
        from torch import nn

        from rlverify.registry import torch_networks

        if isinstance(value, torch_networks.RecordingCritic):
            self.records.append(value)
            return {
                "kind": "recording_critic",
                "id": len(self.records) - 1,
                "critic": self.module(value.critic),
                "squeeze": value.squeeze,
            }
        if isinstance(value, torch_networks.ConcatCritic):
            return {"kind": "concat_critic", "network": self.module(value.network)}
        if isinstance(value, torch_networks.GaussianActor):
            return {
                "kind": "gaussian_actor",
                "network": self.module(value.network),
                "low": value.log_std_min,
                "high": value.log_std_max,
            }
        if type(value) is nn.Sequential:
            return {"kind": "sequential", "layers": [self.module(layer) for layer in value]}
        if type(value) is nn.Linear:
            return {
                "kind": "linear",
                "weight": self.leaf(value.weight),
                "bias": self.leaf(value.bias),
            }
        for kind, layer in (("tanh", nn.Tanh), ("relu", nn.ReLU), ("identity", nn.Identity)):
            if type(value) is layer:
                return {"kind": kind}
        tensors = getattr(value, "tensors", None)
        if type(value) is nn.Module and isinstance(tensors, nn.ParameterList):
            return {"kind": "tensor_module", "tensors": [self.leaf(t) for t in tensors]}
        raise TypeError(f"rlverify check cannot send a {type(value).__name__} to the child")


# Replies in.


_EXCEPTIONS: dict[str, type[Exception]] = {
    error.__name__: error
    for error in (
        ArithmeticError,
        AssertionError,
        AttributeError,
        FloatingPointError,
        IndexError,
        KeyError,
        LookupError,
        NotImplementedError,
        OverflowError,
        RuntimeError,
        TypeError,
        ValueError,
        ZeroDivisionError,
    )
}


def _exception(name: Any, message: Any) -> Exception:
    """The exception the child's call raised, by its name and message, as the runner reports it."""
    if not isinstance(name, str) or not isinstance(message, str):
        raise ProtocolError("an exception must be a name and a message")
    message = message[:4000]
    base = _EXCEPTIONS.get(name, Exception)
    shown = name if name.isidentifier() and len(name) <= 100 else "Exception"
    kind = type(shown, (base,), {"__str__": lambda _self: message, "__module__": "builtins"})
    error: Exception = kind(message)
    return error


def _warning(name: Any) -> type[Warning]:
    if not isinstance(name, str):
        raise ProtocolError("a warning's category must be a name")
    category = getattr(builtins, name, None) if name.isidentifier() else None
    if isinstance(category, type) and issubclass(category, Warning):
        return category
    fits = name.isidentifier() and len(name) <= 100
    return type(name if fits else "UserWarning", (UserWarning,), {})


def _same_kind(array: np.ndarray[Any, Any], leaf: Any) -> None:
    """``array`` has ``leaf``'s shape and dtype, or the reply is refused."""
    expected = leaf if isinstance(leaf, np.ndarray) else leaf.detach().cpu().numpy()
    if array.shape != expected.shape or array.dtype != expected.dtype:
        raise ProtocolError(
            f"an input came back as {array.dtype}{list(array.shape)}, it was "
            f"{expected.dtype}{list(expected.shape)}"
        )


class RemoteFunction:
    """Stands for the user's function in the parent: each call is evaluated by the child."""

    def __init__(
        self, child: Child, hello: Any, target: str, deadline: float, torch_used: bool
    ) -> None:
        if not isinstance(hello, dict):
            raise ProtocolError("the child's first message is not a greeting")
        self.child = child
        self.target = target
        self.deadline = deadline
        self.torch_used = torch_used
        name = hello.get("name")
        # printed in reports (an adapter's text): a name, not text the child chose
        fits = isinstance(name, str) and name.isidentifier() and len(name) <= 100
        self.__name__ = self.__qualname__ = name if fits else "function"
        self.history = {}
        parameters = hello.get("signature")
        if parameters is not None:
            self.__signature__ = _signature(parameters)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        __tracebackhide__ = True
        self.child.calls += 1
        number = self.child.calls
        encoder = _Encoder()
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
        try:
            reply = self.child.exchange(request)
            if not isinstance(reply, dict):
                raise ProtocolError("a reply must be an object")
            if reply.get("deadline") is True:
                raise Stop(
                    f"call {number} of {self.target} took more than {self.deadline:g} s (the "
                    f"per-example deadline, --deadline)"
                )
            if "exit" in reply:
                raise Stop(
                    f"call {number} of {self.target} raised {str(reply['exit'])[:500]} instead "
                    f"of returning; a function under check must return its result"
                )
            self._earlier(reply.get("earlier", []))
            self.history[number] = encoder.leaves
            while len(self.history) > KEPT:
                del self.history[next(iter(self.history))]
            _advance(reply.get("globals_changed", []))
            caught = reply.get("warnings", [])
            if not isinstance(caught, list):
                raise ProtocolError("warnings must be a list")
            for entry in caught[:20]:
                if not isinstance(entry, list) or len(entry) != 2:
                    raise ProtocolError("a warning must be a category and a message")
                warnings.warn(str(entry[1])[:1000], _warning(entry[0]), stacklevel=2)
            if "raised" in reply:
                raised = reply["raised"]
                if not isinstance(raised, list) or len(raised) != 2:
                    raise ProtocolError("an exception must be a name and a message")
                error = _exception(*raised)
            else:
                return _Reply(encoder, reply, self.torch_used).apply()
        except ProtocolError as broken:
            raise Stop(
                f"the process running {self.target} sent a reply to call {number} that is not "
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
            _same_kind(value, leaf)
            target = leaf if isinstance(leaf, np.ndarray) else leaf.detach().numpy()
            target[...] = value

    history: dict[int, list[Any]]


KEPT = 16
"""How many earlier calls' inputs are kept, for the writes later calls make into them."""


def _advance(names: Any) -> None:
    """Draw once from each global generator the child's call drew from, so that the kit sees
    here that the call did not keep to the generator it was given."""
    if not isinstance(names, list) or not all(
        name in ("random", "numpy", "torch") for name in names
    ):
        raise ProtocolError("the global generators must be named")
    for name in dict.fromkeys(names):
        if name == "random":
            random.random()
        elif name == "numpy":
            np.random.random()  # noqa: NPY002 - the legacy global generator itself
        elif "torch" in sys.modules:
            import torch

            torch.rand(1)


def ended_message(target: str, code: int | None, time_limit: float) -> str:
    if code is None:
        return (
            f"the check of {target} did not finish within the time limit of {time_limit:g} s "
            f"(--time-limit); it was stopped"
        )
    how = f"was killed by {signal_name(-code)}" if code < 0 else f"exited with code {code}"
    return (
        f"the process running the check {how} while checking {target}, without a verdict: does "
        f"the function or its module call os._exit, or crash the interpreter?"
    )


def _signature(parameters: Any) -> inspect.Signature:
    if not isinstance(parameters, list) or len(parameters) > 100:
        raise ProtocolError("a signature must be a list of parameters")
    made = []
    for entry in parameters:
        if not (
            isinstance(entry, list)
            and len(entry) == 3
            and isinstance(entry[0], str)
            and entry[0].isidentifier()
            and type(entry[1]) is int
            and 0 <= entry[1] <= 4
        ):
            raise ProtocolError("a parameter must be a name, a kind and whether it has a default")
        kind = inspect._ParameterKind(entry[1])
        default = None if entry[2] else inspect.Parameter.empty
        made.append(inspect.Parameter(entry[0], kind, default=default))
    try:
        return inspect.Signature(made)
    except ValueError as error:
        raise ProtocolError(f"not a signature: {error}") from None


class _Reply:
    """What one reply says the call did, applied to the parent's arguments."""

    def __init__(self, encoder: _Encoder, reply: dict[str, Any], torch_used: bool) -> None:
        self.encoder = encoder
        self.reply = reply
        self.torch_used = torch_used

    def apply(self) -> Any:
        encoder, reply = self.encoder, self.reply
        after = reply.get("leaves")
        if not isinstance(after, list) or len(after) != len(encoder.leaves):
            raise ProtocolError("the reply must give every input back")
        for leaf, document in zip(encoder.leaves, after, strict=True):
            self._restore(leaf, document)
        self._records(reply.get("records"))
        self._generators(reply.get("generators"))
        return self._result(reply.get("result"))

    def _restore(self, leaf: Any, document: Any) -> None:
        if not isinstance(document, dict) or not isinstance(document.get("written"), bool):
            raise ProtocolError("an input must come back as its value and whether it was written")
        value = read_array(document.get("value"))
        _same_kind(value, leaf)
        if isinstance(leaf, np.ndarray):
            if document["written"] or document.get("grad") is not None:
                raise ProtocolError("an array has no torch writes and no .grad")
            if not np.array_equal(value, leaf, equal_nan=True):
                leaf[...] = value
            return
        import torch

        current = leaf.detach().cpu().numpy()
        if document["written"]:  # a torch op, which the kit's own watch sees as such
            leaf.detach().copy_(torch.from_numpy(value))
        elif current.tobytes() != value.tobytes():
            leaf.detach().numpy()[...] = value
        grad = document.get("grad")
        if grad is not None:
            array = read_array(grad)
            _same_kind(array, leaf)
            leaf.grad = torch.from_numpy(array)

    def _records(self, records: Any) -> None:
        if not isinstance(records, dict) or len(records) != len(self.encoder.records):
            raise ProtocolError("the reply must give each recording critic's calls")
        for index, critic in enumerate(self.encoder.records):
            calls = records.get(str(index))
            if not isinstance(calls, list):
                raise ProtocolError("a critic's calls must be a list")
            for call in calls[:1000]:
                if not isinstance(call, list) or len(call) != 2:
                    raise ProtocolError("a critic's call must be its states and actions")
                critic.calls.append(
                    tuple(None if v is None else read_array(v).astype(np.float64) for v in call)
                )

    def _generators(self, states: Any) -> None:
        if not isinstance(states, dict) or len(states) != len(self.encoder.generators):
            raise ProtocolError("the reply must give each generator's state")
        for index, generator in enumerate(self.encoder.generators):
            state = states.get(str(index))
            try:
                if isinstance(generator, np.random.Generator):
                    if (
                        not isinstance(state, dict)
                        or state.get("bit_generator") != type(generator.bit_generator).__name__
                    ):
                        raise ProtocolError("a generator came back as another kind")
                    generator.bit_generator.state = state
                else:
                    import torch

                    array = read_array(state)
                    if array.dtype != np.uint8 or array.shape != tuple(generator.get_state().shape):
                        raise ProtocolError("a torch generator's state came back malformed")
                    generator.set_state(torch.from_numpy(array))
            except (TypeError, ValueError, KeyError, RuntimeError, OverflowError) as error:
                raise ProtocolError(f"a generator's state is not one: {error}") from None

    # the result

    def _result(self, node: Any) -> Any:
        if isinstance(node, dict) and node.get("t") in ("list", "tuple"):
            items = node.get("items")
            if not isinstance(items, list):
                raise ProtocolError("a list must have items")
            first = next(
                (
                    i
                    for i, item in enumerate(items)
                    if isinstance(item, dict) and item.get("t") == "tensor"
                ),
                None,
            )
            values = [
                self._value(item, 1, differentiable=i == first) for i, item in enumerate(items)
            ]
            return values if node["t"] == "list" else tuple(values)
        return self._value(node, 0, differentiable=True)

    def _value(self, node: Any, depth: int, *, differentiable: bool = False) -> Any:
        if node is None or isinstance(node, (bool, int, float, str)):
            return node
        if not isinstance(node, dict) or depth > 10:
            raise ProtocolError("a result must be plain data")
        kind = node.get("t")
        if kind in ("list", "tuple"):
            items = node.get("items")
            if not isinstance(items, list):
                raise ProtocolError("a list must have items")
            values = [self._value(item, depth + 1) for item in items]
            return values if kind == "list" else tuple(values)
        if kind == "opaque":
            return Unreadable(str(node.get("type"))[:100])
        if kind == "npscalar":
            array = read_array(node)
            if array.shape != ():
                raise ProtocolError("a NumPy scalar has shape ()")
            return array[()]
        if kind == "ndarray":
            return self._array(node)
        if kind == "tensor" and self.torch_used:
            return self._tensor(node, differentiable)
        raise ProtocolError(f"a result of kind {kind!r} is not allowed")

    def _alias(self, node: dict[str, Any], kind: type) -> Any | None:
        alias = node.get("alias")
        if alias is None:
            return None
        if type(alias) is not int or not 0 <= alias < len(self.encoder.leaves):
            raise ProtocolError("an alias must name an input")
        leaf = self.encoder.leaves[alias]
        if not isinstance(leaf, kind):
            raise ProtocolError("an alias must name an input of its kind")
        return leaf

    def _array(self, node: dict[str, Any]) -> Any:
        array = read_array(node)
        leaf = self._alias(node, np.ndarray)
        if leaf is None:
            return array
        # The result is (a view of) an input, as it was in the child: the same memory here.
        if array.shape == leaf.shape:
            return leaf if node.get("same", True) else leaf.view()
        flat = leaf.reshape(-1)
        if array.size <= flat.size and np.shares_memory(flat, leaf):
            return flat[: array.size].reshape(array.shape)
        return leaf

    def _tensor(self, node: dict[str, Any], differentiable: bool) -> Any:
        import torch

        array = read_array(node)
        requires_grad = node.get("requires_grad")
        if not isinstance(requires_grad, bool):
            raise ProtocolError("a tensor must say whether it requires grad")
        leaf = self._alias(node, torch.Tensor)
        if leaf is not None:
            if array.shape == tuple(leaf.shape):
                return leaf if node.get("same") is True else leaf.view(leaf.shape)
            flat = leaf.reshape(-1)
            if array.size <= flat.numel():
                return flat[: array.size].view(array.shape)
            return leaf
        value = torch.from_numpy(array)
        if not requires_grad:
            return value
        if not value.is_floating_point():
            raise ProtocolError("only a floating-point tensor requires grad")
        if not differentiable:
            return value.requires_grad_(True)
        return self._differentiable(value)

    def _differentiable(self, value: Any) -> Any:
        """``value`` as a result whose sum's gradient w.r.t. each input is the child's."""
        import torch

        leaves = self.encoder.leaves
        wanted = [
            i for i, t in enumerate(leaves) if isinstance(t, torch.Tensor) and t.requires_grad
        ]
        problem = self.reply.get("grad_error")
        grads: dict[int, Any] = {}
        if problem is None:
            given = self.reply.get("grads", [])
            if not isinstance(given, list):
                raise ProtocolError("gradients must be a list")
            for entry in given:
                if not (isinstance(entry, list) and len(entry) == 2 and entry[0] in wanted):
                    raise ProtocolError("a gradient must name an input that requires grad")
                if entry[1] is not None:
                    array = read_array(entry[1])
                    _same_kind(array, leaves[entry[0]])
                    grads[entry[0]] = torch.from_numpy(array)
        elif not isinstance(problem, str):
            raise ProtocolError("a gradient error must be a message")
        if not wanted:
            return value.requires_grad_(True)
        inputs = [leaves[i] for i in wanted]
        return _Replay.apply(value, [grads.get(i) for i in wanted], problem, *inputs)


def _replay_class() -> Any:
    import torch

    class Replay(torch.autograd.Function):
        """The child's result, with the gradient of its sum the child computed."""

        @staticmethod
        def forward(ctx: Any, value: Any, grads: Any, problem: Any, *inputs: Any) -> Any:
            del inputs
            ctx.grads = grads
            ctx.problem = problem
            return value.clone()

        @staticmethod
        def backward(ctx: Any, output: Any) -> Any:
            if ctx.problem is not None:
                raise RuntimeError(ctx.problem)
            if not bool(torch.all(output == 1)):
                raise RuntimeError("rlverify check evaluated only the gradient of the result's sum")
            return (None, None, None, *ctx.grads)

    return Replay


class _LazyReplay:
    function: Any = None

    def apply(self, *args: Any) -> Any:
        if self.function is None:
            self.function = _replay_class()
        return self.function.apply(*args)


_Replay = _LazyReplay()
