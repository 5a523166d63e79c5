"""Making environments and reading their spaces, with one-line errors for what cannot work."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from rlverify.errors import ConfigError


def make_env(env_id: str) -> gym.Env[Any, Any]:
    """``gymnasium.make(env_id)``; an unknown id or a missing dependency is a ConfigError."""
    if not isinstance(env_id, str) or not env_id:
        raise ConfigError(f"env_id must be a non-empty string, got {env_id!r}")
    try:
        return gym.make(env_id)
    except gym.error.Error as error:
        first = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise ConfigError(f"cannot make environment {env_id!r}: {first}") from None
    except ModuleNotFoundError as error:
        raise ConfigError(f"cannot make environment {env_id!r}: {error}") from None


def env_name(env: gym.Env[Any, Any]) -> str:
    """The registered id of ``env``, or its class name when it was not made by id."""
    spec = env.spec
    return spec.id if spec is not None else type(env.unwrapped).__name__


def observation_dim(env: gym.Env[Any, Any], algo: str) -> int:
    """``F``, the length of the flattened observation; only Box observations are supported."""
    space = env.observation_space
    if not isinstance(space, gym.spaces.Box):
        raise ConfigError(f"{algo} needs a Box observation space; {env_name(env)} has {space}")
    return int(np.prod(space.shape)) if space.shape else 1


def flat(observation: Any) -> npt.NDArray[np.float32]:
    """An observation as a fresh ``[F]`` float32 array."""
    return np.array(observation, dtype=np.float32).reshape(-1)


def rng_state(env: gym.Env[Any, Any]) -> dict[str, Any]:
    """The state of the environment's own random generator (the one ``reset(seed=...)`` seeds)."""
    return dict(env.unwrapped.np_random.bit_generator.state)


def set_rng_state(env: gym.Env[Any, Any], state: dict[str, Any]) -> None:
    env.unwrapped.np_random.bit_generator.state = state
