"""Tests of the SAC actor loss L = 1/N Σ (α log π(ã_i | s_i) − min_k Q_k(s_i, ã_i)), ã
reparameterised."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given

from rlverify import reference
from rlverify.registry import Case
from rlverify.registry.equations.sac.actor_loss import sac_actor_loss_gradient
from rlverify.testing.strategies import sac_actor_loss_cases
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    assert_within_tolerance,
    implementations,
    needs_torch,
)

NAME = "sac_actor_loss"
verifies = pytest.mark.verifies(NAME)


def _sample(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """(ã, log π(ã | s)) from the reference, in float64."""
    mean, log_std = case["actor"].numpy_gaussian_actor()(case["states"])
    return reference.squashed_gaussian(mean, log_std, case["noise"])


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The torch implementation agrees with the NumPy reference on every drawn case, and its
    gradient in the actor's parameters with the explicit chain rule (the record's contract)."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("sac_actor_loss", implementations(NAME))
@given(case=sac_actor_loss_cases())
def test_alpha_zero_is_minus_the_smallest_critic_at_the_sampled_action(
    sac_actor_loss: Implementation, case: Case
) -> None:
    """With α = 0, L = −1/N Σ min_k Q_k(s_i, tanh(μ(s_i) + σ(s_i)ε_i)).

    What is left is the DDPG actor loss on the clipped double Q at the squashed sample: the largest
    critic, their mean, one critic alone, a sum over the batch or the sign flipped differ.
    """
    case = {**case, "alpha": 0.0}
    (loss,) = sac_actor_loss(case)
    actions, _ = _sample(case)
    values = [critic.numpy_critic()(case["states"], actions) for critic in case["critics"]]
    expected = -np.mean(np.min(values, axis=0))
    assert_within_tolerance(NAME, sac_actor_loss, case, [expected], [loss])


@verifies
@pytest.mark.parametrize("sac_actor_loss", implementations(NAME))
@given(case=sac_actor_loss_cases())
def test_the_loss_grows_by_alpha_times_the_mean_log_density(
    sac_actor_loss: Implementation, case: Case
) -> None:
    """L(α) − L(0) = α · 1/N Σ log π(ã_i | s_i), log π from squashed_gaussian.

    The loss is affine in α: an entropy term subtracted, left out, or a log-density without its
    tanh correction or averaged over the action dimensions, breaks the slope.
    """
    (loss,) = sac_actor_loss(case)
    (without,) = sac_actor_loss({**case, "alpha": 0.0})
    _, log_prob = _sample(case)
    expected = without + case["alpha"] * np.mean(log_prob)
    assert_within_tolerance(NAME, sac_actor_loss, case, [expected], [loss])


@verifies
@needs_torch
@given(case=sac_actor_loss_cases())
def test_torch_gradient_is_the_chain_rule_through_the_reparameterisation(case: Case) -> None:
    """∇_θ L by autograd equals the chain rule written out on the reference's Jacobians, in float64:
    the gradient reaches μ and log σ through the action the critics see and through log π.

    The chain rule (:func:`rlverify.registry.equations.sac.actor_loss.sac_actor_loss_gradient`)
    multiplies ∂L/∂μ = (2αa − g(1 − a²))/N and ∂L/∂log σ = (α(2aσε − 1) − g(1 − a²)σε)/N by the
    actor's Jacobians, g = ∇_a of the smallest critic. A sample detached before the critics, a
    log π computed from detached μ or σ, or a non-reparameterised sample keep the loss's value and
    change this gradient.
    """
    import torch

    from rlverify.registry.torch_networks import torch_critic, torch_gaussian_actor
    from rlverify.torch import sac_actor_loss

    actor = torch_gaussian_actor(case["actor"], torch.float64)
    critics = [torch_critic(critic, torch.float64) for critic in case["critics"]]
    loss = sac_actor_loss(
        torch.tensor(case["states"]),
        torch.tensor(case["noise"]),
        actor=actor,
        critics=critics,
        alpha=case["alpha"],
    )
    gradient = torch.autograd.grad(loss, list(actor.parameters()))
    for got, expected in zip(gradient, sac_actor_loss_gradient(case), strict=True):
        np.testing.assert_allclose(got.numpy(), expected, rtol=1e-9, atol=1e-11)


@verifies
@given(case=sac_actor_loss_cases())
def test_the_chain_rule_is_the_gradient_of_the_reference_loss(case: Case) -> None:
    """The chain rule equals central differences of rlverify.reference.sac_actor_loss in each
    actor parameter (h = 1e-6: accurate to about h² times the third derivative).

    This checks the oracle of the test above without torch.
    """
    actor = case["actor"].numpy_gaussian_actor()
    critics = [critic.numpy_critic() for critic in case["critics"]]

    def loss() -> float:
        return reference.sac_actor_loss(
            case["states"], case["noise"], actor=actor, critics=critics, alpha=case["alpha"]
        )

    h = 1e-6
    for theta, g in zip(actor.parameters(), sac_actor_loss_gradient(case), strict=True):
        numeric = np.zeros_like(theta)
        for index in np.ndindex(theta.shape):
            saved = theta[index]
            theta[index] = saved + h
            up = loss()
            theta[index] = saved - h
            down = loss()
            theta[index] = saved
            numeric[index] = (up - down) / (2 * h)
        np.testing.assert_allclose(g, numeric, rtol=1e-4, atol=1e-6)


@verifies
@pytest.mark.parametrize("sac_actor_loss", implementations(NAME))
@given(case=sac_actor_loss_cases())
def test_every_bad_argument_is_named(sac_actor_loss: Implementation, case: Case) -> None:
    """Any array argument of the wrong rank, of another batch length, not finite (reference) or
    not a tensor (torch) is refused with an error naming it; an empty batch names ``states``."""
    assert_bad_arguments_are_named(
        NAME, sac_actor_loss, case, batch=("states", "noise"), empty="states"
    )


@verifies
@pytest.mark.parametrize("sac_actor_loss", implementations(NAME))
@given(case=sac_actor_loss_cases())
def test_rejects_a_negative_temperature_and_noise_that_does_not_fit(
    sac_actor_loss: Implementation, case: Case
) -> None:
    """α < 0 is refused naming alpha and the value; noise of another action dimension than the
    actor's means names noise and both shapes; no critic at all names critics."""
    with pytest.raises(ValueError, match=r"^alpha must be >= 0, got -0\.5$"):
        sac_actor_loss({**case, "alpha": -0.5})
    wider = np.concatenate([case["noise"], case["noise"][:, :1]], axis=1)
    with pytest.raises(ValueError, match=r"^noise has shape \(\d+, \d+\) but actor returns means"):
        sac_actor_loss({**case, "noise": wider})
    with pytest.raises(ValueError, match=r"^critics is empty; give one critic or more$"):
        sac_actor_loss({**case, "critics": []})


