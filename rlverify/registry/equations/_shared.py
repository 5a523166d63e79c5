"""What several records share: common symbols, the handout's two errata, a tolerance scale, and the
actor-critic inputs of the DDPG and TD3 records."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.cases import Case, MLPParams, bench_mlp
from rlverify.registry.record import Symbol
from rlverify.registry.strategies import batch_sizes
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


def state_action_sizes() -> st.SearchStrategy[tuple[int, int, int]]:
    """A batch size, a number of state features and of action dimensions."""
    return st.tuples(batch_sizes(16), st.integers(1, 4), st.integers(1, 3))


def critic_values(
    params: MLPParams, states: Any, actions: Any, *, swapped: bool = False
) -> NDArray[np.float64]:
    """A critic's values at (states, actions), [B]; ``swapped`` calls it as Q(actions, states)."""
    first, second = (actions, states) if swapped else (states, actions)
    x = np.concatenate(
        [np.asarray(first, dtype=np.float64), np.asarray(second, dtype=np.float64)], axis=1
    )
    return np.asarray(params.numpy_network().forward(x)[:, 0], dtype=np.float64)


def bench_actor_critic(rng: np.random.Generator) -> tuple[MLPParams, MLPParams]:
    """An actor 3 → 32 → 32 → 1 and a critic [3 + 1] → 32 → 32 → 1."""
    return bench_mlp(rng, [3, 32, 32, 1], tanh_out=True), bench_mlp(
        rng, [4, 32, 32, 1], critic_state=3
    )
