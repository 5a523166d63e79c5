"""A step's *wiring*: one way to connect the handout's equations into an update step.

:class:`Wiring` holds what every algorithm's step decides (which flag masks the bootstrap, where the
bootstrap is read, the loss, the clipping, which optimisers keep their gradients); each algorithm's
record extends it with its own choices (``rlverify.registry.steps.dqn.DQNWiring``, ...). The
defaults are the handout's; a bug hypothesis is a wiring with one field changed.

This module uses NumPy only (it uses nothing at all).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

__all__ = ["Loss", "Mask", "TargetUpdate", "Wiring"]

Mask = Literal["terminated", "done", "none", "inverted", "terminal_before_limit", "truncated"]
Loss = Literal["mse", "huber", "sum", "broadcast"]


@dataclass(frozen=True)
class TargetUpdate:
    """A target-network update that a step makes inside itself, declared to
    :func:`~rlverify.testing.check_update` (``target_update=``) for a step whose contract otherwise
    leaves its target alone (DQN, Double DQN).

    On every ``every``-th call (counting from 1): ``θ' ← τθ + (1 − τ)θ'``, from the online weights
    after that call's gradient step (``order="after"``: CleanRL's order, and rlverify's agents'), or
    from the online weights the call started with, before its gradient step, whose target then
    uses the updated target network (``order="before"``: Stable-Baselines3's order, where the
    update in ``_on_step`` comes before ``train``). ``tau=1`` is a copy: ``TargetUpdate(every=N)``
    copies every N calls, ``TargetUpdate(tau=0.01)`` soft-updates on every call.
    """

    tau: float = 1.0
    every: int = 1
    order: Literal["after", "before"] = "after"

    def __post_init__(self) -> None:
        tau = self.tau
        if isinstance(tau, bool) or not isinstance(tau, (int, float)):
            raise TypeError(f"tau must be a number in (0, 1], got {type(tau).__name__}")
        if not (math.isfinite(tau) and 0.0 < tau <= 1.0):
            raise ValueError(f"tau must be in (0, 1], got {tau!r}")
        every = self.every
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be a whole number of calls, at least 1, got {every!r}")
        if self.order not in ("after", "before"):
            raise ValueError(f"order must be 'after' or 'before', got {self.order!r}")

    def due(self, index: int) -> bool:
        """Whether call ``index`` (from 0) updates the target."""
        return (index + 1) % self.every == 0

    def describe(self) -> str:
        how = "copied from" if self.tau == 1.0 else f"soft-updated (τ = {self.tau:g}) toward"
        when = (
            "every call"
            if self.every == 1
            else f"calls {self.every}, {2 * self.every}, ... (once every {self.every} calls)"
        )
        weights = (
            "the online weights after the call's gradient step"
            if self.order == "after"
            else "the online weights before the call's gradient step, which then uses it"
        )
        return f"{how} {weights}, on {when}"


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
    target_update: TargetUpdate | None = None
    """The target update the step declares making inside itself (``check_update``'s
    ``target_update=``); ``None``: whatever the algorithm's contract says."""
