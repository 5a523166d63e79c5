"""Correct update steps, written the ways people write them: the kit must pass every one.

- CleanRL-style: the update blocks of ``cleanrl/dqn.py`` and ``ddpg_continuous_action.py``
  (:mod:`rlverify.testing.adapters.cleanrl`, re-exported here), on rlverify's ``[B]`` layout;
- Stable-Baselines3-style: ``[B, 1]`` columns of float dones (``Conventions(columns=True,
  flags="float")``), targets reshaped to ``(-1, 1)``, Huber loss and gradient clipping as its DQN;
- TD3, CleanRL-style (``td3_continuous_action.py``, also in
  :mod:`rlverify.testing.adapters.cleanrl`: two critics, one optimiser over both, the delayed actor
  and target update) and SB3-style (``TD3.train`` on ``[B, 1]`` columns: the critics'
  values concatenated and minimised over, the summed losses, ``polyak_update``'s ``mul_``/``add_``);
- variations that are right although they look different: Adam instead of SGD, the actor stepped at
  the old critic with both losses summed (TorchRL's way, critic parameters detached in the actor
  loss), ``zero_grad`` after the step, a target computed without ``no_grad`` from a target network no
  optimiser owns.
"""

from __future__ import annotations

from typing import cast

import torch
import torch.nn.functional as F  # noqa: N812 (the name everyone writes)
from torch import Tensor, nn
from torch.func import functional_call

from rlverify.testing.adapters.cleanrl import ddpg_step, dqn_step, td3_step
from rlverify.testing.update import Batch

Optimizer = torch.optim.Optimizer

__all__ = [
    "ddpg_step",
    "ddpg_step_summed_losses",
    "double_dqn_step",
    "double_dqn_target",
    "dqn_step",
    "dqn_step_zero_grad_last",
    "sac_step_cleanrl",
    "sac_step_cleanrl_delayed",
    "sac_step_cleanrl_fresh_noise",
    "sac_step_fixed_alpha",
    "sac_step_sb3",
    "sb3_ddpg_step",
    "sb3_dqn_step",
    "sb3_td3_step",
    "td3_step",
    "td3_step_old_critic",
    "td3_step_two_optimizers",
    "td3_step_two_optimizers_one_backward",
]


def double_dqn_target(
    batch: Batch, q_network: nn.Module, target_network: nn.Module, gamma: float
) -> Tensor:
    with torch.no_grad():
        best = q_network(batch.next_observations).argmax(dim=1, keepdim=True)
        value = target_network(batch.next_observations).gather(1, best).squeeze(1)
        return torch.where(batch.terminated, batch.rewards, batch.rewards + gamma * value)


