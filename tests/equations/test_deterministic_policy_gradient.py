"""Tests of the deterministic policy gradient Δθ = 1/N Σ ∇_a Q(s, a)|_{a=π(s)} ∇_θ π(s)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.testing.strategies import Case, dpg_cases, float_arrays
from tests.helpers import TORCH_DTYPES, assert_cross_check, needs_torch

NAME = "deterministic_policy_gradient"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """Autograd (torch) agrees with the explicit chain rule on NumPy Jacobians (reference).

    Two different ways to the same derivative: one differentiates the loss numerically exact by
    reverse mode, the other multiplies ∇_a Q and ∇_θ π written out layer by layer.
    """
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@pytest.mark.verifies(NAME, "actor_loss")
@given(case=dpg_cases())
def test_reference_is_minus_the_gradient_of_the_actor_loss(case: Case) -> None:
    """The explicit chain rule equals −∇_θ actor_loss, measured by central differences.

    actor_loss = −1/N Σ Q(s_i, π(s_i; θ)); by the chain rule its gradient is −1/N Σ ∇_a Q ∇_θ π,
    the negative of the policy gradient. A central difference with h = 1e-6 is accurate to about
    h² times the third derivative, far below the tolerance.
    """
    actor, critic = case["actor"].numpy_actor(), case["critic"].numpy_critic()
    states = case["states"]
    gradient = reference.deterministic_policy_gradient(states, actor=actor, critic=critic)
    h = 1e-6
    for theta, g in zip(actor.parameters(), gradient):
        numeric = np.zeros_like(theta)
        for index in np.ndindex(theta.shape):
            saved = theta[index]
            theta[index] = saved + h
            up = reference.actor_loss(states, actor=actor, critic=critic)
            theta[index] = saved - h
            down = reference.actor_loss(states, actor=actor, critic=critic)
            theta[index] = saved
            numeric[index] = -(up - down) / (2 * h)
        np.testing.assert_allclose(g, numeric, rtol=1e-5, atol=1e-7)


@pytest.mark.verifies(NAME, "actor_loss")
@needs_torch
@given(case=dpg_cases())
def test_torch_is_minus_the_gradient_of_the_torch_actor_loss(case: Case) -> None:
    """The torch policy gradient is −∇_θ of rlverify.torch.actor_loss, by backward()."""
    import torch

    from rlverify.testing.torch_networks import torch_actor, torch_critic
    from rlverify.torch import actor_loss, deterministic_policy_gradient

    actor = torch_actor(case["actor"], torch.float64)
    critic = torch_critic(case["critic"], torch.float64)
    states = torch.tensor(case["states"])
    gradient = deterministic_policy_gradient(states, actor=actor, critic=critic)
    actor_loss(states, actor=actor, critic=critic).backward()
    for p, g in zip(actor.parameters(), gradient):
        assert p.grad is not None
        torch.testing.assert_close(g, -p.grad, rtol=1e-12, atol=1e-12)


@verifies
@needs_torch
@given(case=dpg_cases())
def test_torch_leaves_every_grad_attribute_untouched(case: Case) -> None:
    """Computing the policy gradient writes no ``.grad``: neither the critic's nor the actor's.

    The DPG only needs ∇_a Q, not ∇ of the critic's parameters; accumulating into the critic's
    gradients would corrupt its next update.
    """
    import torch

    from rlverify.testing.torch_networks import torch_actor, torch_critic
    from rlverify.torch import deterministic_policy_gradient

    actor = torch_actor(case["actor"], torch.float64)
    critic = torch_critic(case["critic"], torch.float64)
    marker = [torch.full_like(p, 7.0) for p in critic.parameters()]
    for p, m in zip(critic.parameters(), marker):
        p.grad = m.clone()
    deterministic_policy_gradient(torch.tensor(case["states"]), actor=actor, critic=critic)
    for p, m in zip(critic.parameters(), marker):
        assert p.grad is not None and torch.equal(p.grad, m)
    assert all(p.grad is None for p in actor.parameters())


# --- a closed form: linear actor, quadratic critic ----------------------------------------------


class LinearActor:
    """π(s) = W s + b, with ∂π_k/∂W_jl = δ_kj s_l and ∂π_k/∂b_j = δ_kj."""

    def __init__(self, W: np.ndarray, b: np.ndarray) -> None:
        self.W, self.b = W, b

    def __call__(self, states: np.ndarray) -> np.ndarray:
        actions: np.ndarray = states @ self.W.T + self.b
        return actions

    def parameters(self) -> list[np.ndarray]:
        return [self.W, self.b]

    def parameter_jacobian(self, state: np.ndarray) -> list[np.ndarray]:
        A = self.W.shape[0]
        eye = np.eye(A)
        return [eye[:, :, None] * state[None, None, :], eye]


class QuadraticCritic:
    """Q(s, a) = −½ (a − K s)ᵀ H (a − K s), with ∇_a Q = −H (a − K s) for symmetric H."""

    def __init__(self, K: np.ndarray, H: np.ndarray) -> None:
        self.K, self.H = K, H

    def __call__(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        gap = actions - states @ self.K.T
        values: np.ndarray = -0.5 * np.einsum("bi,ij,bj->b", gap, self.H, gap)
        return values

    def action_gradient(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        gradient: np.ndarray = -self.H @ (action - self.K @ state)
        return gradient


@st.composite
def linear_quadratic(draw: st.DrawFn) -> dict[str, Any]:
    B, F, A = draw(st.integers(1, 8)), draw(st.integers(1, 3)), draw(st.integers(1, 3))
    root = draw(float_arrays((A, A), -1.0, 1.0))
    return {
        "states": draw(float_arrays((B, F), -2.0, 2.0)),
        "W": draw(float_arrays((A, F), -1.0, 1.0)),
        "b": draw(float_arrays(A, -1.0, 1.0)),
        "K": draw(float_arrays((A, F), -1.0, 1.0)),
        "H": root @ root.T + np.eye(A),
    }


def _closed_form(p: dict[str, Any]) -> list[np.ndarray]:
    """ΔW = 1/N Σ g_i s_iᵀ, Δb = 1/N Σ g_i, with g_i = −H(W s_i + b − K s_i)."""
    s = p["states"]
    g = -(s @ p["W"].T + p["b"] - s @ p["K"].T) @ p["H"].T
    return [g.T @ s / len(s), g.mean(axis=0)]


@verifies
@given(p=linear_quadratic())
def test_reference_matches_the_closed_form_for_a_linear_actor_and_quadratic_critic(
    p: dict[str, Any],
) -> None:
    """For π(s) = Ws + b and Q = −½(a − Ks)ᵀH(a − Ks): ΔW = 1/N Σ g_i s_iᵀ and Δb = 1/N Σ g_i,
    with g_i = ∇_a Q = −H(Ws_i + b − Ks_i).

    The formula's two factors have closed forms here: ∇_a Q is linear in a and ∇_θ π is the state
    (for W) or the identity (for b).
    """
    gradient = reference.deterministic_policy_gradient(
        p["states"], actor=LinearActor(p["W"], p["b"]), critic=QuadraticCritic(p["K"], p["H"])
    )
    for got, expected in zip(gradient, _closed_form(p)):
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10)


@verifies
@needs_torch
@given(p=linear_quadratic())
def test_torch_matches_the_closed_form_for_a_linear_actor_and_quadratic_critic(
    p: dict[str, Any],
) -> None:
    """The same closed form, through autograd on an ``nn.Linear`` actor and a quadratic critic."""
    import torch

    from rlverify.torch import deterministic_policy_gradient

    A, F = p["W"].shape
    actor = torch.nn.Linear(F, A, dtype=torch.float64)
    with torch.no_grad():
        actor.weight.copy_(torch.tensor(p["W"]))
        actor.bias.copy_(torch.tensor(p["b"]))
    K, H = torch.tensor(p["K"]), torch.tensor(p["H"])

    def critic(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        gap = a - s @ K.T
        return -0.5 * torch.einsum("bi,ij,bj->b", gap, H, gap)

    gradient = deterministic_policy_gradient(torch.tensor(p["states"]), actor=actor, critic=critic)
    for got, expected in zip(gradient, _closed_form(p)):
        np.testing.assert_allclose(got.numpy(), expected, rtol=1e-10, atol=1e-10)


@verifies
def test_reference_is_zero_where_the_actor_already_maximises_the_critic() -> None:
    """If π(s) = argmax_a Q(s, a) for every state, ∇_a Q vanishes at π(s) and so does Δθ.

    With π(s) = K s (W = K, b = 0) the quadratic critic's maximum is attained exactly.
    """
    K = np.array([[0.5, -1.0]])
    states = np.array([[1.0, 2.0], [-3.0, 0.5]])
    gradient = reference.deterministic_policy_gradient(
        states, actor=LinearActor(K.copy(), np.zeros(1)), critic=QuadraticCritic(K, np.eye(1))
    )
    for g in gradient:
        np.testing.assert_array_equal(g, 0.0)


@verifies
@needs_torch
def test_torch_rejects_an_actor_that_is_not_a_module() -> None:
    """The torch policy gradient needs the actor's parameters, so the actor must be an nn.Module."""
    import torch

    from rlverify.torch import deterministic_policy_gradient

    with pytest.raises(TypeError, match=r"actor must be a torch\.nn\.Module, got function"):
        deterministic_policy_gradient(
            torch.zeros(2, 1),
            actor=lambda s: s,  # type: ignore[arg-type]
            critic=lambda s, a: a[:, 0],
        )
