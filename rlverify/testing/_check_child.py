"""The process in which ``rlverify check`` runs a user's function: it only evaluates.

:func:`rlverify.testing.commands.check_command` starts ``python -m rlverify.testing._check_child``
in a session of its own, with a clean environment, and runs the whole check itself: it draws every
input, sends it here as plain data (:mod:`rlverify.testing._wire`), and judges what comes back.
This process imports the function, and for each request rebuilds the arguments (arrays, tensors,
the kit's networks, generators), calls the function and sends back, as plain data, what the parent
asks of a call: the result, every input's numbers after the call (and whether a torch op wrote into
it), the ``.grad`` the call left, the calls each recording critic saw, the generators' states, the
warnings, and on torch the gradient of the result's first tensor (summed) with respect to each
input that requires one. Nothing here decides anything: whatever this process sends, or fails to
send, the parent's verdict is made from it, and a reply that is not the protocol's is a failure.

A call that ``sys.exit``\\ s or raises ``SystemExit``/``KeyboardInterrupt`` is reported as such; a
call past the per-example deadline is stopped by SIGALRM and reported; SIGINT is ignored (the
parent handles Ctrl-C and ends this process's session). A watchdog thread ends this process when
the parent has gone.
"""

from __future__ import annotations

import functools
import inspect
import json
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
from rlverify.testing._wire import MAX_MESSAGE, ProtocolError, frame, loads, read_array, write_array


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


# Rebuilding the arguments the parent described.


class _Arguments:
    """The arguments of one call, rebuilt, with what the reply reports on: the leaves (arrays,
    tensors, parameters, by the parent's numbering), recording critics and generators."""

    def __init__(self, leaves: list[Any]) -> None:
        self.leaves = leaves
        self.records: dict[int, Any] = {}
        self.generators: dict[int, Any] = {}

    def build(self, node: Any) -> Any:
        if not isinstance(node, dict):
            return node
        kind = node["t"]
        if kind == "leaf":
            return self.leaves[node["id"]]
        if kind in ("list", "tuple"):
            items = [self.build(item) for item in node["items"]]
            return items if kind == "list" else tuple(items)
        if kind == "module":
            return self._module(node)
        if kind == "torch_generator":
            import torch

            generator = torch.Generator()
            generator.set_state(torch.from_numpy(read_array(node["state"])))
            self.generators[node["id"]] = generator
            return generator
        if kind == "numpy_generator":
            bit_generator = getattr(np.random, node["bit_generator"])()
            bit_generator.state = node["state"]
            drawn = np.random.Generator(bit_generator)
            self.generators[node["id"]] = drawn
            return drawn
        if kind == "np_mlp":
            from rlverify.reference.networks import MLP

            weights = [self.build(w) for w in node["weights"]]
            biases = [self.build(b) for b in node["biases"]]
            network = MLP(
                weights,
                biases,
                hidden_activation=node["hidden"],
                output_activation=node["output"],
            )
            network.weights, network.biases = weights, biases  # the leaves themselves
            return network
        if kind == "np_actor":
            from rlverify.reference.networks import MLPActor

            return MLPActor(self.build(node["network"]))
        if kind == "np_critic":
            from rlverify.reference.networks import MLPCritic

            return MLPCritic(self.build(node["network"]), node["state_features"])
        if kind == "np_gaussian_actor":
            from rlverify.reference.networks import GaussianActor

            return GaussianActor(
                self.build(node["network"]), log_std_min=node["low"], log_std_max=node["high"]
            )
        if kind == "np_recording_critic":
            from rlverify.testing.recording import RecordingNumpyCritic

            critic = RecordingNumpyCritic(self.build(node["critic"]), column=node["column"])
            self.records[node["id"]] = critic
            return critic
        raise ProtocolError(f"unknown argument kind {kind!r}")

    def _module(self, node: dict[str, Any]) -> Any:
        from torch import nn

        from rlverify.registry import torch_networks

        kind = node["kind"]
        if kind == "sequential":
            return nn.Sequential(*(self._module(layer) for layer in node["layers"]))
        if kind == "linear":
            weight, bias = self.leaves[node["weight"]], self.leaves[node["bias"]]
            layer = nn.Linear(weight.shape[1], weight.shape[0], dtype=weight.dtype)
            layer.weight, layer.bias = weight, bias
            return layer
        if kind in ("tanh", "relu", "identity"):
            return {"tanh": nn.Tanh, "relu": nn.ReLU, "identity": nn.Identity}[kind]()
        if kind == "concat_critic":
            return torch_networks.ConcatCritic(self._module(node["network"]))
        if kind == "gaussian_actor":
            return torch_networks.GaussianActor(
                self._module(node["network"]), node["low"], node["high"]
            )
        if kind == "recording_critic":
            critic = torch_networks.RecordingCritic(
                self._module(node["critic"]), squeeze=node["squeeze"]
            )
            self.records[node["id"]] = critic
            return critic
        if kind == "tensor_module":
            module = nn.Module()
            module.tensors = nn.ParameterList([self.leaves[i] for i in node["tensors"]])
            return module
        raise ProtocolError(f"unknown module kind {kind!r}")


