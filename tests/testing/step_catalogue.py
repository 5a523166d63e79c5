"""A catalogue of update steps with one wiring bug each, and the diagnosis the kit must give.

Each entry is a step as people write them (CleanRL-style: the update block top to bottom) with one
mistake of the kinds that shipped in public code (the docs page "Verify your own update step" cites
where). The parts that carry no bug go through the small helpers at the top, so that each step shows
its own mistake. ``python -m tests.testing.step_catalogue`` runs them all and prints the detection
rate and the median time to the first counterexample.
"""

from __future__ import annotations

import inspect
import statistics
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, cast

import torch
import torch.nn.functional as F  # noqa: N812 (the name everyone writes)
from torch import Tensor, nn

from rlverify.testing.update import Batch
from tests.testing.correct_steps import double_dqn_target, dqn_step

Optimizer = torch.optim.Optimizer


@dataclass(frozen=True)
class StepBug:
    algorithm: str
    bug: str
    """The diagnosis the kit must give first."""
    step: Callable[..., Any]
    options: tuple[tuple[str, Any], ...] = ()
    """Keyword arguments of check_update for this entry."""

    @property
    def id(self) -> str:
        return f"{self.algorithm}-{self.step.__name__}"


# --- the parts without a bug --------------------------------------------------------------------


def fit(loss: Tensor, optimizer: Optimizer) -> None:
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def taken(q_network: nn.Module, batch: Batch) -> Tensor:
    q: Tensor = q_network(batch.observations)
    return q.gather(1, batch.actions.unsqueeze(1)).squeeze(1)


def not_done(batch: Batch) -> Tensor:
    return (~batch.terminated).float()


def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for t, p in zip(target.parameters(), online.parameters(), strict=True):
            t.lerp_(p, tau)


def dqn_target(batch: Batch, target_network: nn.Module, gamma: float) -> Tensor:
    with torch.no_grad():
        next_q: Tensor = target_network(batch.next_observations).max(dim=1).values
        return batch.rewards + gamma * not_done(batch) * next_q


def ddpg_target(
    batch: Batch, actor_target: nn.Module, critic_target: nn.Module, gamma: float
) -> Tensor:
    with torch.no_grad():
        next_actions = actor_target(batch.next_observations)
        next_q: Tensor = critic_target(batch.next_observations, next_actions).squeeze(1)
        return batch.rewards + gamma * not_done(batch) * next_q


def critic_step(batch: Batch, critic: nn.Module, optimizer: Optimizer, y: Tensor) -> None:
    fit(F.mse_loss(critic(batch.observations, batch.actions).squeeze(1), y), optimizer)


def actor_step(batch: Batch, actor: nn.Module, critic: nn.Module, optimizer: Optimizer) -> None:
    fit(-critic(batch.observations, actor(batch.observations)).mean(), optimizer)


# --- DQN ----------------------------------------------------------------------------------------


