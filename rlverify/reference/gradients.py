"""Global-norm gradient clipping, the NumPy reference."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from rlverify.reference import _checks
from rlverify.reference._checks import FloatArray

__all__ = ["clip_grad_norm"]

_EPSILON = 1e-6
"""Keeps the coefficient finite at a zero norm (torch's value, in :func:`torch.nn.utils.clip_grad_norm_`)."""


def clip_grad_norm(gradients: Sequence[Any], *, max_norm: float) -> list[FloatArray]:
    r"""Scale the gradients down together so that their global L2 norm is at most ``max_norm``.

    .. math::
        g_k \leftarrow g_k \cdot \min\Bigl(1, \frac{c}{\lVert g \rVert_2 + \varepsilon}\Bigr),
        \qquad \lVert g \rVert_2 = \sqrt{\textstyle\sum_k \lVert g_k \rVert_2^2}

    Pascanu, Mikolov & Bengio (2013), On the difficulty of training recurrent neural networks,
    Algorithm 1; with ``ε = 1e-6`` as in :func:`torch.nn.utils.clip_grad_norm_`. One coefficient
    scales every array, so the direction of the whole gradient is kept; gradients already within
    the cap are returned unchanged (the coefficient is capped at 1, never scaling up).

    Args:
        gradients: ``g_k``, a sequence of arrays of any shapes. Not modified; every entry must be
            finite.
        max_norm: ``c > 0``; ``inf`` leaves every gradient as it is.

    Returns:
        The clipped gradients, a list of new float64 arrays in the order given (an empty list for
        no gradients). A total norm that overflows float64 is infinite and scales every gradient
        to 0, as torch does.
    """
    max_norm = _checks.positive("max_norm", max_norm, allow_infinity=True)
    if isinstance(gradients, np.ndarray) or not isinstance(gradients, Sequence):  # type: ignore[unreachable]
        raise TypeError(f"gradients must be a sequence of arrays, got {type(gradients).__name__}")
    g = [
        _checks.floats(f"gradients[{k}]", value, np.ndim(value))
        for k, value in enumerate(gradients)
    ]
    with np.errstate(over="ignore"):  # a norm beyond float64's range is infinite: coefficient 0
        squared = sum(float(np.sum(g_k * g_k)) for g_k in g)
    norm = math.sqrt(squared)
    coefficient = min(1.0, max_norm / (norm + _EPSILON))
    return [g_k * coefficient for g_k in g]
