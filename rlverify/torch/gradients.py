"""Global-norm gradient clipping, the torch implementation."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from rlverify.torch import _checks

__all__ = ["clip_grad_norm"]


class _Holder:
    """What :func:`torch.nn.utils.clip_grads_with_norm_` reads of a parameter: its ``.grad``."""

    __slots__ = ("grad",)

    def __init__(self, grad: Tensor) -> None:
        self.grad = grad


def clip_grad_norm(gradients: Sequence[Tensor], *, max_norm: float) -> Tensor:
    r"""Scale the gradients in place so that their global L2 norm is at most ``max_norm``,
    :math:`g_k \leftarrow g_k \min(1, c / (\lVert g \rVert_2 + 10^{-6}))`; see
    :func:`rlverify.reference.clip_grad_norm`.

    The same gradients and the same total norm as :func:`torch.nn.utils.clip_grad_norm_` on
    parameters holding these gradients, bit for bit, including its handling of non-finite norms
    (an infinite norm scales every gradient by 0, so finite entries become 0 and infinite ones NaN;
    a NaN norm makes every gradient NaN). It takes the gradients themselves (``p.grad``), not
    the parameters.

    When every gradient is a float32 CPU tensor (the agents' case) the norm comes back to the
    host once, the coefficient is worked out there in float32 exactly as torch evaluates it
    (``max_norm`` times the reciprocal of ``norm + 1e-6``), and the gradients are touched only
    when it is below 1 (torch multiplies them by 1.0 otherwise): about a third of
    ``clip_grad_norm_``'s time on the agents' networks. Any other dtype or device goes through
    :func:`torch.nn.utils.get_total_norm` and :func:`torch.nn.utils.clip_grads_with_norm_`
    themselves, without a synchronisation.

    Args:
        gradients: ``g_k``, a sequence of floating-point tensors; scaled in place.
        max_norm: ``c > 0``; ``inf`` leaves every gradient as it is.

    Returns:
        The total norm ``‖g‖₂`` before clipping, a 0-d tensor (as ``clip_grad_norm_`` returns it;
        ``tensor(0.)`` for no gradients).
    """
    max_norm = _checks.positive("max_norm", max_norm, allow_infinity=True)
    if isinstance(gradients, Tensor) or not isinstance(gradients, Sequence):  # type: ignore[unreachable]
        raise TypeError(f"gradients must be a sequence of tensors, got {type(gradients).__name__}")
    grads = list(gradients)
    lean = True  # every gradient a float32 CPU tensor outside autograd
    for k, g in enumerate(grads):
        if not isinstance(g, Tensor):
            raise TypeError(f"gradients[{k}] must be a torch.Tensor, got {type(g).__name__}")
        if g.dtype is not torch.float32:
            if not g.is_floating_point():
                raise ValueError(
                    f"gradients[{k}] must be a floating-point tensor, got dtype {g.dtype}"
                )
            lean = False
        elif g.requires_grad or not g.is_cpu:
            lean = False
    if not grads:
        return torch.tensor(0.0)
    if lean:
        return _clip_float32_cpu(grads, max_norm)
    with torch.no_grad():
        total = torch.nn.utils.get_total_norm(grads)
        holders = [_Holder(g) for g in grads]
        torch.nn.utils.clip_grads_with_norm_(holders, max_norm, total)  # type: ignore[arg-type]
    return total


def _clip_float32_cpu(grads: list[Tensor], max_norm: float) -> Tensor:
    # get_total_norm's arithmetic: the norm of each tensor, then the norm of those norms.
    total: Tensor = torch.linalg.vector_norm(
        torch.stack([torch.linalg.vector_norm(g) for g in grads])
    )
    with np.errstate(all="ignore"):  # an infinite or NaN norm gives a coefficient of 0 or NaN
        shifted = np.float32(total.item()) + np.float32(1e-6)
        coefficient = (np.float32(1.0) / shifted) * np.float32(max_norm)
    if coefficient < 1.0 or math.isnan(coefficient):
        for g in grads:
            g.mul_(float(coefficient))
    return total
