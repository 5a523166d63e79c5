"""Tests of the DDPG actor loss L = −1/N Σ Q(s_i, π(s_i))."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given

from rlverify.registry import Case
from rlverify.testing.strategies import actor_loss_cases
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    close,
    implementations,
    needs_torch,
)

NAME = "actor_loss"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on random small networks."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("actor_loss", implementations(NAME))
@given(case=actor_loss_cases())
def test_is_minus_the_mean_critic_value_of_the_actors_actions(
    actor_loss: Implementation, case: Case
) -> None:
    """L = −mean_i Q(s_i, π(s_i)): evaluated by hand with the reference networks.

    The sign makes minimising the loss the same as maximising the critic's value (gradient
    ascent on Q, as the handout's §3.4.2 asks).
    """
    (loss,) = actor_loss(case)
    actor, critic = case["actor"].numpy_actor(), case["critic"].numpy_critic()
    expected = -np.mean(critic(case["states"], actor(case["states"])))
    scale = case["critic"].magnitude() * case["actor"].magnitude()
    assert close(loss, expected, actor_loss.dtype, scale, ulps=16)


@verifies
@needs_torch
def test_torch_gradient_flows_into_the_actor_through_the_critic() -> None:
    """Backpropagating the loss reaches the actor's parameters through the action.

    ∂L/∂θ^π = −1/N Σ ∇_a Q · ∇_θ π is non-zero for a critic that depends on the action.
    """
    import torch

    from rlverify.torch import actor_loss

    torch.manual_seed(0)
    actor = torch.nn.Linear(3, 2)
    critic = torch.nn.Linear(5, 1)
    loss = actor_loss(
        torch.randn(8, 3), actor=actor, critic=lambda s, a: critic(torch.cat([s, a], dim=1))
    )
    loss.backward()
    assert actor.weight.grad is not None and bool(actor.weight.grad.abs().sum() > 0)


@verifies
@pytest.mark.parametrize("actor_loss", implementations(NAME))
def test_rejects_an_actor_returning_one_action_for_the_whole_batch(
    actor_loss: Implementation,
) -> None:
    """An actor whose output is not [B, A] is refused, naming the actor and the shape it returned."""

    library, dtype = actor_loss.library, actor_loss.dtype
    impl = actor_loss.function
    if library == "torch":
        import torch

        states: Any = torch.zeros(4, 2, dtype=getattr(torch, dtype))
    else:
        states = np.zeros((4, 2))
    with pytest.raises(ValueError, match=r"actor must map states .* returned shape \(2,\)"):
        impl(states, actor=lambda s: s[0], critic=lambda s, a: a[:, 0])


@verifies
@pytest.mark.parametrize("actor_loss", implementations(NAME))
@given(case=actor_loss_cases())
def test_every_bad_argument_is_named(actor_loss: Implementation, case: Case) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(NAME, actor_loss, case, batch=("states",), empty="states")


@verifies
@pytest.mark.parametrize("actor_loss", implementations(NAME))
def test_rejects_a_critic_returning_a_matrix(actor_loss: Implementation) -> None:
    """A critic whose output is [B, B] (a broadcast accident) is refused, naming the critic."""

    library, dtype = actor_loss.library, actor_loss.dtype
    impl = actor_loss.function
    if library == "torch":
        import torch

        states: Any = torch.zeros(4, 2, dtype=getattr(torch, dtype))
    else:
        states = np.zeros((4, 2))
    with pytest.raises(
        ValueError,
        match=r"critic must return values of shape \[B\] or \[B, 1\] = \(4,\) or \(4, 1\), returned shape \(4, 4\)",
    ):
        impl(states, actor=lambda s: s[:, :1], critic=lambda s, a: a @ a.T)
