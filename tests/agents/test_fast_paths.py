"""The agents' fast paths train bit for bit as the plain paths they stand for.

The fast path (the copy of the target networks alone on a step with a target update and no
gradient step, for the take-back) is switched back to the plain path (every tensor copied) in a
second agent of the same seed, in the same process, which also passes its target tensors as plain
lists instead of ``check_pairs``' tuples; after a run with gradient steps and target updates both
agents are the same, bit for bit. Two code paths compared in one process, not a digest pinned to
one build of torch.
"""

from __future__ import annotations

import copy
import pickle
from typing import Any

import pytest

from rlverify.agents import DDPG, DQN
from tests.agents.conftest import agent_state, state_equal


@pytest.mark.slow
@pytest.mark.parametrize("tau", [0.005, 1.0], ids=["soft", "hard"])
def test_dqn_fast_paths_train_as_the_plain_paths(tau: float) -> None:
    """The CartPole-v1 preset for 1,600 steps (150 gradient steps, a target update every step or
    every 10th), with and without the fast path."""
    overrides = {"tau": tau, "target_update_interval": 1 if tau < 1 else 10}
    fast = DQN.from_preset("CartPole-v1", seed=4, **overrides)
    plain = DQN.from_preset("CartPole-v1", seed=4, **overrides)
    plain._target_tensors = list(plain._target_tensors)
    plain._online_tensors = list(plain._online_tensors)
    plain._target_snapshot = plain._snapshot  # every tensor copied on target-only steps too
    fast.learn(1_600)
    plain.learn(1_600)
    assert fast.num_updates == plain.num_updates == 150
    assert state_equal(agent_state(fast), agent_state(plain))


@pytest.mark.slow
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
@pytest.mark.parametrize("algo", ["dqn", "ddpg"])
def test_an_agent_copied_mid_run_goes_on_as_the_original(algo: str, how: str) -> None:
    """An agent copied (``copy.deepcopy``, or a pickle round trip) after its first gradient steps
    trains on exactly as the original does: its checked target tensors are its own networks'."""
    config_overrides = {"learning_starts": 300, "batch_size": 32}
    if algo == "dqn":
        original: Any = DQN.from_preset("CartPole-v1", seed=2, **config_overrides)
    else:
        original = DDPG.from_preset("Pendulum-v1", seed=2, **config_overrides)
    original.learn(400)
    copied = copy.deepcopy(original) if how == "deepcopy" else pickle.loads(pickle.dumps(original))
    original.learn(600)
    copied.learn(600)
    assert copied.num_updates == original.num_updates >= 75
    assert state_equal(agent_state(copied), agent_state(original))
