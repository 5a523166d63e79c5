"""The episode in progress and the log of finished ones, each with its checkpoint state."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from rlverify.agents import checkpoint
from rlverify.agents._env import flat, set_rng_state
from rlverify.errors import CheckpointError

LOG_COLUMNS = ("step", "episode", "return", "length", "exploration")
"""Columns every agent logs once per finished episode, before its loss columns and ``time_s``."""

_EPISODE_KEYS = (
    "observation", "actions", "reset_seed", "env_rng_before_reset", "return", "length",
    "loss_sums", "loss_count",
)  # fmt: skip

Mark = tuple["Episode", int, float, int, tuple[float, ...], int, Any]
"""What :meth:`Episode.mark` remembers, for :meth:`Episode.rewind`."""


def set_generator_state(
    generator: np.random.BitGenerator, state: Any, name: str, fields: checkpoint.FieldReader
) -> None:
    """Set a NumPy bit generator's state from the file; a state of another shape is refused."""
    fields.mapping(state, name)
    try:
        generator.state = state
    except (TypeError, ValueError, KeyError, OverflowError) as error:
        fields.fail(name, f"is not a {type(generator).__name__} state ({error})")


@dataclass
class Episode:
    """The episode in progress: how it started (so that it can be replayed), the actions taken
    so far and its running sums. ``observation`` is ``None`` between episodes, before the reset
    that starts the next one."""

    n_losses: int
    observation: npt.NDArray[np.float32] | None = None
    actions: list[Any] = field(default_factory=list)
    reset_seed: int | None = None
    env_rng: dict[str, Any] | None = None
    """The env generator's state just before the reset that started this episode."""
    total_return: float = 0.0
    length: int = 0
    loss_sums: list[float] = field(default_factory=list)
    loss_count: int = 0

    def __post_init__(self) -> None:
        if not self.loss_sums:
            self.loss_sums = [0.0] * self.n_losses

    def record_step(self, action: Any, reward: float) -> None:
        self.actions.append(action)
        self.total_return += reward
        self.length += 1

    def record_losses(self, values: tuple[float, ...]) -> None:
        for index, value in enumerate(values):
            self.loss_sums[index] += value
        self.loss_count += 1

    def mark(self) -> Mark:
        """Enough to :meth:`rewind` this episode to now, cheaply (the actions are not copied)."""
        return (
            self, len(self.actions), self.total_return, self.length, tuple(self.loss_sums),
            self.loss_count, self.observation,
        )  # fmt: skip

    @staticmethod
    def rewind(mark: Mark) -> Episode:
        """The episode of ``mark``, put back as it was when marked."""
        episode, count, total_return, length, loss_sums, loss_count, observation = mark
        del episode.actions[count:]
        episode.total_return, episode.length = total_return, length
        episode.loss_sums, episode.loss_count = list(loss_sums), loss_count
        episode.observation = observation
        return episode

    def replay(self, env: gym.Env[Any, Any]) -> npt.NDArray[np.float32]:
        """Step ``env`` from this episode's reset through its actions; the observation reached."""
        if self.env_rng is not None:
            set_rng_state(env, self.env_rng)
        raw, _ = env.reset(seed=self.reset_seed)
        for action in self.actions:
            raw, *_ = env.step(action)
        return flat(raw)

    def state_dict(self) -> dict[str, Any] | None:
        """The checkpoint's ``episode`` field; ``None`` between episodes."""
        if self.observation is None:
            return None
        return {
            "observation": self.observation,
            "actions": np.asarray(self.actions),
            "reset_seed": self.reset_seed,
            "env_rng_before_reset": self.env_rng,
            "return": self.total_return,
            "length": self.length,
            "loss_sums": list(self.loss_sums),
            "loss_count": self.loss_count,
        }

    @classmethod
    def from_state_dict(
        cls,
        value: Any,
        fields: checkpoint.FieldReader,
        *,
        env: gym.Env[Any, Any],
        n_losses: int,
        length: int,
        reset_seed: int | None,
        observation_dim: int,
    ) -> Episode:
        """The saved episode (``length`` steps, reset with ``reset_seed``), checked, and replayed
        in ``env`` from its reset and actions so that the env is back in the exact saved state."""
        episode = fields.mapping(value, "episode", keys=_EPISODE_KEYS)
        actions = _checked_actions(episode["actions"], env, fields)
        if fields.integer(episode["length"], "episode.length") != len(actions):
            fields.fail("episode.length", f"is not the {len(actions)} actions it holds")
        if len(actions) != length:
            fields.fail("episode", f"holds {len(actions)} steps where {length} are unlogged")
        saved_seed = episode["reset_seed"]
        if saved_seed != reset_seed or isinstance(saved_seed, bool):
            fields.expect(
                "episode.reset_seed", "the seed on the first episode, else None", saved_seed
            )
        env_rng = fields.mapping(episode["env_rng_before_reset"], "episode.env_rng_before_reset")
        episode_return = fields.real(episode["return"], "episode.return")
        sums = fields.sequence(episode["loss_sums"], "episode.loss_sums", n_losses)
        loss_sums = [fields.real(v, "episode.loss_sums") for v in sums]
        loss_count = fields.integer(episode["loss_count"], "episode.loss_count")
        saved = fields.array(
            episode["observation"], "episode.observation", shape=(observation_dim,), kind="f"
        )

        generator = env.unwrapped.np_random.bit_generator
        set_generator_state(generator, env_rng, "episode.env_rng_before_reset", fields)
        raw, _ = env.reset(seed=saved_seed)
        for action in actions:
            raw, *_ = env.step(action)
        observation = flat(raw)
        if not np.array_equal(observation, saved.astype(np.float32)):
            raise CheckpointError(
                f"{fields.where!r}: replaying the current episode did not reach the saved state; "
                f"the environment is not deterministic given its seed"
            )
        return cls(
            n_losses, observation, list(actions), saved_seed, env_rng, episode_return,
            len(actions), loss_sums, loss_count,
        )  # fmt: skip


