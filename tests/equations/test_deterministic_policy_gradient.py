"""Tests of the deterministic policy gradient Δθ = 1/N Σ ∇_a Q(s, a)|_{a=π(s)} ∇_θ π(s)."""

from __future__ import annotations

import importlib.util
import itertools
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.reference.networks import Activation
from rlverify.registry import Case
from rlverify.testing.strategies import dpg_cases, float_arrays
from tests.helpers import (
    TORCH_DTYPES,
    Implementation,
    assert_bad_arguments_are_named,
    assert_cross_check,
    implementations,
    needs_torch,
)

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

    from rlverify.registry.torch_networks import torch_actor, torch_critic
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

    from rlverify.registry.torch_networks import torch_actor, torch_critic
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


@verifies
@pytest.mark.parametrize("deterministic_policy_gradient", implementations(NAME))
@given(case=dpg_cases())
def test_every_bad_argument_is_named(
    deterministic_policy_gradient: Implementation, case: Case
) -> None:
    """Any argument of the wrong rank, of the wrong batch length, not finite (reference) or not a
    tensor (torch) is refused with an error that names that argument."""
    assert_bad_arguments_are_named(
        NAME, deterministic_policy_gradient, case, batch=("states",), empty="states"
    )


# --- the reference's networks: the Jacobians the chain rule multiplies --------------------------


@st.composite
def networks(draw: st.DrawFn) -> tuple[Any, np.ndarray]:
    from rlverify.reference import MLP

    sizes = draw(st.lists(st.integers(1, 4), min_size=2, max_size=4))
    kinds: list[Activation] = ["tanh", "relu", "identity"]
    hidden, output = draw(st.sampled_from(kinds)), draw(st.sampled_from(kinds))
    weights = [draw(float_arrays((o, i), -1.0, 1.0)) for i, o in itertools.pairwise(sizes)]
    biases = [draw(float_arrays(o, -1.0, 1.0)) for o in sizes[1:]]
    x = draw(float_arrays(sizes[0], -2.0, 2.0))
    return MLP(weights, biases, hidden_activation=hidden, output_activation=output), x


@verifies
@given(net=networks())
def test_reference_network_jacobians_match_central_differences(net: tuple[Any, np.ndarray]) -> None:
    """The hand-written backpropagation of the reference MLP gives ∂out/∂θ and ∂out/∂x equal to
    central differences, for tanh, ReLU and identity layers.

    The policy gradient's reference is only as good as these two Jacobians (∇_θ π and ∇_a Q). A
    ReLU kink within h of a pre-activation would make the difference one-sided, so such draws are
    discarded.
    """
    network, x = net
    h = 1e-6
    _, pre = network._forward(x)
    assume(all(np.all(np.abs(z) > 1e-3) for z in pre))
    d_params, d_input = network.jacobian(x)
    for theta, jacobian in zip(network.parameters(), d_params):
        for index in np.ndindex(theta.shape):
            saved = theta[index]
            theta[index] = saved + h
            up = network.forward(x[None])[0]
            theta[index] = saved - h
            down = network.forward(x[None])[0]
            theta[index] = saved
            np.testing.assert_allclose(
                jacobian[:, index[0]] if len(index) == 1 else jacobian[:, index[0], index[1]],
                (up - down) / (2 * h),
                atol=1e-6,
            )
    for i in range(x.shape[0]):
        step = np.zeros_like(x)
        step[i] = h
        numeric = (network.forward((x + step)[None])[0] - network.forward((x - step)[None])[0]) / (
            2 * h
        )
        np.testing.assert_allclose(d_input[:, i], numeric, atol=1e-6)