def dqn_done_is_terminated_or_truncated(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    done = (batch.terminated | batch.truncated).float()
    with torch.no_grad():
        y = (
            batch.rewards
            + gamma * (1 - done) * target_network(batch.next_observations).max(1).values
        )
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_time_limit_overrides_terminal(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    # "ignore the done signal at the time limit", applied to every done at the limit
    done = (batch.terminated & ~batch.truncated).float()
    with torch.no_grad():
        y = (
            batch.rewards
            + gamma * (1 - done) * target_network(batch.next_observations).max(1).values
        )
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_masks_with_truncated(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        next_q = target_network(batch.next_observations).max(1).values
        y = batch.rewards + gamma * (1 - batch.truncated.float()) * next_q
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_no_mask(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        y = batch.rewards + gamma * target_network(batch.next_observations).max(1).values
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_inverted_mask(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        next_q = target_network(batch.next_observations).max(1).values
        y = batch.rewards + gamma * batch.terminated.float() * next_q
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_target_at_observations(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        next_q = target_network(batch.observations).max(1).values
        y = batch.rewards + gamma * not_done(batch) * next_q
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_forgets_reward(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        y = gamma * not_done(batch) * target_network(batch.next_observations).max(1).values
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_gamma_from_default(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
    discount: float = 0.99,
) -> None:
    fit(F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, discount)), optimizer)


def dqn_unsqueezed_prediction(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    q = q_network(batch.observations).gather(1, batch.actions.unsqueeze(1))  # [B, 1]
    fit(F.mse_loss(q, dqn_target(batch, target_network, gamma)), optimizer)


def dqn_smooth_l1(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    fit(
        F.smooth_l1_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma)),
        optimizer,
    )


def dqn_summed_loss(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    y = dqn_target(batch, target_network, gamma)
    fit(((taken(q_network, batch) - y) ** 2).sum(), optimizer)


def dqn_without_zero_grad(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    loss = F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma))
    loss.backward()
    optimizer.step()


def dqn_target_from_q_network(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    fit(F.mse_loss(taken(q_network, batch), dqn_target(batch, q_network, gamma)), optimizer)


def dqn_target_with_gradient(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    next_q = q_network(batch.next_observations).max(1).values  # no target network, no no_grad
    y = batch.rewards + gamma * not_done(batch) * next_q
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_argmax_as_value(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        best = target_network(batch.next_observations).argmax(1).float()
        y = batch.rewards + gamma * not_done(batch) * best
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_max_without_dim(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        y = batch.rewards + gamma * not_done(batch) * target_network(batch.next_observations).max()
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_max_as_prediction(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    q = q_network(batch.observations).max(1).values
    fit(F.mse_loss(q, dqn_target(batch, target_network, gamma)), optimizer)


def dqn_copies_target_each_step(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    fit(F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma)), optimizer)
    target_network.load_state_dict(q_network.state_dict())


def dqn_forgets_step(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    loss = F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma))
    optimizer.zero_grad()
    loss.backward()


def dqn_steps_twice(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    loss = F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma))
    fit(loss, optimizer)
    optimizer.step()


def dqn_optimizer_made_inside(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    optim = torch.optim.SGD(q_network.parameters(), lr=0.1)
    fit(F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma)), optim)


def dqn_adds_into_rewards(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        y = batch.rewards
        y += gamma * not_done(batch) * target_network(batch.next_observations).max(1).values
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def dqn_decays_lr(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    fit(F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma)), optimizer)
    for group in optimizer.param_groups:
        group["lr"] *= 0.999


def dqn_hook_halves_gradients(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    def halve(opt: Optimizer, args: object, kwargs: object) -> None:
        for group in opt.param_groups:
            for parameter in group["params"]:
                parameter.grad.mul_(0.5)

    handle = optimizer.register_step_pre_hook(halve)
    fit(F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma)), optimizer)
    handle.remove()


def polyak(params: Iterable[Tensor], target_params: Iterable[Tensor], tau: float) -> None:
    """Stable-Baselines3's argument order: the online parameters first."""
    with torch.no_grad():
        for p, t in zip(params, target_params, strict=True):
            t.mul_(1 - tau).add_(p, alpha=tau)


def dqn_polyak_in_our_order(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    fit(F.mse_loss(taken(q_network, batch), dqn_target(batch, target_network, gamma)), optimizer)
    polyak(target_network.parameters(), q_network.parameters(), 1.0)  # meant: copy into the target


def double_selects_with_target(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        next_target = target_network(batch.next_observations)
        best = next_target.argmax(1, keepdim=True)
        y = batch.rewards + gamma * not_done(batch) * next_target.gather(1, best).squeeze(1)
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def double_selects_at_observations(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        best = q_network(batch.observations).argmax(1, keepdim=True)
        value = target_network(batch.next_observations).gather(1, best).squeeze(1)
        y = batch.rewards + gamma * not_done(batch) * value
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def double_evaluates_with_online(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    with torch.no_grad():
        next_online = q_network(batch.next_observations)
        best = next_online.argmax(1, keepdim=True)
        y = batch.rewards + gamma * not_done(batch) * next_online.gather(1, best).squeeze(1)
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def double_done_is_terminated_or_truncated(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    done = batch.terminated | batch.truncated
    with torch.no_grad():
        best = q_network(batch.next_observations).argmax(1, keepdim=True)
        value = target_network(batch.next_observations).gather(1, best).squeeze(1)
        y = batch.rewards + gamma * (1 - done.float()) * value
    fit(F.mse_loss(taken(q_network, batch), y), optimizer)


def double_unsqueezed_prediction(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    q = q_network(batch.observations).gather(1, batch.actions.unsqueeze(1))  # [B, 1]
    y = double_dqn_target(batch, q_network, target_network, gamma)
    fit(F.mse_loss(q, y), optimizer)


def double_without_zero_grad(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    y = double_dqn_target(batch, q_network, target_network, gamma)
    F.mse_loss(taken(q_network, batch), y).backward()
    optimizer.step()


# --- DDPG ---------------------------------------------------------------------------------------


def ddpg_done_is_terminated_or_truncated(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    done = torch.logical_or(batch.terminated, batch.truncated).float()
    with torch.no_grad():
        next_q = critic_target(batch.next_observations, actor_target(batch.next_observations))
        y = batch.rewards + gamma * (1 - done) * next_q.squeeze(1)
    critic_step(batch, critic, critic_optimizer, y)
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_target_with_online_actor(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(batch, critic, critic_optimizer, ddpg_target(batch, actor, critic_target, gamma))
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_target_with_online_critic(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic, gamma))
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_without_target_networks(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(batch, critic, critic_optimizer, ddpg_target(batch, actor, critic, gamma))
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_one_loss_one_backward(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    y = ddpg_target(batch, actor_target, critic_target, gamma)
    q = critic(batch.observations, batch.actions).squeeze(1)
    loss = F.mse_loss(q, y) - critic(batch.observations, actor(batch.observations)).mean()
    critic_optimizer.zero_grad()
    actor_optimizer.zero_grad()
    loss.backward()
    critic_optimizer.step()
    actor_optimizer.step()
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_actor_at_batch_actions(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    fit(-critic(batch.observations, batch.actions).mean(), actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_actor_minimises_q(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    fit(critic(batch.observations, actor(batch.observations)).mean(), actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_soft_update_first(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    y = ddpg_target(batch, actor_target, critic_target, gamma)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)
    critic_step(batch, critic, critic_optimizer, y)
    actor_step(batch, actor, critic, actor_optimizer)


def ddpg_forgets_actor_target(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(critic_target, critic, tau)


def ddpg_forgets_critic_target(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)


def ddpg_rebinds_targets(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    actor_step(batch, actor, critic, actor_optimizer)
    for target, online in ((actor_target, actor), (critic_target, critic)):
        blended: list[Tensor] = list(target.parameters())
        for i, p in enumerate(online.parameters()):
            blended[i] = tau * p.detach() + (1 - tau) * blended[i].detach()  # a new list entry


def ddpg_hard_copy(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    actor_step(batch, actor, critic, actor_optimizer)
    actor_target.load_state_dict(actor.state_dict())
    critic_target.load_state_dict(critic.state_dict())


def ddpg_tau_swapped(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, 1 - tau)
    soft_update(critic_target, critic, 1 - tau)


class _Agent:
    tau = 0.005


def ddpg_tau_from_attribute(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, _Agent.tau)
    soft_update(critic_target, critic, _Agent.tau)


def ddpg_polyak_in_our_order(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    actor_step(batch, actor, critic, actor_optimizer)
    polyak(actor_target.parameters(), actor.parameters(), tau)
    polyak(critic_target.parameters(), critic.parameters(), tau)


def ddpg_critic_without_zero_grad(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    y = ddpg_target(batch, actor_target, critic_target, gamma)
    F.mse_loss(critic(batch.observations, batch.actions).squeeze(1), y).backward()
    critic_optimizer.step()
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_actor_without_zero_grad(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    (-critic(batch.observations, actor(batch.observations)).mean()).backward()
    actor_optimizer.step()
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_critic_column_against_target(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    y = ddpg_target(batch, actor_target, critic_target, gamma)  # [B]
    fit(F.mse_loss(critic(batch.observations, batch.actions), y), critic_optimizer)  # [B, 1]
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_forgets_actor_step(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, gamma)
    )
    actor_optimizer.zero_grad()
    (-critic(batch.observations, actor(batch.observations)).mean()).backward()
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_gamma_from_default(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    critic_step(
        batch, critic, critic_optimizer, ddpg_target(batch, actor_target, critic_target, 0.99)
    )
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


def ddpg_target_at_observations(
    batch: Batch,
    *,
    actor: nn.Module,
    critic: nn.Module,
    actor_target: nn.Module,
    critic_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
) -> None:
    with torch.no_grad():
        next_q = critic_target(batch.observations, actor_target(batch.observations)).squeeze(1)
        y = batch.rewards + gamma * not_done(batch) * next_q
    critic_step(batch, critic, critic_optimizer, y)
    actor_step(batch, actor, critic, actor_optimizer)
    soft_update(actor_target, actor, tau)
    soft_update(critic_target, critic, tau)


# --- TD3 ----------------------------------------------------------------------------------------
# A TD3 step takes 14 keywords; these entries take them as **k and read what they use from it
# (check_update passes them by name either way).


def delayed(k: dict[str, Any]) -> bool:
    return bool(k["n_updates"] % k["policy_delay"] == 0)


def smoothed(batch: Batch, k: dict[str, Any]) -> Tensor:
    clipped = k["noise"].clamp(-k["noise_clip"], k["noise_clip"])
    actions: Tensor = (k["actor_target"](batch.next_observations) + clipped).clamp(-1.0, 1.0)
    return actions


def twin_min(batch: Batch, k: dict[str, Any], actions: Tensor) -> Tensor:
    s = batch.next_observations
    values: Tensor = torch.min(k["critic_1_target"](s, actions), k["critic_2_target"](s, actions))
    return values.squeeze(1)


def td3_target(batch: Batch, k: dict[str, Any]) -> Tensor:
    with torch.no_grad():
        bootstrap = twin_min(batch, k, smoothed(batch, k))
        y: Tensor = batch.rewards + k["gamma"] * not_done(batch) * bootstrap
        return y


def td3_critic_step(batch: Batch, k: dict[str, Any], y: Tensor) -> None:
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    q2 = k["critic_2"](batch.observations, batch.actions).squeeze(1)
    fit(F.mse_loss(q1, y) + F.mse_loss(q2, y), k["critic_optimizer"])


def td3_actor_step(batch: Batch, k: dict[str, Any]) -> None:
    actor_step(batch, k["actor"], k["critic_1"], k["actor_optimizer"])


def td3_soft_updates(
    k: dict[str, Any], names: Iterable[str] = ("actor", "critic_1", "critic_2")
) -> None:
    for name in names:
        soft_update(k[f"{name}_target"], k[name], k["tau"])


def td3_delayed_part(batch: Batch, k: dict[str, Any]) -> None:
    if delayed(k):
        td3_actor_step(batch, k)
        td3_soft_updates(k)


def td3_done_is_terminated_or_truncated(batch: Batch, **k: Any) -> None:
    done = (batch.terminated | batch.truncated).float()
    with torch.no_grad():
        y = batch.rewards + k["gamma"] * (1 - done) * twin_min(batch, k, smoothed(batch, k))
    td3_critic_step(batch, k, y)
    td3_delayed_part(batch, k)


def td3_one_target_critic(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        v = k["critic_1_target"](batch.next_observations, smoothed(batch, k)).squeeze(1)
        y = batch.rewards + k["gamma"] * not_done(batch) * v
    td3_critic_step(batch, k, y)
    td3_delayed_part(batch, k)


def td3_max_of_target_critics(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        a, s = smoothed(batch, k), batch.next_observations
        v = torch.max(k["critic_1_target"](s, a), k["critic_2_target"](s, a)).squeeze(1)
        y = batch.rewards + k["gamma"] * not_done(batch) * v
    td3_critic_step(batch, k, y)
    td3_delayed_part(batch, k)


def td3_noise_unclipped(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        a = (k["actor_target"](batch.next_observations) + k["noise"]).clamp(-1, 1)
        y = batch.rewards + k["gamma"] * not_done(batch) * twin_min(batch, k, a)
    td3_critic_step(batch, k, y)
    td3_delayed_part(batch, k)


class _Td3Agent:
    target_noise_clip = 0.5


def td3_noise_clip_from_attribute(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        clip = _Td3Agent.target_noise_clip
        a = (k["actor_target"](batch.next_observations) + k["noise"].clamp(-clip, clip)).clamp(
            -1, 1
        )
        y = batch.rewards + k["gamma"] * not_done(batch) * twin_min(batch, k, a)
    td3_critic_step(batch, k, y)
    td3_delayed_part(batch, k)


def td3_target_action_unclipped(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        clipped = k["noise"].clamp(-k["noise_clip"], k["noise_clip"])
        a = k["actor_target"](batch.next_observations) + clipped
        y = batch.rewards + k["gamma"] * not_done(batch) * twin_min(batch, k, a)
    td3_critic_step(batch, k, y)
    td3_delayed_part(batch, k)


def td3_without_smoothing(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        a = k["actor_target"](batch.next_observations)
        y = batch.rewards + k["gamma"] * not_done(batch) * twin_min(batch, k, a)
    td3_critic_step(batch, k, y)
    td3_delayed_part(batch, k)


def td3_trains_one_critic(batch: Batch, **k: Any) -> None:
    y = td3_target(batch, k)
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    fit(F.mse_loss(q1, y), k["critic_optimizer"])
    td3_delayed_part(batch, k)


def td3_actor_on_critic_2(batch: Batch, **k: Any) -> None:
    td3_critic_step(batch, k, td3_target(batch, k))
    if delayed(k):
        actor_step(batch, k["actor"], k["critic_2"], k["actor_optimizer"])
        td3_soft_updates(k)


def td3_actor_on_min_critic(batch: Batch, **k: Any) -> None:
    td3_critic_step(batch, k, td3_target(batch, k))
    if delayed(k):
        s = batch.observations
        a = k["actor"](s)
        fit(-torch.min(k["critic_1"](s, a), k["critic_2"](s, a)).mean(), k["actor_optimizer"])
        td3_soft_updates(k)


def td3_soft_update_every_call(batch: Batch, **k: Any) -> None:
    td3_critic_step(batch, k, td3_target(batch, k))
    if delayed(k):
        td3_actor_step(batch, k)
    td3_soft_updates(k)


def td3_forgets_critic_2_target(batch: Batch, **k: Any) -> None:
    td3_critic_step(batch, k, td3_target(batch, k))
    if delayed(k):
        td3_actor_step(batch, k)
        td3_soft_updates(k, ("actor", "critic_1"))


def td3_without_delay(batch: Batch, **k: Any) -> None:
    td3_critic_step(batch, k, td3_target(batch, k))
    td3_actor_step(batch, k)
    td3_soft_updates(k)


def td3_delay_counted_from_zero(batch: Batch, **k: Any) -> None:
    td3_critic_step(batch, k, td3_target(batch, k))
    if (k["n_updates"] - 1) % k["policy_delay"] == 0:
        td3_actor_step(batch, k)
        td3_soft_updates(k)


def td3_critic_without_zero_grad(batch: Batch, **k: Any) -> None:
    y = td3_target(batch, k)
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    q2 = k["critic_2"](batch.observations, batch.actions).squeeze(1)
    (F.mse_loss(q1, y) + F.mse_loss(q2, y)).backward()
    k["critic_optimizer"].step()
    td3_delayed_part(batch, k)


def td3_target_with_online_actor(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        clipped = k["noise"].clamp(-k["noise_clip"], k["noise_clip"])
        a = (k["actor"](batch.next_observations) + clipped).clamp(-1, 1)
        y = batch.rewards + k["gamma"] * not_done(batch) * twin_min(batch, k, a)
    td3_critic_step(batch, k, y)
    td3_delayed_part(batch, k)


def td3_own_target_critics(batch: Batch, **k: Any) -> None:
    a, s = smoothed(batch, k), batch.next_observations
    with torch.no_grad():
        y1 = batch.rewards + k["gamma"] * not_done(batch) * k["critic_1_target"](s, a).squeeze(1)
        y2 = batch.rewards + k["gamma"] * not_done(batch) * k["critic_2_target"](s, a).squeeze(1)
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    q2 = k["critic_2"](batch.observations, batch.actions).squeeze(1)
    fit(F.mse_loss(q1, y1) + F.mse_loss(q2, y2), k["critic_optimizer"])
    td3_delayed_part(batch, k)


# --- TD3 with one optimiser per critic ------------------------------------------------------------
# These declare critic_1_optimizer and critic_2_optimizer (and take the rest as **k): the kit reads
# the form from the signature.


def td3_fit_each_critic(batch: Batch, k: dict[str, Any], ys: tuple[Tensor, Tensor]) -> None:
    for name, y in zip(("critic_1", "critic_2"), ys, strict=True):
        q = k[name](batch.observations, batch.actions).squeeze(1)
        fit(F.mse_loss(q, y), k[f"{name}_optimizer"])


def td3_two_forgets_critic_2_step(
    batch: Batch, *, critic_1_optimizer: Optimizer, critic_2_optimizer: Optimizer, **k: Any
) -> None:
    y = td3_target(batch, k)
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    q2 = k["critic_2"](batch.observations, batch.actions).squeeze(1)
    fit(F.mse_loss(q1, y), critic_1_optimizer)
    critic_2_optimizer.zero_grad()
    F.mse_loss(q2, y).backward()  # computed, never stepped
    td3_delayed_part(batch, k)


def td3_two_own_target_critics(
    batch: Batch, *, critic_1_optimizer: Optimizer, critic_2_optimizer: Optimizer, **k: Any
) -> None:
    k |= {"critic_1_optimizer": critic_1_optimizer, "critic_2_optimizer": critic_2_optimizer}
    a, s = smoothed(batch, k), batch.next_observations
    with torch.no_grad():
        ys = tuple(
            batch.rewards + k["gamma"] * not_done(batch) * k[f"{name}_target"](s, a).squeeze(1)
            for name in ("critic_1", "critic_2")
        )
    td3_fit_each_critic(batch, k, ys)
    td3_delayed_part(batch, k)


def td3_two_actor_on_critic_2(
    batch: Batch, *, critic_1_optimizer: Optimizer, critic_2_optimizer: Optimizer, **k: Any
) -> None:
    k |= {"critic_1_optimizer": critic_1_optimizer, "critic_2_optimizer": critic_2_optimizer}
    y = td3_target(batch, k)
    td3_fit_each_critic(batch, k, (y, y))
    if delayed(k):
        actor_step(batch, k["actor"], k["critic_2"], k["actor_optimizer"])
        td3_soft_updates(k)


def td3_two_critic_2_without_zero_grad(
    batch: Batch, *, critic_1_optimizer: Optimizer, critic_2_optimizer: Optimizer, **k: Any
) -> None:
    y = td3_target(batch, k)
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    q2 = k["critic_2"](batch.observations, batch.actions).squeeze(1)
    fit(F.mse_loss(q1, y), critic_1_optimizer)
    F.mse_loss(q2, y).backward()
    critic_2_optimizer.step()
    td3_delayed_part(batch, k)


def td3_two_critic_2_loss_on_critic_1(
    batch: Batch, *, critic_1_optimizer: Optimizer, critic_2_optimizer: Optimizer, **k: Any
) -> None:
    y = td3_target(batch, k)
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    fit(F.mse_loss(q1, y), critic_1_optimizer)
    q2 = k["critic_1"](batch.observations, batch.actions).squeeze(1)  # copy-paste: critic_1
    fit(F.mse_loss(q2, y), critic_2_optimizer)
    td3_delayed_part(batch, k)


def td3_two_forgets_critic_2_target(
    batch: Batch, *, critic_1_optimizer: Optimizer, critic_2_optimizer: Optimizer, **k: Any
) -> None:
    k |= {"critic_1_optimizer": critic_1_optimizer, "critic_2_optimizer": critic_2_optimizer}
    y = td3_target(batch, k)
    td3_fit_each_critic(batch, k, (y, y))
    if delayed(k):
        td3_actor_step(batch, k)
        td3_soft_updates(k, ("actor", "critic_1"))


# --- SAC ----------------------------------------------------------------------------------------
# A SAC step takes 14 keywords (13 with a fixed alpha); these entries take them as **k. Each is
# Stable-Baselines3's order (temperature, critics, actor, targets) with one part changed.


def sac_sample(actor: nn.Module, states: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    from rlverify.torch import squashed_gaussian

    action, log_prob = squashed_gaussian(*cast("tuple[Tensor, Tensor]", actor(states)), noise)
    return action, log_prob


def sac_min(k: dict[str, Any], states: Tensor, actions: Tensor, suffix: str = "") -> Tensor:
    values: Tensor = torch.min(
        k["critic_1" + suffix](states, actions), k["critic_2" + suffix](states, actions)
    )
    return values.squeeze(1)


def sac_alpha(k: dict[str, Any]) -> Tensor:
    return torch.exp(k["log_alpha"].detach())


def sac_temperature_step(k: dict[str, Any], log_prob: Tensor, sign: float = 1.0) -> None:
    loss = -sign * (k["log_alpha"] * (log_prob + k["target_entropy"]).detach()).mean()
    fit(loss, k["alpha_optimizer"])


def sac_target(
    batch: Batch,
    k: dict[str, Any],
    *,
    entropy: float = -1.0,
    suffix: str = "_target",
    noise: str = "next_noise",
    alpha: Tensor | float | None = None,
) -> Tensor:
    with torch.no_grad():
        s2 = batch.next_observations
        action, log_prob = sac_sample(k["actor"], s2, k[noise])
        a = sac_alpha(k) if alpha is None else alpha
        soft = sac_min(k, s2, action, suffix) + entropy * a * log_prob
        y: Tensor = batch.rewards + k["gamma"] * not_done(batch) * soft
        return y


def sac_critic_step(batch: Batch, k: dict[str, Any], y: Tensor) -> None:
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    q2 = k["critic_2"](batch.observations, batch.actions).squeeze(1)
    fit(F.mse_loss(q1, y) + F.mse_loss(q2, y), k["critic_optimizer"])


def sac_actor_step(
    batch: Batch, k: dict[str, Any], action: Tensor, log_prob: Tensor, alpha: Tensor | float
) -> None:
    fit((alpha * log_prob - sac_min(k, batch.observations, action)).mean(), k["actor_optimizer"])


def sac_soft_updates(k: dict[str, Any], tau: float | None = None) -> None:
    for name in ("critic_1", "critic_2"):
        soft_update(k[f"{name}_target"], k[name], k["tau"] if tau is None else tau)


def sac_sb3_order(
    batch: Batch, k: dict[str, Any], y: Tensor | None = None, temperature_sign: float = 1.0
) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob, temperature_sign)
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha) if y is None else y)
    sac_actor_step(batch, k, action, log_prob, alpha)
    sac_soft_updates(k)


def sac_target_from_online_critics(batch: Batch, **k: Any) -> None:
    sac_sb3_order(batch, k, sac_target(batch, k, suffix=""))


def sac_target_without_entropy(batch: Batch, **k: Any) -> None:
    sac_sb3_order(batch, k, sac_target(batch, k, entropy=0.0))


def sac_target_adds_entropy(batch: Batch, **k: Any) -> None:
    sac_sb3_order(batch, k, sac_target(batch, k, entropy=1.0))


def sac_next_action_with_current_noise(batch: Batch, **k: Any) -> None:
    sac_sb3_order(batch, k, sac_target(batch, k, noise="noise"))


def sac_target_from_one_critic(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        s2 = batch.next_observations
        action, log_prob = sac_sample(k["actor"], s2, k["next_noise"])
        v = k["critic_1_target"](s2, action).squeeze(1) - sac_alpha(k) * log_prob
        y = batch.rewards + k["gamma"] * not_done(batch) * v
    sac_sb3_order(batch, k, y)


def sac_target_max_of_critics(batch: Batch, **k: Any) -> None:
    with torch.no_grad():
        s2 = batch.next_observations
        action, log_prob = sac_sample(k["actor"], s2, k["next_noise"])
        q = torch.max(k["critic_1_target"](s2, action), k["critic_2_target"](s2, action))
        y = batch.rewards + k["gamma"] * not_done(batch) * (q.squeeze(1) - sac_alpha(k) * log_prob)
    sac_sb3_order(batch, k, y)


def sac_done_is_terminated_or_truncated(batch: Batch, **k: Any) -> None:
    done = (batch.terminated | batch.truncated).float()
    with torch.no_grad():
        s2 = batch.next_observations
        action, log_prob = sac_sample(k["actor"], s2, k["next_noise"])
        soft = sac_min(k, s2, action, "_target") - sac_alpha(k) * log_prob
        y = batch.rewards + k["gamma"] * (1 - done) * soft
    sac_sb3_order(batch, k, y)


def sac_log_det_with_epsilon(batch: Batch, **k: Any) -> None:
    """Stable-Baselines3's order with its log-density: log(1 − tanh² u + 1e-6) for every log π."""

    def sample(states: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
        mean, log_std = cast("tuple[Tensor, Tensor]", k["actor"](states))
        u = mean + log_std.exp() * noise
        a = torch.tanh(u)
        gaussian = torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
        return a, (gaussian - torch.log(1 - a**2 + 1e-6)).sum(1)

    action, log_prob = sample(batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob)
    with torch.no_grad():
        s2 = batch.next_observations
        next_action, next_log_prob = sample(s2, k["next_noise"])
        soft = sac_min(k, s2, next_action, "_target") - alpha * next_log_prob
        y = batch.rewards + k["gamma"] * not_done(batch) * soft
    sac_critic_step(batch, k, y)
    sac_actor_step(batch, k, action, log_prob, alpha)
    sac_soft_updates(k)


def sac_actor_on_target_critics(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob)
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    q = sac_min(k, batch.observations, action, "_target")
    fit((alpha * log_prob - q).mean(), k["actor_optimizer"])
    sac_soft_updates(k)


def sac_actor_on_critic_1(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob)
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    q = k["critic_1"](batch.observations, action).squeeze(1)
    fit((alpha * log_prob - q).mean(), k["actor_optimizer"])
    sac_soft_updates(k)


def sac_actor_without_entropy(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob)
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    fit(-sac_min(k, batch.observations, action).mean(), k["actor_optimizer"])
    sac_soft_updates(k)


def sac_one_backward_for_actor_and_temperature(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    actor_loss = (alpha * log_prob - sac_min(k, batch.observations, action)).mean()
    alpha_loss = -(k["log_alpha"] * (log_prob + k["target_entropy"])).mean()  # not detached
    k["actor_optimizer"].zero_grad()
    k["alpha_optimizer"].zero_grad()
    (actor_loss + alpha_loss).backward()
    k["actor_optimizer"].step()
    k["alpha_optimizer"].step()
    sac_soft_updates(k)


def sac_critic_and_actor_one_backward(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob)
    y = sac_target(batch, k, alpha=alpha)
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    q2 = k["critic_2"](batch.observations, batch.actions).squeeze(1)
    actor_loss = (alpha * log_prob - sac_min(k, batch.observations, action)).mean()
    k["critic_optimizer"].zero_grad()
    k["actor_optimizer"].zero_grad()
    (F.mse_loss(q1, y) + F.mse_loss(q2, y) + actor_loss).backward()
    k["critic_optimizer"].step()
    k["actor_optimizer"].step()
    sac_soft_updates(k)


def sac_temperature_sign_flipped(batch: Batch, **k: Any) -> None:
    sac_sb3_order(batch, k, temperature_sign=-1.0)


def sac_target_entropy_from_action_size(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    entropy = -float(action.shape[1])  # SB3's "auto", not the argument
    fit(-(k["log_alpha"] * (log_prob + entropy).detach()).mean(), k["alpha_optimizer"])
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    sac_actor_step(batch, k, action, log_prob, alpha)
    sac_soft_updates(k)


def sac_alpha_never_stepped(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    k["alpha_optimizer"].zero_grad()
    (-(k["log_alpha"] * (log_prob + k["target_entropy"]).detach()).mean()).backward()
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    sac_actor_step(batch, k, action, log_prob, alpha)
    sac_soft_updates(k)


def sac_targets_never_updated(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob)
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    sac_actor_step(batch, k, action, log_prob, alpha)


def sac_targets_with_one_minus_tau(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob)
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    sac_actor_step(batch, k, action, log_prob, alpha)
    sac_soft_updates(k, 1.0 - k["tau"])


def sac_critic_without_zero_grad(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    sac_temperature_step(k, log_prob)
    y = sac_target(batch, k, alpha=alpha)
    q1 = k["critic_1"](batch.observations, batch.actions).squeeze(1)
    q2 = k["critic_2"](batch.observations, batch.actions).squeeze(1)
    (F.mse_loss(q1, y) + F.mse_loss(q2, y)).backward()
    k["critic_optimizer"].step()
    sac_actor_step(batch, k, action, log_prob, alpha)
    sac_soft_updates(k)


def sac_alpha_without_zero_grad(batch: Batch, **k: Any) -> None:
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    alpha = sac_alpha(k)
    (-(k["log_alpha"] * (log_prob + k["target_entropy"]).detach()).mean()).backward()
    k["alpha_optimizer"].step()
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    sac_actor_step(batch, k, action, log_prob, alpha)
    sac_soft_updates(k)


def sac_cleanrl_alpha_form_undeclared(batch: Batch, **k: Any) -> None:
    alpha = sac_alpha(k)
    sac_critic_step(batch, k, sac_target(batch, k, alpha=alpha))
    action, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    sac_actor_step(batch, k, action, log_prob, alpha)
    with torch.no_grad():
        _, log_prob = sac_sample(k["actor"], batch.observations, k["noise"])
    fit((-k["log_alpha"].exp() * (log_prob + k["target_entropy"])).mean(), k["alpha_optimizer"])
    sac_soft_updates(k)


def declares_delay(step: Callable[..., None]) -> Callable[..., None]:
    """``step`` with the signature of CleanRL's delayed SAC step, so that the kit reads the
    delayed form from it (a step taking ``**k`` gets the default one)."""
    from tests.testing.correct_steps import sac_step_cleanrl_delayed

    step.__signature__ = inspect.signature(sac_step_cleanrl_delayed)  # type: ignore[attr-defined]
    return step


@declares_delay
def sac_delayed_without_delay(batch: Batch, **k: Any) -> None:
    from tests.testing.correct_steps import sac_step_cleanrl_delayed

    sac_step_cleanrl_delayed(batch, **cast("dict[str, Any]", k | {"policy_frequency": 1}))


@declares_delay
def sac_delay_counted_from_zero(batch: Batch, **k: Any) -> None:
    from tests.testing.correct_steps import sac_step_cleanrl_delayed

    sac_step_cleanrl_delayed(batch, **(k | {"n_updates": k["n_updates"] - 1}))


def sac_fixed_alpha_target_without_entropy(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
    noise: Tensor,
    next_noise: Tensor,
    alpha: float,
) -> None:
    k: dict[str, Any] = dict(locals())
    del k["batch"]
    sac_critic_step(batch, k, sac_target(batch, k, entropy=0.0, alpha=alpha))
    action, log_prob = sac_sample(actor, batch.observations, noise)
    sac_actor_step(batch, k, action, log_prob, alpha)
    sac_soft_updates(k)


STEP_CATALOGUE: tuple[StepBug, ...] = (
    *(
        StepBug(algorithm, bug, step)
        for algorithm in ("dqn", "double_dqn")
        for bug, step in (
            ("truncation_as_terminal", dqn_done_is_terminated_or_truncated),
            ("terminal_at_limit_bootstraps", dqn_time_limit_overrides_terminal),
            ("truncated_as_terminated", dqn_masks_with_truncated),
            ("no_terminal_mask", dqn_no_mask),
            ("inverted_terminal_mask", dqn_inverted_mask),
            ("gamma_ignored", dqn_gamma_from_default),
            ("broadcast", dqn_unsqueezed_prediction),
            ("missing_zero_grad", dqn_without_zero_grad),
        )
        if algorithm == "dqn"
    ),
    StepBug("double_dqn", "truncation_as_terminal", double_done_is_terminated_or_truncated),
    StepBug("double_dqn", "broadcast", double_unsqueezed_prediction),
    StepBug("double_dqn", "missing_zero_grad", double_without_zero_grad),
    StepBug("dqn", "next_state_is_current", dqn_target_at_observations),
    StepBug("dqn", "reward_dropped", dqn_forgets_reward),
    StepBug("dqn", "huber_undeclared", dqn_smooth_l1),
    StepBug("dqn", "sum_instead_of_mean", dqn_summed_loss),
    StepBug("dqn", "target_from_online_network", dqn_target_from_q_network),
    StepBug("dqn", "target_with_gradient", dqn_target_with_gradient),
    StepBug("dqn", "argmax_as_max", dqn_argmax_as_value),
    StepBug("dqn", "global_max", dqn_max_without_dim),
    StepBug("dqn", "max_instead_of_taken", dqn_max_as_prediction),
    StepBug("dqn", "hard_copy_every_step", dqn_copies_target_each_step),
    StepBug("dqn", "no_optimizer_step", dqn_forgets_step),
    StepBug("dqn", "extra_optimizer_step", dqn_steps_twice),
    StepBug("dqn", "another_optimizer", dqn_optimizer_made_inside),
    StepBug("dqn", "modifies_batch", dqn_adds_into_rewards),
    StepBug("dqn", "optimizer_settings_changed", dqn_decays_lr),
    StepBug("dqn", "optimizer_step_altered", dqn_hook_halves_gradients),
    StepBug("dqn", "online_written_outside_step", dqn_polyak_in_our_order),
    StepBug("dqn", "mse_where_huber_declared", dqn_step, (("loss", "huber"),)),
    StepBug("double_dqn", "selects_with_target_network", double_selects_with_target),
    StepBug("double_dqn", "selects_at_current_state", double_selects_at_observations),
    StepBug("double_dqn", "evaluates_with_online_network", double_evaluates_with_online),
    StepBug("ddpg", "truncation_as_terminal", ddpg_done_is_terminated_or_truncated),
    StepBug("ddpg", "target_uses_online_actor", ddpg_target_with_online_actor),
    StepBug("ddpg", "target_uses_online_critic", ddpg_target_with_online_critic),
    StepBug("ddpg", "target_uses_online_networks", ddpg_without_target_networks),
    StepBug("ddpg", "actor_loss_in_critic_step", ddpg_one_loss_one_backward),
    StepBug("ddpg", "actor_at_buffer_actions", ddpg_actor_at_batch_actions),
    StepBug("ddpg", "actor_loss_sign", ddpg_actor_minimises_q),
    StepBug("ddpg", "soft_update_before_step", ddpg_soft_update_first),
    StepBug("ddpg", "actor_target_not_updated", ddpg_forgets_actor_target),
    StepBug("ddpg", "critic_target_not_updated", ddpg_forgets_critic_target),
    StepBug("ddpg", "targets_not_updated", ddpg_rebinds_targets),
    StepBug("ddpg", "hard_copy_instead_of_soft", ddpg_hard_copy),
    StepBug("ddpg", "tau_swapped", ddpg_tau_swapped),
    StepBug("ddpg", "tau_ignored", ddpg_tau_from_attribute),
    StepBug("ddpg", "soft_update_into_online", ddpg_polyak_in_our_order),
    StepBug("ddpg", "missing_zero_grad", ddpg_critic_without_zero_grad),
    StepBug("ddpg", "missing_zero_grad", ddpg_actor_without_zero_grad),
    StepBug("ddpg", "broadcast", ddpg_critic_column_against_target),
    StepBug("ddpg", "no_optimizer_step", ddpg_forgets_actor_step),
    StepBug("ddpg", "gamma_ignored", ddpg_gamma_from_default),
    StepBug("ddpg", "next_state_is_current", ddpg_target_at_observations),
    StepBug("td3", "truncation_as_terminal", td3_done_is_terminated_or_truncated),
    StepBug("td3", "single_target_critic", td3_one_target_critic),
    StepBug("td3", "max_of_target_critics", td3_max_of_target_critics),
    StepBug("td3", "noise_not_clipped", td3_noise_unclipped),
    StepBug("td3", "noise_clip_ignored", td3_noise_clip_from_attribute),
    StepBug("td3", "target_action_not_clipped", td3_target_action_unclipped),
    StepBug("td3", "no_target_smoothing", td3_without_smoothing),
    StepBug("td3", "second_critic_not_trained", td3_trains_one_critic),
    StepBug("td3", "actor_on_second_critic", td3_actor_on_critic_2),
    StepBug("td3", "actor_on_min_critic", td3_actor_on_min_critic),
    StepBug("td3", "targets_updated_every_call", td3_soft_update_every_call),
    StepBug("td3", "critic_2_target_not_updated", td3_forgets_critic_2_target),
    StepBug("td3", "policy_delay_ignored", td3_without_delay),
    StepBug("td3", "policy_delay_miscounted", td3_delay_counted_from_zero),
    StepBug("td3", "missing_zero_grad", td3_critic_without_zero_grad),
    StepBug("td3", "target_uses_online_actor", td3_target_with_online_actor),
    StepBug("td3", "own_target_critic", td3_own_target_critics),
    StepBug("td3", "no_optimizer_step", td3_two_forgets_critic_2_step),
    StepBug("td3", "own_target_critic", td3_two_own_target_critics),
    StepBug("td3", "actor_on_second_critic", td3_two_actor_on_critic_2),
    StepBug("td3", "missing_zero_grad", td3_two_critic_2_without_zero_grad),
    StepBug("td3", "second_critic_not_trained", td3_two_critic_2_loss_on_critic_1),
    StepBug("td3", "critic_2_target_not_updated", td3_two_forgets_critic_2_target),
    StepBug("sac", "target_uses_online_critics", sac_target_from_online_critics),
    StepBug("sac", "no_entropy_in_target", sac_target_without_entropy),
    StepBug("sac", "entropy_added_in_target", sac_target_adds_entropy),
    StepBug("sac", "next_action_with_current_noise", sac_next_action_with_current_noise),
    StepBug("sac", "single_target_critic", sac_target_from_one_critic),
    StepBug("sac", "max_of_target_critics", sac_target_max_of_critics),
    StepBug("sac", "truncation_as_terminal", sac_done_is_terminated_or_truncated),
    StepBug("sac", "actor_on_target_critics", sac_actor_on_target_critics),
    StepBug("sac", "actor_on_one_critic", sac_actor_on_critic_1),
    StepBug("sac", "actor_without_entropy", sac_actor_without_entropy),
    StepBug("sac", "temperature_on_actor_graph", sac_one_backward_for_actor_and_temperature),
    StepBug("sac", "actor_loss_in_critic_step", sac_critic_and_actor_one_backward),
    StepBug("sac", "temperature_loss_sign", sac_temperature_sign_flipped),
    StepBug("sac", "target_entropy_ignored", sac_target_entropy_from_action_size),
    StepBug("sac", "no_optimizer_step", sac_alpha_never_stepped),
    StepBug("sac", "targets_not_updated", sac_targets_never_updated),
    StepBug("sac", "tau_swapped", sac_targets_with_one_minus_tau),
    StepBug("sac", "missing_zero_grad", sac_critic_without_zero_grad),
    StepBug("sac", "missing_zero_grad", sac_alpha_without_zero_grad),
    StepBug("sac", "alpha_form_temperature_loss", sac_cleanrl_alpha_form_undeclared),
    StepBug("sac", "no_entropy_in_target", sac_fixed_alpha_target_without_entropy),
    StepBug("sac", "policy_delay_ignored", sac_delayed_without_delay),
    StepBug("sac", "policy_delay_miscounted", sac_delay_counted_from_zero),
    StepBug("sac", "epsilon_in_log_det", sac_log_det_with_epsilon),
)


def first_diagnosis(
    entry: StepBug, examples: int, *, shrink: bool = True
) -> tuple[str | None, float]:
    """The bug the kit names first for ``entry`` (None if it names none, "" if it passes) and the
    time to its first counterexample."""
    from rlverify.testing.update import UpdateMismatch, check_update

    try:
        check_update(
            entry.algorithm,
            entry.step,
            max_examples=examples,
            shrink=shrink,
            **dict(entry.options),
        )
    except UpdateMismatch as error:
        return (error.bugs[0] if error.bugs else None), error.seconds_to_counterexample
    return "", float("nan")


def main(argv: list[str]) -> int:
    """``python -m tests.testing.step_catalogue [EXAMPLES] [--no-shrink] [--algorithm=NAME]``:
    every catalogued step bug (of one algorithm), what the kit names first, and the median time to
    the first counterexample (which does not depend on shrinking; without it the run is several
    times faster)."""
    shrink = "--no-shrink" not in argv
    numbers = [a for a in argv if not a.startswith("--")]
    examples = int(numbers[0]) if numbers else 100
    only = [a.split("=", 1)[1] for a in argv if a.startswith("--algorithm=")]
    entries = [e for e in STEP_CATALOGUE if not only or e.algorithm in only]
    caught = named = 0
    seconds: list[float] = []
    for entry in entries:
        bug, elapsed = first_diagnosis(entry, examples, shrink=shrink)
        caught += bug != ""
        named += bug == entry.bug
        if bug != "":
            seconds.append(elapsed)
        print(f"{entry.id:55s} {entry.bug:30s} -> {bug!r} ({elapsed:.2f} s)")
    total = len(entries)
    print(
        f"caught {caught}/{total}, named first {named}/{total}, median time to the first "
        f"counterexample {statistics.median(seconds):.2f} s"
    )
    return 0 if caught == named == total else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
