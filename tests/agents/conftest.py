"""Fixtures of the agent tests: tiny configs and a few purpose-built environments."""

from __future__ import annotations

from typing import Any

import pytest

pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from gymnasium.envs.classic_control.cartpole import CartPoleEnv  # noqa: E402

from rlverify.agents import DDPGConfig, DQNConfig  # noqa: E402

NAN_REWARD_ENV = "RlverifyTestNaNReward-v0"
"""CartPole whose reward turns NaN at step 300: drives a loss non-finite on purpose."""


class NaNRewardCartPole(CartPoleEnv):
    def __init__(self, nan_after: int = 300, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._steps = 0
        self._nan_after = nan_after

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = super().step(action)  # type: ignore[no-untyped-call]
        self._steps += 1
        if self._steps >= self._nan_after:
            reward = float("nan")
        return obs, reward, terminated, truncated, info


if NAN_REWARD_ENV not in gym.registry:
    gym.register(
        id=NAN_REWARD_ENV,
        entry_point=NaNRewardCartPole,
        max_episode_steps=500,
        disable_env_checker=True,
    )


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    # Bit-for-bit comparisons need a fixed thread count; the nets are too small to gain from more.
    torch.set_num_threads(1)


@pytest.fixture
def tiny_dqn() -> DQNConfig:
    """A DQN config that trains within a second on CartPole (no claim that it learns)."""
    return DQNConfig(
        total_timesteps=600,
        learning_starts=100,
        batch_size=16,
        buffer_size=2_000,
        hidden_sizes=(16,),
        target_update_interval=50,
        train_freq=2,
        gradient_steps=1,
    )


@pytest.fixture
def tiny_ddpg() -> DDPGConfig:
    """A DDPG config that trains within a second on Pendulum (no claim that it learns)."""
    return DDPGConfig(
        total_timesteps=500,
        learning_starts=100,
        batch_size=16,
        buffer_size=2_000,
        actor_hidden_sizes=(16,),
        critic_hidden_sizes=(16,),
    )


def state_equal(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Two nested state dicts (tensors, arrays, numbers) are identical, bit for bit."""
    if a.keys() != b.keys():
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, dict):
            if not isinstance(y, dict) or not state_equal(x, y):
                return False
        elif isinstance(x, torch.Tensor):
            if not (isinstance(y, torch.Tensor) and x.dtype == y.dtype and torch.equal(x, y)):
                return False
        elif isinstance(x, np.ndarray):
            if not (isinstance(y, np.ndarray) and np.array_equal(x, y, equal_nan=True)):
                return False
        elif isinstance(x, (list, tuple)):
            if len(x) != len(y) or not all(
                state_equal({"v": p}, {"v": q}) for p, q in zip(x, y, strict=True)
            ):
                return False
        elif isinstance(x, float) and isinstance(y, float) and np.isnan(x) and np.isnan(y):
            continue
        elif x != y:
            return False
    return True


def agent_state(agent: Any) -> dict[str, Any]:
    """Everything that decides an agent's future, without the wall-clock figures."""
    log = {name: list(values) for name, values in agent.episode_log.items() if name != "time_s"}
    return {
        "modules": agent._modules_state(),
        "buffer": agent.buffer.state_dict(),
        "numpy": agent._np_rng.bit_generator.state,
        "torch": agent._torch_rng.get_state(),
        "env": dict(agent.env.unwrapped.np_random.bit_generator.state),
        "counters": [agent.num_timesteps, agent.num_episodes, agent.num_updates],
        "observation": agent.episode.observation,
        "log": log,
    }
