"""CleanRL's DQN, DDPG, TD3 and SAC update blocks as steps: a worked example of a loop body in the
contract.

CleanRL (``cleanrl/dqn.py``, ``cleanrl/ddpg_continuous_action.py``,
``cleanrl/td3_continuous_action.py``, ``cleanrl/sac_continuous_action.py``) is a set of single-file
scripts, not a package, so there is nothing to import: these are their update blocks written out in
the step contract of :func:`~rlverify.testing.check_update` (with its variable names where they help
the comparison), on rlverify's ``[B]`` layout. Two differences from the scripts, both outside the
step: the target network of ``dqn.py`` is copied every ``target_network_frequency`` steps by the
loop, and ``ddpg_continuous_action.py`` steps the actor (and the targets) every ``policy_frequency``
= 2 updates by default; here every update does both, as the handout's DDPG does. The TD3 block
keeps its delay, counted by the kit's ``n_updates`` where the script reads ``global_step``, and
takes the kit's ``noise`` where the script calls ``torch.randn_like(actions) * policy_noise``.
The SAC block keeps its delay too (``policy_frequency``, counted by ``n_updates``), but steps the
actor and the temperature once on a delayed call where the script loops ``policy_frequency``
times (the kit judges one step per optimiser a call); its ``normal.rsample()`` draws are the
kit's ``noise``, ``next_noise`` and ``temperature_noise``, and its two conventions are declared:
the temperature loss ``−α·(log π + H̄)`` and the ``+ 1e-6`` in ``log(1 − tanh² u + 1e-6)``.

To check your own loop body, write it the same way: take the batch and the keywords, do one update.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 (the name CleanRL writes)
from torch import Tensor, nn

from rlverify.testing.adapters import StepAdapter
from rlverify.testing.update import Batch

__all__ = ["ddpg", "ddpg_step", "dqn", "dqn_step", "sac", "sac_step", "td3", "td3_step"]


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


def td3_step(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    actor_target: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    actor_optimizer: torch.optim.Optimizer,
    critic_optimizer: torch.optim.Optimizer,
    gamma: float,
    tau: float,
    noise: Tensor,
    noise_clip: float,
    policy_delay: int,
    n_updates: int,
) -> None:
    """The update of ``cleanrl/td3_continuous_action.py`` (``qf1``, ``qf2`` are ``critic_1``,
    ``critic_2``; ``q_optimizer`` is ``critic_optimizer``; the action scale is 1): the critics on
    the sum of their losses to a no-grad target from the smaller target critic at the smoothed
    target action; every ``policy_delay``-th update the actor on ``-Q_1(s, π(s))`` and the soft
    update of the three targets."""
    with torch.no_grad():
        clipped_noise = noise.clamp(-noise_clip, noise_clip)
        next_state_actions = (actor_target(batch.next_observations) + clipped_noise).clamp(-1, 1)
        qf1_next_target = critic_1_target(batch.next_observations, next_state_actions)
        qf2_next_target = critic_2_target(batch.next_observations, next_state_actions)
        min_qf_next_target = torch.min(qf1_next_target, qf2_next_target)
        next_q_value = batch.rewards.flatten() + (
            1 - batch.terminated.float().flatten()
        ) * gamma * min_qf_next_target.view(-1)
    qf1_a_values = critic_1(batch.observations, batch.actions).view(-1)
    qf2_a_values = critic_2(batch.observations, batch.actions).view(-1)
    qf_loss = F.mse_loss(qf1_a_values, next_q_value) + F.mse_loss(qf2_a_values, next_q_value)
    critic_optimizer.zero_grad()
    qf_loss.backward()
    critic_optimizer.step()
    if n_updates % policy_delay == 0:
        actor_loss = -critic_1(batch.observations, actor(batch.observations)).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
        _soft_update(actor_target, actor, tau)
        _soft_update(critic_1_target, critic_1, tau)
        _soft_update(critic_2_target, critic_2, tau)


def _get_action(actor: nn.Module, x: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    """``Actor.get_action`` of ``sac_continuous_action.py`` with the action scale 1 and bias 0:
    the Gaussian's density at ``x_t = mean + std · noise``, less ``log(1 − y_t² + 1e-6)``."""
    mean, log_std = actor(x)
    std = log_std.exp()
    normal = torch.distributions.Normal(mean, std)
    x_t = mean + std * noise  # normal.rsample() with the kit's draw
    y_t = torch.tanh(x_t)
    log_prob = normal.log_prob(x_t)
    log_prob -= torch.log(1 - y_t.pow(2) + 1e-6)
    return y_t, log_prob.sum(1, keepdim=True)


