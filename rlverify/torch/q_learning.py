"""Tabular Q-learning (handout §2.4.1), the torch implementation."""

from __future__ import annotations

import torch
from torch import Tensor

from rlverify.torch import _checks

__all__ = ["q_learning_update"]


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
    after another, in the table's dtype. On the CPU (float32 or float64) the loop runs over a NumPy
    view of the new table and keeps each row's maximum up to date, instead of paying torch's
    per-operation dispatch for every scalar; on other devices and dtypes it runs with tensor
    operations, the indices read to the host once, up front. Both give the same numbers.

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
        if Q.device.type == "cpu" and Q.dtype in (torch.float32, torch.float64):
            _recurrence_on_host(Q, s, a, s_next, rewards, bootstrap_weight, alpha)
        else:
            _recurrence_with_tensors(Q, s, a, s_next, rewards, bootstrap_weight, alpha)
    return Q


def _recurrence_with_tensors(
    Q: Tensor, s: Tensor, a: Tensor, s_next: Tensor, r: Tensor, weight: Tensor, alpha: float
) -> None:
    """``Q[s, a] += α(r + w·max Q[s'] − Q[s, a])`` for each transition in turn, in place."""
    for i, (si, ai, sn) in enumerate(zip(s.tolist(), a.tolist(), s_next.tolist())):
        td_error = r[i] + weight[i] * Q[sn].max() - Q[si, ai]
        Q[si, ai] += alpha * td_error


def _recurrence_on_host(
    Q: Tensor, s: Tensor, a: Tensor, s_next: Tensor, r: Tensor, weight: Tensor, alpha: float
) -> None:
    """The same recurrence on a NumPy view of the CPU table ``Q``, with NumPy scalars of its dtype
    (so every operation rounds as the tensor operation would).

    ``best[k]`` is row ``k``'s maximum, kept current: a write that is at least the maximum becomes
    it; a write into the entry that held the maximum (or any NaN) recomputes the row.
    """
    table = Q.numpy()
    alpha_ = table.dtype.type(alpha)
    best = table.max(axis=1)
    transitions = zip(s.tolist(), a.tolist(), s_next.tolist(), r.numpy(), weight.numpy())
    for si, ai, sn, ri, wi in transitions:
        q = table[si, ai]
        value = q + alpha_ * (ri + wi * best[sn] - q)
        table[si, ai] = value
        top = best[si]
        if value >= top:
            best[si] = value
        elif not (q < top and value < top):
            best[si] = table[si].max()
