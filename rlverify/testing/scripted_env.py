"""A scripted Gymnasium environment whose every transition is known in advance.

Stable-Baselines3's issue #284 was not a wrong formula: the buffer *stored* ``done = terminated or
truncated``, and every target computed from it stopped bootstrapping at the time limit. A check of
the update step cannot see that; a check of what the loop stored can. :class:`ScriptedEnv` is a
small environment whose every transition is known in advance: episodes of scripted lengths that end
by termination, by a time-limit truncation, or by both at once (a terminal state reached on the
last allowed step); rewards that differ on every step; and observations that say which episode and
step they belong to, so that every stored row can be traced back to the step that produced it. It
logs each step it takes; :func:`rlverify.testing.check_storage`
(:mod:`rlverify.testing.storage_check`) compares what a loop stored with that log.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

__all__ = ["DEFAULT_SCRIPT", "Episode", "ScriptedEnv", "Transition"]

Ending = Literal["terminated", "truncated", "terminated_at_limit"]


@dataclass(frozen=True)
class Episode:
    """One scripted episode: ``length`` steps, ended by ``ending``."""

    length: int
    ending: Ending
    """``"terminated"`` (a terminal state), ``"truncated"`` (the time limit), or
    ``"terminated_at_limit"`` (a terminal state on the last allowed step: both flags are set, and
    the transition is terminal)."""

    def __post_init__(self) -> None:
        if self.length < 1:
            raise ValueError(f"an episode has at least one step, got length={self.length}")
        if self.ending not in ("terminated", "truncated", "terminated_at_limit"):
            raise ValueError(
                "ending must be 'terminated', 'truncated' or 'terminated_at_limit', got "
                f"{self.ending!r}"
            )


DEFAULT_SCRIPT: tuple[Episode, ...] = (
    Episode(3, "terminated"),
    Episode(4, "truncated"),
    Episode(2, "terminated_at_limit"),
    Episode(3, "truncated"),
    Episode(1, "terminated"),
)
"""Thirteen steps that contain each ending, repeated for as long as the env is stepped."""


@dataclass(frozen=True)
class Transition:
    """One step the env took, as it happened."""

    observation: NDArray[np.float32]
    action: Any
    reward: float
    next_observation: NDArray[np.float32]
    """The observation the step returned: for the last step of an episode, its final one."""
    terminated: bool
    truncated: bool
    episode: int
    step: int
    """1 for the episode's first step."""


class ScriptedEnv(gym.Env[NDArray[np.float32], Any]):
    """An environment whose episodes, rewards and endings are scripted.

    The observation is ``[index, episode, t]`` (float32): the env's index (to tell the envs of a
    vector env apart), the episode number (from 0) and the step within it (0 at reset), so every
    observation is unique and no final observation equals a first one. Step ``t`` of episode ``e``
    rewards ``1 + t + (e mod 4) / 4``, whatever the action. Episode ``e`` follows
    ``script[e % len(script)]``. Actions: ``Discrete(2)``, or ``Box(-1, 1, (1,))`` with
    ``continuous``. Every step is appended to :attr:`log`; a seeded reset starts the script and
    the log over (seed the first reset only, as usual).

    Args:
        script: the episodes, repeated.
        continuous: a Box action space (for DDPG) instead of a Discrete one.
        index: the first observation entry (give each env of a vector env its own).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium's class attribute)

    def __init__(
        self,
        script: Sequence[Episode] = DEFAULT_SCRIPT,
        *,
        continuous: bool = False,
        index: int = 0,
    ) -> None:
        if not script:
            raise ValueError("script needs at least one episode")
        self.script = tuple(script)
        self.index = int(index)
        self.continuous = continuous
        longest = max(e.length for e in self.script)
        if self.index < 0:
            raise ValueError(f"index must be at least 0, got {index}")
        self.observation_space = gym.spaces.Box(
            low=np.zeros(3, dtype=np.float32),
            high=np.array([max(self.index, 1), 2**20, longest], dtype=np.float32),
            dtype=np.float32,
        )
        self.action_space: gym.spaces.Space[Any] = (
            gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
            if continuous
            else gym.spaces.Discrete(2)
        )
        self.log: list[Transition] = []
        """Every step taken since the last seeded reset, in order."""
        self._episode = -1
        self._t = 0
        self._done = True

    def _observation(self, episode: int, t: int) -> NDArray[np.float32]:
        return np.array([self.index, episode, t], dtype=np.float32)

    @staticmethod
    def reward_of(episode: int, t: int) -> float:
        """The reward of step ``t`` (from 1) of ``episode``."""
        return 1.0 + t + (episode % 4) / 4

    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,  # noqa: ARG002
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start the next scripted episode: its first observation, and ``{"episode": e}``."""
        super().reset(seed=seed)
        if seed is not None:  # a seeded reset starts the script, and the log, over
            self._episode = -1
            self.log = []
        self._episode += 1
        self._t = 0
        self._done = False
        return self._observation(self._episode, 0), {"episode": self._episode}

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One scripted step (whatever the action): ``(next_obs, reward, terminated, truncated,
        {})``, logged in :attr:`log`."""
        if self._done:
            raise RuntimeError("ScriptedEnv.step after the episode ended: call reset() first")
        episode = self.script[self._episode % len(self.script)]
        observation = self._observation(self._episode, self._t)
        self._t += 1
        last = self._t == episode.length
        terminated = last and episode.ending in ("terminated", "terminated_at_limit")
        truncated = last and episode.ending in ("truncated", "terminated_at_limit")
        reward = self.reward_of(self._episode, self._t)
        next_observation = self._observation(self._episode, self._t)
        self._done = terminated or truncated
        stored = np.array(action, dtype=np.float32).copy() if self.continuous else int(action)
        self.log.append(
            Transition(
                observation,
                stored,
                reward,
                next_observation,
                terminated,
                truncated,
                self._episode,
                self._t,
            )
        )
        return next_observation, reward, terminated, truncated, {}
