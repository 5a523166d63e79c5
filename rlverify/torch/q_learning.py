"""Tabular Q-learning (handout §2.4.1), the torch implementation."""

from __future__ import annotations

import torch
from torch import Tensor

from rlverify.torch import _checks


def q_learning_update(
    q_table: Tensor,
    state: Tensor,
    action: Tensor,
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    alpha: float,
    gamma: float,
) -> Tensor:
    r"""One Q-learning step per transition, applied in order; see
    :func:`rlverify.reference.q_learning_update` for the formula.

    The updates are a recurrence (a later transition reads what an earlier one wrote), so they run one
    after another; the state and action indices are read to the host once, up front.

    Args:
        q_table: ``[S, A]``, floating point. Not modified.
        state, action, next_state: integer tensors, 0-d or ``[N]``.
        reward: floating tensor, same shape as ``state``.
        terminated: boolean tensor, same shape as ``state``.
        alpha: ``α`` in [0, 1].
        gamma: ``γ`` in [0, 1].

    Returns:
        A new ``[S, A]`` table with the dtype and device of ``q_table``.
    """
    alpha = _checks.unit_interval("alpha", alpha)
    gamma = _checks.unit_interval("gamma", gamma)
    table = _checks.tensor("q_table", q_table, 2)
    S, A = table.shape
    if S == 0 or A == 0:
        raise ValueError(
            f"q_table must have at least one state and one action, got shape {tuple(table.shape)}"
        )
    if not isinstance(state, Tensor):
        raise TypeError(f"state must be a torch.Tensor, got {type(state).__name__}")
    if state.dim() > 1:
        raise ValueError(f"state must be 0-d or 1-D, got shape {tuple(state.shape)}")
    ndim = state.dim()
    s = _checks.indices("state", state, ndim, S, "states of q_table").reshape(-1)
    a = _checks.indices("action", action, ndim, A, "actions of q_table").reshape(-1)
    r = _checks.tensor("reward", reward, ndim).reshape(-1)
    s_next = _checks.indices("next_state", next_state, ndim, S, "states of q_table").reshape(-1)
    d = _checks.flags("terminated", terminated, ndim).reshape(-1)
    _checks.batch(state=s, action=a, reward=r, next_state=s_next, terminated=d)

    with torch.no_grad():
        Q = table.detach().clone()
        bootstrap_weight = gamma * (~d).to(Q.dtype)  # γ(1 − d), per transition
        rewards = r.to(Q.dtype)
        for i, (si, ai, sn) in enumerate(zip(s.tolist(), a.tolist(), s_next.tolist())):
            td_error = rewards[i] + bootstrap_weight[i] * Q[sn].max() - Q[si, ai]
            Q[si, ai] += alpha * td_error
    return Q
