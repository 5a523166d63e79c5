"""Small NumPy networks with hand-written derivatives, for the DDPG and SAC references.

The deterministic policy gradient needs two derivatives: of the critic with respect to the action, and of
the actor with respect to its parameters. Here both are written out by the chain rule, layer by layer,
so that the reference :func:`~rlverify.reference.deterministic_policy_gradient` owes nothing to
automatic differentiation. :class:`GaussianActor` is SAC's actor, a mean and a log standard deviation
per action, with the same derivatives.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from rlverify.reference import _checks
from rlverify.reference._checks import FloatArray

__all__ = [
    "MLP",
    "DifferentiableActor",
    "DifferentiableCritic",
    "GaussianActor",
    "MLPActor",
    "MLPCritic",
]

Activation = Literal["tanh", "relu", "identity"]


@runtime_checkable
class DifferentiableActor(Protocol):
    """A deterministic policy ``π(s; θ)`` that can say how its output moves with its parameters."""

    def __call__(self, states: FloatArray) -> FloatArray:
        """Actions for a batch of states: ``[B, F] -> [B, A]``."""
        ...

    def parameters(self) -> list[FloatArray]:
        """The parameter arrays ``θ``, in a fixed order."""
        ...

    def parameter_jacobian(self, state: FloatArray) -> list[FloatArray]:
        """``∂π(s)_k / ∂θ`` for one state ``[F]``: one array ``[A, *θ_j.shape]`` per parameter."""
        ...


@runtime_checkable
class DifferentiableCritic(Protocol):
    """An action-value function ``Q(s, a)`` that can say how it moves with the action."""

    def __call__(self, states: FloatArray, actions: FloatArray) -> FloatArray:
        """Values for a batch: ``([B, F], [B, A]) -> [B]``."""
        ...

    def action_gradient(self, state: FloatArray, action: FloatArray) -> FloatArray:
        """``∇_a Q(s, a)`` for one state ``[F]`` and action ``[A]``: shape ``[A]``."""
        ...


def _activate(kind: Activation, z: FloatArray) -> FloatArray:
    if kind == "tanh":
        return np.tanh(z)
    if kind == "relu":
        return np.maximum(z, 0.0)
    return z


def _derivative(kind: Activation, z: FloatArray) -> FloatArray:
    """d activation / d z at ``z``."""
    if kind == "tanh":
        tanh: FloatArray = np.tanh(z)
        return 1.0 - tanh**2
    if kind == "relu":
        return (z > 0.0).astype(np.float64)
    return np.ones_like(z)


class MLP:
    """A multilayer perceptron ``x ↦ σ_out(W_L … σ(W_1 x + b_1) … + b_L)``.

    Weights are stored as ``W_l`` of shape ``[out, in]`` and biases ``b_l`` of shape ``[out]``, the
    layout of :class:`torch.nn.Linear`, so one parameter list describes the same network in both
    backends. :meth:`parameters` returns ``[W_1, b_1, W_2, b_2, …]``.
    """

    def __init__(
        self,
        weights: Sequence[FloatArray],
        biases: Sequence[FloatArray],
        *,
        hidden_activation: Activation = "tanh",
        output_activation: Activation = "identity",
    ) -> None:
        if len(weights) != len(biases) or not weights:
            raise ValueError(
                f"need one bias per weight matrix and at least one layer, got {len(weights)} "
                f"weights and {len(biases)} biases"
            )
        self.weights = [_checks.floats(f"weights[{i}]", w, 2) for i, w in enumerate(weights)]
        self.biases = [_checks.floats(f"biases[{i}]", b, 1) for i, b in enumerate(biases)]
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if b.shape[0] != w.shape[0]:
                raise ValueError(f"layer {i}: weight shape {w.shape} does not fit bias {b.shape}")
            if i > 0 and w.shape[1] != self.weights[i - 1].shape[0]:
                raise ValueError(
                    f"layer {i}: weight shape {w.shape} does not follow "
                    f"layer {i - 1}'s {self.weights[i - 1].shape}"
                )
        self.hidden_activation: Activation = hidden_activation
        self.output_activation: Activation = output_activation

    @property
    def in_features(self) -> int:
        return int(self.weights[0].shape[1])

    @property
    def out_features(self) -> int:
        return int(self.weights[-1].shape[0])

    def parameters(self) -> list[FloatArray]:
        return [p for layer in zip(self.weights, self.biases) for p in layer]

    def _kind(self, layer: int) -> Activation:
        return self.output_activation if layer == len(self.weights) - 1 else self.hidden_activation

    def _forward(self, x: FloatArray) -> tuple[list[FloatArray], list[FloatArray]]:
        """Inputs to each layer and pre-activations of each layer, for one example ``x``."""
        inputs, pre = [], []
        h = x
        for layer, (w, b) in enumerate(zip(self.weights, self.biases)):
            inputs.append(h)
            z = w @ h + b
            pre.append(z)
            h = _activate(self._kind(layer), z)
        return inputs, pre

    def forward(self, x: FloatArray) -> FloatArray:
        """Outputs for a batch ``[B, in] -> [B, out]``."""
        x = _checks.floats("x", x, 2)
        if x.shape[1] != self.in_features:
            raise ValueError(f"x has {x.shape[1]} features, the network takes {self.in_features}")
        out = np.empty((x.shape[0], self.out_features))
        for i in range(x.shape[0]):
            _, pre = self._forward(x[i])
            out[i] = _activate(self._kind(len(self.weights) - 1), pre[-1])
        return out

    def _backward(self, x: FloatArray, upstream: FloatArray) -> tuple[list[FloatArray], FloatArray]:
        """Chain rule for one example: given ``∂L/∂out`` (``[out]``), return ``∂L/∂θ`` and ``∂L/∂x``."""
        inputs, pre = self._forward(x)
        grads: list[FloatArray] = [np.empty(0)] * (2 * len(self.weights))
        delta = upstream
        for layer in reversed(range(len(self.weights))):
            delta = delta * _derivative(self._kind(layer), pre[layer])  # ∂L/∂z_l
            grads[2 * layer] = np.outer(delta, inputs[layer])  # ∂L/∂W_l
            grads[2 * layer + 1] = delta.copy()  # ∂L/∂b_l
            delta = self.weights[layer].T @ delta  # ∂L/∂(input of layer l)
        return grads, delta

    def jacobian(self, x: FloatArray) -> tuple[list[FloatArray], FloatArray]:
        """For one input ``x`` (``[in]``): ``∂out_k/∂θ_j`` as ``[out, *θ_j.shape]`` arrays, and
        ``∂out/∂x`` as ``[out, in]``."""
        per_output = [
            self._backward(x, np.eye(self.out_features)[k]) for k in range(self.out_features)
        ]
        params = [np.stack([g[j] for g, _ in per_output]) for j in range(2 * len(self.weights))]
        inputs = np.stack([dx for _, dx in per_output])
        return params, inputs


class MLPActor:
    """A deterministic policy ``π(s) = MLP(s)``, satisfying :class:`DifferentiableActor`."""

    def __init__(self, network: MLP) -> None:
        self.network = network

    def __call__(self, states: FloatArray) -> FloatArray:
        return self.network.forward(states)

    def parameters(self) -> list[FloatArray]:
        return self.network.parameters()

    def parameter_jacobian(self, state: FloatArray) -> list[FloatArray]:
        return self.network.jacobian(np.asarray(state, dtype=np.float64))[0]


class MLPCritic:
    """An action-value function ``Q(s, a) = MLP([s, a])`` with one output, satisfying
    :class:`DifferentiableCritic`. The state comes first in the concatenated input."""

    def __init__(self, network: MLP, state_features: int) -> None:
        if network.out_features != 1:
            raise ValueError(f"a critic has one output, this network has {network.out_features}")
        if not 0 <= state_features < network.in_features:
            raise ValueError(
                f"state_features={state_features} leaves no room for an action in "
                f"{network.in_features} inputs"
            )
        self.network = network
        self.state_features = state_features

    def __call__(self, states: FloatArray, actions: FloatArray) -> FloatArray:
        inputs = np.concatenate([np.asarray(states), np.asarray(actions)], axis=1)
        return self.network.forward(inputs)[:, 0]

    def action_gradient(self, state: FloatArray, action: FloatArray) -> FloatArray:
        x = np.concatenate(
            [np.asarray(state, dtype=np.float64), np.asarray(action, dtype=np.float64)]
        )
        _, d_input = self.network.jacobian(x)
        return d_input[0, self.state_features :]


class GaussianActor:
    """SAC's actor: ``s ↦ (μ(s), log σ(s))``, the Gaussian over actions before the tanh squash.

    One MLP with ``2A`` outputs: the first ``A`` are the mean, the last ``A`` are squashed into
    ``[log σ_min, log σ_max]`` as CleanRL's SAC actor does it,
    ``log σ = log σ_min + ½ (log σ_max − log σ_min)(tanh z + 1)``; a smooth bound, so the gradient
    through it never vanishes at a clamp's edge. :meth:`parameters` are the MLP's.
    """

    def __init__(
        self, network: MLP, *, log_std_min: float = -5.0, log_std_max: float = 2.0
    ) -> None:
        if network.out_features % 2:
            raise ValueError(
                f"a Gaussian actor's network has 2A outputs (mean, log_std), this one has "
                f"{network.out_features}"
            )
        low = _checks.finite_real("log_std_min", log_std_min)
        high = _checks.finite_real("log_std_max", log_std_max)
        if not low < high:
            raise ValueError(f"log_std_min must be below log_std_max, got {low} and {high}")
        self.network = network
        self.log_std_min = low
        self.log_std_max = high

    @property
    def action_dim(self) -> int:
        return self.network.out_features // 2

    def _log_std(self, z: FloatArray) -> FloatArray:
        half_range = 0.5 * (self.log_std_max - self.log_std_min)
        log_std: FloatArray = self.log_std_min + half_range * (np.tanh(z) + 1.0)
        return log_std

    def __call__(self, states: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(mean [B, A], log_std [B, A])`` for states ``[B, F]``."""
        out = self.network.forward(states)
        A = self.action_dim
        return out[:, :A], self._log_std(out[:, A:])

    def parameters(self) -> list[FloatArray]:
        return self.network.parameters()

    def parameter_jacobian(self, state: FloatArray) -> tuple[list[FloatArray], list[FloatArray]]:
        """For one state ``[F]``: ``∂μ_k/∂θ`` and ``∂(log σ)_k/∂θ``, one array ``[A, *θ_j.shape]``
        per parameter each."""
        x = np.asarray(state, dtype=np.float64)
        params, _ = self.network.jacobian(x)
        A = self.action_dim
        z = self.network.forward(x[None])[0, A:]
        # d log σ / d z = ½ (log σ_max − log σ_min)(1 − tanh² z), one factor per output k
        slope = 0.5 * (self.log_std_max - self.log_std_min) * (1.0 - np.tanh(z) ** 2)
        mean = [p[:A] for p in params]
        log_std = [p[A:] * slope.reshape((A,) + (1,) * (p.ndim - 1)) for p in params]
        return mean, log_std
