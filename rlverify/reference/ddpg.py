"""The DDPG critic target, the two losses and the deterministic policy gradient (handout §3.4),
the NumPy reference."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rlverify.reference import _checks
from rlverify.reference._checks import FloatArray
from rlverify.reference.networks import DifferentiableActor, DifferentiableCritic

__all__ = [
    "actor_loss",
    "critic_loss",
    "ddpg_critic_target",
    "deterministic_policy_gradient",
    "td3_critic_target",
]

ActorFn = Callable[[FloatArray], Any]
CriticFn = Callable[[FloatArray, FloatArray], Any]


def _actions(actor: ActorFn, states: FloatArray, name: str) -> FloatArray:
    actions = np.asarray(actor(states))  # not cast here: a bool or complex output is refused
    if actions.ndim != 2 or actions.shape[0] != states.shape[0]:
        raise ValueError(
            f"{name} must map states [B, F] = {states.shape} to actions [B, A], "
            f"returned shape {actions.shape}"
        )
    return _checks.floats(f"{name}(states)", actions, 2)


def _values(critic: CriticFn, states: FloatArray, actions: FloatArray, name: str) -> FloatArray:
    values = np.asarray(critic(states, actions))
    B = states.shape[0]
    if values.shape == (B, 1):
        values = values[:, 0]
    if values.shape != (B,):
        raise ValueError(
            f"{name} must return values of shape [B] or [B, 1] = ({B},) or ({B}, 1), "
            f"returned shape {values.shape}"
        )
    return _checks.floats(f"{name}(states, actions)", values, 1)


def ddpg_critic_target(
    reward: ArrayLike,
    next_state: ArrayLike,
    terminated: ArrayLike,
    *,
    target_actor: ActorFn,
    target_critic: CriticFn,
    gamma: float,
) -> FloatArray:
    r"""The DDPG critic's regression target, from the target actor and the target critic.

    .. math::
        y_i = r_i + \gamma (1 - d_i)\, Q'\bigl(s'_i, \pi'(s'_i; \theta^{\pi'}); \theta^{Q'}\bigr)

    Lillicrap et al. (2016), Algorithm 1. The handout omits ``(1 − d)``; a terminated transition does
    not bootstrap, a truncated one does.

    Args:
        reward: ``r``, shape ``[B]``.
        next_state: ``s'``, shape ``[B, F]``.
        terminated: ``d``, boolean, shape ``[B]``.
        target_actor: ``π'``, maps states ``[B, F]`` to actions ``[B, A]``.
        target_critic: ``Q'``, maps ``(states [B, F], actions [B, A])`` to values ``[B]`` or ``[B, 1]``.
        gamma: discount ``γ`` in [0, 1].

    Returns:
        ``y``, shape ``[B]``, float64.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    r = _checks.floats("reward", reward, 1)
    s_next = _checks.floats("next_state", next_state, 2)
    d = _checks.flags("terminated", terminated, 1)
    B = _checks.same_length(reward=r, next_state=s_next, terminated=d)
    a_next = _actions(target_actor, s_next, "target_actor")
    q_next = _values(target_critic, s_next, a_next, "target_critic")
    y = np.empty(B)
    for i in range(B):
        y[i] = r[i] + gamma * (1.0 - d[i]) * q_next[i]
    return y


