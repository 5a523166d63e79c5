"""What several records share: common symbols, the handout's two errata, a tolerance scale."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rlverify.registry.cases import Case
from rlverify.registry.record import Symbol
from rlverify.registry.tolerance import UlpTolerance, scale_of

GAMMA = Symbol(r"\gamma", "gamma", "discount factor, in [0, 1]")
REWARD = Symbol("r", "reward", "immediate reward, [B]")
DONE = Symbol(
    "d", "terminated", "Gymnasium's terminated flag, boolean [B]; truncated transitions bootstrap"
)
MISPLACED_SQUARE = (
    "The handout prints the square on the target alone, {printed}. That is a misplaced parenthesis: "
    "the text calls it the mean squared error between predicted and target Q-values, so the square "
    "belongs to the whole difference. rlverify implements the mean squared TD error (without rlax's "
    "factor ½)."
)
NO_TERMINAL = (
    "The handout writes the target without the factor (1 − d). At a terminal state there is no next "
    "state to bootstrap from, so rlverify multiplies the bootstrap term by (1 − d), where d is "
    "Gymnasium's terminated flag (not truncated)."
)
LOSS_GRADIENT_WHY = "one subtraction and one scaling per entry: a few ulps of |Q| + |y|."


def mse_scale(*names: str) -> Callable[[Case], float]:
    """Summing B squares loses about B ulps of the largest square."""
    return lambda case: (
        (np.shape(case[names[0]])[0] + 4) * sum(scale_of([case[name]]) for name in names) ** 2
    )


def mse_loss_tolerance() -> UlpTolerance:
    """The value tolerance of a mean squared error between ``q_values`` and ``target`` (the DQN loss
    and the DDPG critic loss)."""
    return UlpTolerance(
        4,
        mse_scale("q_values", "target"),
        "B squared differences summed: the rounding error grows with B times the largest square.",
    )
