"""How both kits write numbers: an array on one line, a warning in a clause, a list of shapes."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["array_text", "shape_list", "warned"]


def array_text(value: Any, *, exact: bool = False, precision: int = 6) -> str:
    """``value`` on one line, to ``precision`` significant digits, or (``exact``) to as many as
    tell it apart from every other float of its dtype."""
    array = np.asarray(value)
    if array.ndim >= 2:  # one line, not one line per row
        return (
            "["
            + ", ".join(array_text(row, exact=exact, precision=precision) for row in array)
            + "]"
        )
    if exact:
        return np.array2string(
            array,
            precision=17,
            floatmode="unique",
            separator=", ",
            threshold=64,
            max_line_width=10_000,
        )
    return np.array2string(
        array, precision=precision, separator=", ", threshold=64, max_line_width=10_000
    )


def warned(caught: Sequence[warnings.WarningMessage]) -> str:
    """The first warning a call gave, as a clause to append to a problem; empty without one."""
    if not caught:
        return ""
    first = caught[0]
    return f" (it warned: {first.category.__name__}: {first.message})"


def shape_list(shapes: list[tuple[int, ...]]) -> str:
    return ", ".join(str(list(s)) for s in shapes) if len(shapes) != 1 else str(list(shapes[0]))