def td3_critic_target(
    reward: ArrayLike,
    next_state: ArrayLike,
    terminated: ArrayLike,
    noise: ArrayLike,
    *,
    target_actor: ActorFn,
    target_critics: Sequence[CriticFn],
    gamma: float,
    noise_clip: float,
) -> FloatArray:
    r"""The TD3 critic target: clipped double-Q learning with target policy smoothing.

    .. math::
        y_i = r_i + \gamma (1 - d_i) \min_k Q'_k\bigl(s'_i, \tilde a_i\bigr), \qquad
        \tilde a_i = \operatorname{clip}\bigl(\pi'(s'_i) + \operatorname{clip}(\varepsilon_i, -c, c),
        -1, 1\bigr)

    Fujimoto, van Hoof & Meger (2018), Addressing function approximation error in actor-critic
    methods, Algorithm 1. The smallest of the target critics curbs the overestimation of
    a single critic; the clipped noise smooths the target over nearby actions. Actions live in the
    normalised space [−1, 1], as in Stable-Baselines3's TD3. ``noise`` is given, unclipped, so the
    target is a deterministic function of its arguments (draw it as ``σ · N(0, 1)``).

    Args:
        reward: ``r``, shape ``[B]``.
        next_state: ``s'``, shape ``[B, F]``.
        terminated: ``d``, boolean, shape ``[B]``.
        noise: ``ε``, the target policy noise before clipping, shape ``[B, A]``.
        target_actor: ``π'``, maps states ``[B, F]`` to actions ``[B, A]``.
        target_critics: ``Q'_1, …, Q'_K``, one or more critics, each mapping ``(states [B, F],
            actions [B, A])`` to values ``[B]`` or ``[B, 1]``.
        gamma: discount ``γ`` in [0, 1].
        noise_clip: ``c ≥ 0``, the bound of the noise.

    Returns:
        ``y``, shape ``[B]``, float64.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    c = _checks.finite_real("noise_clip", noise_clip)
    if c < 0:
        raise ValueError(f"noise_clip must be >= 0, got {noise_clip!r}")
    r = _checks.floats("reward", reward, 1)
    s_next = _checks.floats("next_state", next_state, 2)
    d = _checks.flags("terminated", terminated, 1)
    eps = _checks.floats("noise", noise, 2)
    B = _checks.same_length(reward=r, next_state=s_next, terminated=d, noise=eps)
    critics = _critic_list(target_critics)
    a_next = _actions(target_actor, s_next, "target_actor")
    if eps.shape != a_next.shape:
        raise ValueError(
            f"noise has shape {eps.shape} but target_actor returns actions of shape {a_next.shape}"
        )
    smoothed = np.empty_like(a_next)
    for i in range(B):
        for j in range(a_next.shape[1]):
            clipped_noise = min(max(eps[i, j], -c), c)
            smoothed[i, j] = min(max(a_next[i, j] + clipped_noise, -1.0), 1.0)
    q = [
        _values(critic, s_next, smoothed, f"target_critics[{k}]")
        for k, critic in enumerate(critics)
    ]
    y = np.empty(B)
    for i in range(B):
        smallest = min(q_k[i] for q_k in q)
        y[i] = r[i] + gamma * (1.0 - d[i]) * smallest
    return y


def _critic_list(critics: Any) -> list[CriticFn]:
    """``target_critics`` as a non-empty list."""
    if callable(critics) or not isinstance(critics, Sequence):
        raise TypeError(
            f"target_critics must be a sequence of critics, got {type(critics).__name__}"
        )
    if not critics:
        raise ValueError("target_critics is empty; give one critic or more")
    return list(critics)


def critic_loss(q_values: ArrayLike, target: ArrayLike) -> float:
    r"""Mean squared Bellman error of the critic.

    .. math::
        \mathcal{L}_{critic}(\theta^Q) = \frac{1}{N} \sum_i \bigl(Q(s_i, a_i; \theta^Q) - y_i\bigr)^2

    The handout prints the square on the target alone, :math:`(Q - (y)^2)`: a misplaced parenthesis.

    Args:
        q_values: ``Q(s_i, a_i)``, shape ``[B]`` (a ``[B, 1]`` critic output must be squeezed first:
            ``[B, 1] − [B]`` would broadcast to ``[B, B]``).
        target: ``y``, shape ``[B]``.

    Returns:
        The loss, a float: ``inf`` when a squared error is beyond float64's range, as torch gives.
    """
    q = _checks.floats("q_values", q_values, 1)
    y = _checks.floats("target", target, 1)
    B = _checks.same_length(q_values=q, target=y)
    _checks.nonempty_batch("q_values", B)
    total = 0.0
    for i in range(B):
        x = float(q[i]) - float(y[i])  # Python floats: an overflow is inf, as in torch
        total += x * x
    return total / B


def actor_loss(states: ArrayLike, *, actor: ActorFn, critic: CriticFn) -> float:
    r"""The actor's loss: minus the critic's mean value of the actor's actions.

    .. math::
        \mathcal{L}_{actor}(\theta^\pi) = -\frac{1}{N} \sum_i Q\bigl(s_i, \pi(s_i; \theta^\pi); \theta^Q\bigr)

    Minimising it ascends the deterministic policy gradient (Silver et al. 2014, Theorem 1).

    Args:
        states: ``s``, shape ``[B, F]``.
        actor: ``π``, maps states ``[B, F]`` to actions ``[B, A]``.
        critic: ``Q``, maps ``(states, actions)`` to values ``[B]`` or ``[B, 1]``.

    Returns:
        The loss, a float.
    """
    s = _checks.floats("states", states, 2)
    _checks.nonempty_batch("states", s.shape[0])
    q = _values(critic, s, _actions(actor, s, "actor"), "critic")
    return -sum(float(q[i]) for i in range(len(q))) / len(q)


def deterministic_policy_gradient(
    states: ArrayLike, *, actor: DifferentiableActor, critic: DifferentiableCritic
) -> list[FloatArray]:
    r"""The deterministic policy gradient, by the chain rule on explicit Jacobians.

    .. math::
        \Delta\theta^\pi = \frac{1}{N} \sum_i
            \nabla_a Q(s_i, a; \theta^Q)\big|_{a = \pi(s_i)}\, \nabla_{\theta^\pi} \pi(s_i; \theta^\pi)

    Silver et al. (2014), Theorem 1; Lillicrap et al. (2016), eq. 6. The ascent direction: it equals
    ``−∇_θ actor_loss``.

    Args:
        states: ``s``, shape ``[B, F]``.
        actor: ``π``, with :meth:`~rlverify.reference.networks.DifferentiableActor.parameter_jacobian`
            (for instance :class:`~rlverify.reference.networks.MLPActor`).
        critic: ``Q``, with :meth:`~rlverify.reference.networks.DifferentiableCritic.action_gradient`
            (for instance :class:`~rlverify.reference.networks.MLPCritic`).

    Returns:
        One array per actor parameter, in ``actor.parameters()`` order, each of that parameter's shape.
    """
    s = _checks.floats("states", states, 2)
    N = s.shape[0]
    _checks.nonempty_batch("states", N)
    actions = _actions(actor, s, "actor")
    delta = [np.zeros_like(theta) for theta in actor.parameters()]
    for i in range(N):
        dq_da = np.asarray(critic.action_gradient(s[i], actions[i]), dtype=np.float64)  # [A]
        dpi_dtheta = actor.parameter_jacobian(s[i])  # per parameter: [A, *shape]
        for j, jacobian in enumerate(dpi_dtheta):
            # ∇_a Q · ∇_θ π: contract the action axis.
            delta[j] += np.tensordot(dq_da, jacobian, axes=(0, 0))
    return [d / N for d in delta]
