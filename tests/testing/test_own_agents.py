"""rlverify's own agents pass check_update: their update steps, verified the way users' code is.

The adapters are thin: they hand the kit's networks, optimisers, γ and τ to a real agent (built on a
real env), give it the kit's batch as its replay buffer's sample, and call its own ``_update``. The
agent's clipping and loss are declared to the check from its config, not switched off.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")

import torch
from torch import Tensor, nn

from rlverify.agents import DDPG, DQN
from rlverify.agents.buffer import Batch as AgentBatch
from rlverify.testing import Batch, check_update

pytestmark = pytest.mark.needs_torch


class _OneBatch:
    """A replay buffer that returns the kit's batch, as the agent's buffer would (NumPy)."""

    def __init__(self, batch: Batch) -> None:
        self.batch = AgentBatch(*(getattr(batch, name).numpy() for name in AgentBatch._fields))

    def sample(self, batch_size: int, rng: np.random.Generator) -> AgentBatch:
        assert batch_size == len(self.batch.rewards)
        return self.batch


class _ValuesOfB(nn.Module):
    """The agents' critics return ``[B]``; the kit's return ``[B, 1]``."""

    def __init__(self, critic: nn.Module) -> None:
        super().__init__()
        self.critic = critic

    def forward(self, states: Tensor, actions: Tensor) -> Tensor:
        out: Tensor = self.critic(states, actions)
        return out.squeeze(1)


def _put(agent: object, **attributes: object) -> None:
    """Hand the kit's objects to the agent under the attributes its ``_update`` reads (typed as the
    agent's own networks and Adam; any module and optimiser do)."""
    for name, value in attributes.items():
        setattr(agent, name, value)


def dqn_step(agent: DQN) -> Callable[..., None]:
    def step(
        batch: Batch,
        *,
        q_network: nn.Module,
        target_network: nn.Module,
        optimizer: torch.optim.Optimizer,
        gamma: float,
    ) -> None:
        lr = optimizer.param_groups[0]["lr"]
        agent.config = dataclasses.replace(
            agent.config, gamma=gamma, learning_rate=lr, batch_size=len(batch)
        )
        _put(
            agent,
            q_network=q_network,
            target_network=target_network,
            optimizer=optimizer,
            _parameters=list(q_network.parameters()),
            _optimizer_step=optimizer.step,
            buffer=_OneBatch(batch),
        )
        agent._update(0)

    return step


def ddpg_step(agent: DDPG) -> Callable[..., None]:
    def step(
        batch: Batch,
        *,
        actor: nn.Module,
        critic: nn.Module,
        actor_target: nn.Module,
        critic_target: nn.Module,
        actor_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        gamma: float,
        tau: float,
    ) -> None:
        agent.config = dataclasses.replace(
            agent.config,
            gamma=gamma,
            tau=tau,
            batch_size=len(batch),
            actor_learning_rate=actor_optimizer.param_groups[0]["lr"],
            critic_learning_rate=critic_optimizer.param_groups[0]["lr"],
        )
        _put(
            agent,
            actor=actor,
            actor_target=actor_target,
            critic=_ValuesOfB(critic),
            critic_target=_ValuesOfB(critic_target),
            actor_optimizer=actor_optimizer,
            critic_optimizer=critic_optimizer,
            _actor_step=actor_optimizer.step,
            _critic_step=critic_optimizer.step,
            _actor_parameters=list(actor.parameters()),
            _critic_parameters=list(critic.parameters()),
            _target_pairs=[
                (list(actor_target.parameters()), list(actor.parameters())),
                (list(critic_target.parameters()), list(critic.parameters())),
            ],
            buffer=_OneBatch(batch),
        )
        # The agent's loop follows each DDPG gradient step with the soft update of both targets.
        agent._update(0)
        agent._update_targets()

    return step


def _options(config: Any) -> dict[str, Any]:
    return {"loss": getattr(config, "loss", "mse"), "max_grad_norm": config.max_grad_norm}


@pytest.mark.parametrize("double_q", [False, True], ids=["dqn", "double_dqn"])
def test_the_dqn_agents_update_step_passes_check_update(double_q: bool) -> None:
    agent = DQN("CartPole-v1", seed=0)
    agent.config = dataclasses.replace(agent.config, double_q=double_q)
    algorithm = "double_dqn" if double_q else "dqn"
    check_update(algorithm, dqn_step(agent), max_examples=30, **_options(agent.config))


def test_the_dqn_agents_huber_option_passes_check_update_as_huber() -> None:
    agent = DQN("CartPole-v1", seed=0)
    agent.config = dataclasses.replace(agent.config, loss="huber", double_q=False)
    check_update("dqn", dqn_step(agent), max_examples=30, **_options(agent.config))


@pytest.mark.slow
def test_the_ddpg_agents_update_step_passes_check_update() -> None:
    agent = DDPG("Pendulum-v1", seed=0)
    report = check_update("ddpg", ddpg_step(agent), max_examples=30, **_options(agent.config))
    assert report.order == "critic_optimizer, then actor_optimizer"
    assert report.actor_gradient_at == "the updated critic"


@pytest.mark.slow
def test_the_adapter_is_not_vacuous_a_wrong_gamma_in_the_agent_is_caught() -> None:
    from rlverify.testing import UpdateMismatch

    agent = DQN("CartPole-v1", seed=0)
    agent.config = dataclasses.replace(agent.config, double_q=False)
    inner = dqn_step(agent)

    def stale_gamma(
        batch: Batch,
        *,
        q_network: nn.Module,
        target_network: nn.Module,
        optimizer: torch.optim.Optimizer,
        gamma: float,
    ) -> None:
        inner(
            batch,
            q_network=q_network,
            target_network=target_network,
            optimizer=optimizer,
            gamma=0.99,
        )

    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", stale_gamma, max_examples=30, **_options(agent.config))
    assert caught.value.bugs[:1] == ("gamma_ignored",)
