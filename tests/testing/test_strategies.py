"""The public strategies: shapes that fit together, float32-exact bounded values, batches of one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import find, given
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry import Case, MLPParams
from rlverify.testing import strategies as rs


def _float32_exact(array: NDArray[np.float64]) -> bool:
    return bool(np.all(array.astype(np.float32).astype(np.float64) == array))


@given(rs.transitions())
def test_discrete_transitions_fit_together(batch: Case) -> None:
    B, F = batch["state"].shape
    assert batch["next_state"].shape == (B, F)
    assert batch["action"].shape == batch["reward"].shape == (B,)
    assert batch["action"].dtype == np.int64
    assert batch["action"].min() >= 0
    assert batch["terminated"].dtype == batch["truncated"].dtype == np.bool_
    for name in ("state", "reward", "next_state"):
        assert _float32_exact(batch[name])
        assert np.all(np.abs(batch[name]) <= 10.0)


@given(rs.transitions(action_dim=2, batch_size=3, state_features=5))
def test_continuous_transitions_have_the_sizes_asked_for(batch: Case) -> None:
    assert batch["state"].shape == (3, 5)
    assert batch["action"].shape == (3, 2)
    assert np.all(np.abs(batch["action"]) <= 1.0)


def test_transitions_refuse_both_kinds_of_action() -> None:
    with pytest.raises(ValueError, match="not both"):
        find(rs.transitions(actions=2, action_dim=2), lambda _: True)


@pytest.mark.slow
def test_a_batch_of_one_is_the_simplest_batch() -> None:
    """Hypothesis shrinks towards B = 1, where [B] vs [B, 1] broadcast bugs hide."""
    assert find(rs.transitions(), lambda b: True)["reward"].shape == (1,)
    assert find(rs.q_value_batches(), lambda q: True).shape == (1, 1)


def test_ties_in_q_values_are_drawn() -> None:
    q = find(
        rs.q_value_batches(actions=3), lambda q: bool(np.any(q.max(1) == np.sort(q, 1)[:, -2]))
    )
    assert q.shape[1] == 3


@given(st.integers(1, 4), st.integers(1, 3), st.data())
def test_actor_and_critic_fit_each_other(F: int, A: int, data: st.DataObject) -> None:
    actor, critic = data.draw(rs.actor_critic_params(F, A, max_width=4))
    assert isinstance(actor, MLPParams)
    assert not actor.is_critic
    assert critic.is_critic
    states = np.zeros((2, F))
    actions = actor.numpy_actor()(states)
    assert actions.shape == (2, A)
    assert np.all(np.abs(actions) <= 1.0)  # tanh output
    assert critic.numpy_critic()(states, actions).shape == (2,)
