"""Soft actor-critic: the squashed Gaussian policy, the critic target, the actor loss and the
temperature loss, the NumPy reference."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rlverify.reference import _checks
from rlverify.reference._checks import FloatArray
from rlverify.reference.ddpg import _values

__all__ = [
    "sac_actor_loss",
    "sac_critic_target",
    "sac_temperature_loss",
    "squashed_gaussian",
]

GaussianActorFn = Callable[[FloatArray], Any]
"""SAC's actor: states ``[B, F]`` to the pair ``(mean [B, A], log_std [B, A])``."""
CriticFn = Callable[[FloatArray, FloatArray], Any]

_LOG_2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _softplus(x: float) -> float:
    """log(1 + eˣ), without overflow for large x."""
    return max(x, 0.0) + math.log1p(math.exp(-abs(x)))


def squashed_gaussian(
    mean: ArrayLike, log_std: ArrayLike, noise: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    r"""A reparameterised sample of the tanh-squashed Gaussian policy, and its log-density.

    .. math::
        u = \mu + e^{\log\sigma} \varepsilon, \qquad a = \tanh u, \qquad
        \log \pi(a \mid s) = \sum_j \bigl[\log \mathcal{N}(\varepsilon_j; 0, 1) - \log\sigma_j
            - \log(1 - \tanh^2 u_j)\bigr]

    Haarnoja et al. (2018), Soft actor-critic, Appendix C (the change of variables through tanh).
    The last term is written as :math:`2(\log 2 - u - \operatorname{softplus}(-2u))`, equal to
    :math:`\log(1 - \tanh^2 u)` and finite for every finite ``u``, where ``1 − tanh² u`` rounds to 0
    beyond ``|u| ≈ 19`` in float64 (and 9 in float32). ``log N(ε) − log σ`` is the log-density of
    ``u``, a Gaussian of mean μ and standard deviation σ.

    Args:
        mean: ``μ``, shape ``[B, A]``.
        log_std: ``log σ``, shape ``[B, A]``.
        noise: ``ε``, standard normal draws, shape ``[B, A]``.

    Returns:
        ``(a, log π)``: the actions ``[B, A]`` in [−1, 1] and their log-densities ``[B]``, float64.
    """
    mu = _checks.floats("mean", mean, 2)
    log_sigma = _checks.floats("log_std", log_std, 2)
    eps = _checks.floats("noise", noise, 2)
    _checks.same_length(mean=mu, log_std=log_sigma, noise=eps)
    if mu.shape != log_sigma.shape:
        raise ValueError(
            f"mean and log_std must have the same shape [B, A], got mean {mu.shape} and "
            f"log_std {log_sigma.shape}"
        )
    if eps.shape != mu.shape:
        raise ValueError(f"noise has shape {eps.shape} but mean and log_std have shape {mu.shape}")
    B, A = mu.shape
    action = np.empty((B, A))
    log_prob = np.zeros(B)
    for i in range(B):
        for j in range(A):
            try:
                sigma = math.exp(log_sigma[i, j])
            except OverflowError:  # beyond float64: u is not a number either way
                sigma = math.inf
            u = mu[i, j] + sigma * eps[i, j]
            if not math.isfinite(u):
                raise ValueError(
                    f"u = mean + exp(log_std)·noise overflows at row {i}, action {j}: "
                    f"log_std = {float(log_sigma[i, j])!r} is too large"
                )
            action[i, j] = math.tanh(u)
            log_normal = -0.5 * eps[i, j] ** 2 - _HALF_LOG_2PI
            log_det = 2.0 * (_LOG_2 - u - _softplus(-2.0 * u))  # log(1 − tanh² u)
            log_prob[i] += log_normal - log_sigma[i, j] - log_det
    return action, log_prob


def _policy(actor: GaussianActorFn, states: FloatArray, name: str) -> tuple[FloatArray, FloatArray]:
    """``actor(states)`` as ``(mean, log_std)``, both ``[B, A]`` of one shape."""
    output = actor(states)
    if not isinstance(output, (tuple, list)) or len(output) != 2:
        raise ValueError(
            f"{name} must return the pair (mean, log_std) of [B, A] arrays, returned "
            f"{type(output).__name__}"
        )
    mean = np.asarray(output[0])
    log_std = np.asarray(output[1])
    B = states.shape[0]
    if mean.ndim != 2 or mean.shape[0] != B or log_std.shape != mean.shape:
        raise ValueError(
            f"{name} must map states [B, F] = {states.shape} to mean and log_std of one shape "
            f"[B, A], returned shapes {mean.shape} and {log_std.shape}"
        )
    return (
        _checks.floats(f"{name}(states) mean", mean, 2),
        _checks.floats(f"{name}(states) log_std", log_std, 2),
    )


def _critic_list(critics: Any, name: str) -> list[CriticFn]:
    """``critics`` as a non-empty list (a single critic is not taken for a list of them)."""
    if callable(critics) or not isinstance(critics, Sequence):
        raise TypeError(f"{name} must be a sequence of critics, got {type(critics).__name__}")
    if not critics:
        raise ValueError(f"{name} is empty; give one critic or more")
    return list(critics)


def _temperature(alpha: object) -> float:
    value = _checks.finite_real("alpha", alpha)
    if value < 0:
        raise ValueError(f"alpha must be >= 0, got {alpha!r}")
    return value


def _sample(
    actor: GaussianActorFn, states: FloatArray, noise: FloatArray, name: str
) -> tuple[FloatArray, FloatArray]:
    """The squashed Gaussian's action and log-density at ``states``, with the noise given."""
    mean, log_std = _policy(actor, states, name)
    if noise.shape != mean.shape:
        raise ValueError(
            f"noise has shape {noise.shape} but {name} returns means of shape {mean.shape}"
        )
    return squashed_gaussian(mean, log_std, noise)


def sac_critic_target(
    reward: ArrayLike,
    next_state: ArrayLike,
    terminated: ArrayLike,
    noise: ArrayLike,
    *,
    actor: GaussianActorFn,
    target_critics: Sequence[CriticFn],
    gamma: float,
    alpha: float,
) -> FloatArray:
    r"""The soft Q target: the smallest target critic minus the entropy term, at a fresh action.

    .. math::
        y_i = r_i + \gamma (1 - d_i) \Bigl(\min_k Q'_k(s'_i, a'_i) - \alpha \log \pi(a'_i \mid s'_i)
            \Bigr), \qquad (a'_i, \log\pi(a'_i \mid s'_i)) = \mathrm{squashed\_gaussian}(
            \pi(s'_i), \varepsilon'_i)

    Haarnoja et al. (2018), Soft actor-critic algorithms and applications, eq. 3 with the clipped
    double Q of Fujimoto et al. (2018). The next action comes from the *current* actor (SAC has no
    target actor) and is evaluated by the *target* critics. A terminated transition does not
    bootstrap, a truncated one does.

    Args:
        reward: ``r``, shape ``[B]``.
        next_state: ``s'``, shape ``[B, F]``.
        terminated: ``d``, boolean, shape ``[B]``.
        noise: ``ε'``, the standard normal noise of the next action, shape ``[B, A]``.
        actor: ``π``, maps states ``[B, F]`` to ``(mean [B, A], log_std [B, A])``.
        target_critics: ``Q'_1, …, Q'_K``, one or more critics, each mapping ``(states [B, F],
            actions [B, A])`` to values ``[B]`` or ``[B, 1]``.
        gamma: discount ``γ`` in [0, 1].
        alpha: temperature ``α ≥ 0``.

    Returns:
        ``y``, shape ``[B]``, float64.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    alpha = _temperature(alpha)
    r = _checks.floats("reward", reward, 1)
    s_next = _checks.floats("next_state", next_state, 2)
    d = _checks.flags("terminated", terminated, 1)
    eps = _checks.floats("noise", noise, 2)
    B = _checks.same_length(reward=r, next_state=s_next, terminated=d, noise=eps)
    critics = _critic_list(target_critics, "target_critics")
    a_next, log_prob = _sample(actor, s_next, eps, "actor")
    q = [
        _values(critic, s_next, a_next, f"target_critics[{k}]") for k, critic in enumerate(critics)
    ]
    y = np.empty(B)
    for i in range(B):
        soft_value = min(q_k[i] for q_k in q) - alpha * log_prob[i]
        y[i] = r[i] + gamma * (1.0 - d[i]) * soft_value
    return y


def sac_actor_loss(
    states: ArrayLike,
    noise: ArrayLike,
    *,
    actor: GaussianActorFn,
    critics: Sequence[CriticFn],
    alpha: float,
) -> float:
    r"""The SAC actor's loss: the temperature-weighted log-density minus the smallest critic, at
    reparameterised actions.

    .. math::
        \mathcal{L}_\pi(\theta) = \frac{1}{N} \sum_i \Bigl(\alpha \log \pi(\tilde a_i \mid s_i)
            - \min_k Q_k(s_i, \tilde a_i)\Bigr), \qquad (\tilde a_i, \log\pi(\tilde a_i \mid s_i))
            = \mathrm{squashed\_gaussian}(\pi(s_i; \theta), \varepsilon_i)

    Haarnoja et al. (2018), Soft actor-critic algorithms and applications, eq. 7 (the
    reparameterisation trick, eq. 8 for its gradient). ``ã`` is a function of the actor's
    parameters through μ and σ, so the gradient reaches the actor both through the critics and
    through log π.

    Args:
        states: ``s``, shape ``[B, F]``.
        noise: ``ε``, standard normal noise, shape ``[B, A]``.
        actor: ``π``, maps states ``[B, F]`` to ``(mean [B, A], log_std [B, A])``.
        critics: ``Q_1, …, Q_K``, the online critics, each ``(states, actions) → [B]`` or ``[B, 1]``.
        alpha: temperature ``α ≥ 0``.

    Returns:
        The loss, a float.
    """
    alpha = _temperature(alpha)
    s = _checks.floats("states", states, 2)
    eps = _checks.floats("noise", noise, 2)
    N = _checks.same_length(states=s, noise=eps)
    _checks.nonempty_batch("states", N)
    critic_list = _critic_list(critics, "critics")
    actions, log_prob = _sample(actor, s, eps, "actor")
    q = [_values(critic, s, actions, f"critics[{k}]") for k, critic in enumerate(critic_list)]
    total = 0.0
    for i in range(N):
        total += alpha * float(log_prob[i]) - min(float(q_k[i]) for q_k in q)
    return total / N


def sac_temperature_loss(
    log_alpha: ArrayLike, log_prob: ArrayLike, *, target_entropy: float
) -> float:
    r"""The temperature's loss, whose gradient moves log α toward the target entropy.

    .. math::
        \mathcal{L}(\log\alpha) = -\frac{1}{N} \sum_i \log\alpha \,\bigl(\log\pi_i + \bar{\mathcal{H}}\bigr)

    Haarnoja et al. (2018), Soft actor-critic algorithms and applications, eq. 18, in
    Stable-Baselines3's and softlearning's form: the loss is written in log α, the parameter the
    optimiser steps. Its gradient, ``−mean(log π + H̄)``, makes a descent step raise α while the
    policy's entropy ``−log π`` is below the target ``H̄`` and lower it while the entropy is above.
    CleanRL writes ``−α (log π + H̄)``: a gradient of the same sign, scaled by α.

    Args:
        log_alpha: ``log α``, a scalar (0-d).
        log_prob: ``log π_i``, the log-densities of actions sampled from the current policy, shape
            ``[B]``; treated as data (no gradient flows into them).
        target_entropy: ``H̄``, the entropy to aim for (commonly ``−A``, minus the action dimension).

    Returns:
        The loss, a float.
    """
    log_a = _checks.floats("log_alpha", log_alpha, 0)
    logp = _checks.floats("log_prob", log_prob, 1)
    H = _checks.finite_real("target_entropy", target_entropy)
    N = int(logp.shape[0])
    _checks.nonempty_batch("log_prob", N)
    total = 0.0
    for i in range(N):
        total += -float(log_a) * (float(logp[i]) + H)
    return total / N
