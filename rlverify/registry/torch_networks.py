"""Torch modules built from :class:`~rlverify.registry.cases.MLPParams`: the same network as the
NumPy reference's, in a given dtype."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from rlverify.registry.cases import MLPParams

__all__ = [
    "ConcatCritic",
    "GaussianActor",
    "RecordingCritic",
    "ScalarParameter",
    "torch_actor",
    "torch_critic",
    "torch_gaussian_actor",
    "torch_mlp",
]

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "identity": nn.Identity,
}


def torch_mlp(params: MLPParams, dtype: torch.dtype = torch.float32) -> nn.Sequential:
    """An :class:`torch.nn.Sequential` of Linear layers holding ``params``' weights."""
    layers: list[nn.Module] = []
    last = len(params.weights) - 1
    for index, (w, b) in enumerate(zip(params.weights, params.biases)):
        linear = nn.Linear(w.shape[1], w.shape[0], dtype=dtype)
        with torch.no_grad():
            linear.weight.copy_(torch.as_tensor(w, dtype=dtype))
            linear.bias.copy_(torch.as_tensor(b, dtype=dtype))
        layers.append(linear)
        kind = params.output_activation if index == last else params.hidden_activation
        layers.append(_ACTIVATIONS[kind]())
    return nn.Sequential(*layers)


class ConcatCritic(nn.Module):
    """``Q(s, a) = MLP([s, a])`` with a ``[B, 1]`` output, the usual DDPG critic layout."""

    def __init__(self, network: nn.Module) -> None:
        super().__init__()
        self.network = network

    def forward(self, states: Tensor, actions: Tensor) -> Tensor:
        out: Tensor = self.network(torch.cat([states, actions], dim=1))
        return out


def torch_actor(params: MLPParams, dtype: torch.dtype = torch.float32) -> nn.Sequential:
    """The actor network of ``params``: ``torch_mlp``."""
    return torch_mlp(params, dtype)


def torch_critic(params: MLPParams, dtype: torch.dtype = torch.float32) -> ConcatCritic:
    """The critic network of ``params``: ``Q(s, a) = MLP([s, a])`` with a ``[B, 1]`` output."""
    return ConcatCritic(torch_mlp(params, dtype))


class GaussianActor(nn.Module):
    """SAC's actor ``s ↦ (μ(s), log σ(s))``, the torch twin of
    :class:`rlverify.reference.networks.GaussianActor`: one network with ``2A`` outputs, the last
    ``A`` squashed into ``[log_std_min, log_std_max]`` by a rescaled tanh."""

    def __init__(self, network: nn.Module, log_std_min: float, log_std_max: float) -> None:
        super().__init__()
        self.network = network
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max

    def forward(self, states: Tensor) -> tuple[Tensor, Tensor]:
        out: Tensor = self.network(states)
        mean, z = out.chunk(2, dim=1)
        half_range = 0.5 * (self.log_std_max - self.log_std_min)
        return mean, self.log_std_min + half_range * (torch.tanh(z) + 1.0)


def torch_gaussian_actor(params: MLPParams, dtype: torch.dtype = torch.float32) -> GaussianActor:
    """The Gaussian actor of ``params`` (whose ``log_std_bounds`` are set)."""
    if params.log_std_bounds is None:
        raise ValueError("these parameters describe no Gaussian actor (no log_std_bounds)")
    low, high = params.log_std_bounds
    return GaussianActor(torch_mlp(params, dtype), low, high)


class RecordingCritic(nn.Module):
    """A critic wrapper for the conformance kit: it records the ``(states, actions)`` of every call
    (as float64 NumPy copies), and returns the wrapped critic's ``[B, 1]`` values, or ``[B]`` ones
    with ``squeeze``, so that an implementation meets both layouts the contract allows."""

    def __init__(self, critic: nn.Module, *, squeeze: bool = False) -> None:
        super().__init__()
        self.critic = critic
        self.squeeze = squeeze
        self.calls: list[tuple[Any, Any]] = []

    def forward(self, states: Tensor, actions: Tensor) -> Tensor:
        self.calls.append((_record(states), _record(actions)))
        out: Tensor = self.critic(states, actions)
        return out.squeeze(1) if self.squeeze else out


def _record(value: object) -> Any:
    if isinstance(value, Tensor):
        return value.detach().cpu().double().numpy().copy()
    return None


class ScalarParameter(nn.Module):
    """One bare 0-d parameter as a module (SAC's ``log_alpha``), so that the kit records and
    optimises it as it does a network; a step is handed its ``value`` parameter itself."""

    def __init__(self, value: float, dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        self.value = nn.Parameter(torch.tensor(value, dtype=dtype))