def sac_step(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    log_alpha: Tensor,
    actor_optimizer: torch.optim.Optimizer,
    alpha_optimizer: torch.optim.Optimizer,
    critic_optimizer: torch.optim.Optimizer,
    gamma: float,
    tau: float,
    target_entropy: float,
    noise: Tensor,
    next_noise: Tensor,
    temperature_noise: Tensor,
    policy_frequency: int,
    n_updates: int,
) -> None:
    """The update of ``cleanrl/sac_continuous_action.py`` with ``autotune`` (``qf1``, ``qf2`` are
    ``critic_1``, ``critic_2``; ``q_optimizer`` is ``critic_optimizer``, ``a_optimizer``
    ``alpha_optimizer``): the critics on the sum of their MSEs to a no-grad target from the online
    actor and the smaller target critic; every ``policy_frequency``-th update the actor on
    ``(α log π − min Q).mean()``, then the temperature on ``−α·(log π + H̄)`` at a fresh sample of
    the stepped actor; the soft update of both targets every update (``target_network_frequency``
    = 1)."""
    alpha = log_alpha.exp().item()
    with torch.no_grad():
        next_state_actions, next_state_log_pi = _get_action(
            actor, batch.next_observations, next_noise
        )
        qf1_next_target = critic_1_target(batch.next_observations, next_state_actions)
        qf2_next_target = critic_2_target(batch.next_observations, next_state_actions)
        min_qf_next_target = torch.min(qf1_next_target, qf2_next_target) - alpha * next_state_log_pi
        next_q_value = batch.rewards.flatten() + (
            1 - batch.terminated.float().flatten()
        ) * gamma * min_qf_next_target.view(-1)
    qf1_a_values = critic_1(batch.observations, batch.actions).view(-1)
    qf2_a_values = critic_2(batch.observations, batch.actions).view(-1)
    qf_loss = F.mse_loss(qf1_a_values, next_q_value) + F.mse_loss(qf2_a_values, next_q_value)
    critic_optimizer.zero_grad()
    qf_loss.backward()
    critic_optimizer.step()
    if n_updates % policy_frequency == 0:
        pi, log_pi = _get_action(actor, batch.observations, noise)
        min_qf_pi = torch.min(critic_1(batch.observations, pi), critic_2(batch.observations, pi))
        actor_loss = ((alpha * log_pi) - min_qf_pi).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
        with torch.no_grad():
            _, log_pi = _get_action(actor, batch.observations, temperature_noise)
        alpha_loss = (-log_alpha.exp() * (log_pi + target_entropy)).mean()
        alpha_optimizer.zero_grad()
        alpha_loss.backward()
        alpha_optimizer.step()
    _soft_update(critic_1_target, critic_1, tau)
    _soft_update(critic_2_target, critic_2, tau)


def dqn() -> StepAdapter:
    """:func:`dqn_step` as an adapter (``check_update("dqn", ...)``)."""
    return StepAdapter("CleanRL (written out)", "dqn", dqn_step)


def ddpg() -> StepAdapter:
    """:func:`ddpg_step` as an adapter (``check_update("ddpg", ...)``)."""
    return StepAdapter("CleanRL (written out)", "ddpg", ddpg_step)


def td3() -> StepAdapter:
    """:func:`td3_step` as an adapter (``check_update("td3", ...)``)."""
    return StepAdapter("CleanRL (written out)", "td3", td3_step)


def sac() -> StepAdapter:
    """:func:`sac_step` as an adapter (``check_update("sac", ..., temperature_loss="alpha",
    log_det_epsilon=1e-6)``)."""
    return StepAdapter(
        "CleanRL (written out)",
        "sac",
        sac_step,
        {"temperature_loss": "alpha", "log_det_epsilon": 1e-6},
    )
