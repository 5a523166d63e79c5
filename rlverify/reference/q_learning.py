"""Tabular Q-learning (handout §2.4.1), the NumPy reference."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rlverify.reference import _checks
from rlverify.reference._checks import FloatArray

__all__ = ["q_learning_update"]


def q_learning_update(
    q_table: ArrayLike,
    state: ArrayLike,
    action: ArrayLike,
    reward: ArrayLike,
    next_state: ArrayLike,
    terminated: ArrayLike,
    *,
    alpha: float,
    gamma: float,
) -> FloatArray:
    r"""One Q-learning step per transition, applied in order.

    .. math::
        Q(s, a) \leftarrow Q(s, a) + \alpha \bigl(r + \gamma (1 - d) \max_{a'} Q(s', a') - Q(s, a)\bigr)

    Watkins & Dayan (1992); Sutton & Barto (2018), eq. 6.8. The handout writes the update without the
    ``(1 - d)`` factor; a terminated transition has no next state to bootstrap from.

    Args:
        q_table: action values, shape ``[S, A]``. Not modified.
        state: state index ``s``, a scalar or shape ``[N]`` for ``N`` transitions.
        action: action index ``a``, same shape as ``state``.
        reward: reward ``r``, same shape as ``state``.
        next_state: next-state index ``s'``, same shape as ``state``.
        terminated: ``d``, boolean, same shape as ``state``. A time-limit truncation is not a
            termination: pass ``False`` there, and the update bootstraps.
        alpha: learning rate ``α`` in [0, 1].
        gamma: discount ``γ`` in [0, 1].

    Returns:
        A new table, shape ``[S, A]``, float64: the input after the ``N`` updates, one after the other
        (a later transition sees the values written by an earlier one).
    """
    alpha = _checks.unit_interval("alpha", alpha)
    gamma = _checks.unit_interval("gamma", gamma)
    Q = _checks.floats("q_table", q_table, ndim=2).copy()
    S, A = Q.shape
    if S == 0 or A == 0:
        raise ValueError(f"q_table must have at least one state and one action, got shape {(S, A)}")
    ndim = np.ndim(state)
    if ndim > 1:
        raise ValueError(f"state must be a scalar or 1-D, got shape {np.shape(state)}")
    s = _checks.indices("state", state, ndim, S, "states of q_table").reshape(-1)
    a = _checks.indices("action", action, ndim, A, "actions of q_table").reshape(-1)
    r = _checks.floats("reward", reward, ndim).reshape(-1)
    s_next = _checks.indices("next_state", next_state, ndim, S, "states of q_table").reshape(-1)
    d = _checks.flags("terminated", terminated, ndim).reshape(-1)
    _checks.same_length(state=s, action=a, reward=r, next_state=s_next, terminated=d)

    for i in range(len(s)):
        max_next = max(Q[s_next[i], b] for b in range(A))
        td_target = r[i] + gamma * (1.0 - d[i]) * max_next
        Q[s[i], a[i]] = Q[s[i], a[i]] + alpha * (td_target - Q[s[i], a[i]])
    result: FloatArray = Q
    return result