def short_action(action: Any) -> str:
    text = repr(action.tolist() if isinstance(action, np.ndarray) else action)
    return text if len(text) <= 40 else text[:37] + "..."


def _checked_actions(
    value: Any, env: gym.Env[Any, Any], fields: checkpoint.FieldReader
) -> list[Any]:
    """The env actions of the current episode, each one the env's action space contains."""
    if isinstance(value, np.ndarray) and value.size == 0:
        return []
    space: gym.Space[Any] = env.action_space
    name = "episode.actions"
    if isinstance(space, gym.spaces.Discrete):
        array = fields.array(value, name, shape=(None,), kind="iu")
        actions: list[Any] = [int(a) for a in array]
    else:
        array = fields.array(value, name, shape=(None, *(space.shape or ())), kind="f")
        actions = list(array)
    limit = env.spec.max_episode_steps if env.spec is not None else None
    if limit is not None and len(actions) > limit:
        fields.fail(name, f"holds {len(actions)} steps, more than an episode's {limit}")
    for action in actions:
        if not space.contains(action):
            fields.fail(name, f"holds {short_action(action)}, outside {space}")
    return actions


class EpisodeLog(dict[str, list[float]]):
    """One row per finished episode, as columns: :data:`LOG_COLUMNS`, the agent's losses (their
    means over the episode's gradient steps), and ``time_s``."""

    def __init__(self, loss_names: tuple[str, ...]) -> None:
        super().__init__({name: [] for name in (*LOG_COLUMNS, *loss_names, "time_s")})
        self.loss_names = loss_names

    def append(
        self, step: int, number: int, episode: Episode, exploration: float, seconds: float
    ) -> None:
        """Log ``episode`` as the ``number``-th, finished at ``step``."""
        self["step"].append(step)
        self["episode"].append(number)
        self["return"].append(episode.total_return)
        self["length"].append(episode.length)
        self["exploration"].append(exploration)
        count = episode.loss_count
        for name, total in zip(self.loss_names, episode.loss_sums, strict=True):
            self[name].append(total / count if count else math.nan)
        self["time_s"].append(seconds)

    def rows(self) -> int:
        return len(self["step"])

    def truncate(self, rows: int) -> None:
        for column in self.values():
            del column[rows:]

    def state_dict(self) -> dict[str, list[float]]:
        return {name: list(values) for name, values in self.items()}

    @classmethod
    def from_state_dict(
        cls,
        value: Any,
        loss_names: tuple[str, ...],
        episodes: int,
        timesteps: int,
        fields: checkpoint.FieldReader,
    ) -> EpisodeLog:
        """The saved log, checked: ``episodes`` rows of numbers (NaN only as a loss), its steps
        counting up to at most ``timesteps``."""
        log = cls(loss_names)
        saved = fields.mapping(value, "log", keys=log)
        for name in log:
            column = fields.sequence(saved[name], f"log.{name}", episodes)
            if name in ("step", "episode", "length"):
                log[name] = [fields.integer(v, f"log.{name}") for v in column]
            else:
                log[name] = [
                    fields.real(v, f"log.{name}", allow_nan=name in loss_names) for v in column
                ]
        steps = log["step"]
        if any(b < a for a, b in itertools.pairwise(steps)) or (steps and steps[-1] > timesteps):
            fields.fail("log.step", f"does not count up to at most {timesteps} steps")
        return log
