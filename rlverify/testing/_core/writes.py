"""A watch on in-place writes into given tensors, with ``torch.overrides.TorchFunctionMode``."""

from __future__ import annotations

import warnings
from typing import Any

__all__ = ["WriteWatch", "writes_can_be_watched"]


class WriteWatch:
    """Whether a call wrote into some tensors' storage (an in-place torch op on them, also through
    ``.data``), whatever it wrote: a target mixed with itself is written but keeps its values, a
    rebound one is not written at all."""

    def __init__(self, pointers: set[int]) -> None:
        from torch.overrides import TorchFunctionMode

        self.pointers = pointers
        self.seen = False
        outer = self

        class Mode(TorchFunctionMode):
            def __torch_function__(
                self, func: Any, types: Any, args: Any = (), kwargs: Any = None
            ) -> Any:
                name = getattr(func, "__name__", "")
                in_place = name.endswith("_") and not name.endswith("__")
                if (in_place or name.startswith("__i")) and args:
                    outer.note(args[0])
                return func(*args, **(kwargs or {}))

        self.mode = Mode()

    @classmethod
    def on(cls, tensors: list[Any] | None) -> WriteWatch | None:
        """A watch on ``tensors``' storage, or ``None`` where nothing can be watched (no tensors,
        or torch's function modes failed the self-check: then no write is ever seen, and the
        values alone decide, as without this watch)."""
        import torch

        if not tensors or not all(isinstance(t, torch.Tensor) for t in tensors):
            return None
        if not writes_can_be_watched():
            return None
        return cls({t.untyped_storage().data_ptr() for t in tensors})

    @classmethod
    def on_storage(cls, tensor: Any) -> WriteWatch:
        return cls({tensor.untyped_storage().data_ptr()})

    def note(self, written: Any) -> None:
        import torch

        for t in written if isinstance(written, (list, tuple)) else (written,):
            if isinstance(t, torch.Tensor) and t.untyped_storage().data_ptr() in self.pointers:
                self.seen = True

    def __enter__(self) -> WriteWatch:
        self.mode.__enter__()  # type: ignore[no-untyped-call]
        return self

    def __exit__(self, *exc: object) -> None:
        self.mode.__exit__(*exc)  # type: ignore[no-untyped-call]


_WATCH_WORKS: list[bool] = []  # the self-check's verdict, once per process


def writes_can_be_watched() -> bool:
    """Once per process: torch.overrides.TorchFunctionMode is not in torch's ``__all__``, so check
    that a mode sees an in-place write into a watched tensor (``Tensor.mul_`` and ``.data.copy_``)
    and not one into another tensor; on any difference or error warn once and watch nothing."""
    if not _WATCH_WORKS:
        try:
            import torch

            watched, other = torch.zeros(2), torch.zeros(2)
            direct, through_data, elsewhere = (WriteWatch.on_storage(watched) for _ in range(3))
            with direct:
                watched.mul_(1.0)
            with through_data:
                watched.data.copy_(watched)
            with elsewhere:
                other.add_(1.0)
            works = direct.seen and through_data.seen and not elsewhere.seen
            reason = "it missed a write or saw one into another tensor"
        except Exception as error:  # a missing class, another signature
            works, reason = False, f"{type(error).__name__}: {error}"
        if not works:
            warnings.warn(
                "check_equation cannot watch in-place writes with torch.overrides.TorchFunctionMode "
                f"({reason}); a target update that mixes the target with itself is then reported "
                "by its values only",
                RuntimeWarning,
                stacklevel=2,
            )
        _WATCH_WORKS.append(works)
    return _WATCH_WORKS[0]
