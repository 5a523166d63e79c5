"""CleanRL's DQN and DDPG update blocks as steps: a worked example of a loop body in the contract.

CleanRL (``cleanrl/dqn.py``, ``cleanrl/ddpg_continuous_action.py``) is a set of single-file
scripts, not a package, so there is nothing to import: these are their update blocks written out in
the step contract of :func:`~rlverify.testing.check_update` (with its variable names where they help
the comparison), on rlverify's ``[B]`` layout. Two differences from the scripts, both outside the
step: the target network of ``dqn.py`` is copied every ``target_network_frequency`` steps by the
loop, and ``ddpg_continuous_action.py`` steps the actor (and the targets) every ``policy_frequency``
= 2 updates by default; here every update does both, as the handout's DDPG does.

To check your own loop body, write it the same way: take the batch and the keywords, do one update.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 (the name CleanRL writes)
from torch import Tensor, nn

from rlverify.testing.adapters import StepAdapter
from rlverify.testing.update import Batch

__all__ = ["ddpg", "ddpg_step", "dqn", "dqn_step"]


def dqn_step(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: torch.optim.Optimizer,
    gamma: float,
) -> None:
    """The update of ``cleanrl/dqn.py``: a no-grad TD target from the target network's max, the
    gathered Q of the taken actions, ``F.mse_loss``, then zero_grad, backward, step."""
    with torch.no_grad():
        target_max, _ = target_network(batch.next_observations).max(dim=1)
        td_target = batch.rewards + gamma * target_max * (1 - batch.terminated.float())
    old_val = q_network(batch.observations).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
    loss = F.mse_loss(td_target, old_val)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def _soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    for target_param, param in zip(target.parameters(), online.parameters(), strict=True):
        target_param.data.copy_(tau * param.data + (1 - tau) * target_param.data)


def ddpg_step(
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
    """The update of ``cleanrl/ddpg_continuous_action.py`` (actor every update): the critic on a
    no-grad target from both target networks, then the actor on ``-Q(s, π(s))`` at the updated
    critic, then the soft update of both targets."""
    with torch.no_grad():
        next_state_actions = actor_target(batch.next_observations)
        qf1_next_target: Tensor = critic_target(batch.next_observations, next_state_actions)
        next_q_value = batch.rewards + (
            1 - batch.terminated.float()
        ) * gamma * qf1_next_target.view(-1)
    qf1_a_values = critic(batch.observations, batch.actions).view(-1)
    qf1_loss = F.mse_loss(qf1_a_values, next_q_value)
    critic_optimizer.zero_grad()
    qf1_loss.backward()
    critic_optimizer.step()
    actor_loss = -critic(batch.observations, actor(batch.observations)).mean()
    actor_optimizer.zero_grad()
    actor_loss.backward()
    actor_optimizer.step()
    _soft_update(actor_target, actor, tau)
    _soft_update(critic_target, critic, tau)


def dqn() -> StepAdapter:
    """:func:`dqn_step` as an adapter (``check_update("dqn", ...)``)."""
    return StepAdapter("CleanRL (written out)", "dqn", dqn_step)


def ddpg() -> StepAdapter:
    """:func:`ddpg_step` as an adapter (``check_update("ddpg", ...)``)."""
    return StepAdapter("CleanRL (written out)", "ddpg", ddpg_step)
