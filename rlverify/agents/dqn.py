"""Deep Q-Network (handout §2), composed from :mod:`rlverify.torch`."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import numpy.typing as npt
import torch

from rlverify import torch as rlt
from rlverify.agents._env import env_name
from rlverify.agents.base import OffPolicyAgent
from rlverify.agents.config import DQNConfig
from rlverify.agents.networks import QNetwork, clear_gradients, gradients, precision_dtype
from rlverify.agents.presets import dqn_config
from rlverify.errors import ConfigError


class DQN(OffPolicyAgent[DQNConfig]):
    """DQN with a target network, experience replay, ε-greedy exploration and optional Double DQN.

    Each gradient step samples a batch, computes the target with
    :func:`rlverify.torch.dqn_td_target` (or :func:`~rlverify.torch.double_dqn_td_target`) from the
    target network, and minimises :func:`rlverify.torch.dqn_loss` (or
    :func:`~rlverify.torch.huber_td_loss`) by one ``optimizer.step()`` of Adam, the gradients
    clipped by :func:`~rlverify.torch.clip_grad_norm` when ``max_grad_norm`` is set; the target
    network follows by :func:`~rlverify.torch.hard_update` every ``target_update_interval`` steps
    (or :func:`~rlverify.torch.soft_update` when ``tau < 1``).
    Actions come from :func:`rlverify.torch.epsilon_greedy` with ``ε`` from
    :func:`rlverify.torch.linear_schedule`.

    Args:
        env: a Gymnasium env with a Discrete action space and a Box observation space, or its id.
        config: hyperparameters; ``None`` takes the preset for the env id, or the defaults.
        seed: seeds the env's first reset, its action space, NumPy and torch generators.

    Example:
        >>> agent = DQN.from_preset("CartPole-v1", seed=0)  # doctest: +SKIP
        >>> agent.learn(agent.config.total_timesteps).evaluate(20)  # doctest: +SKIP
    """

    algo: ClassVar[str] = "dqn"
    loss_names: ClassVar[tuple[str, ...]] = ("loss",)
    config_class: ClassVar[type[DQNConfig]] = DQNConfig

    @staticmethod
    def default_config(env_id: str | None) -> DQNConfig:
        return dqn_config(env_id)

    def _check_action_space(self, env: gym.Env[Any, Any]) -> None:
        space = env.action_space
        if not isinstance(space, gym.spaces.Discrete):
            raise ConfigError(
                f"DQN needs a Discrete action space; {env_name(env)} has {space}; use DDPG"
            )
        self.n_actions = int(space.n)
        self._action_start = int(space.start)

    def _action_shape(self) -> tuple[int, ...]:
        return ()

    def _build(self) -> None:
        config = self.config
        sizes, dtype = config.hidden_sizes, precision_dtype(config.hidden_precision)
        self.q_network = QNetwork(self.observation_dim, self.n_actions, sizes, hidden_dtype=dtype)
        self.target_network = QNetwork(
            self.observation_dim, self.n_actions, sizes, hidden_dtype=dtype
        )
        rlt.hard_update(self.target_network, self.q_network)
        self.target_network.requires_grad_(False)
        # Tensor lists for the target updates, gathered and checked once instead of walking the
        # modules and checking them again each time.
        self._target_tensors, self._online_tensors = rlt.target_update.check_pairs(
            [*self.target_network.parameters(), *self.target_network.buffers()],
            [*self.q_network.parameters(), *self.q_network.buffers()],
        )
        self._parameters = list(self.q_network.parameters())
        self.optimizer = torch.optim.Adam(
            self.q_network.parameters(), lr=config.learning_rate, fused=True
        )

    # -- acting

    def exploration_rate(self, step: int) -> float:
        """``ε`` at environment step ``step`` of a run of :attr:`schedule_total` steps."""
        config = self.config
        duration = max(1, round(config.exploration_fraction * self._schedule_total))
        return rlt.linear_schedule(
            config.exploration_initial_eps, config.exploration_final_eps, duration, step
        )

    def _act(self, observation: npt.NDArray[np.float32], step: int) -> tuple[Any, Any, float]:
        if step < self.config.learning_starts:
            index = int(self._np_rng.integers(self.n_actions))
            return index + self._action_start, index, 1.0
        epsilon = self.exploration_rate(step)
        with torch.no_grad():
            q_values = self.q_network(torch.from_numpy(observation).unsqueeze(0))
            index = int(rlt.epsilon_greedy(q_values, epsilon=epsilon, rng=self._torch_rng))
        return index + self._action_start, index, epsilon

    def _greedy(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        with torch.no_grad():
            q_values = self.q_network(torch.from_numpy(observations))
            greedy: npt.NDArray[Any] = q_values.argmax(dim=1).numpy() + self._action_start
            return greedy

    def _exploratory(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        with torch.no_grad():
            q_values = self.q_network(torch.from_numpy(observations))
            actions = rlt.epsilon_greedy(
                q_values, epsilon=self.config.exploration_final_eps, rng=self._torch_rng
            )
            exploratory: npt.NDArray[Any] = actions.numpy() + self._action_start
            return exploratory

    # -- learning

    def learning_rate_at(self, step: int) -> float:
        """The learning rate at environment step ``step`` (annealed if ``learning_rate_end`` is set)."""
        config = self.config
        if config.learning_rate_end is None:
            return config.learning_rate
        return rlt.linear_schedule(
            config.learning_rate, config.learning_rate_end, self._schedule_total, step
        )

    @property
    def target_update_interval(self) -> int:
        return self.config.target_update_interval

    def _update_targets(self) -> None:
        if self.config.tau >= 1.0:
            rlt.hard_update(self._target_tensors, self._online_tensors)
        else:
            rlt.soft_update(self._target_tensors, self._online_tensors, tau=self.config.tau)

    def _target_modules(self) -> list[torch.nn.Module]:
        return [self.target_network]

    def _update(self, step: int) -> tuple[float, ...]:
        config = self.config
        batch = self.buffer.sample(config.batch_size, self._np_rng)
        observations = torch.from_numpy(batch.observations)
        next_observations = torch.from_numpy(batch.next_observations)
        actions = torch.from_numpy(batch.actions)
        rewards = torch.from_numpy(batch.rewards)
        terminated = torch.from_numpy(batch.terminated)

        with torch.no_grad():
            next_q_target = self.target_network(next_observations)
        if config.double_q:
            # The next states' online values only pick the action: without gradient, so the
            # backward pass runs over the batch alone.
            with torch.no_grad():
                next_q_online = self.q_network(next_observations)
            q_values = self.q_network(observations)
            target = rlt.double_dqn_td_target(
                rewards, next_q_online, next_q_target, terminated, gamma=config.gamma
            )
        else:
            q_values = self.q_network(observations)
            target = rlt.dqn_td_target(rewards, next_q_target, terminated, gamma=config.gamma)
        if config.loss == "mse":
            loss = rlt.dqn_loss(q_values, actions, target)
        else:
            loss = rlt.huber_td_loss(q_values, actions, target)
        value = float(loss.item())
        if not math.isfinite(value):
            raise self._diverged("loss", value, step)

        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate_at(step)
        clear_gradients(self.optimizer)
        loss.backward()
        if config.max_grad_norm is not None:
            rlt.clip_grad_norm(gradients(self._parameters), max_norm=config.max_grad_norm)
        self.optimizer.step()
        return (value,)

    # -- checkpoints

    def _module_parts(self) -> dict[str, Any]:
        return {
            "q_network": self.q_network,
            "target_network": self.target_network,
            "optimizer": self.optimizer,
        }
