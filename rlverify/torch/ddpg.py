"""The DDPG critic target, the two losses and the deterministic policy gradient (handout §3.4), the
torch implementation."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from rlverify.torch import _checks

__all__ = [
    "actor_loss",
    "critic_loss",
    "ddpg_critic_target",
    "deterministic_policy_gradient",
    "td3_critic_target",
]

ActorFn = Callable[[Tensor], Tensor]
CriticFn = Callable[[Tensor, Tensor], Tensor]


def ddpg_critic_target(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    target_actor: ActorFn,
    target_critic: CriticFn,
    gamma: float,
) -> Tensor:
    r"""The DDPG critic target :math:`y = r + \gamma (1 - d)\, Q'(s', \pi'(s'))`; see
    :func:`rlverify.reference.ddpg_critic_target`.

    Runs both target networks without gradient. A ``[B, 1]`` critic output is squeezed to ``[B]``
    explicitly, never broadcast.

    Args:
        reward: ``[B]``.
        next_state: ``[B, F]``.
        terminated: ``[B]``, boolean.
        target_actor: ``π'``, ``[B, F] -> [B, A]``.
        target_critic: ``Q'``, ``([B, F], [B, A]) -> [B]`` or ``[B, 1]``.
        gamma: ``γ`` in [0, 1].

    Returns:
        ``[B]``.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    _checks.tensor("reward", reward, 1)
    _checks.tensor("next_state", next_state, 2)
    _checks.flags("terminated", terminated, 1)
    B = _checks.batch(reward=reward, next_state=next_state, terminated=terminated)
    with torch.no_grad():
        next_action = _checks.actions_of("target_actor", target_actor(next_state), B)
        next_value = _checks.values_of("target_critic", target_critic(next_state, next_action), B)
        return reward + gamma * torch.where(terminated, 0.0, next_value)


def td3_critic_target(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    noise: Tensor,
    *,
    target_actor: ActorFn,
    target_critics: Sequence[CriticFn],
    gamma: float,
    noise_clip: float,
) -> Tensor:
    r"""The TD3 critic target
    :math:`y = r + \gamma (1 - d) \min_k Q'_k(s', \operatorname{clip}(\pi'(s') +
    \operatorname{clip}(\varepsilon, -c, c), -1, 1))`; see
    :func:`rlverify.reference.td3_critic_target`.

    Runs every target network without gradient; each critic's ``[B, 1]`` output is squeezed to
    ``[B]`` explicitly, never broadcast.

    Args:
        reward: ``[B]``.
        next_state: ``[B, F]``.
        terminated: ``[B]``, boolean.
        noise: ``[B, A]``, the target policy noise before clipping.
        target_actor: ``π'``, ``[B, F] -> [B, A]``.
        target_critics: one or more critics ``Q'_k``, each ``([B, F], [B, A]) -> [B]`` or ``[B, 1]``.
        gamma: ``γ`` in [0, 1].
        noise_clip: ``c ≥ 0``.

    Returns:
        ``[B]``.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    c = _checks.finite_real("noise_clip", noise_clip)
    if c < 0:
        raise ValueError(f"noise_clip must be >= 0, got {noise_clip!r}")
    _checks.tensor("reward", reward, 1)
    _checks.tensor("next_state", next_state, 2)
    _checks.flags("terminated", terminated, 1)
    _checks.tensor("noise", noise, 2)
    B = _checks.batch(reward=reward, next_state=next_state, terminated=terminated, noise=noise)
    if callable(target_critics) or not isinstance(target_critics, Sequence):
        raise TypeError(
            f"target_critics must be a sequence of critics, got {type(target_critics).__name__}"
        )
    if not target_critics:
        raise ValueError("target_critics is empty; give one critic or more")
    with torch.no_grad():
        next_action = _checks.actions_of("target_actor", target_actor(next_state), B)
        if noise.shape != next_action.shape:
            raise ValueError(
                f"noise has shape {tuple(noise.shape)} but target_actor returns actions of shape "
                f"{tuple(next_action.shape)}"
            )
        smoothed = (next_action + noise.clamp(-c, c)).clamp(-1.0, 1.0)
        values = [
            _checks.values_of(f"target_critics[{k}]", critic(next_state, smoothed), B)
            for k, critic in enumerate(target_critics)
        ]
        smallest = values[0]
        for value in values[1:]:
            smallest = torch.minimum(smallest, value)
        return reward + gamma * torch.where(terminated, 0.0, smallest)


def critic_loss(q_values: Tensor, target: Tensor) -> Tensor:
    r"""Mean squared Bellman error :math:`\frac{1}{N}\sum_i (Q(s_i, a_i) - y_i)^2`; see
    :func:`rlverify.reference.critic_loss`.

    Both arguments must be ``[B]``: a ``[B, 1]`` critic output minus a ``[B]`` target would broadcast
    to ``[B, B]``, so it is refused. No gradient flows into ``target``.

    Returns:
        A 0-d tensor.
    """
    _checks.tensor("q_values", q_values, 1)
    _checks.tensor("target", target, 1)
    B = _checks.batch(q_values=q_values, target=target)
    _checks.nonempty("q_values", B)
    return (q_values - target.detach()).square().mean()


def actor_loss(states: Tensor, *, actor: ActorFn, critic: CriticFn) -> Tensor:
    r"""The actor's loss :math:`-\frac{1}{N}\sum_i Q(s_i, \pi(s_i))`; see
    :func:`rlverify.reference.actor_loss`.

    Gradient flows through the critic into the actor; an optimiser built on the actor's parameters
    alone then ascends the deterministic policy gradient.

    Returns:
        A 0-d tensor.
    """
    _checks.tensor("states", states, 2)
    B = states.shape[0]
    _checks.nonempty("states", B)
    actions = _checks.actions_of("actor", actor(states), B)
    return -_checks.values_of("critic", critic(states, actions), B).mean()


def deterministic_policy_gradient(
    states: Tensor, *, actor: nn.Module, critic: CriticFn
) -> list[Tensor]:
    r"""The deterministic policy gradient
    :math:`\frac{1}{N}\sum_i \nabla_a Q(s_i, a)|_{a=\pi(s_i)} \nabla_\theta \pi(s_i)`, by autograd;
    see :func:`rlverify.reference.deterministic_policy_gradient`.

    It is ``−∇_θ actor_loss``. Computed with :func:`torch.autograd.grad`, so no ``.grad`` attribute is
    touched: neither the critic's nor the actor's.

    Args:
        states: ``[B, F]``.
        actor: ``π``, a module; its parameters are ``θ``.
        critic: ``Q``, ``([B, F], [B, A]) -> [B]`` or ``[B, 1]``.

    Returns:
        One tensor per actor parameter, in ``actor.parameters()`` order (zeros for frozen ones).
    """
    if not isinstance(actor, nn.Module):
        raise TypeError(f"actor must be a torch.nn.Module, got {type(actor).__name__}")
    params = list(actor.parameters())
    trainable = [p for p in params if p.requires_grad]
    with torch.enable_grad():
        loss = actor_loss(states, actor=actor, critic=critic)
        grads = iter(torch.autograd.grad(loss, trainable, allow_unused=True) if trainable else ())
    result = []
    for p in params:
        g = next(grads) if p.requires_grad else None
        result.append(torch.zeros_like(p) if g is None else -g)
    return result
