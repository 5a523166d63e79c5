"""Soft actor-critic: the squashed Gaussian policy, the critic target, the actor loss and the
temperature loss, the torch implementation."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor

from rlverify.torch import _checks

__all__ = [
    "sac_actor_loss",
    "sac_critic_target",
    "sac_temperature_loss",
    "squashed_gaussian",
]

GaussianActorFn = Callable[[Tensor], Any]
"""SAC's actor: states ``[B, F]`` to the pair ``(mean [B, A], log_std [B, A])``."""
CriticFn = Callable[[Tensor, Tensor], Tensor]

_LOG_2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def squashed_gaussian(mean: Tensor, log_std: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    r"""A reparameterised sample :math:`a = \tanh(\mu + e^{\log\sigma}\varepsilon)` and its
    log-density :math:`\sum_j [\log\mathcal{N}(\varepsilon_j) - \log\sigma_j - \log(1 - \tanh^2
    u_j)]`; see :func:`rlverify.reference.squashed_gaussian`.

    The log-determinant is ``2(log 2 − u − softplus(−2u))``, finite for any finite ``u``. The
    gradient flows to ``mean`` and ``log_std`` through ``u`` (the reparameterisation trick).

    Args:
        mean: ``[B, A]``.
        log_std: ``[B, A]``.
        noise: ``[B, A]``, standard normal.

    Returns:
        ``(action [B, A], log_prob [B])``.
    """
    _checks.tensor("mean", mean, 2)
    _checks.tensor("log_std", log_std, 2)
    _checks.tensor("noise", noise, 2)
    _checks.batch(mean=mean, log_std=log_std, noise=noise)
    if mean.shape != log_std.shape:
        raise ValueError(
            f"mean and log_std must have the same shape [B, A], got mean {tuple(mean.shape)} and "
            f"log_std {tuple(log_std.shape)}"
        )
    if noise.shape != mean.shape:
        raise ValueError(
            f"noise has shape {tuple(noise.shape)} but mean and log_std have shape "
            f"{tuple(mean.shape)}"
        )
    return _squash(mean, log_std, noise)


def _squash(mean: Tensor, log_std: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    u = mean + log_std.exp() * noise
    log_normal = -0.5 * noise.square() - _HALF_LOG_2PI
    # log(1 − tanh² u) = 2(log 2 − u − softplus(−2u)); softplus as logaddexp(0, x), exact for
    # every x (F.softplus turns linear beyond x = 20, 3e-10 off in float64) and with the exact
    # slope at 0
    log_det = 2.0 * (_LOG_2 - u - torch.logaddexp(torch.zeros_like(u), -2.0 * u))
    return torch.tanh(u), (log_normal - log_std - log_det).sum(dim=1)


def _policy(actor: GaussianActorFn, states: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    """The squashed Gaussian at ``actor(states)`` with ``noise``, the actor's output checked."""
    output = actor(states)
    if not isinstance(output, (tuple, list)) or len(output) != 2:
        raise ValueError(
            f"actor must return the pair (mean, log_std) of [B, A] tensors, returned "
            f"{type(output).__name__}"
        )
    B = states.shape[0]
    mean = _checks.actions_of("actor", output[0], B)
    log_std = output[1]
    if not isinstance(log_std, Tensor) or log_std.shape != mean.shape:
        shape = tuple(log_std.shape) if isinstance(log_std, Tensor) else type(log_std).__name__
        raise ValueError(
            f"actor must map states [B, F] with B={B} to mean and log_std of one shape [B, A], "
            f"returned shapes {tuple(mean.shape)} and {shape}"
        )
    if noise.shape != mean.shape:
        raise ValueError(
            f"noise has shape {tuple(noise.shape)} but actor returns means of shape "
            f"{tuple(mean.shape)}"
        )
    return _squash(mean, log_std, noise)


def _critic_list(critics: object, name: str) -> Sequence[CriticFn]:
    if callable(critics) or not isinstance(critics, Sequence):
        raise TypeError(f"{name} must be a sequence of critics, got {type(critics).__name__}")
    if not critics:
        raise ValueError(f"{name} is empty; give one critic or more")
    return critics


def _smallest(critics: Sequence[CriticFn], name: str, states: Tensor, actions: Tensor) -> Tensor:
    B = states.shape[0]
    values = [
        _checks.values_of(f"{name}[{k}]", critic(states, actions), B)
        for k, critic in enumerate(critics)
    ]
    smallest = values[0]
    for value in values[1:]:
        smallest = torch.minimum(smallest, value)
    return smallest


def _temperature(alpha: object) -> float:
    value = _checks.finite_real("alpha", alpha)
    if value < 0:
        raise ValueError(f"alpha must be >= 0, got {alpha!r}")
    return value


def sac_critic_target(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    noise: Tensor,
    *,
    actor: GaussianActorFn,
    target_critics: Sequence[CriticFn],
    gamma: float,
    alpha: float,
) -> Tensor:
    r"""The soft Q target :math:`y = r + \gamma (1 - d)(\min_k Q'_k(s', a') - \alpha \log\pi(a' \mid
    s'))` at :math:`a' = \tanh(\mu(s') + \sigma(s')\varepsilon')`; see
    :func:`rlverify.reference.sac_critic_target`.

    Runs the actor and every target critic without gradient; each critic's ``[B, 1]`` output is
    squeezed to ``[B]`` explicitly, never broadcast.

    Args:
        reward: ``[B]``.
        next_state: ``[B, F]``.
        terminated: ``[B]``, boolean.
        noise: ``[B, A]``, the standard normal noise of the next action.
        actor: ``π``, ``[B, F] -> (mean [B, A], log_std [B, A])``, the current actor.
        target_critics: one or more target critics ``Q'_k``, each ``([B, F], [B, A]) -> [B]`` or
            ``[B, 1]``.
        gamma: ``γ`` in [0, 1].
        alpha: ``α ≥ 0``.

    Returns:
        ``[B]``.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    alpha = _temperature(alpha)
    _checks.tensor("reward", reward, 1)
    _checks.tensor("next_state", next_state, 2)
    _checks.flags("terminated", terminated, 1)
    _checks.tensor("noise", noise, 2)
    _checks.batch(reward=reward, next_state=next_state, terminated=terminated, noise=noise)
    critics = _critic_list(target_critics, "target_critics")
    with torch.no_grad():
        next_action, log_prob = _policy(actor, next_state, noise)
        soft_value = _smallest(critics, "target_critics", next_state, next_action)
        soft_value = soft_value - alpha * log_prob
        return reward + gamma * torch.where(terminated, 0.0, soft_value)


def sac_actor_loss(
    states: Tensor,
    noise: Tensor,
    *,
    actor: GaussianActorFn,
    critics: Sequence[CriticFn],
    alpha: float,
) -> Tensor:
    r"""The SAC actor's loss :math:`\frac{1}{N}\sum_i (\alpha \log\pi(\tilde a_i \mid s_i) -
    \min_k Q_k(s_i, \tilde a_i))` at reparameterised actions; see
    :func:`rlverify.reference.sac_actor_loss`.

    Gradient flows into the actor through ``ã`` (into the critics too: an optimiser over the
    actor's parameters alone steps the actor only; zero the critics' gradients before their own
    step).

    Args:
        states: ``[B, F]``.
        noise: ``[B, A]``, standard normal.
        actor: ``π``, ``[B, F] -> (mean [B, A], log_std [B, A])``.
        critics: one or more online critics, each ``([B, F], [B, A]) -> [B]`` or ``[B, 1]``.
        alpha: ``α ≥ 0``.

    Returns:
        A 0-d tensor.
    """
    alpha = _temperature(alpha)
    _checks.tensor("states", states, 2)
    _checks.tensor("noise", noise, 2)
    B = _checks.batch(states=states, noise=noise)
    _checks.nonempty("states", B)
    critic_list = _critic_list(critics, "critics")
    actions, log_prob = _policy(actor, states, noise)
    return (alpha * log_prob - _smallest(critic_list, "critics", states, actions)).mean()


def sac_temperature_loss(log_alpha: Tensor, log_prob: Tensor, *, target_entropy: float) -> Tensor:
    r"""The temperature's loss :math:`-\frac{1}{N}\sum_i \log\alpha\,(\log\pi_i + \bar{\mathcal{H}})`;
    see :func:`rlverify.reference.sac_temperature_loss`.

    ``log_prob`` is detached: the loss moves ``log_alpha`` only, never the actor that produced the
    log-densities.

    Args:
        log_alpha: a 0-d tensor, the parameter the temperature's optimiser steps.
        log_prob: ``[B]``.
        target_entropy: ``H̄``.

    Returns:
        A 0-d tensor.
    """
    _checks.tensor("log_alpha", log_alpha, 0)
    _checks.tensor("log_prob", log_prob, 1)
    H = _checks.finite_real("target_entropy", target_entropy)
    _checks.nonempty("log_prob", log_prob.shape[0])
    return -(log_alpha * (log_prob.detach() + H)).mean()