@verifies
def test_reference_networks_refuse_parameters_that_do_not_chain() -> None:
    """Layers that do not fit together, a critic with more than one output, or a state width that
    leaves no room for the action are refused, naming the layer or the width."""
    from rlverify.reference import MLP, MLPCritic

    w2, b2 = np.zeros((2, 3)), np.zeros(2)
    with pytest.raises(
        ValueError, match=r"one bias per weight matrix .* got 2 weights and 1 biases"
    ):
        MLP([w2, w2], [b2])
    with pytest.raises(ValueError, match=r"at least one layer, got 0 weights"):
        MLP([], [])
    with pytest.raises(
        ValueError, match=r"layer 0: weight shape \(2, 3\) does not fit bias \(3,\)"
    ):
        MLP([w2], [np.zeros(3)])
    with pytest.raises(
        ValueError, match=r"layer 1: weight shape \(1, 3\) does not follow layer 0's \(2, 3\)"
    ):
        MLP([w2, np.zeros((1, 3))], [b2, np.zeros(1)])
    with pytest.raises(
        ValueError, match=r"layer 2: weight shape \(1, 4\) does not follow layer 1's \(2, 2\)"
    ):
        MLP([w2, np.zeros((2, 2)), np.zeros((1, 4))], [b2, b2, np.zeros(1)])
    with pytest.raises(ValueError, match=r"weights\[0\] must have 2 dimension"):
        MLP([np.zeros(3)], [b2])
    with pytest.raises(ValueError, match=r"biases\[0\] must have 1 dimension"):
        MLP([w2], [np.zeros((2, 1))])
    with pytest.raises(ValueError, match=r"x has 2 features, the network takes 3"):
        MLP([w2], [b2]).forward(np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"a critic has one output, this network has 2"):
        MLPCritic(MLP([w2], [b2]), 1)
    one = MLP([np.zeros((1, 3))], [np.zeros(1)])
    assert MLPCritic(one, 0).state_features == 0  # a critic of the action alone is allowed
    for width in (3, -1):
        with pytest.raises(
            ValueError, match=rf"state_features={width} leaves no room for an action in 3 inputs"
        ):
            MLPCritic(one, width)


@verifies
def test_reference_network_defaults_are_tanh_hidden_and_identity_output() -> None:
    """Without activation arguments an MLP has tanh hidden layers and a linear output: on a
    one-unit chain with unit weights, x ↦ tanh(x)."""
    from rlverify.reference import MLP

    one = np.ones((1, 1))
    network = MLP([one, one], [np.zeros(1), np.zeros(1)])
    np.testing.assert_allclose(network.forward(np.array([[0.5], [-3.0]])), np.tanh([[0.5], [-3.0]]))


