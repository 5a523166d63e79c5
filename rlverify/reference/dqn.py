"""The DQN target and loss (handout §2.4.2), the NumPy reference."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rlverify.reference import _checks
from rlverify.reference._checks import FloatArray

__all__ = ["double_dqn_td_target", "dqn_loss", "dqn_td_target", "huber_td_loss"]


def _transitions(
    reward: ArrayLike, terminated: ArrayLike, **q_values: ArrayLike
) -> tuple[FloatArray, _checks.BoolArray, dict[str, FloatArray]]:
    r = _checks.floats("reward", reward, ndim=1)
    d = _checks.flags("terminated", terminated, ndim=1)
    q = {name: _checks.floats(name, value, ndim=2) for name, value in q_values.items()}
    _checks.same_length(reward=r, terminated=d, **q)
    shapes = {value.shape for value in q.values()}
    if len(shapes) > 1:
        described = ", ".join(f"{name} {value.shape}" for name, value in q.items())
        raise ValueError(f"Q-value arrays must have the same shape: {described}")
    (shape,) = shapes
    if shape[1] == 0:
        raise ValueError(f"Q-values need at least one action, got shape {shape}")
    return r, d, q


def dqn_td_target(
    reward: ArrayLike, next_q_values: ArrayLike, terminated: ArrayLike, *, gamma: float
) -> FloatArray:
    r"""The DQN regression target, bootstrapped from the target network.

    .. math::
        y_i = r_i + \gamma (1 - d_i) \max_{a'} Q(s'_i, a'; \theta^-)

    Mnih et al. (2015), Algorithm 1. ``d_i`` is Gymnasium's ``terminated``; a transition cut by a time
    limit (``truncated``) still bootstraps.

    Args:
        reward: ``r``, shape ``[B]``.
        next_q_values: ``Q(s', ·; θ⁻)`` from the target network, shape ``[B, A]``.
        terminated: ``d``, boolean, shape ``[B]``.
        gamma: discount ``γ`` in [0, 1].

    Returns:
        ``y``, shape ``[B]``, float64.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    r, d, q = _transitions(reward, terminated, next_q_values=next_q_values)
    q_next = q["next_q_values"]
    B, A = q_next.shape
    y = np.empty(B)
    for i in range(B):
        max_next = max(q_next[i, b] for b in range(A))
        y[i] = r[i] + gamma * (1.0 - d[i]) * max_next
    return y


def double_dqn_td_target(
    reward: ArrayLike,
    next_q_online: ArrayLike,
    next_q_target: ArrayLike,
    terminated: ArrayLike,
    *,
    gamma: float,
) -> FloatArray:
    r"""The Double DQN target: the online network picks the action, the target network values it.

    .. math::
        y_i = r_i + \gamma (1 - d_i)\, Q\bigl(s'_i, \arg\max_{a'} Q(s'_i, a'; \theta); \theta^-\bigr)

    van Hasselt, Guez & Silver (2016), eq. 4. Ties in the argmax go to the lowest action index.

    Args:
        reward: ``r``, shape ``[B]``.
        next_q_online: ``Q(s', ·; θ)`` from the online network, shape ``[B, A]``.
        next_q_target: ``Q(s', ·; θ⁻)`` from the target network, shape ``[B, A]``.
        terminated: ``d``, boolean, shape ``[B]``.
        gamma: discount ``γ`` in [0, 1].

    Returns:
        ``y``, shape ``[B]``, float64.
    """
    gamma = _checks.unit_interval("gamma", gamma)
    r, d, q = _transitions(
        reward, terminated, next_q_online=next_q_online, next_q_target=next_q_target
    )
    online, target = q["next_q_online"], q["next_q_target"]
    B, A = online.shape
    y = np.empty(B)
    for i in range(B):
        greedy = 0
        for b in range(1, A):
            if online[i, b] > online[i, greedy]:
                greedy = b
        y[i] = r[i] + gamma * (1.0 - d[i]) * target[i, greedy]
    return y


def dqn_loss(q_values: ArrayLike, action: ArrayLike, target: ArrayLike) -> float:
    r"""Mean squared TD error on the actions taken.

    .. math::
        \mathcal{L}(\theta) = \frac{1}{N} \sum_i \bigl(Q(s_i, a_i; \theta) - y_i\bigr)^2

    The handout prints this as :math:`\frac{1}{N}\sum_i (Q - (y)^2)`, with the square on the target
    alone: a misplaced parenthesis. This is the mean squared error it describes in words (Mnih et al.
    2015, eq. 2), without rlax's factor ½.

    Args:
        q_values: ``Q(s, ·; θ)``, shape ``[B, A]``.
        action: the actions taken ``a``, integers in ``[0, A)``, shape ``[B]``.
        target: ``y`` (for example from :func:`dqn_td_target`), shape ``[B]``.

    Returns:
        The loss, a float: ``inf`` when a squared TD error is beyond float64's range (finite inputs
        near 1e200, say), as torch gives, not an ``OverflowError``.
    """
    q, a, y = _loss_inputs(q_values, action, target)
    B = q.shape[0]
    total = 0.0
    for i in range(B):
        x = float(q[i, a[i]]) - float(y[i])  # Python floats: an overflow is inf, as in torch
        total += x * x
    return total / int(B)


def huber_td_loss(
    q_values: ArrayLike, action: ArrayLike, target: ArrayLike, *, delta: float = 1.0
) -> float:
    r"""Mean Huber loss of the TD errors on the actions taken.

    .. math::
        \mathcal{L}(\theta) = \frac{1}{N} \sum_i h_\delta\bigl(Q(s_i, a_i; \theta) - y_i\bigr),
        \qquad h_\delta(x) = \begin{cases} \tfrac12 x^2 & |x| \le \delta \\
                                        \delta\,(|x| - \tfrac12 \delta) & \text{otherwise}
                          \end{cases}

    Huber (1964), Robust estimation of a location parameter; the loss of the DQN of Mnih et al.
    (2015), who clip the error term's derivative to [−1, 1], and of Stable-Baselines3's and
    Tianshou's DQN. Quadratic near zero and linear beyond ``δ``, so one large TD error cannot
    dominate the gradient: its slope is ``clip(x, −δ, δ)``. With ``δ = 1`` it is torch's
    ``smooth_l1_loss``; for another ``δ`` it is ``δ`` times ``smooth_l1_loss(beta=δ)``.

    Args:
        q_values: ``Q(s, ·; θ)``, shape ``[B, A]``.
        action: the actions taken ``a``, integers in ``[0, A)``, shape ``[B]``.
        target: ``y`` (for example from :func:`dqn_td_target`), shape ``[B]``.
        delta: ``δ > 0``, where the loss turns from quadratic to linear.

    Returns:
        The loss, a float.
    """
    delta = _checks.positive("delta", delta)
    q, a, y = _loss_inputs(q_values, action, target)
    B = q.shape[0]
    total = 0.0
    for i in range(B):
        x = float(q[i, a[i]]) - float(y[i])  # Python floats: an overflow is inf, as in torch
        if abs(x) <= delta:
            total += 0.5 * x * x
        else:
            total += delta * (abs(x) - 0.5 * delta)
    return total / int(B)


def _loss_inputs(
    q_values: ArrayLike, action: ArrayLike, target: ArrayLike
) -> tuple[FloatArray, _checks.IntArray, FloatArray]:
    """The checked arguments of a loss on the taken actions' values."""
    q = _checks.floats("q_values", q_values, ndim=2)
    B, A = q.shape
    a = _checks.indices("action", action, ndim=1, upper=A, what="actions of q_values")
    y = _checks.floats("target", target, ndim=1)
    _checks.same_length(q_values=q, action=a, target=y)
    _checks.nonempty_batch("q_values", B)
    return q, a, y
