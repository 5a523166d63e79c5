"""ε-greedy action selection and its linear schedule (handout §2.1.7), the NumPy reference."""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike

from rlverify.reference import _checks
from rlverify.reference._checks import IntArray

__all__ = ["epsilon_greedy", "linear_schedule"]


def epsilon_greedy(q_values: ArrayLike, *, epsilon: float, rng: np.random.Generator) -> IntArray:
    r"""Pick the greedy action with probability ``1 − ε`` and a uniform one with probability ``ε``.

    .. math::
        a = \begin{cases} \arg\max_{a'} Q(s, a') & \text{with probability } 1 - \epsilon \\
                          \text{uniform on } \{0, \dots, A - 1\} & \text{with probability } \epsilon
            \end{cases}

    so the greedy action is taken with probability ``1 − ε + ε / A`` (Sutton & Barto 2018, §2.2).
    Ties in the argmax go to the lowest action index.

    Args:
        q_values: ``Q(s, ·)``, shape ``[B, A]``.
        epsilon: ``ε`` in [0, 1].
        rng: the source of randomness, a :class:`numpy.random.Generator`.

    Returns:
        One action per row, shape ``[B]``, int64.
    """
    epsilon = _checks.unit_interval("epsilon", epsilon)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    q = _checks.floats("q_values", q_values, 2)
    B, A = q.shape
    if A == 0:
        raise ValueError(f"q_values needs at least one action, got shape {q.shape}")
    actions = np.empty(B, dtype=np.int64)
    for i in range(B):
        if rng.random() < epsilon:
            actions[i] = rng.integers(A)
        else:
            actions[i] = int(np.argmax(q[i]))
    return actions


def _count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def linear_schedule(start: float, end: float, duration: int, step: int) -> float:
    r"""A value that moves linearly from ``start`` to ``end`` over ``duration`` steps, then stays.

    .. math::
        \epsilon_t = \epsilon_0 + \min\!\left(\tfrac{t}{T}, 1\right) (\epsilon_{end} - \epsilon_0)

    For a decaying schedule (``end ≤ start``) this is
    :math:`\max(\epsilon_{end}, \epsilon_0 + t\,(\epsilon_{end} - \epsilon_0)/T)`, the form of Mnih et
    al. (2015); the clipped fraction also serves a rising schedule.

    Args:
        start: ``ε_0``, the value at step 0.
        end: ``ε_end``, the value from step ``T`` on.
        duration: ``T``, a positive number of steps.
        step: ``t``, a step count ≥ 0.

    Returns:
        ``ε_t``, a float.
    """
    eps_0 = _checks.finite_real("start", start)
    eps_end = _checks.finite_real("end", end)
    T = _count("duration", duration, 1)
    t = _count("step", step, 0)
    if t >= T:
        return eps_end  # min(t/T, 1) = 1: the ramp is over
    value = eps_0 + (t / T) * (eps_end - eps_0)
    # Rounding must not carry the value past either end point.
    return min(max(value, min(eps_0, eps_end)), max(eps_0, eps_end))