def _leaf(document: dict[str, Any]) -> Any:
    array = read_array(document)
    if document["kind"] == "ndarray":
        return array
    import torch

    tensor = torch.from_numpy(array)
    if document["kind"] == "parameter":
        return torch.nn.Parameter(tensor, requires_grad=document["requires_grad"])
    return tensor.requires_grad_(document["requires_grad"])


# Writing what the call did.


def _storage(value: Any) -> int | None:
    try:
        return int(value.untyped_storage().data_ptr())
    except Exception:
        return None


class _Writes:
    """The leaves' storages that an in-place torch op wrote into during the call."""

    def __init__(self, leaves: list[Any]) -> None:
        import torch
        from torch.overrides import TorchFunctionMode

        pointers = {_storage(t): i for i, t in enumerate(leaves) if isinstance(t, torch.Tensor)}
        self.written: set[int] = set()
        outer = self

        class Mode(TorchFunctionMode):
            def __torch_function__(
                self, func: Any, types: Any, args: Any = (), kwargs: Any = None
            ) -> Any:
                name = getattr(func, "__name__", "")
                in_place = name.endswith("_") and not name.endswith("__")
                if (in_place or name.startswith("__i")) and args:
                    first = args[0]
                    for t in first if isinstance(first, (list, tuple)) else (first,):
                        if isinstance(t, torch.Tensor) and _storage(t) in pointers:
                            outer.written.add(pointers[_storage(t)])
                return func(*args, **(kwargs or {}))

        self.mode = Mode()


def _result(value: Any, leaves: list[Any], depth: int = 0) -> Any:
    """The result as plain data; an array or tensor that shares memory with an input names it."""
    if depth > 8:
        return {"t": "opaque", "type": "deeply nested value"}
    if value is None or isinstance(value, (bool, int, float, str)):
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**63:
            return {"t": "opaque", "type": "int"}
        return value
    if isinstance(value, (list, tuple)):
        return {
            "t": "list" if isinstance(value, list) else "tuple",
            "items": [_result(item, leaves, depth + 1) for item in value[:10_000]],
        }
    if isinstance(value, np.generic) and value.dtype.name in _wire_dtypes():
        return {"t": "npscalar", **write_array(np.asarray(value))}
    if isinstance(value, np.ndarray) and value.dtype.name in _wire_dtypes():
        alias = next(
            (
                i
                for i, leaf in enumerate(leaves)
                if isinstance(leaf, np.ndarray) and np.shares_memory(value, leaf)
            ),
            None,
        )
        same = alias is not None and value is leaves[alias]
        return {"t": "ndarray", "alias": alias, "same": same, **write_array(value)}
    if type(value).__module__.startswith("torch") and hasattr(value, "detach"):
        import torch

        if isinstance(value, torch.Tensor) and value.dtype in _TORCH_NAMES:
            pointer = _storage(value)
            alias = next(
                (
                    i
                    for i, leaf in enumerate(leaves)
                    if isinstance(leaf, torch.Tensor) and pointer == _storage(leaf)
                ),
                None,
            )
            array = value.detach().cpu().resolve_conj().resolve_neg().numpy()
            return {
                "t": "tensor",
                "alias": alias,
                "same": alias is not None and value is leaves[alias],
                "requires_grad": bool(value.requires_grad),
                **write_array(array),
            }
    return {"t": "opaque", "type": type(value).__name__}


