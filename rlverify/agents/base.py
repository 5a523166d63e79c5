"""What DQN and DDPG share: an agent on one env, its acting, evaluation, clocks and checkpoints.

The training loop itself is ``rlverify.agents.loop``; the all-or-nothing step
:mod:`rlverify.agents.transaction`; the checkpoint document :mod:`rlverify.agents.persistence`.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import os
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, ClassVar, Generic, TypeVar

import gymnasium as gym
import numpy as np
import numpy.typing as npt
import torch

from rlverify.agents import _signals, _undo, checkpoint, loop, persistence
from rlverify.agents._env import flat, make_env, observation_dim, rng_state, set_rng_state
from rlverify.agents.buffer import ReplayBuffer
from rlverify.agents.config import DDPGConfig, DQNConfig, SACConfig
from rlverify.agents.episode import LOG_COLUMNS, Episode, EpisodeLog
from rlverify.agents.keep_best import KEEP_BEST_SEED, KeepBest
from rlverify.agents.noise import ActionNoise
from rlverify.agents.persistence import MAX_SEED
from rlverify.agents.state import Modules, RandomGenerators
from rlverify.agents.transaction import noise_states, set_noise_states
from rlverify.errors import CheckpointError, ConfigError, RlverifyError, TrainingDiverged

__all__ = [
    "KEEP_BEST_SEED", "LOG_COLUMNS", "MAX_SEED", "KeepBest", "OffPolicyAgent", "check_seed",
    "check_steps",
]  # fmt: skip

ConfigT = TypeVar("ConfigT", DQNConfig, DDPGConfig, SACConfig)
AgentT = TypeVar("AgentT", bound="OffPolicyAgent[Any]")


def check_seed(seed: object) -> int:
    """A seed in ``[0, 2**32 - 1]``, as an int; anything else is a one-line ConfigError."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or int(seed) < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    if int(seed) > MAX_SEED:
        raise ConfigError(
            f"seed must be at most 2**32 - 1 = {MAX_SEED} (torch keeps 32 bits of a seed), "
            f"got {seed}"
        )
    return int(seed)


