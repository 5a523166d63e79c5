"""The agents' networks: plain ReLU MLPs, an actor that ends in ``tanh``, a state-action critic."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def mlp(in_features: int, hidden_sizes: tuple[int, ...], out_features: int) -> nn.Sequential:
    """Linear layers with ReLU between them and no activation after the last.

    Maps ``[B, in_features]`` to ``[B, out_features]``; PyTorch's default initialisation.
    """
    layers: list[nn.Module] = []
    width = in_features
    for hidden in hidden_sizes:
        layers += [nn.Linear(width, hidden), nn.ReLU()]
        width = hidden
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


class QNetwork(nn.Module):
    """``Q(s, ·)``: maps states ``[B, F]`` to one value per action, ``[B, A]``."""

    def __init__(self, observation_dim: int, n_actions: int, hidden_sizes: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(observation_dim, hidden_sizes, n_actions)

    def forward(self, states: Tensor) -> Tensor:
        out: Tensor = self.net(states)
        return out


class Actor(nn.Module):
    """``π(s)``: maps states ``[B, F]`` to normalised actions ``[B, A]`` in ``[-1, 1]``."""

    def __init__(
        self, observation_dim: int, action_dim: int, hidden_sizes: tuple[int, ...]
    ) -> None:
        super().__init__()
        self.net = mlp(observation_dim, hidden_sizes, action_dim)

    def forward(self, states: Tensor) -> Tensor:
        return torch.tanh(self.net(states))


class Critic(nn.Module):
    """``Q(s, a)``: maps states ``[B, F]`` and normalised actions ``[B, A]`` to values ``[B]``."""

    def __init__(
        self, observation_dim: int, action_dim: int, hidden_sizes: tuple[int, ...]
    ) -> None:
        super().__init__()
        self.net = mlp(observation_dim + action_dim, hidden_sizes, 1)

    def forward(self, states: Tensor, actions: Tensor) -> Tensor:
        out: Tensor = self.net(torch.cat([states, actions], dim=1))
        return out.squeeze(1)
