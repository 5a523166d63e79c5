"""DQN, DDPG and SAC agents built from :mod:`rlverify.torch`, with presets, a replay buffer and noise.

>>> from rlverify.agents import DQN
>>> agent = DQN.from_preset("CartPole-v1", seed=0)  # doctest: +SKIP
>>> agent.learn(agent.config.total_timesteps)  # doctest: +SKIP
>>> agent.evaluate(n_episodes=20)  # doctest: +SKIP
"""

from rlverify.agents.base import KeepBest
from rlverify.agents.buffer import Batch, ReplayBuffer
from rlverify.agents.config import DDPGConfig, DQNConfig, SACConfig
from rlverify.agents.ddpg import DDPG
from rlverify.agents.dqn import DQN
from rlverify.agents.noise import ActionNoise, GaussianNoise, NoNoise, OrnsteinUhlenbeckNoise
from rlverify.agents.presets import (
    DDPG_PRESETS,
    DQN_PRESETS,
    SAC_PRESETS,
    ddpg_config,
    dqn_config,
    sac_config,
)
from rlverify.agents.sac import SAC

__all__ = [
    "DDPG",
    "DDPG_PRESETS",
    "DQN",
    "DQN_PRESETS",
    "SAC",
    "SAC_PRESETS",
    "ActionNoise",
    "Batch",
    "DDPGConfig",
    "DQNConfig",
    "GaussianNoise",
    "KeepBest",
    "NoNoise",
    "OrnsteinUhlenbeckNoise",
    "ReplayBuffer",
    "SACConfig",
    "ddpg_config",
    "dqn_config",
    "sac_config",
]
