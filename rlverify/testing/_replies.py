"""Replies in, for ``rlverify check``: what the child says one call did, applied in the parent to
the kit's own arguments, so that the kit sees what an in-process call would have left (the result,
each input's numbers after the call, its ``.grad``, the recording critics' calls, the generators'
states, the warnings; on torch a result whose gradient is the child's). Anything that is not the
protocol is a :class:`~rlverify.testing._wire.ProtocolError`.
"""

from __future__ import annotations

import builtins
import inspect
import random
import sys
from typing import Any

import numpy as np

from rlverify.testing._arguments import Encoder
from rlverify.testing._wire import ProtocolError, Unreadable, read_array

__all__ = [
    "KEPT",
    "Reply",
    "advance_generators",
    "check_same_kind",
    "raised_exception",
    "signature_of",
    "warning_category",
]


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


def raised_exception(name: Any, message: Any) -> Exception:
    """The exception the child's call raised, by its name and message, as the runner reports it."""
    if not isinstance(name, str) or not isinstance(message, str):
        raise ProtocolError("an exception must be a name and a message")
    message = message[:4000]
    base = _EXCEPTIONS.get(name, Exception)
    shown = name if name.isidentifier() and len(name) <= 100 else "Exception"
    kind = type(shown, (base,), {"__str__": lambda _self: message, "__module__": "builtins"})
    error: Exception = kind(message)
    return error


def warning_category(name: Any) -> type[Warning]:
    if not isinstance(name, str):
        raise ProtocolError("a warning's category must be a name")
    category = getattr(builtins, name, None) if name.isidentifier() else None
    if isinstance(category, type) and issubclass(category, Warning):
        return category
    fits = name.isidentifier() and len(name) <= 100
    return type(name if fits else "UserWarning", (UserWarning,), {})


def check_same_kind(array: np.ndarray[Any, Any], leaf: Any) -> None:
    """``array`` has ``leaf``'s shape and dtype, or the reply is refused."""
    expected = leaf if isinstance(leaf, np.ndarray) else leaf.detach().cpu().numpy()
    if array.shape != expected.shape or array.dtype != expected.dtype:
        raise ProtocolError(
            f"an input came back as {array.dtype}{list(array.shape)}, it was "
            f"{expected.dtype}{list(expected.shape)}"
        )


KEPT = 16
"""How many earlier calls' inputs are kept, for the writes later calls make into them."""


def advance_generators(names: Any) -> None:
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


def greeting(hello: Any, fallback: str) -> tuple[str, inspect.Signature | None]:
    """The name and the signature the child's first message gives its function or step. The name
    is printed in reports (in an adapter's text): an identifier, else ``fallback``, never text the
    child chose."""
    if not isinstance(hello, dict):
        raise ProtocolError("the child's first message is not a greeting")
    name = hello.get("name")
    if not (isinstance(name, str) and name.isidentifier() and len(name) <= 100):
        name = fallback
    parameters = hello.get("signature")
    return name, None if parameters is None else signature_of(parameters)


def signature_of(parameters: Any) -> inspect.Signature:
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


class Reply:
    """What one reply says the call did, applied to the parent's arguments."""

    def __init__(self, encoder: Encoder, reply: dict[str, Any], torch_used: bool) -> None:
        self.encoder = encoder
        self.reply = reply
        self.torch_used = torch_used
        self.earlier = False

    def apply(self, times: int = 1) -> list[Any]:
        """Restore what the call (or the last of ``times`` calls) left, and give its result, after
        the earlier calls' results when there were several."""
        encoder, reply = self.encoder, self.reply
        after = reply.get("leaves")
        if not isinstance(after, list) or len(after) != len(encoder.leaves):
            raise ProtocolError("the reply must give every input back")
        for leaf, document in zip(encoder.leaves, after, strict=True):
            self._restore(leaf, document)
        self._records(reply.get("records"))
        self._generators(reply.get("generators"))
        earlier = reply.get("results", [])
        if not isinstance(earlier, list) or len(earlier) != times - 1:
            raise ProtocolError(f"the reply must give the results of all {times} calls")
        return [
            *(self._result(node, earlier=True) for node in earlier),
            self._result(reply.get("result")),
        ]

    def _restore(self, leaf: Any, document: Any) -> None:
        if not isinstance(document, dict) or not isinstance(document.get("written"), bool):
            raise ProtocolError("an input must come back as its value and whether it was written")
        value = read_array(document.get("value"))
        check_same_kind(value, leaf)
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
            check_same_kind(array, leaf)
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

    def _result(self, node: Any, *, earlier: bool = False) -> Any:
        """The result. An ``earlier`` one (of repeated calls) is its values as they were then:
        the memory it shared with an input and the gradient (the last result's) belong to the
        last."""
        self.earlier = earlier
        gradient = not earlier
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
                self._value(item, 1, differentiable=gradient and i == first)
                for i, item in enumerate(items)
            ]
            return values if node["t"] == "list" else tuple(values)
        return self._value(node, 0, differentiable=gradient)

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
        if alias is None or self.earlier:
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
                    check_same_kind(array, leaves[entry[0]])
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
