"""A step's *wiring*: one way to connect the handout's equations into an update step.

:class:`Wiring` holds what every algorithm's step decides (which flag masks the bootstrap, where the
bootstrap is read, the loss, the clipping, which optimisers keep their gradients); each algorithm's
record extends it with its own choices (``rlverify.registry.steps.dqn.DQNWiring``, ...). The
defaults are the handout's; a bug hypothesis is a wiring with one field changed.

This module uses NumPy only (it uses nothing at all).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["Loss", "Mask", "Wiring"]

Mask = Literal["terminated", "done", "none", "inverted", "terminal_before_limit", "truncated"]
Loss = Literal["mse", "huber", "sum", "broadcast"]


@dataclass(frozen=True)
class Wiring:
    """How a step connects the equations, in what every algorithm shares. The defaults are the
    handout's; a bug hypothesis changes one field."""

    mask: Mask = "terminated"
    """The bootstrap mask ``m`` in ``y = r + γ·m·V``: ``1 − terminated`` (right); ``1 − (terminated ∨
    truncated)`` (``"done"``); 1 (``"none"``); ``terminated`` (``"inverted"``); ``1 − (terminated
    ∧ ¬truncated)`` (``"terminal_before_limit"``: a terminal state reached at the time limit
    bootstraps); ``1 − truncated`` (``"truncated"``)."""
    next_states: Literal["next", "current"] = "next"
    """Where the bootstrap value is read: at ``s'``, or at ``s``."""
    reward: Literal["reward", "zero"] = "reward"
    gamma: float | None = None
    """The discount used; ``None`` is the argument."""
    loss: Loss = "mse"
    """Mean squared TD error; Huber (δ = 1); the sum instead of the mean; ``"broadcast"``: a ``[B, 1]``
    prediction against a ``[B]`` target, averaged over all ``B²`` pairs."""
    clip: float | None = None
    """Gradient-norm clipping of the (critic's) gradient, ``g · min(1, c / (‖g‖ + 1e-6))``."""
    accumulate: frozenset[str] = frozenset()
    """Optimisers whose ``.grad`` is not cleared before the backward pass: they apply the gradient
    left over from the previous call plus this one's."""
    target_gradient: bool = False
    """The target is computed with gradient and back-propagated into whatever makes it."""
