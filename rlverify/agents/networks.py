"""The agents' networks: plain ReLU MLPs, an actor that ends in ``tanh``, SAC's Gaussian actor, a
state-action critic."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torch.nn import functional

_PRECISION_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}


def precision_dtype(precision: str) -> torch.dtype:
    """The torch dtype a config's ``hidden_precision`` names (``"float32"`` or ``"bfloat16"``)."""
    try:
        return _PRECISION_DTYPES[precision]
    except KeyError:
        raise ValueError(
            f"precision must be one of {', '.join(_PRECISION_DTYPES)}, got {precision!r}"
        ) from None


class MLP(nn.Module):
    """Linear layers with ReLU between them and no activation after the last.

    Maps ``[B, in_features]`` to ``[B, out_features]``; PyTorch's default initialisation. The forward
    pass calls the layers' weights directly instead of each submodule: these networks are so small
    that per-module call overhead, not arithmetic, dominates their cost on a CPU.

    ``hidden_dtype=torch.bfloat16`` runs the layers between two hidden layers in bfloat16, as
    ``torch.autocast`` would (inputs, weights and bias cast, bfloat16 result); the first and the last
    layer, the parameters and their gradients stay float32, so observations go in and values come out
    at full precision. A network with one hidden layer has no such layer and is unchanged.
    """

    def __init__(
        self,
        in_features: int,
        hidden_sizes: tuple[int, ...],
        out_features: int,
        *,
        hidden_dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        if hidden_dtype not in _PRECISION_DTYPES.values():
            raise ValueError(
                f"hidden_dtype must be torch.float32 or torch.bfloat16, got {hidden_dtype}"
            )
        widths = [in_features, *hidden_sizes, out_features]
        self.layers = nn.ModuleList(
            nn.Linear(width, following) for width, following in itertools.pairwise(widths)
        )
        self.hidden_dtype = hidden_dtype
        self._linears: list[nn.Linear] = list(self.layers)  # type: ignore[arg-type]
        self._last = len(self._linears) - 1

    def forward(self, x: Tensor) -> Tensor:
        if self.hidden_dtype is not torch.float32:
            return self._forward_mixed(x, self.hidden_dtype)
        for index, layer in enumerate(self._linears):
            x = functional.linear(x, layer.weight, layer.bias)
            if index < self._last:
                x = torch.relu_(x)  # in place on the layer's fresh output: one tensor less a layer
        return x

    def _forward_mixed(self, x: Tensor, dtype: torch.dtype) -> Tensor:
        for index, layer in enumerate(self._linears):
            weight, bias = layer.weight, layer.bias
            if 0 < index < self._last:
                x = functional.linear(x.to(dtype), weight.to(dtype), bias.to(dtype))
            else:
                if index:
                    x = x.to(weight.dtype)  # back to float32 after a bfloat16 layer
                x = functional.linear(x, weight, bias)
            if index < self._last:
                x = torch.relu_(x)
        return x


class QNetwork(nn.Module):
    """``Q(s, ·)``: maps states ``[B, F]`` to one value per action, ``[B, A]``."""

    def __init__(
        self,
        observation_dim: int,
        n_actions: int,
        hidden_sizes: tuple[int, ...],
        *,
        hidden_dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        self.net = MLP(observation_dim, hidden_sizes, n_actions, hidden_dtype=hidden_dtype)

    def forward(self, states: Tensor) -> Tensor:
        out: Tensor = self.net(states)
        return out


class Actor(nn.Module):
    """``π(s)``: maps states ``[B, F]`` to normalised actions ``[B, A]`` in ``[-1, 1]``."""

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        hidden_sizes: tuple[int, ...],
        *,
        hidden_dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        self.net = MLP(observation_dim, hidden_sizes, action_dim, hidden_dtype=hidden_dtype)

    def forward(self, states: Tensor) -> Tensor:
        return torch.tanh(self.net(states))


LOG_STD_MIN = -20.0
"""The smallest ``log σ`` :class:`GaussianActor` returns (``σ ≈ 2e-9``)."""
LOG_STD_MAX = 2.0
"""The largest ``log σ`` :class:`GaussianActor` returns (``σ ≈ 7.4``)."""


class GaussianActor(nn.Module):
    """SAC's actor: maps states ``[B, F]`` to ``(mean [B, A], log_std [B, A])`` of the Gaussian
    that :func:`rlverify.torch.squashed_gaussian` squashes into ``[-1, 1]``.

    One MLP gives both halves. ``log_std`` is clamped to ``[LOG_STD_MIN, LOG_STD_MAX]`` here, in
    the network, so that ``exp(log_std)`` neither underflows to a zero scale nor explodes early in
    training; the clamp passes no gradient outside that range.
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        hidden_sizes: tuple[int, ...],
        *,
        hidden_dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        self.action_dim = action_dim
        self.net = MLP(observation_dim, hidden_sizes, 2 * action_dim, hidden_dtype=hidden_dtype)

    def forward(self, states: Tensor) -> tuple[Tensor, Tensor]:
        out: Tensor = self.net(states)
        mean, log_std = out.split(self.action_dim, dim=1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


class Critic(nn.Module):
    """``Q(s, a)``: maps states ``[B, F]`` and normalised actions ``[B, A]`` to values ``[B]``."""

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        hidden_sizes: tuple[int, ...],
        *,
        hidden_dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        self.net = MLP(observation_dim + action_dim, hidden_sizes, 1, hidden_dtype=hidden_dtype)

    def forward(self, states: Tensor, actions: Tensor) -> Tensor:
        out: Tensor = self.net(torch.cat([states, actions], dim=1))
        return out.squeeze(1)


def clear_gradients(optimizer: torch.optim.Optimizer) -> None:
    """What ``optimizer.zero_grad()`` does: each of its parameters' ``.grad`` set to ``None``, the
    next backward pass writing a fresh one, without the profiler record and the setup that
    ``zero_grad`` spends on each call, which a step of these small networks feels."""
    for group in optimizer.param_groups:
        for parameter in group["params"]:
            parameter.grad = None


def gradients(parameters: Sequence[Tensor]) -> list[Tensor]:
    """The gradients the last backward pass left on ``parameters`` (those that have one), in order:
    the tensors :func:`rlverify.torch.clip_grad_norm` scales in place before the optimiser reads them."""
    return [p.grad for p in parameters if p.grad is not None]
