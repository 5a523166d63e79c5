"""What the agents with a Box action space share: the space's check, and the affine map from the
actor's ``[-1, 1]`` actions onto the Box's bounds."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from rlverify.agents._env import env_name
from rlverify.agents.base import ConfigT, OffPolicyAgent
from rlverify.errors import ConfigError

__all__ = ["ContinuousAgent"]


class ContinuousAgent(OffPolicyAgent[ConfigT]):
    """An off-policy agent whose actor acts in ``[-1, 1]`` per dimension of a finite Box."""

    def _check_action_space(self, env: gym.Env[Any, Any]) -> None:
        name = type(self).__name__
        space = env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise ConfigError(
                f"{name} needs a Box action space; {env_name(env)} has {space}; use DQN"
            )
        low = np.asarray(space.low, dtype=np.float64).reshape(-1)
        high = np.asarray(space.high, dtype=np.float64).reshape(-1)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
            raise ConfigError(
                f"{name} needs finite action bounds with high > low; {env_name(env)} has {space}"
            )
        self.action_dim = int(low.size)
        self._env_action_shape = tuple(space.shape)
        self._env_action_dtype = space.dtype
        self._low = low
        self._high = high

    def _action_shape(self) -> tuple[int, ...]:
        return (self.action_dim,)

    def scale_action(self, normalised: npt.NDArray[Any]) -> npt.NDArray[Any]:
        """Map normalised actions ``[..., A]`` in ``[-1, 1]`` affinely onto the Box bounds."""
        scaled = self._low + (np.asarray(normalised, np.float64) + 1.0) * 0.5 * (
            self._high - self._low
        )
        return np.clip(scaled, self._low, self._high).astype(self._env_action_dtype)

    def _to_env(self, normalised: npt.NDArray[Any]) -> npt.NDArray[Any]:
        return self.scale_action(normalised).reshape(self._env_action_shape)

    @abstractmethod
    def _normalised_greedy(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        """The actor's deterministic actions in ``[-1, 1]`` at ``[N, F]`` observations."""

    def _greedy(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        normalised = self._normalised_greedy(observations)
        return self.scale_action(normalised).reshape(-1, *self._env_action_shape)
