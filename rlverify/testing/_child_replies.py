"""Inside the ``rlverify check`` child: what one call did, as plain data for the parent
(:mod:`rlverify.testing._replies` reads it): the result, every input's numbers after the call and
whether a torch op wrote into it, the gradient of the result, and the writes a call made into the
inputs of earlier calls."""

from __future__ import annotations

from typing import Any

import numpy as np

from rlverify.testing._wire import write_array

__all__ = [
    "Writes",
    "array_of",
    "earlier_changes",
    "gradients_of",
    "name_torch_dtypes",
    "result_document",
]


def _storage(value: Any) -> int | None:
    try:
        return int(value.untyped_storage().data_ptr())
    except Exception:
        return None


class Writes:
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


def result_document(value: Any, leaves: list[Any], depth: int = 0) -> Any:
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
            "items": [result_document(item, leaves, depth + 1) for item in value[:10_000]],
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


def name_torch_dtypes() -> None:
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


def array_of(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value
    return value.detach().cpu().numpy()


def gradients_of(result: Any, leaves: list[Any]) -> dict[str, Any]:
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


def earlier_changes(number: int, leaves: list[Any]) -> list[list[Any]]:
    """What changed in earlier calls' inputs since they were last reported; then this call's
    inputs join them."""
    changed: list[list[Any]] = []
    for call, (kept, snapshots) in _EARLIER.items():
        for index, leaf in enumerate(kept):
            now = array_of(leaf)
            if now.tobytes() != snapshots[index]:
                snapshots[index] = now.tobytes()
                changed.append([call, index, write_array(now)])
    _EARLIER[number] = (leaves, [array_of(leaf).tobytes() for leaf in leaves])
    while len(_EARLIER) > _KEPT:
        del _EARLIER[next(iter(_EARLIER))]
    return changed[:1000]