def _call(implementation: Implementation, actor: Any) -> Any:
    """The loss on four zero states with ``actor`` (a function of NumPy arrays, wrapped for torch)
    and the critic Q(s, a) = a_0."""
    function = implementation.function
    if implementation.library == "numpy":
        return function(
            np.zeros((4, 2)),
            np.zeros((4, 1)),
            actor=actor,
            critics=[lambda s, a: a[:, 0]],
            alpha=0.2,
        )
    import torch

    dtype = getattr(torch, implementation.dtype)

    def torch_actor(s: Any) -> Any:
        output = actor(s.numpy())
        if isinstance(output, tuple):
            return tuple(torch.tensor(part, dtype=dtype) for part in output)
        return torch.tensor(output, dtype=dtype)

    return function(
        torch.zeros(4, 2, dtype=dtype),
        torch.zeros(4, 1, dtype=dtype),
        actor=torch_actor,
        critics=[lambda s, a: a[:, 0]],
        alpha=0.2,
    )


@verifies
@pytest.mark.parametrize("sac_actor_loss", implementations(NAME))
def test_rejects_an_actor_that_is_not_a_gaussian_over_the_batch(
    sac_actor_loss: Implementation,
) -> None:
    """An actor returning one array instead of (mean, log_std), a mean and a log_std of different
    shapes, or one row for the whole batch is refused, naming the actor and what it returned."""
    with pytest.raises(ValueError, match=r"^actor must return the pair \(mean, log_std\)"):
        _call(sac_actor_loss, lambda s: np.zeros((len(s), 1)))
    with pytest.raises(ValueError, match=r"^actor must map states .* one shape \[B, A\]"):
        _call(sac_actor_loss, lambda s: (np.zeros((len(s), 1)), np.zeros((len(s), 2))))
    with pytest.raises(ValueError, match=r"^actor must map states"):
        _call(sac_actor_loss, lambda s: (np.zeros((1, 1)), np.zeros((1, 1))))


@verifies
@pytest.mark.parametrize("sac_actor_loss", implementations(NAME))
def test_worked_example(sac_actor_loss: Implementation) -> None:
    """π ≡ (0, 0) and ε = 0 give ã = 0 and log π = −½ log 2π; with Q(s, a) = a_0 the loss is
    α · (−½ log 2π) − 0 = −0.1 log 2π at α = 0.2."""
    loss = _call(sac_actor_loss, lambda s: (np.zeros((len(s), 1)), np.zeros((len(s), 1))))
    assert math.isclose(float(loss), -0.1 * math.log(2 * math.pi), rel_tol=1e-6)


@verifies
@needs_torch
def test_torch_checks_without_reading_values() -> None:
    """On meta tensors (no values) the loss is a 0-d tensor: nothing waits for the device."""
    from rlverify.torch import sac_actor_loss
    from tests.helpers import meta_tensor

    B, A = 6, 2
    loss = sac_actor_loss(
        meta_tensor((B, 3)),
        meta_tensor((B, A)),
        actor=lambda s: (meta_tensor((B, A)), meta_tensor((B, A))),
        critics=[lambda s, a: meta_tensor((B, 1)), lambda s, a: meta_tensor((B,))],
        alpha=0.2,
    )
    assert loss.shape == () and loss.device.type == "meta"
