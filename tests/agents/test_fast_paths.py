"""The agents' fast paths train bit for bit as the plain paths they stand for.

The fast paths (the copy of the target networks alone on a step with a target update and no
gradient step, for the take-back; the gradients cleared by ``clear_gradients``) are switched back
to the plain paths (every tensor copied; ``optimizer.zero_grad()``) in a second agent of the same
seed, in the same process, which also passes its target tensors as plain lists instead of
``check_pairs``' tuples; after a run with gradient steps and target updates both agents are the
same, bit for bit. Two code paths compared in one process, not a digest pinned to one build of
torch.
"""

from __future__ import annotations

import copy
import pickle
from typing import Any

import pytest

from rlverify.agents import DDPG, DQN
from rlverify.agents import ddpg as ddpg_module
from rlverify.agents import dqn as dqn_module
from tests.agents.conftest import agent_state, state_equal


def _zero_grad(optimizer: Any) -> None:
    optimizer.zero_grad()


@pytest.mark.slow
@pytest.mark.parametrize("tau", [0.005, 1.0], ids=["soft", "hard"])
def test_dqn_fast_paths_train_as_the_plain_paths(
    tau: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The CartPole-v1 preset for 1,600 steps (150 gradient steps, a target update every step or
    every 10th), with and without the fast paths."""
    overrides = {"tau": tau, "target_update_interval": 1 if tau < 1 else 10}
    fast = DQN.from_preset("CartPole-v1", seed=4, **overrides)
    plain = DQN.from_preset("CartPole-v1", seed=4, **overrides)
    plain._target_tensors = list(plain._target_tensors)
    plain._online_tensors = list(plain._online_tensors)
    plain._target_snapshot = plain._snapshot  # every tensor copied on target-only steps too
    fast.learn(1_600)
    monkeypatch.setattr(dqn_module, "clear_gradients", _zero_grad)
    plain.learn(1_600)
    assert fast.num_updates == plain.num_updates == 150
    assert state_equal(agent_state(fast), agent_state(plain))


@pytest.mark.slow
def test_ddpg_fast_paths_train_as_the_plain_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The Pendulum-v1 preset for 500 steps (200 gradient steps), with and without the fast
    paths."""
    fast = DDPG.from_preset("Pendulum-v1", seed=4, learning_starts=300, batch_size=32)
    plain = DDPG.from_preset("Pendulum-v1", seed=4, learning_starts=300, batch_size=32)
    fast.learn(500)
    monkeypatch.setattr(ddpg_module, "clear_gradients", _zero_grad)
    plain.learn(500)
    assert fast.num_updates == plain.num_updates == 200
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
