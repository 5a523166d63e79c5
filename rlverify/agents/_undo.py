"""Taking back a training step that raised: a copy of every tensor a step may change, kept cheap.

A step of the learn loop changes networks, optimiser state and target networks in place. To leave an
agent at its last whole step when a step raises part-way (Ctrl-C, an env that fails, a bad batch), the
loop copies those tensors just before the first of them a step writes (its target update or its
first gradient step; a step that writes none copies nothing; a step with a target update and no
gradient step copies the target networks alone, in a second snapshot) and writes them back on failure. The
copy is one ``torch.cat`` into a preallocated buffer per dtype, to keep it cheap beside a step
(evidence: docs/presets.md); the buffer is rebuilt only when the set of tensors changes: an optimiser that creates its state on its first step, or one whose state was loaded.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn


class TensorSnapshot:
    """The values of every parameter and buffer of ``modules`` and every state tensor and setting
    of ``optimizers``, as of the last :meth:`take`; :meth:`restore` writes them back in place.

    Optimiser state created after :meth:`take` (an optimiser's first step) is dropped again, so the
    optimiser is as it was: without state for those parameters.
    """

    def __init__(self, modules: Sequence[nn.Module], optimizers: Sequence[torch.optim.Optimizer]):
        self.modules = list(modules)
        self.optimizers = list(optimizers)
        self._layout: tuple[tuple[int, int], ...] | None = None
        self._views: list[list[Tensor]] = []
        self._flats: list[Tensor] = []
        self._settings: list[list[dict[str, Any]]] = []
        self._taken = False

    def _key(self) -> tuple[tuple[int, int], ...]:
        return tuple((id(optimizer.state), len(optimizer.state)) for optimizer in self.optimizers)

    def _tensors(self) -> list[Tensor]:
        seen: set[int] = set()
        found: list[Tensor] = []

        def add(tensor: Tensor) -> None:
            if id(tensor) not in seen:
                seen.add(id(tensor))
                found.append(tensor)

        for module in self.modules:
            for tensor in (*module.parameters(), *module.buffers()):
                add(tensor)
        for optimizer in self.optimizers:
            for entry in optimizer.state.values():
                for value in entry.values():
                    if isinstance(value, Tensor):
                        add(value)
        return found

    def _rebuild(self) -> None:
        by_dtype: dict[torch.dtype, list[Tensor]] = defaultdict(list)
        for tensor in self._tensors():
            by_dtype[tensor.dtype].append(tensor.detach().view(-1))
        self._views = list(by_dtype.values())
        self._flats = [
            torch.empty(sum(view.numel() for view in views), dtype=views[0].dtype)
            for views in self._views
        ]
        self._layout = self._key()

    def take(self) -> None:
        """Copy the current values (and the optimisers' settings, such as the learning rate)."""
        if self._layout != self._key():
            self._rebuild()
        with torch.no_grad():
            for views, flat in zip(self._views, self._flats, strict=True):
                torch.cat(views, out=flat)
        self._settings = [
            [{k: v for k, v in group.items() if k != "params"} for group in optimizer.param_groups]
            for optimizer in self.optimizers
        ]
        self._taken = True

    def restore(self) -> None:
        """Write the values of the last :meth:`take` back into the same tensors."""
        if not self._taken or self._layout is None:
            return
        for optimizer, (state_id, count), settings in zip(
            self.optimizers, self._layout, self._settings, strict=True
        ):
            if id(optimizer.state) != state_id:
                raise RuntimeError("an optimiser's state was replaced during the step")
            if len(optimizer.state) != count:
                # State created by this step's first optimiser step: drop it (a fresh dict, so
                # that nothing holding the old one sees entries the step should not have made).
                kept: defaultdict[Any, dict[str, Any]] = defaultdict(dict)
                for key, entry in list(optimizer.state.items())[:count]:
                    kept[key] = entry
                optimizer.state = kept
            for group, saved in zip(optimizer.param_groups, settings, strict=True):
                group.update(saved)
        with torch.no_grad():
            for views, flat in zip(self._views, self._flats, strict=True):
                offset = 0
                for view in views:
                    view.copy_(flat[offset : offset + view.numel()])
                    offset += view.numel()
        self._layout = self._key()
