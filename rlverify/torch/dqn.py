"""The DQN target and loss (handout §2.4.2), the torch implementation."""

from __future__ import annotations

import torch
from torch import Tensor
from torch.nn import functional

from rlverify.torch import _checks

__all__ = ["double_dqn_td_target", "dqn_loss", "dqn_td_target", "huber_td_loss"]


def _check_targets(reward: Tensor, terminated: Tensor, **q_values: Tensor) -> None:
    _checks.tensor("reward", reward, 1)
    _checks.flags("terminated", terminated, 1)
    for name, q in q_values.items():
        _checks.tensor(name, q, 2)
    _checks.batch(reward=reward, terminated=terminated, **q_values)
    shapes = {tuple(q.shape) for q in q_values.values()}
    if len(shapes) > 1:
        described = ", ".join(f"{name} {tuple(q.shape)}" for name, q in q_values.items())
        raise ValueError(f"Q-value tensors must have the same shape: {described}")
    (shape,) = shapes
    if shape[1] == 0:
        raise ValueError(f"Q-values need at least one action, got shape {shape}")


def dqn_td_target(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    r"""The DQN target :math:`y = r + \gamma (1 - d) \max_{a'} Q(s', a'; \theta^-)`; see
    :func:`rlverify.reference.dqn_td_target`.

    Computed without gradient. A terminated transition's target is exactly ``r``, even where the
    next-state values are not finite.

    Args:
        reward: ``[B]``.
        next_q_values: ``[B, A]``, from the target network.
        terminated: ``[B]``, boolean.
        gamma: ``γ`` in [0, 1].

    Returns:
        ``[B]``, in the promoted dtype of ``reward`` and ``next_q_values``.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    _check_targets(reward, terminated, next_q_values=next_q_values)
    with torch.no_grad():
        max_next = next_q_values.max(dim=1).values
        return reward + gamma * torch.where(terminated, 0.0, max_next)


def double_dqn_td_target(
    reward: Tensor,
    next_q_online: Tensor,
    next_q_target: Tensor,
    terminated: Tensor,
    *,
    gamma: float,
) -> Tensor:
    r"""The Double DQN target; see :func:`rlverify.reference.double_dqn_td_target`.

    The online values choose :math:`a^* = \arg\max_{a'} Q(s', a'; \theta)` (lowest index on ties), the
    target values score it. Computed without gradient.

    Args:
        reward: ``[B]``.
        next_q_online: ``[B, A]``, from the online network.
        next_q_target: ``[B, A]``, from the target network.
        terminated: ``[B]``, boolean.
        gamma: ``γ`` in [0, 1].

    Returns:
        ``[B]``.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    _check_targets(reward, terminated, next_q_online=next_q_online, next_q_target=next_q_target)
    with torch.no_grad():
        greedy = next_q_online.argmax(dim=1, keepdim=True)
        evaluated = next_q_target.gather(1, greedy).squeeze(1)
        return reward + gamma * torch.where(terminated, 0.0, evaluated)


def dqn_loss(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    r"""Mean squared TD error on the actions taken,
    :math:`\frac{1}{N}\sum_i (Q(s_i, a_i; \theta) - y_i)^2`; see :func:`rlverify.reference.dqn_loss`.

    No gradient flows into ``target``.

    Args:
        q_values: ``[B, A]``, from the online network.
        action: ``[B]``, integer, in ``[0, A)``.
        target: ``[B]``.

    Returns:
        A 0-d tensor.
    """
    q_taken = _taken(q_values, action, target)
    return (q_taken - target.detach()).square().mean()


def huber_td_loss(
    q_values: Tensor, action: Tensor, target: Tensor, *, delta: float = 1.0
) -> Tensor:
    r"""Mean Huber loss of the TD errors on the actions taken,
    :math:`\frac{1}{N}\sum_i h_\delta(Q(s_i, a_i; \theta) - y_i)`; see
    :func:`rlverify.reference.huber_td_loss`.

    :func:`torch.nn.functional.huber_loss` on the taken actions' values; with ``δ = 1`` the same
    value and gradient as :func:`torch.nn.functional.smooth_l1_loss`, bit for bit. No gradient
    flows into ``target``.

    Args:
        q_values: ``[B, A]``, from the online network.
        action: ``[B]``, integer, in ``[0, A)``.
        target: ``[B]``.
        delta: ``δ > 0``.

    Returns:
        A 0-d tensor.
    """
    delta = _checks.positive("delta", delta)
    q_taken = _taken(q_values, action, target)
    return functional.huber_loss(q_taken, target.detach(), delta=delta)


def _taken(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    """``Q(s_i, a_i)``, ``[B]``, after checking the arguments of a loss on the taken actions."""
    _checks.tensor("q_values", q_values, 2)
    B, A = q_values.shape
    a = _checks.indices("action", action, 1, A, "actions of q_values")
    _checks.tensor("target", target, 1)
    _checks.batch(q_values=q_values, action=a, target=target)
    _checks.nonempty("q_values", B)
    return q_values.gather(1, a.unsqueeze(1)).squeeze(1)