@verifies
@needs_torch
def test_torch_returns_zeros_for_frozen_and_unused_parameters() -> None:
    """One gradient per actor parameter, in order: a frozen parameter (requires_grad False) or one
    the forward pass never uses gets zeros, and the others still get −∇_θ actor_loss."""
    import torch

    from rlverify.torch import actor_loss, deterministic_policy_gradient

    class Actor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.linear = torch.nn.Linear(2, 1)
            self.unused = torch.nn.Parameter(torch.ones(3))

        def forward(self, s: torch.Tensor) -> torch.Tensor:
            out: torch.Tensor = self.linear(s)
            return out

    torch.manual_seed(0)
    actor = Actor()
    actor.linear.bias.requires_grad_(False)
    states = torch.randn(5, 2)

    def critic(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return -(a - s[:, :1]).square().squeeze(1)

    names = [name for name, _ in actor.named_parameters()]
    gradient = dict(zip(names, deterministic_policy_gradient(states, actor=actor, critic=critic)))
    weight, bias, unused = gradient["linear.weight"], gradient["linear.bias"], gradient["unused"]
    assert torch.equal(bias, torch.zeros(1)) and torch.equal(unused, torch.zeros(3))
    actor_loss(states, actor=actor, critic=critic).backward()
    assert actor.linear.weight.grad is not None
    torch.testing.assert_close(weight, -actor.linear.weight.grad)
    frozen = torch.nn.Linear(2, 1).requires_grad_(False)
    assert all(
        torch.equal(g, torch.zeros_like(g))
        for g in deterministic_policy_gradient(states, actor=frozen, critic=critic)
    )


@verifies
def test_reference_relu_has_derivative_zero_at_its_kink() -> None:
    """At a ReLU pre-activation of exactly 0 the reference takes the derivative 0 (ReLU's
    subgradient convention, the one torch's autograd uses), so no gradient flows through a unit
    sitting on its kink; the central differences above avoid the kink and cannot see this."""
    from rlverify.reference import MLP

    network = MLP(
        [np.array([[1.0, -1.0]]), np.array([[2.0]])],
        [np.zeros(1), np.zeros(1)],
        hidden_activation="relu",
        output_activation="identity",
    )
    x = np.array([0.5, 0.5])  # the hidden pre-activation is 0.5 − 0.5 = 0
    d_params, d_input = network.jacobian(x)
    np.testing.assert_array_equal(d_input, np.zeros((1, 2)))
    np.testing.assert_array_equal(d_params[0], np.zeros((1, 1, 2)))  # ∂out/∂W_1
    np.testing.assert_array_equal(d_params[1], np.zeros((1, 1)))  # ∂out/∂b_1
    if importlib.util.find_spec("torch") is not None:  # the same convention as torch
        import torch

        z = torch.zeros(1, requires_grad=True)
        torch.relu(z).sum().backward()
        assert z.grad is not None and float(z.grad) == 0.0


@verifies
def test_reference_network_names_a_bad_input() -> None:
    """An input batch that is not finite is refused, naming ``x`` (the network's argument)."""
    from rlverify.reference import MLP

    network = MLP([np.ones((1, 2))], [np.zeros(1)])
    with pytest.raises(ValueError, match=r"^x must be finite"):
        network.forward(np.array([[0.0, np.nan]]))


class _BatchLosingActor(LinearActor):
    """A linear actor whose call returns one action for the whole batch (the first state's)."""

    def __call__(self, states: np.ndarray) -> np.ndarray:
        first: np.ndarray = super().__call__(states)[0]
        return first


@verifies
def test_reference_names_an_actor_that_loses_the_batch() -> None:
    """An actor that returns one action for the whole batch instead of ``[B, A]`` is refused before
    any Jacobian is taken, naming ``actor`` and the shape it returned."""
    K = np.array([[0.5, -1.0]])
    with pytest.raises(ValueError, match=r"^actor must map states .*returned shape \(1,\)$"):
        reference.deterministic_policy_gradient(
            np.ones((3, 2)),
            actor=_BatchLosingActor(K.copy(), np.zeros(1)),
            critic=QuadraticCritic(K, np.eye(1)),
        )


class _GradientIn(QuadraticCritic):
    """A third of the quadratic critic's action gradient, computed and returned in ``dtype``, or
    rounded to float64 from it (``rounded=True``); only the gradient is used by the reference."""

    def __init__(self, K: np.ndarray, H: np.ndarray, dtype: Any, rounded: bool) -> None:
        super().__init__(K, H)
        self.dtype, self.rounded = dtype, rounded

    def action_gradient(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        gradient: np.ndarray[Any, np.dtype[Any]] = (
            super().action_gradient(state, action).astype(self.dtype) / 3
        )
        return gradient.astype(np.float64) if self.rounded else gradient


@verifies
@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.longdouble])
def test_reference_computes_in_float64_whatever_the_critics_gradient_dtype(dtype: Any) -> None:
    """The reference works in float64: a critic's action gradient of another dtype (half, single,
    or extended precision where NumPy has it) is taken as its value in float64, so the policy
    gradient equals, bit for bit and as float64, the one from that gradient rounded to float64."""
    rng = np.random.default_rng(3)
    K, H = rng.normal(size=(2, 3)), np.array([[2.0, 0.5], [0.5, 1.0]])
    states = rng.normal(size=(8, 3))
    actor = LinearActor(rng.normal(size=(2, 3)), rng.normal(size=2))
    got = reference.deterministic_policy_gradient(
        states, actor=actor, critic=_GradientIn(K, H, dtype, rounded=False)
    )
    expected = reference.deterministic_policy_gradient(
        states, actor=actor, critic=_GradientIn(K, H, dtype, rounded=True)
    )
    for g, e in zip(got, expected, strict=True):
        assert g.dtype == np.float64
        assert g.tobytes() == e.tobytes()
