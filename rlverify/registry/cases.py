"""A *case*: one input of an equation, in a form both backends are built from.

A case is a plain ``dict`` from argument name to value: float64 arrays (of float32 values), boolean
arrays, int64 arrays, Python floats and ints, :class:`MLPParams` for a network, or lists of those.
:func:`numpy_value` and :func:`torch_value` turn each value into what the reference and the torch
implementation take; :func:`as_outputs` turns what they return into float64 arrays.

This module imports torch only inside :func:`torch_value`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rlverify.reference.networks import MLP, Activation, GaussianActor, MLPActor, MLPCritic

if TYPE_CHECKING:
    import torch

__all__ = [
    "Case",
    "MLPParams",
    "as_outputs",
    "bench_mlp",
    "bench_normal",
    "numpy_value",
    "torch_value",
]

Case = dict[str, Any]
"""One input of an equation: argument name → value (float64, boolean or int64 arrays, Python numbers,
:class:`MLPParams` for a network, or lists of those)."""


@dataclass(frozen=True)
class MLPParams:
    """The parameters of a small MLP, ``[W_1, b_1, W_2, b_2, …]`` in :class:`torch.nn.Linear` layout
    (``W`` is ``[out, in]``), with its activations. The same parameters build a NumPy network for the
    reference (:meth:`numpy_actor`, :meth:`numpy_critic`) and a torch module for the torch backend
    (:func:`rlverify.registry.torch_networks.torch_actor`, ``torch_critic``)."""

    weights: tuple[NDArray[np.float64], ...]
    biases: tuple[NDArray[np.float64], ...]
    hidden_activation: Activation = "tanh"
    output_activation: Activation = "identity"
    state_features: int | None = None
    """Set for a critic ``Q(s, a)``: how many leading inputs are the state (the rest is the action)."""
    log_std_bounds: tuple[float, float] | None = None
    """Set for SAC's Gaussian actor: the network's ``2A`` outputs are the mean and the log standard
    deviation, squashed into these bounds (:class:`~rlverify.reference.networks.GaussianActor`)."""

    @property
    def is_critic(self) -> bool:
        return self.state_features is not None

    @property
    def is_gaussian_actor(self) -> bool:
        return self.log_std_bounds is not None

    @property
    def in_features(self) -> int:
        return int(self.weights[0].shape[1])

    @property
    def out_features(self) -> int:
        return int(self.weights[-1].shape[0])

    def parameters(self) -> list[NDArray[np.float64]]:
        return [p for layer in zip(self.weights, self.biases) for p in layer]

    def numpy_network(self) -> MLP:
        return MLP(
            self.weights,
            self.biases,
            hidden_activation=self.hidden_activation,
            output_activation=self.output_activation,
        )

    def numpy_actor(self) -> MLPActor:
        return MLPActor(self.numpy_network())

    def numpy_gaussian_actor(self) -> GaussianActor:
        if self.log_std_bounds is None:
            raise ValueError("these parameters describe no Gaussian actor (no log_std_bounds)")
        low, high = self.log_std_bounds
        return GaussianActor(self.numpy_network(), log_std_min=low, log_std_max=high)

    def numpy_critic(self) -> MLPCritic:
        if self.state_features is None:
            raise ValueError("these parameters describe an actor, not a critic (no state_features)")
        return MLPCritic(self.numpy_network(), self.state_features)

    def magnitude(self) -> float:
        """A bound on how much the network can amplify its inputs and rounding errors: the product
        over layers of (1 + the largest absolute row sum of W + the largest absolute bias)."""
        bound = 1.0
        for w, b in zip(self.weights, self.biases):
            row_sum = float(np.max(np.sum(np.abs(w), axis=1))) if w.size else 0.0
            bias = float(np.max(np.abs(b))) if b.size else 0.0
            bound *= 1.0 + row_sum + bias
        return bound


def numpy_value(value: Any) -> Any:
    """A case value as the reference takes it: a fresh copy of an array, a NumPy network for
    :class:`MLPParams`, the same for each entry of a list."""
    if isinstance(value, MLPParams):
        if value.is_gaussian_actor:
            return value.numpy_gaussian_actor()
        return value.numpy_critic() if value.is_critic else value.numpy_actor()
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, list):
        return [numpy_value(item) for item in value]
    return value


def torch_value(value: Any, dtype: torch.dtype) -> Any:
    """A case value as the torch implementation takes it: a tensor (floats in ``dtype``, integers
    as int64, booleans as bool), a module for :class:`MLPParams`, the same for each entry of a
    list."""
    import torch

    from rlverify.registry.torch_networks import torch_actor, torch_critic, torch_gaussian_actor

    if isinstance(value, MLPParams):
        if value.is_gaussian_actor:
            return torch_gaussian_actor(value, dtype)
        return torch_critic(value, dtype) if value.is_critic else torch_actor(value, dtype)
    if isinstance(value, np.ndarray):
        if value.dtype == np.bool_:
            return torch.from_numpy(value.copy())
        if np.issubdtype(value.dtype, np.integer):
            return torch.from_numpy(value.astype(np.int64))
        return torch.from_numpy(value.copy()).to(dtype)
    if isinstance(value, list):
        return [torch_value(item, dtype) for item in value]
    return value


def as_outputs(result: Any) -> list[NDArray[np.float64]]:
    """An implementation's result as a list of float64 arrays (a scalar or tensor becomes one entry,
    a sequence of arrays or tensors one entry each)."""
    if isinstance(result, (list, tuple)):
        return [entry for item in result for entry in as_outputs(item)]
    if hasattr(result, "detach"):  # a torch tensor, without importing torch here
        result = result.detach().cpu().double().numpy()
    return [np.array(result, dtype=np.float64)]


# --- fixed inputs for the benchmarks ------------------------------------------------------------


def bench_normal(rng: np.random.Generator, shape: int | tuple[int, ...]) -> NDArray[np.float64]:
    """Standard normal values rounded to float32, so that both backends see the same numbers."""
    values: NDArray[np.float64] = rng.standard_normal(shape).astype(np.float32).astype(np.float64)
    return values


def bench_mlp(
    rng: np.random.Generator,
    sizes: list[int],
    *,
    critic_state: int | None = None,
    tanh_out: bool = False,
) -> MLPParams:
    """A tanh MLP of the given layer sizes with weights of PyTorch's default scale."""
    weights = tuple(rng.uniform(-1, 1, (o, i)) / np.sqrt(i) for i, o in itertools.pairwise(sizes))
    biases = tuple(rng.uniform(-0.1, 0.1, o) for o in sizes[1:])
    return MLPParams(weights, biases, "tanh", "tanh" if tanh_out else "identity", critic_state)