def double_dqn_step(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    y = double_dqn_target(batch, q_network, target_network, gamma)
    q = q_network(batch.observations)[torch.arange(len(batch)), batch.actions]
    loss = ((q - y) ** 2).mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def dqn_step_zero_grad_last(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    """``zero_grad`` after the step, with a target computed without ``no_grad``: the target
    network gets a ``.grad`` (a warning), but no optimiser owns it, so the update is right."""
    next_q = target_network(batch.next_observations).max(dim=1).values
    y = batch.rewards + gamma * (~batch.terminated) * next_q
    q = q_network(batch.observations).gather(1, batch.actions[:, None])[:, 0]
    F.mse_loss(q, y).backward()
    optimizer.step()
    optimizer.zero_grad()


def sb3_dqn_step(
    batch: Batch,
    *,
    q_network: nn.Module,
    target_network: nn.Module,
    optimizer: Optimizer,
    gamma: float,
) -> None:
    """Stable-Baselines3's DQN.train body, on its [B, 1] float columns; Huber loss, clipping at 10."""
    with torch.no_grad():
        next_q_values = target_network(batch.next_observations)
        next_q_values, _ = next_q_values.max(dim=1)
        next_q_values = next_q_values.reshape(-1, 1)
        target_q_values = batch.rewards + (1 - batch.terminated) * gamma * next_q_values
    current_q_values = q_network(batch.observations)
    current_q_values = torch.gather(current_q_values, dim=1, index=batch.actions.long())
    loss = F.smooth_l1_loss(current_q_values, target_q_values)
    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(q_network.parameters(), 10.0)
    optimizer.step()


def sb3_ddpg_step(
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
    """Stable-Baselines3's TD3.train with one critic, no policy delay and no smoothing noise (its
    DDPG), on [B, 1] float columns; polyak_update as SB3 writes it (mul_, then add_)."""
    with torch.no_grad():
        next_actions = actor_target(batch.next_observations).clamp(-1, 1)
        next_q_values = critic_target(batch.next_observations, next_actions)
        target_q_values = batch.rewards + (1 - batch.terminated) * gamma * next_q_values
    current_q_values = critic(batch.observations, batch.actions)
    critic_loss = F.mse_loss(current_q_values, target_q_values)
    critic_optimizer.zero_grad()
    critic_loss.backward()
    critic_optimizer.step()
    actor_loss = -critic(batch.observations, actor(batch.observations)).mean()
    actor_optimizer.zero_grad()
    actor_loss.backward()
    actor_optimizer.step()
    with torch.no_grad():
        for online, target in ((critic, critic_target), (actor, actor_target)):
            for param, target_param in zip(online.parameters(), target.parameters(), strict=True):
                target_param.data.mul_(1 - tau)
                torch.add(target_param.data, param.data, alpha=tau, out=target_param.data)


def ddpg_step_summed_losses(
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
    """TorchRL's way: both losses summed, one backward, both optimisers stepped; the actor loss
    reads the critic through detached parameters, so its gradient stays out of the critic's step
    and the actor's gradient is the one at the old critic."""
    with torch.no_grad():
        next_q = critic_target(batch.next_observations, actor_target(batch.next_observations))
        y = batch.rewards + gamma * (~batch.terminated) * next_q.squeeze(1)
    q = critic(batch.observations, batch.actions).squeeze(1)
    frozen = {name: p.detach() for name, p in critic.named_parameters()}
    policy_q = functional_call(critic, frozen, (batch.observations, actor(batch.observations)))
    loss = F.mse_loss(q, y) - policy_q.mean()
    critic_optimizer.zero_grad()
    actor_optimizer.zero_grad()
    loss.backward()
    critic_optimizer.step()
    actor_optimizer.step()
    with torch.no_grad():
        for target, online in ((actor_target, actor), (critic_target, critic)):
            for t, p in zip(target.parameters(), online.parameters(), strict=True):
                t.lerp_(p, tau)


def sb3_td3_step(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    actor_target: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
    noise: Tensor,
    noise_clip: float,
    policy_delay: int,
    n_updates: int,
) -> None:
    """Stable-Baselines3's TD3.train on [B, 1] float columns, the kit's noise where it calls
    normal_; polyak_update as SB3 writes it (mul_, then add_)."""
    critics, targets = (critic_1, critic_2), (critic_1_target, critic_2_target)
    with torch.no_grad():
        clipped = noise.clamp(-noise_clip, noise_clip)
        next_actions = (actor_target(batch.next_observations) + clipped).clamp(-1, 1)
        next_q_values = torch.cat([t(batch.next_observations, next_actions) for t in targets], 1)
        next_q_values, _ = torch.min(next_q_values, dim=1, keepdim=True)
        target_q_values = batch.rewards + (1 - batch.terminated) * gamma * next_q_values
    current_q_values = [c(batch.observations, batch.actions) for c in critics]
    critic_loss = sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)
    critic_optimizer.zero_grad()
    critic_loss.backward()  # type: ignore[union-attr]
    critic_optimizer.step()
    if n_updates % policy_delay == 0:
        actor_loss = -critic_1(batch.observations, actor(batch.observations)).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
        with torch.no_grad():
            pairs = [
                (actor, actor_target),
                (critic_1, critic_1_target),
                (critic_2, critic_2_target),
            ]
            for online, target in pairs:
                for param, target_param in zip(online.parameters(), target.parameters()):
                    target_param.data.mul_(1 - tau)
                    torch.add(target_param.data, param.data, alpha=tau, out=target_param.data)


def td3_step_old_critic(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    actor_target: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
    noise: Tensor,
    noise_clip: float,
    policy_delay: int,
    n_updates: int,
) -> None:
    """The actor's loss taken before the critic step (at the old critic), both steps after it;
    targets blended with lerp_."""
    update_actor = n_updates % policy_delay == 0
    actor_optimizer.zero_grad()
    if update_actor:
        (-critic_1(batch.observations, actor(batch.observations)).mean()).backward()
    with torch.no_grad():
        a = (actor_target(batch.next_observations) + noise.clamp(-noise_clip, noise_clip)).clamp(
            -1, 1
        )
        v = torch.minimum(
            critic_1_target(batch.next_observations, a), critic_2_target(batch.next_observations, a)
        ).squeeze(1)
        y = torch.where(batch.terminated, batch.rewards, batch.rewards + gamma * v)
    critic_1_loss, critic_2_loss = (
        ((c(batch.observations, batch.actions).squeeze(1) - y) ** 2).mean()
        for c in (critic_1, critic_2)
    )
    loss: Tensor = critic_1_loss + critic_2_loss  # sum() adds an int 0 to the type
    critic_optimizer.zero_grad()  # clears what the actor's backward left in critic_1
    loss.backward()
    critic_optimizer.step()
    if update_actor:
        actor_optimizer.step()
        with torch.no_grad():
            for target, online in (
                (actor_target, actor),
                (critic_1_target, critic_1),
                (critic_2_target, critic_2),
            ):
                for t, p in zip(target.parameters(), online.parameters(), strict=True):
                    t.lerp_(p, tau)


def td3_step_two_optimizers(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    actor_target: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_1_optimizer: Optimizer,
    critic_2_optimizer: Optimizer,
    gamma: float,
    tau: float,
    noise: Tensor,
    noise_clip: float,
    policy_delay: int,
    n_updates: int,
) -> None:
    """TD3 with one optimiser per critic (Tianshou's form): each critic's own loss, backward and
    step, the first critic's before the second's; then the delayed actor step and soft updates."""
    with torch.no_grad():
        a = (actor_target(batch.next_observations) + noise.clamp(-noise_clip, noise_clip)).clamp(
            -1, 1
        )
        v = torch.min(
            critic_1_target(batch.next_observations, a), critic_2_target(batch.next_observations, a)
        ).squeeze(1)
        y = batch.rewards + gamma * (~batch.terminated).float() * v
    for critic, optimizer in ((critic_1, critic_1_optimizer), (critic_2, critic_2_optimizer)):
        loss = F.mse_loss(critic(batch.observations, batch.actions).squeeze(1), y)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    if n_updates % policy_delay == 0:
        actor_loss = -critic_1(batch.observations, actor(batch.observations)).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
        with torch.no_grad():
            for target, online in (
                (actor_target, actor),
                (critic_1_target, critic_1),
                (critic_2_target, critic_2),
            ):
                for t, p in zip(target.parameters(), online.parameters(), strict=True):
                    t.lerp_(p, tau)


def td3_step_two_optimizers_one_backward(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    actor_target: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    actor_optimizer: Optimizer,
    critic_1_optimizer: Optimizer,
    critic_2_optimizer: Optimizer,
    gamma: float,
    tau: float,
    noise: Tensor,
    noise_clip: float,
    policy_delay: int,
    n_updates: int,
) -> None:
    """One optimiser per critic, one backward of the summed losses, the second critic's optimiser
    stepped first; ``[B, 1]`` columns throughout; targets by ``mul_`` then ``add_``."""
    with torch.no_grad():
        smoothed = actor_target(batch.next_observations) + noise.clamp(-noise_clip, noise_clip)
        a = smoothed.clamp(-1, 1)
        values = torch.cat(
            [
                critic_1_target(batch.next_observations, a),
                critic_2_target(batch.next_observations, a),
            ],
            dim=1,
        )
        y = (
            batch.rewards.unsqueeze(1)
            + gamma
            * (1 - batch.terminated.float().unsqueeze(1))
            * values.min(dim=1, keepdim=True).values
        )
    critic_1_optimizer.zero_grad()
    critic_2_optimizer.zero_grad()
    q1 = critic_1(batch.observations, batch.actions)
    q2 = critic_2(batch.observations, batch.actions)
    (F.mse_loss(q1, y) + F.mse_loss(q2, y)).backward()
    critic_2_optimizer.step()
    critic_1_optimizer.step()
    if n_updates % policy_delay == 0:
        actor_optimizer.zero_grad()
        (-critic_1(batch.observations, actor(batch.observations)).mean()).backward()
        actor_optimizer.step()
        with torch.no_grad():
            for target, online in (
                (actor_target, actor),
                (critic_1_target, critic_1),
                (critic_2_target, critic_2),
            ):
                for t, p in zip(target.parameters(), online.parameters(), strict=True):
                    t.mul_(1 - tau).add_(p, alpha=tau)


# --- SAC --------------------------------------------------------------------------------------


def _sac_soft_target(
    batch: Batch,
    actor: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    next_noise: Tensor,
    alpha: Tensor | float,
    gamma: float,
) -> Tensor:
    from rlverify.torch import squashed_gaussian

    with torch.no_grad():
        next_action, next_log_prob = squashed_gaussian(
            *cast("tuple[Tensor, Tensor]", actor(batch.next_observations)), next_noise
        )
        s2 = batch.next_observations
        soft = (
            torch.min(critic_1_target(s2, next_action), critic_2_target(s2, next_action)).squeeze(1)
            - alpha * next_log_prob
        )
        y: Tensor = batch.rewards + gamma * (~batch.terminated).float() * soft
        return y


def _sac_critics(
    batch: Batch, critic_1: nn.Module, critic_2: nn.Module, y: Tensor, optimizer: Optimizer
) -> None:
    q_1 = critic_1(batch.observations, batch.actions).squeeze(1)
    q_2 = critic_2(batch.observations, batch.actions).squeeze(1)
    loss = F.mse_loss(q_1, y) + F.mse_loss(q_2, y)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def _sac_targets(pairs: tuple[tuple[nn.Module, nn.Module], ...], tau: float) -> None:
    with torch.no_grad():
        for target, online in pairs:
            for t, p in zip(target.parameters(), online.parameters(), strict=True):
                t.lerp_(p, tau)


def sac_step_sb3(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    log_alpha: Tensor,
    actor_optimizer: Optimizer,
    alpha_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
    target_entropy: float,
    noise: Tensor,
    next_noise: Tensor,
) -> None:
    """Stable-Baselines3's SAC.train order: the temperature first, from the current actor's log π
    (one sample, kept for the actor loss), then the critics, then the actor, then the targets."""
    from rlverify.torch import squashed_gaussian

    action, log_prob = squashed_gaussian(
        *cast("tuple[Tensor, Tensor]", actor(batch.observations)), noise
    )
    alpha = torch.exp(log_alpha.detach())
    alpha_loss = -(log_alpha * (log_prob + target_entropy).detach()).mean()
    alpha_optimizer.zero_grad()
    alpha_loss.backward()
    alpha_optimizer.step()
    y = _sac_soft_target(batch, actor, critic_1_target, critic_2_target, next_noise, alpha, gamma)
    _sac_critics(batch, critic_1, critic_2, y, critic_optimizer)
    q = torch.min(critic_1(batch.observations, action), critic_2(batch.observations, action))
    actor_loss = (alpha * log_prob - q.squeeze(1)).mean()
    actor_optimizer.zero_grad()
    actor_loss.backward()
    actor_optimizer.step()
    _sac_targets(((critic_1_target, critic_1), (critic_2_target, critic_2)), tau)


def sac_step_cleanrl(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    log_alpha: Tensor,
    actor_optimizer: Optimizer,
    alpha_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
    target_entropy: float,
    noise: Tensor,
    next_noise: Tensor,
) -> None:
    """CleanRL's sac_continuous_action.py order: critics, actor, then the temperature on
    −α·(log π + H̄) at the stepped actor (reusing noise: checked with temperature_loss="alpha")."""
    from rlverify.torch import squashed_gaussian

    alpha = log_alpha.exp().item()
    y = _sac_soft_target(batch, actor, critic_1_target, critic_2_target, next_noise, alpha, gamma)
    _sac_critics(batch, critic_1, critic_2, y, critic_optimizer)
    pi, log_pi = squashed_gaussian(*cast("tuple[Tensor, Tensor]", actor(batch.observations)), noise)
    min_q = torch.min(critic_1(batch.observations, pi), critic_2(batch.observations, pi))
    actor_loss = (alpha * log_pi - min_q.view(-1)).mean()
    actor_optimizer.zero_grad()
    actor_loss.backward()
    actor_optimizer.step()
    with torch.no_grad():
        _, log_pi = squashed_gaussian(
            *cast("tuple[Tensor, Tensor]", actor(batch.observations)), noise
        )
    alpha_loss = (-log_alpha.exp() * (log_pi + target_entropy)).mean()
    alpha_optimizer.zero_grad()
    alpha_loss.backward()
    alpha_optimizer.step()
    _sac_targets(((critic_1_target, critic_1), (critic_2_target, critic_2)), tau)


def sac_step_cleanrl_fresh_noise(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    log_alpha: Tensor,
    actor_optimizer: Optimizer,
    alpha_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
    target_entropy: float,
    noise: Tensor,
    next_noise: Tensor,
    temperature_noise: Tensor,
) -> None:
    """CleanRL's order with its fresh sample for the temperature: the kit hands that draw in as
    temperature_noise to a step that declares it; the log-α form of the loss."""
    from rlverify.torch import sac_temperature_loss, squashed_gaussian

    alpha = log_alpha.exp().item()
    y = _sac_soft_target(batch, actor, critic_1_target, critic_2_target, next_noise, alpha, gamma)
    _sac_critics(batch, critic_1, critic_2, y, critic_optimizer)
    pi, log_pi = squashed_gaussian(*cast("tuple[Tensor, Tensor]", actor(batch.observations)), noise)
    min_q = torch.min(critic_1(batch.observations, pi), critic_2(batch.observations, pi))
    actor_loss = (alpha * log_pi - min_q.view(-1)).mean()
    actor_optimizer.zero_grad()
    actor_loss.backward()
    actor_optimizer.step()
    with torch.no_grad():
        _, log_pi = squashed_gaussian(
            *cast("tuple[Tensor, Tensor]", actor(batch.observations)), temperature_noise
        )
    alpha_loss = sac_temperature_loss(log_alpha, log_pi, target_entropy=target_entropy)
    alpha_optimizer.zero_grad()
    alpha_loss.backward()
    alpha_optimizer.step()
    _sac_targets(((critic_1_target, critic_1), (critic_2_target, critic_2)), tau)


def sac_step_fixed_alpha(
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
    """A fixed temperature (SB3's ent_coef=0.2, CleanRL without autotune): critics, actor,
    targets, with the actor's loss through rlverify.torch.sac_actor_loss."""
    from rlverify.torch import sac_actor_loss

    y = _sac_soft_target(batch, actor, critic_1_target, critic_2_target, next_noise, alpha, gamma)
    _sac_critics(batch, critic_1, critic_2, y, critic_optimizer)
    loss = sac_actor_loss(
        batch.observations, noise, actor=actor, critics=[critic_1, critic_2], alpha=alpha
    )
    actor_optimizer.zero_grad()
    loss.backward()
    actor_optimizer.step()
    _sac_targets(((critic_1_target, critic_1), (critic_2_target, critic_2)), tau)


def sac_step_cleanrl_delayed(
    batch: Batch,
    *,
    actor: nn.Module,
    critic_1: nn.Module,
    critic_2: nn.Module,
    critic_1_target: nn.Module,
    critic_2_target: nn.Module,
    log_alpha: Tensor,
    actor_optimizer: Optimizer,
    alpha_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    gamma: float,
    tau: float,
    target_entropy: float,
    noise: Tensor,
    next_noise: Tensor,
    temperature_noise: Tensor,
    policy_frequency: int,
    n_updates: int,
) -> None:
    """CleanRL's order with its delay: the critics and the targets on every call, the actor and
    the temperature (at a fresh sample) when n_updates % policy_frequency == 0."""
    from rlverify.torch import sac_temperature_loss, squashed_gaussian

    alpha = log_alpha.exp().item()
    y = _sac_soft_target(batch, actor, critic_1_target, critic_2_target, next_noise, alpha, gamma)
    _sac_critics(batch, critic_1, critic_2, y, critic_optimizer)
    if n_updates % policy_frequency == 0:
        pi, log_pi = squashed_gaussian(
            *cast("tuple[Tensor, Tensor]", actor(batch.observations)), noise
        )
        min_q = torch.min(critic_1(batch.observations, pi), critic_2(batch.observations, pi))
        actor_optimizer.zero_grad()
        (alpha * log_pi - min_q.view(-1)).mean().backward()
        actor_optimizer.step()
        with torch.no_grad():
            _, log_pi = squashed_gaussian(
                *cast("tuple[Tensor, Tensor]", actor(batch.observations)), temperature_noise
            )
        alpha_optimizer.zero_grad()
        sac_temperature_loss(log_alpha, log_pi, target_entropy=target_entropy).backward()
        alpha_optimizer.step()
    _sac_targets(((critic_1_target, critic_1), (critic_2_target, critic_2)), tau)