def _wire_dtypes() -> tuple[str, ...]:
    from rlverify.testing._wire import DTYPES

    return DTYPES


_TORCH_NAMES: dict[Any, str] = {}


def _torch_names() -> None:
    import torch

    _TORCH_NAMES.update(
        {
            torch.bool: "bool",
            torch.uint8: "uint8",
            torch.int8: "int8",
            torch.int16: "int16",
            torch.int32: "int32",
            torch.int64: "int64",
            torch.float16: "float16",
            torch.float32: "float32",
            torch.float64: "float64",
        }
    )


def _array_of(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value
    return value.detach().cpu().numpy()


def _gradients(result: Any, leaves: list[Any]) -> dict[str, Any]:
    """The gradient of the result's first tensor, summed, w.r.t. each leaf that requires one."""
    import torch

    tensors = [result] if isinstance(result, torch.Tensor) else []
    if isinstance(result, (list, tuple)):
        tensors = [t for t in result if isinstance(t, torch.Tensor)]
    if not tensors or not tensors[0].requires_grad:
        return {}
    wanted = [i for i, t in enumerate(leaves) if isinstance(t, torch.Tensor) and t.requires_grad]
    try:
        grads = torch.autograd.grad(
            tensors[0].sum(), [leaves[i] for i in wanted], allow_unused=True, retain_graph=True
        )
    except Exception as error:
        return {"grad_error": f"{type(error).__name__}: {error}"}
    return {
        "grads": [
            [i, None if g is None else write_array(g.detach().cpu().numpy())]
            for i, g in zip(wanted, grads, strict=True)
        ]
    }


_EARLIER: dict[int, tuple[list[Any], list[bytes]]] = {}
"""Each earlier call's inputs (by the parent's call number) and their bytes when last reported:
a call that writes into an earlier call's inputs (kept from then) is reported too."""

_KEPT = 16
"""How many earlier calls' inputs are watched: the ones a function that keeps its last batch
writes into, without a cost that grows with the calls (a sampler is called thousands of times)."""


def _earlier(number: int, leaves: list[Any]) -> list[list[Any]]:
    """What changed in earlier calls' inputs since they were last reported; then this call's
    inputs join them."""
    changed: list[list[Any]] = []
    for call, (kept, snapshots) in _EARLIER.items():
        for index, leaf in enumerate(kept):
            now = _array_of(leaf)
            if now.tobytes() != snapshots[index]:
                snapshots[index] = now.tobytes()
                changed.append([call, index, write_array(now)])
    _EARLIER[number] = (leaves, [_array_of(leaf).tobytes() for leaf in leaves])
    while len(_EARLIER) > _KEPT:
        del _EARLIER[next(iter(_EARLIER))]
    return changed[:1000]


def _call(
    implementation: Callable[..., Any], request: dict[str, Any], deadline: float
) -> dict[str, Any]:
    torch_used = request["torch"]
    if torch_used:
        _torch_names()
    leaves = [_leaf(document) for document in request["leaves"]]
    arguments = _Arguments(leaves)
    args = [arguments.build(node) for node in request["args"]]
    kwargs = {name: arguments.build(node) for name, node in request["kwargs"].items()}
    writes = _Writes(leaves) if torch_used else None

    def expired(signum: int, frame: Any) -> None:
        del signum, frame
        raise _Stop

    globals_before = generators.states()
    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, deadline)
    started = time.monotonic()
    reply: dict[str, Any] = {}
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if writes is None:
                result = implementation(*args, **kwargs)
            else:
                with writes.mode:
                    result = implementation(*args, **kwargs)
    except _Stop:
        return {"deadline": True}
    except Exception as error:
        reply = {"raised": [type(error).__name__, str(error)]}
    except BaseException as error:
        return {"exit": describe(error)}
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    if time.monotonic() - started > deadline:  # C code that the alarm could not interrupt
        return {"deadline": True}
    reply["warnings"] = [[w.category.__name__, str(w.message)] for w in caught[:20]]
    reply["globals_changed"] = generators.moved(globals_before)
    reply["earlier"] = _earlier(int(request.get("id", 0)), leaves)
    if "raised" in reply:
        return reply
    reply["result"] = _result(result, leaves)
    reply["leaves"] = [
        {
            "value": write_array(_array_of(leaf)),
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
        reply |= _gradients(result, leaves)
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


def _update(
    channel: _Channel,
    implementation: Callable[..., Any],
    target: str,
    deadline: float,
    name: str,
    examples: int,
    options: dict[str, Any],
    kit: Any,
) -> NoReturn:
    """``--update``: run check_update (``kit``, imported before the step's module) here and send
    its verdict. Computed where the step runs, this verdict is the child's word: docs/safety.md
    says what that does not guarantee."""
    from rlverify.errors import ConfigError

    Conventions, TargetUpdate, UpdateMismatch, check_update = kit

    calls = [0]

    def expired(signum: int, frame: Any) -> None:
        del signum, frame
        raise _Stop

    @functools.wraps(implementation)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        previous = signal.signal(signal.SIGALRM, expired)
        signal.setitimer(signal.ITIMER_REAL, deadline)
        started = time.monotonic()
        try:
            result = implementation(*args, **kwargs)
        except _Stop:
            raise _Deadline(calls[0]) from None
        except Exception:
            raise  # an ordinary failing example: the kit reports and shrinks it
        except BaseException as error:
            raise _Exited(calls[0], describe(error)) from None
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        if time.monotonic() - started > deadline:
            raise _Deadline(calls[0])
        return result

    def finish(verdict: str, message: str) -> NoReturn:
        sys.stdout.flush()
        sys.stderr.flush()
        channel.send({"verdict": verdict, "message": message})
        os._exit(0)

    declared = options.pop("target_update", None)
    try:
        report = check_update(
            name,
            guarded,
            max_examples=examples,
            conventions=Conventions(**options.pop("conventions")),
            target_update=None if declared is None else TargetUpdate(**declared),
            **options,
        )
    except UpdateMismatch as mismatch:
        finish("mismatch", mismatch.report())
    except _Deadline as late:
        finish(
            "fail",
            f"call {late.call} of {target} took more than {deadline:g} s (the per-example "
            f"deadline, --deadline)",
        )
    except _Exited as exited:
        finish(
            "fail",
            f"call {exited.call} of {target} raised {exited.what} instead of returning; a "
            f"function under check must return its result",
        )
    except ConfigError as error:
        finish("error", str(error))
    except ModuleNotFoundError as error:
        from rlverify._extras import missing_dependency

        missing = missing_dependency(error, "check")
        if missing is None:
            finish("fail", f"the check raised {describe(error)}")
        finish("error", str(missing))
    except BaseException as error:  # anything else the check let through: no verdict is a pass
        finish("fail", f"the check ended with {describe(error)}")
    finish("pass", str(report))


class _Deadline(BaseException):
    def __init__(self, call: int) -> None:
        super().__init__(call)
        self.call = call


class _Exited(BaseException):
    def __init__(self, call: int, what: str) -> None:
        super().__init__(call, what)
        self.call = call
        self.what = what


def main(argv: list[str]) -> NoReturn:
    requests, replies, kind, target, deadline, *more = argv
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    channel = _Channel(int(requests), int(replies))
    os.set_inheritable(channel.requests, False)
    os.set_inheritable(channel.replies, False)
    threading.Thread(target=_watch, args=(os.getppid(),), daemon=True).start()

    from rlverify.errors import ConfigError
    from rlverify.testing.commands import load_target

    kit = None
    if kind == "update":  # bound before the step's module can replace it (no guarantee)
        from rlverify.testing import Conventions, TargetUpdate, UpdateMismatch, check_update

        kit = (Conventions, TargetUpdate, UpdateMismatch, check_update)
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
    if kind == "update":
        algorithm, examples, options = more
        _update(
            channel, implementation, target, float(deadline), algorithm, int(examples),
            json.loads(options), kit,
        )  # fmt: skip
    call = functools.partial(_call, implementation, deadline=float(deadline))
    while True:
        request = channel.receive()
        if not isinstance(request, dict) or "call" not in request:
            os._exit(0)
        reply = call(request["call"])
        sys.stdout.flush()
        sys.stderr.flush()
        channel.send(reply)


if __name__ == "__main__":  # pragma: no cover - run by check_command in a child process
    main(sys.argv[1:])