def check_steps(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    if value <= 0:
        raise ConfigError(f"{name} must be a positive number of steps, got {value}")
    return int(value)


class OffPolicyAgent(ABC, Generic[ConfigT]):
    """An off-policy agent on one Gymnasium environment with a replay buffer.

    The loop steps a single environment and resets it itself when an episode ends, so every stored
    transition's next observation is the real one the step returned.
    """

    algo: ClassVar[str]
    """``"dqn"``, ``"ddpg"`` or ``"sac"``: names the checkpoint's algorithm."""
    loss_names: ClassVar[tuple[str, ...]]
    """The losses one gradient step returns, in order; each is a column of the episode log."""
    config_class: ClassVar[type[DQNConfig] | type[DDPGConfig] | type[SACConfig]]

    def __init__(
        self, env: gym.Env[Any, Any] | str, config: ConfigT | None = None, seed: int = 0
    ) -> None:
        if isinstance(env, str):
            env = make_env(env)
        if not isinstance(env, gym.Env):
            raise ConfigError(f"env must be a gymnasium.Env or an env id, got {type(env).__name__}")
        self.seed = check_seed(seed)
        self.env = env
        self.env_id: str | None = env.spec.id if env.spec is not None else None
        self.observation_dim = observation_dim(env, self.algo.upper())
        self._check_action_space(env)
        if config is None:
            config = self.default_config(self.env_id)
        if not isinstance(config, self.config_class):
            raise ConfigError(
                f"config must be a {self.config_class.__name__}, got {type(config).__name__}"
            )
        self.config: ConfigT = config
        if config.keep_best_every is not None and env.spec is None:
            raise ConfigError(
                f"keep_best_every={config.keep_best_every} scores the policy on fresh copies of the "
                f"env, which needs an env made by gymnasium.make (this one has no spec)"
            )

        self._np_rng = np.random.default_rng(self.seed)
        self._torch_rng = torch.Generator().manual_seed(self.seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self._build()
        env.action_space.seed(self.seed)
        self.buffer = ReplayBuffer(config.buffer_size, self.observation_dim, self._action_shape())
        found = list(vars(self).values())
        self._snapshot = _undo.TensorSnapshot(
            [v for v in found if isinstance(v, torch.nn.Module)],
            [v for v in found if isinstance(v, torch.optim.Optimizer)],
        )
        # A step with a target update and no gradient step writes the target networks alone.
        self._target_snapshot = _undo.TensorSnapshot(self._target_modules(), [])
        self._noises = [v for v in found if isinstance(v, ActionNoise)]
        self.keep_best: KeepBest | None = None
        """The best-scoring point so far of a run with ``keep_best_every`` (``None`` before the
        first score, and always without it)."""
        self._taking_back = False
        self._whole = True

        self.num_timesteps = 0
        self.num_episodes = 0
        self.num_updates = 0
        self.train_seconds = 0.0
        self.train_cpu_seconds = 0.0
        """CPU seconds of this process spent in :meth:`learn` (all its threads), summed over resumes."""
        self._schedule_total = config.total_timesteps
        self._stop_requested = False
        self._trained_modules = Modules(self._module_parts())
        self._generators = RandomGenerators(self._np_rng, self._torch_rng, env)
        self.episode = Episode(len(self.loss_names))
        """The episode in progress (its ``observation`` is ``None`` between episodes)."""
        self._last_losses: tuple[float, ...] = tuple(math.nan for _ in self.loss_names)
        self.episode_log: EpisodeLog = EpisodeLog(self.loss_names)

    # -- what each algorithm provides

    @staticmethod
    @abstractmethod
    def default_config(env_id: str | None) -> ConfigT:
        """The preset for ``env_id`` or the defaults."""

    @abstractmethod
    def _check_action_space(self, env: gym.Env[Any, Any]) -> None:
        """Raise ConfigError if the agent cannot act in ``env``."""

    @abstractmethod
    def _build(self) -> None:
        """Create networks and optimisers (torch's global generator is seeded and restored)."""

    @abstractmethod
    def _action_shape(self) -> tuple[int, ...]:
        """Shape of one action as the replay buffer stores it."""

    @abstractmethod
    def _act(self, observation: npt.NDArray[np.float32], step: int) -> tuple[Any, Any, float]:
        """(action for env.step, action for the buffer, exploration level) while training."""

    @abstractmethod
    def _greedy(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        """Deterministic env actions for ``[N, F]`` observations."""

    @abstractmethod
    def _exploratory(self, observations: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        """Env actions with exploration for ``[N, F]`` observations (for ``predict``)."""

    @abstractmethod
    def _update(self, step: int) -> tuple[float, ...]:
        """One gradient step; returns the (finite) losses in ``loss_names`` order."""

    @abstractmethod
    def _update_targets(self) -> None:
        """Move the target networks towards the online ones (the loop decides when)."""

    @property
    def target_update_interval(self) -> int | None:
        """Environment steps between two target updates; ``None``: the targets follow every
        gradient step instead (``rlverify.agents.loop`` reads this)."""
        return None

    def _target_modules(self) -> list[torch.nn.Module]:
        """The modules :meth:`_update_targets` writes: a step that updates the targets and takes
        no gradient step copies these alone, to take the step back. By default every module of
        the agent, which is always enough; an agent names its target networks to copy less."""
        return list(self._snapshot.modules)

    def _episode_started(self) -> None:
        """Hook at every reset (DDPG resets its noise)."""

    def _episode_started_on_load(self) -> None:
        """Hook after the current episode was replayed on load (noise state comes from modules)."""

    @abstractmethod
    def _module_parts(self) -> dict[str, Any]:
        """Networks, optimisers and other parts with a ``state_dict``, by checkpoint name."""

    def _modules_state(self) -> dict[str, Any]:
        """The checkpoint's ``modules`` field."""
        return self._trained_modules.state_dict()

    def _networks_state(self) -> dict[str, dict[str, torch.Tensor]]:
        """The networks' part of :meth:`_modules_state` (no optimiser, no noise)."""
        return self._trained_modules.networks_state()

    # -- training

    @classmethod
    def from_preset(cls: type[AgentT], env_id: str, seed: int = 0, **overrides: Any) -> AgentT:
        """Make ``env_id`` and an agent with its preset (or the defaults), ``overrides`` applied."""
        env = make_env(env_id)
        config = cls.default_config(env_id)
        if overrides:
            from rlverify.agents.config import replace_config

            config = replace_config(config, **overrides)
        return cls(env, config, seed)

    def request_stop(self) -> None:
        """Ask a running :meth:`learn` to return after the current step (or the next call to
        return before its first step); safe in a signal handler."""
        self._stop_requested = True

    @property
    def schedule_total(self) -> int:
        """The run length the schedules (ε, learning rate) span: the last ``learn`` target."""
        return self._schedule_total

    def learn(
        self: AgentT,
        total_timesteps: int,
        progress_bar: bool = False,
        callback: Callable[[AgentT], bool | None] | None = None,
    ) -> AgentT:
        """Train until the agent has taken ``total_timesteps`` environment steps in all.

        Schedules span ``total_timesteps``. Called again on a loaded checkpoint with the same
        total, it continues the run exactly where it stopped. It returns early, in a consistent
        state, after :meth:`request_stop` (made while it runs, or before it is called: then it
        takes no step; the request is cleared when it returns) or when ``callback`` (called with
        the agent after every environment step) returns ``False``. While it runs, torch flushes
        subnormal floats to zero (``torch.set_flush_denormal``); it turns that off again, torch's
        default, when it returns.

        The thread count is torch's, which this leaves alone: ``rlverify train`` sets one thread,
        and from Python ``torch.set_num_threads(1)`` is the faster choice for networks as small
        as the presets', where handing tiny products and the Adam step to a second thread costs
        more than it saves (evidence: docs/presets.md).

        Raises:
            TrainingDiverged: a loss became NaN or infinite; the message names the step.
        """
        total = check_steps("total_timesteps", total_timesteps)
        if not self._whole:
            raise RlverifyError(
                "this agent was stopped while it was taking back an interrupted step and is not "
                "whole; load its last checkpoint to go on"
            )
        self._schedule_total = total
        # A stop requested before the first step (a signal between the caller's handler going in
        # and this call) is honoured, not cleared: the request is cleared when learn returns.
        loop.learn(self, total, progress_bar, callback)
        return self

    def _record_losses(self, values: tuple[float, ...]) -> None:
        self.num_updates += 1
        self._last_losses = values
        self.episode.record_losses(values)

    def _diverged(self, name: str, value: float, step: int) -> TrainingDiverged:
        return TrainingDiverged(
            f"{self.algo.upper()} {name} became {value} at step {step} "
            f"(update {self.num_updates + 1}); training stopped"
        )

    def _start_episode(self) -> None:
        """Reset the env for the next episode; if that raises, the agent stays between episodes."""
        seed = self.seed if self.num_episodes == 0 else None
        before = rng_state(self.env)
        noises = noise_states(self)
        try:
            raw, _ = self.env.reset(seed=seed)
            observation = flat(raw)
            self._episode_started()
        except BaseException:
            self._taking_back = True
            try:
                with _signals.held_signals():
                    set_rng_state(self.env, before)
                    set_noise_states(self, noises)
            finally:
                self._taking_back = False
            raise
        self.episode = Episode(len(self.loss_names), observation, [], seed, before)

    def _finish_episode(self, exploration: float) -> None:
        self.num_episodes += 1
        log = self.episode_log
        log.append(
            self.num_timesteps, self.num_episodes, self.episode, exploration, self.elapsed_seconds()
        )
        if self._bar is not None:
            recent = log["return"][-10:]
            self._bar.set_postfix_str(
                f"episode {self.num_episodes}, return {sum(recent) / len(recent):.1f}",
                refresh=False,
            )

    _bar: Any = None
    _clock_start: float | None = None
    _cpu_start: float = 0.0

    def _start_clocks(self) -> None:
        self._clock_start = time.perf_counter()
        self._cpu_start = time.process_time()

    def _stop_clocks(self) -> None:
        self.train_seconds = self.elapsed_seconds()
        self.train_cpu_seconds = self.elapsed_cpu_seconds()
        self._clock_start = None

    def elapsed_seconds(self) -> float:
        """Wall-clock seconds spent in :meth:`learn`, summed over resumes, the running call included."""
        running = 0.0 if self._clock_start is None else time.perf_counter() - self._clock_start
        return self.train_seconds + running

    def elapsed_cpu_seconds(self) -> float:
        """CPU seconds of this process in :meth:`learn`, summed over resumes, the running call
        included (with :meth:`paused_clock` blocks left out, like :meth:`elapsed_seconds`)."""
        running = 0.0 if self._clock_start is None else time.process_time() - self._cpu_start
        return self.train_cpu_seconds + running

    @contextlib.contextmanager
    def paused_clock(self) -> Iterator[None]:
        """Leave the time spent in the ``with`` block out of the training time.

        For work a :meth:`learn` callback does that is not training, such as a periodic evaluation
        (``rlverify train --eval-every``): :meth:`elapsed_seconds` and the log's ``time_s`` then
        count training alone.
        """
        paused = time.perf_counter()
        paused_cpu = time.process_time()
        try:
            yield
        finally:
            if self._clock_start is not None:
                self._clock_start += time.perf_counter() - paused
                self._cpu_start += time.process_time() - paused_cpu

    # -- acting and evaluation

    def predict(
        self, observation: npt.ArrayLike, deterministic: bool = True
    ) -> tuple[npt.NDArray[Any], None]:
        """The action for one observation (or ``[N, *obs_shape]`` observations), SB3-style.

        Returns:
            ``(action, None)``: the env action (or ``[N]`` / ``[N, *action_shape]`` of them) and no
            recurrent state. ``deterministic=False`` adds the training exploration (final ε, noise).
            An empty batch (``N = 0``) gives an empty array of actions, of that shape and dtype.
        """
        array = np.asarray(observation, dtype=np.float32)
        shape = self.env.observation_space.shape or ()
        if array.shape == tuple(shape):
            batch = array.reshape(1, self.observation_dim)
            single = True
        elif array.shape[1:] == tuple(shape) and array.ndim == len(shape) + 1:
            batch = array.reshape(array.shape[0], self.observation_dim)
            single = False
        else:
            raise ValueError(
                f"observation must have shape {tuple(shape)} or [N, *{tuple(shape)}], "
                f"got {array.shape}"
            )
        if not len(batch):
            # No observations, no actions: the shape and dtype of a batch's, and no draw from the
            # exploration generators (so an empty call leaves the run's randomness alone).
            empty: npt.NDArray[Any] = self._greedy(np.zeros((1, self.observation_dim), np.float32))
            return empty[:0], None
        actions = self._greedy(batch) if deterministic else self._exploratory(batch)
        return (actions[0] if single else actions), None

    def evaluate(self, n_episodes: int = 20, seed: int = 10_000) -> tuple[float, float]:
        """Mean and standard deviation of the return of ``n_episodes`` deterministic episodes.

        Runs on a fresh copy of the environment (the training env is untouched); episode ``i``
        starts from ``reset(seed=seed + i)``.
        """
        n = check_steps("n_episodes", n_episodes)
        seed = check_seed(seed)
        env = self._evaluation_env()
        returns = []
        try:
            for episode in range(n):
                raw, _ = env.reset(seed=seed + episode)
                total = 0.0
                done = False
                while not done:
                    action = self._greedy(flat(raw).reshape(1, -1))[0]
                    raw, reward, terminated, truncated, _ = env.step(action)
                    total += float(reward)
                    done = bool(terminated or truncated)
                returns.append(total)
        finally:
            env.close()
        return float(np.mean(returns)), float(np.std(returns))

    def _evaluation_env(self) -> gym.Env[Any, Any]:
        spec = self.env.spec
        if spec is None:
            raise ConfigError(
                "evaluate needs an env made by gymnasium.make: it builds a fresh copy from the spec"
            )
        return gym.make(spec)

    # -- checkpoints

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write a complete checkpoint: networks, optimisers, replay buffer, the state of every
        random generator, the counters, the current episode and the log.

        Atomic: a crash while saving leaves the previous file intact.
        """
        if not self._whole:
            raise RlverifyError(
                "this agent was stopped while it was taking back an interrupted step and is not "
                "whole; it is not saved (load its last checkpoint instead)"
            )
        return checkpoint.write(path, persistence.payload(self))

    @classmethod
    def load(
        cls: type[AgentT], path: str | os.PathLike[str], env: gym.Env[Any, Any] | None = None
    ) -> AgentT:
        """Rebuild an agent from :meth:`save`'s file, ready to ``learn`` on or to evaluate.

        ``env`` defaults to ``gymnasium.make`` of the saved env id. The current episode is replayed
        from its saved reset and actions, so the environment is back in the exact saved state.

        Raises:
            CheckpointError: missing, truncated, foreign or mismatched file (one line).
        """
        return cls.restore(checkpoint.read(path, algo=cls.algo), env, str(path))

    @classmethod
    def restore(
        cls: type[AgentT], document: dict[str, Any], env: gym.Env[Any, Any] | None, where: str
    ) -> AgentT:
        """Rebuild an agent from a checkpoint document already read
        (``rlverify.agents.checkpoint.read``)."""
        try:
            return persistence.from_document(cls, document, env, where)
        except CheckpointError:
            raise
        except Exception as error:  # the fields are checked; this is the net under the checks
            detail = str(error).splitlines()[0][:160] if str(error) else ""
            raise CheckpointError(
                f"{where!r} does not match this {cls.algo.upper()} agent "
                f"({type(error).__name__}: {detail})"
            ) from None
