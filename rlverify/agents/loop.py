"""The training loop of both agents: act, step the env, store, update, all or nothing per step."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import torch

from rlverify.agents import _signals
from rlverify.agents._env import env_name, flat
from rlverify.agents.buffer import ReplayBuffer
from rlverify.agents.episode import Episode
from rlverify.agents.keep_best import score_and_keep_best
from rlverify.agents.transaction import step_transaction

if TYPE_CHECKING:
    from rlverify.agents.base import OffPolicyAgent


def take_step(agent: OffPolicyAgent[Any], env: gym.Env[Any, Any], buffer: ReplayBuffer) -> None:
    """One environment step and the gradient steps due after it, all or nothing."""
    config = agent.config
    with step_transaction(agent) as undo:
        episode = agent.episode
        observation = episode.observation
        assert observation is not None
        env_action, stored_action, exploration = agent._act(observation, agent.num_timesteps)
        undo.env_stepped()
        raw_next, raw_reward, terminated, truncated, _ = env.step(env_action)
        next_observation, reward = flat(raw_next), float(raw_reward)
        buffer.add(
            observation, stored_action, reward, next_observation, bool(terminated), bool(truncated)
        )
        episode.record_step(env_action, reward)
        agent.num_timesteps = step = agent.num_timesteps + 1

        # Gradient steps every train_freq steps after the warm-up. DQN's target network follows on
        # its own interval; DDPG's targets (no interval) follow each of its gradient steps.
        updates = step > config.learning_starts and step % config.train_freq == 0
        interval = agent.target_update_interval
        targets = interval is not None and step % interval == 0
        if updates or targets:
            # The step's first write to a network or optimiser tensor is below: copy them (a
            # target update alone writes the target networks alone).
            undo.protect(agent._snapshot if updates else agent._target_snapshot)
        if targets:
            agent._update_targets()
        if updates:
            for _ in range(config.gradient_steps):
                agent._record_losses(agent._update(step))
                if interval is None:
                    agent._update_targets()

        if terminated or truncated:
            agent._finish_episode(exploration)
            # The next episode starts with the next step: its reset is not part of this one.
            agent.episode = Episode(len(agent.loss_names))
        else:
            episode.observation = next_observation


def learn(
    agent: OffPolicyAgent[Any],
    total: int,
    progress_bar: bool,
    callback: Callable[[Any], bool | None] | None,
) -> None:
    """Step ``agent`` until ``total`` steps, a stop request, or ``callback`` returns ``False``;
    keep-best scores between steps. Ctrl-C raises KeyboardInterrupt after the step in progress."""
    config = agent.config
    env, buffer = agent.env, agent.buffer
    bar = _progress_bar(agent, total) if progress_bar else None
    agent._start_clocks()
    shown = agent.num_timesteps
    # Adam's second-moment estimates decay into subnormal floats, which CPUs process tens of
    # times slower (evidence: docs/presets.md).
    torch.set_flush_denormal(True)
    interrupts = _signals.HeldInterrupt.install(agent)
    try:
        while agent.num_timesteps < total and not agent._stop_requested:
            if agent.episode.observation is None:
                agent._start_episode()
            take_step(agent, env, buffer)
            if config.keep_best_every is not None and (
                agent.num_timesteps % config.keep_best_every == 0 or agent.num_timesteps == total
            ):
                score_and_keep_best(agent, config.keep_best_episodes, total)
            if bar is not None and agent.num_timesteps - shown >= 250:
                bar.update(agent.num_timesteps - shown)
                shown = agent.num_timesteps
            if callback is not None and callback(agent) is False:
                break
    finally:
        agent._stop_requested = False
        if interrupts is not None:
            interrupts.uninstall()
        torch.set_flush_denormal(False)
        agent._stop_clocks()
        if bar is not None:
            bar.update(agent.num_timesteps - shown)
            bar.close()
    if interrupts is not None and interrupts.received:
        raise KeyboardInterrupt


def _progress_bar(agent: OffPolicyAgent[Any], total: int) -> Any:
    from tqdm import tqdm

    agent._bar = tqdm(
        total=total,
        initial=agent.num_timesteps,
        unit="step",
        desc=f"{agent.algo.upper()} {env_name(agent.env)}",
        file=sys.stderr,
        dynamic_ncols=True,
        mininterval=0.5,
    )
    return agent._bar
