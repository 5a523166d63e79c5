"""The all-or-nothing training step: ``with step_transaction(agent) as undo: ...``.

If the block raises (Ctrl-C, an env that fails, a diverged loss), the agent is put back as it was
before the block, signals held meanwhile, and the error goes on. The env is brought back by
replaying the current episode from its reset, as a checkpoint taken inside an episode is.
"""

from __future__ import annotations

from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from rlverify.agents import _signals, _undo
from rlverify.agents.episode import Episode
from rlverify.errors import RlverifyError

if TYPE_CHECKING:
    from rlverify.agents.base import OffPolicyAgent


def noise_states(agent: OffPolicyAgent[Any]) -> list[dict[str, Any]]:
    return [dict(vars(noise)) for noise in agent._noises]


def set_noise_states(agent: OffPolicyAgent[Any], states: list[dict[str, Any]]) -> None:
    for noise, saved in zip(agent._noises, states, strict=True):
        vars(noise).clear()
        vars(noise).update(saved)


class step_transaction:  # noqa: N801 - used as a context manager, named as one
    """The agent as it was when the block began, written back if the block raises.

    Inside, the step says how far it got: :meth:`env_stepped` once it is about to step the env
    (which a take-back must then replay), and :meth:`protect` before its first write to a network
    or optimiser tensor (the snapshot that copies them; a step that writes none copies nothing).
    """

    __slots__ = (
        "agent",
        "buffer",
        "counters",
        "episode",
        "generators",
        "last_losses",
        "logged",
        "noises",
        "snapshot",
        "stepped",
    )  # fmt: skip

    def __init__(self, agent: OffPolicyAgent[Any]) -> None:
        self.agent = agent

    def __enter__(self) -> step_transaction:
        agent = self.agent
        self.counters = (agent.num_timesteps, agent.num_episodes, agent.num_updates)
        self.episode = agent.episode.mark()
        self.last_losses = agent._last_losses
        self.logged = agent.episode_log.rows()
        self.generators = agent._generators.undo_point()
        self.noises = noise_states(agent)
        self.buffer = agent.buffer.undo_point()
        self.stepped = False
        self.snapshot: _undo.TensorSnapshot | None = None
        return self

    def env_stepped(self) -> None:
        self.stepped = True

    def protect(self, snapshot: _undo.TensorSnapshot) -> None:
        """Copy the tensors ``snapshot`` holds now, to write them back if the step fails."""
        snapshot.take()
        self.snapshot = snapshot

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if kind is not None:
            self.agent._taking_back = True
            self.take_back()

    def take_back(self) -> None:
        """Put the agent back as it was (signals held, so a second Ctrl-C cannot cut this short)."""
        agent = self.agent
        agent._taking_back = True
        agent._whole = False
        try:
            with _signals.held_signals():
                agent.num_timesteps, agent.num_episodes, agent.num_updates = self.counters
                agent.episode = Episode.rewind(self.episode)
                agent._last_losses = self.last_losses
                agent.episode_log.truncate(self.logged)
                agent._generators.undo(self.generators)
                set_noise_states(agent, self.noises)
                agent.buffer.undo(self.buffer)
                if self.snapshot is not None:
                    self.snapshot.restore()
                if self.stepped:
                    _replay_current_episode(agent)
                agent._whole = True
        finally:
            agent._taking_back = False


def _replay_current_episode(agent: OffPolicyAgent[Any]) -> None:
    """Step the env from the current episode's reset through its actions so far, back to the
    state of its observation (the env must be deterministic given its seed, as it must for a
    checkpoint taken inside an episode)."""
    episode = agent.episode
    observation = episode.replay(agent.env)
    if episode.observation is None or not np.array_equal(observation, episode.observation):
        agent._whole = False
        raise RlverifyError(
            "could not take back the interrupted step: replaying the episode did not reach "
            "its state (the env is not deterministic given its seed); the agent is not saved"
        )
