"""Tabular Q-learning (handout §2.4.1), the torch implementation."""

from __future__ import annotations

import numbers
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from rlverify.torch import _checks

__all__ = ["q_learning_update"]


def q_learning_update(
    q_table: Tensor,
    state: Tensor | int,
    action: Tensor | int,
    reward: Tensor | float,
    next_state: Tensor | int,
    terminated: Tensor | bool,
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
        state, action, next_state: integer tensors, 0-d or ``[N]``, or Python (or NumPy) integers
            for one transition.
        reward: floating tensor, same shape as ``state``, or a Python number.
        terminated: boolean tensor, same shape as ``state``, or a Python bool.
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
    state = _scalar("state", state, "index", table)
    action = _scalar("action", action, "index", table)
    reward = _scalar("reward", reward, "real", table)
    next_state = _scalar("next_state", next_state, "index", table)
    terminated = _scalar("terminated", terminated, "flag", table)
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


def _scalar(name: str, value: object, kind: Literal["index", "real", "flag"], table: Tensor) -> Any:
    """A Python or NumPy scalar as a 0-d tensor on the table's device, as the reference takes one
    transition in plain numbers; anything else is returned as it is, for the checks to judge."""
    if isinstance(value, Tensor) or not isinstance(value, (numbers.Number, np.bool_)):
        return value
    is_bool = isinstance(value, (bool, np.bool_))
    if kind == "flag":
        if not is_bool:
            raise ValueError(f"{name} must be a bool, got {value!r}")
        return torch.tensor(bool(value), device=table.device)
    if kind == "index":
        if is_bool or not isinstance(value, numbers.Integral):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        return torch.tensor(int(value), device=table.device)
    if is_bool or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    return torch.tensor(float(value), dtype=table.dtype, device=table.device)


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
