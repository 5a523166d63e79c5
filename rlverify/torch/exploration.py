"""ε-greedy action selection and its linear schedule (handout §2.1.7), the torch implementation."""

from __future__ import annotations

import numbers

import torch
from torch import Tensor

from rlverify.torch import _checks

__all__ = ["epsilon_greedy", "linear_schedule"]


def epsilon_greedy(q_values: Tensor, *, epsilon: float, rng: torch.Generator | None) -> Tensor:
    r"""Greedy with probability ``1 − ε``, uniform with probability ``ε``; see
    :func:`rlverify.reference.epsilon_greedy`.

    Every row draws one uniform number and one random action from ``rng`` (on the device of
    ``q_values``), whatever the outcome, so the stream of random numbers does not depend on the values.
    Ties go to the lowest index.

    Args:
        q_values: ``[B, A]``.
        epsilon: ``ε`` in [0, 1].
        rng: a :class:`torch.Generator` on the device of ``q_values``, or ``None`` for torch's global
            generator.

    Returns:
        ``[B]``, int64.
    """
    epsilon = _checks.unit_interval("epsilon", epsilon)
    if rng is not None and not isinstance(rng, torch.Generator):
        raise ValueError(f"rng must be a torch.Generator or None, got {type(rng).__name__}")
    _checks.tensor("q_values", q_values, 2)
    device = q_values.device
    if rng is not None and rng.device.type != device.type:
        raise ValueError(f"rng is on {rng.device} but q_values on {device}")
    B, A = q_values.shape
    if A == 0:
        raise ValueError(f"q_values needs at least one action, got shape {tuple(q_values.shape)}")
    # No torch.no_grad() needed: argmax, rand and randint make integer or fresh tensors that
    # autograd never tracks, whatever q_values requires.
    greedy = q_values.argmax(dim=1)
    explore = torch.rand(B, generator=rng, device=device) < epsilon
    uniform = torch.randint(A, (B,), generator=rng, device=device)
    return torch.where(explore, uniform, greedy)


def linear_schedule(start: float, end: float, duration: int, step: int) -> float:
    r"""Linear interpolation from ``start`` to ``end`` over ``duration`` steps, constant after; see
    :func:`rlverify.reference.linear_schedule`. Plain Python arithmetic: it runs once per step on the
    host, where a tensor would only add overhead.

    Returns:
        ``ε_t``, a float.
    """
    start = _checks.finite_real("start", start)
    end = _checks.finite_real("end", end)
    counts: tuple[tuple[str, object, int], ...] = (("duration", duration, 1), ("step", step, 0))
    for name, count, minimum in counts:
        if type(count) is int and count >= minimum:
            continue  # the common case, without the slower checks below
        if isinstance(count, bool) or not isinstance(count, numbers.Integral):
            raise ValueError(f"{name} must be an integer, got {count!r}")
        if count < minimum:
            raise ValueError(f"{name} must be >= {minimum}, got {count!r}")
    if step >= duration:
        return end
    value = start + (end - start) * (step / duration)
    low, high = (start, end) if start <= end else (end, start)
    return low if value < low else high if value > high else value
