"""The agents' networks: plain ReLU MLPs, an actor that ends in ``tanh``, a state-action critic."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional
from torch.optim import optimizer as _optimizer_module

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


def clip_gradients(parameters: Sequence[Tensor], max_norm: float) -> None:
    """Scale the gradients of ``parameters`` so that their global L2 norm is at most ``max_norm``.

    The arithmetic of :func:`torch.nn.utils.clip_grad_norm_`, bit for bit: the coefficient
    ``max_norm / (norm + 1e-6)`` in float32 (as torch evaluates it: the reciprocal times
    ``max_norm``), capped at 1. The norm comes back to the host once and the coefficient is worked
    out there, so the gradients are only touched when they are scaled down (torch multiplies them by
    1.0 otherwise); its general machinery costs more than the clipping on these small networks.
    """
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    if total.dtype != torch.float32:
        torch._foreach_mul_(grads, torch.clamp(max_norm / (total + 1e-6), max=1.0))
        return
    with np.errstate(all="ignore"):
        shifted = np.float32(total.item()) + np.float32(1e-6)
        coefficient = (np.float32(1.0) / shifted) * np.float32(max_norm)
    if coefficient < 1.0 or math.isnan(coefficient):  # a NaN norm spreads, as in torch
        torch._foreach_mul_(grads, float(coefficient))


def clear_gradients(parameters: Sequence[Tensor]) -> None:
    """``optimizer.zero_grad(set_to_none=True)`` without the optimiser's bookkeeping."""
    for p in parameters:
        p.grad = None


class AdamStep:
    """``optimizer.step()`` for a fused CPU :class:`torch.optim.Adam`, without the step's bookkeeping.

    :meth:`torch.optim.Optimizer.step` regroups the parameters, their gradients and their state by
    device and dtype on every call; for the agents' small networks that costs more than the update
    (about 200 µs a step against 90 µs for the fused kernel alone, one thread, 122k parameters).
    This keeps the state lists from the first step and calls the same kernel with the same
    arguments, so the parameters and the optimiser state are those of ``optimizer.step()``, bit for
    bit. The state stays in the optimiser (``state_dict``/``load_state_dict`` as usual; a loaded
    state is picked up on the next call). Anything the lean path does not cover (several parameter
    groups, AMSGrad, step hooks of the optimiser or global ones, a non-CPU tensor, a missing
    gradient or state, a torch without the kernel) falls through to ``optimizer.step()``.
    """

    def __init__(self, optimizer: torch.optim.Adam) -> None:
        self.optimizer = optimizer
        self._state: object = None
        self._lists: tuple[list[Tensor], list[Tensor], list[Tensor], list[Tensor]] | None = None
        self._kernel = getattr(torch, "_fused_adam_", None)

    def _cached_lists(
        self, group: dict[str, Any]
    ) -> tuple[list[Tensor], list[Tensor], list[Tensor], list[Tensor]] | None:
        state = self.optimizer.state
        if self._state is state and self._lists is not None:
            return self._lists
        params: list[Tensor] = list(group["params"])
        entries = [state.get(p) for p in params]
        if not all(entries) or any(p.device.type != "cpu" for p in params):
            return None
        try:
            lists = (
                params,
                [entry["exp_avg"] for entry in entries],  # type: ignore[index]
                [entry["exp_avg_sq"] for entry in entries],  # type: ignore[index]
                [entry["step"] for entry in entries],  # type: ignore[index]
            )
        except KeyError:
            return None
        self._state, self._lists = state, lists
        return lists

    def __call__(self) -> None:
        optimizer = self.optimizer
        groups = optimizer.param_groups
        group = groups[0]
        lean = (
            self._kernel is not None
            and len(groups) == 1
            and group.get("fused")
            and not group.get("amsgrad")
            and not group.get("decoupled_weight_decay")
            and not group.get("capturable")
            and not group.get("differentiable")
            and not isinstance(group["lr"], Tensor)
            and not optimizer._optimizer_step_pre_hooks
            and not optimizer._optimizer_step_post_hooks
            and not getattr(_optimizer_module, "_global_optimizer_pre_hooks", None)
            and not getattr(_optimizer_module, "_global_optimizer_post_hooks", None)
        )
        lists = self._cached_lists(group) if lean else None
        if lists is None:
            optimizer.step()
            return
        params, exp_avgs, exp_avg_sqs, steps = lists
        grads = [p.grad for p in params]
        if any(g is None for g in grads):
            optimizer.step()
            return
        beta1, beta2 = group["betas"]
        with torch.no_grad():
            torch._foreach_add_(steps, 1)
            self._kernel(  # type: ignore[misc]
                params,
                grads,
                exp_avgs,
                exp_avg_sqs,
                [],
                steps,
                lr=group["lr"],
                beta1=beta1,
                beta2=beta2,
                weight_decay=group["weight_decay"],
                eps=group["eps"],
                amsgrad=False,
                maximize=group["maximize"],
                grad_scale=None,
                found_inf=None,
            )
