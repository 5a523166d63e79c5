"""The agents' networks: plain ReLU MLPs, an actor that ends in ``tanh``, a state-action critic."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torch.nn import functional


class MLP(nn.Module):
    """Linear layers with ReLU between them and no activation after the last.

    Maps ``[B, in_features]`` to ``[B, out_features]``; PyTorch's default initialisation. The forward
    pass calls the layers' weights directly instead of each submodule: these networks are so small
    that per-module call overhead, not arithmetic, dominates their cost on a CPU.
    """

    def __init__(self, in_features: int, hidden_sizes: tuple[int, ...], out_features: int) -> None:
        super().__init__()
        widths = [in_features, *hidden_sizes, out_features]
        self.layers = nn.ModuleList(
            nn.Linear(width, following) for width, following in itertools.pairwise(widths)
        )
        self._linears: list[nn.Linear] = list(self.layers)  # type: ignore[arg-type]
        self._last = len(self._linears) - 1

    def forward(self, x: Tensor) -> Tensor:
        for index, layer in enumerate(self._linears):
            x = functional.linear(x, layer.weight, layer.bias)
            if index < self._last:
                x = torch.relu(x)
        return x


class QNetwork(nn.Module):
    """``Q(s, ·)``: maps states ``[B, F]`` to one value per action, ``[B, A]``."""

    def __init__(self, observation_dim: int, n_actions: int, hidden_sizes: tuple[int, ...]) -> None:
        super().__init__()
        self.net = MLP(observation_dim, hidden_sizes, n_actions)

    def forward(self, states: Tensor) -> Tensor:
        out: Tensor = self.net(states)
        return out


class Actor(nn.Module):
    """``π(s)``: maps states ``[B, F]`` to normalised actions ``[B, A]`` in ``[-1, 1]``."""

    def __init__(
        self, observation_dim: int, action_dim: int, hidden_sizes: tuple[int, ...]
    ) -> None:
        super().__init__()
        self.net = MLP(observation_dim, hidden_sizes, action_dim)

    def forward(self, states: Tensor) -> Tensor:
        return torch.tanh(self.net(states))


class Critic(nn.Module):
    """``Q(s, a)``: maps states ``[B, F]`` and normalised actions ``[B, A]`` to values ``[B]``."""

    def __init__(
        self, observation_dim: int, action_dim: int, hidden_sizes: tuple[int, ...]
    ) -> None:
        super().__init__()
        self.net = MLP(observation_dim + action_dim, hidden_sizes, 1)

    def forward(self, states: Tensor, actions: Tensor) -> Tensor:
        out: Tensor = self.net(torch.cat([states, actions], dim=1))
        return out.squeeze(1)


def clip_gradients(parameters: Sequence[Tensor], max_norm: float) -> None:
    """Scale the gradients of ``parameters`` so that their global L2 norm is at most ``max_norm``.

    The arithmetic of :func:`torch.nn.utils.clip_grad_norm_` (coefficient
    ``max_norm / (norm + 1e-6)``, capped at 1), in four fused calls instead of its general
    machinery, which costs more than the clipping itself on these small networks.
    """
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    torch._foreach_mul_(grads, torch.clamp(max_norm / (total + 1e-6), max=1.0))


def clear_gradients(parameters: Sequence[Tensor]) -> None:
    """``optimizer.zero_grad(set_to_none=True)`` without the optimiser's bookkeeping."""
    for p in parameters:
        p.grad = None
