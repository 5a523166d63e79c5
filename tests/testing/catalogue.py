"""A catalogue of plausible buggy implementations, one bug each, with the diagnosis the kit must give.

Each entry is the kind of code a student writes for the handout's lab: the right signature, a small
mistake. tests/testing/test_catalogue.py checks that the kit catches and names each; ``nox -s
catalogue`` (``python -m tools.catalogue [EXAMPLES]``) runs them all and prints the detection rate
and the median time to the first counterexample.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 (the name everyone writes)
from numpy.typing import NDArray
from torch import Tensor

Array = NDArray[np.float64]
ActorFn = Callable[[Tensor], Tensor]
CriticFn = Callable[[Tensor, Tensor], Tensor]


@dataclass(frozen=True)
class Bug:
    equation: str
    bug: str
    """The diagnosis the kit must give: its first bug, and with :attr:`also` all of them."""
    implementation: Callable[..., Any]
    backend: str = "torch"
    also: tuple[str, ...] = ()
    """Further diagnoses the kit must give."""
    hazards: str = "warn"
    """``check_equation``'s ``hazards``: ``"fail"`` for the bugs that are harmless in context
    (a warning by default, tests/testing/test_check_equation.py)."""

    @property
    def id(self) -> str:
        return f"{self.equation}-{self.bug}-{self.backend}"


# --- tabular Q-learning -------------------------------------------------------------------------


def _q_loop(
    q_table: Tensor,
    state: Tensor,
    action: Tensor,
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    alpha: float,
    gamma: float,
    step: Callable[[Tensor, int, int, float, int, bool], None],
) -> Tensor:
    Q = q_table.clone()
    for s, a, r, s2, d in zip(
        state.reshape(-1).tolist(),
        action.reshape(-1).tolist(),
        reward.reshape(-1).tolist(),
        next_state.reshape(-1).tolist(),
        terminated.reshape(-1).tolist(),
        strict=True,
    ):
        step(Q, s, a, r, s2, d)
    return Q


def q_no_terminal(
    q_table: Tensor,
    state: Tensor,
    action: Tensor,
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    alpha: float,
    gamma: float,
) -> Tensor:
    def step(Q: Tensor, s: int, a: int, r: float, s2: int, d: bool) -> None:
        Q[s, a] += alpha * (r + gamma * Q[s2].max() - Q[s, a])

    return _q_loop(q_table, state, action, reward, next_state, terminated, alpha, gamma, step)


def q_ignores_alpha(
    q_table: Tensor,
    state: Tensor,
    action: Tensor,
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    alpha: float,
    gamma: float,
) -> Tensor:
    def step(Q: Tensor, s: int, a: int, r: float, s2: int, d: bool) -> None:
        Q[s, a] = r + gamma * (1 - d) * Q[s2].max()

    return _q_loop(q_table, state, action, reward, next_state, terminated, alpha, gamma, step)


def q_in_place(
    q_table: Tensor,
    state: Tensor,
    action: Tensor,
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    alpha: float,
    gamma: float,
) -> Tensor:
    Q = q_table  # no copy: the caller's table is overwritten
    for s, a, r, s2, d in zip(
        state.reshape(-1).tolist(),
        action.reshape(-1).tolist(),
        reward.reshape(-1).tolist(),
        next_state.reshape(-1).tolist(),
        terminated.reshape(-1).tolist(),
        strict=True,
    ):
        Q[s, a] += alpha * (r + gamma * (1 - d) * Q[s2].max() - Q[s, a])
    return Q


def q_vectorised_accumulate(
    q_table: Tensor,
    state: Tensor,
    action: Tensor,
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    alpha: float,
    gamma: float,
) -> Tensor:
    s, a = state.reshape(-1), action.reshape(-1)
    r, s2, d = reward.reshape(-1), next_state.reshape(-1), terminated.reshape(-1)
    td = r + gamma * (~d) * q_table[s2].max(dim=1).values - q_table[s, a]
    return q_table.clone().index_put_((s, a), alpha * td, accumulate=True)


def q_numpy_inverted_mask(
    q_table: Array,
    state: Any,
    action: Any,
    reward: Any,
    next_state: Any,
    terminated: Any,
    *,
    alpha: float,
    gamma: float,
) -> Array:
    Q = np.array(q_table, dtype=np.float64)
    for s, a, r, s2, d in zip(
        np.ravel(state), np.ravel(action), np.ravel(reward), np.ravel(next_state),
        np.ravel(terminated), strict=True,
    ):  # fmt: skip
        Q[s, a] += alpha * (r + gamma * d * Q[s2].max() - Q[s, a])
    return Q


def q_numpy_fancy_index(
    q_table: Array,
    state: Any,
    action: Any,
    reward: Any,
    next_state: Any,
    terminated: Any,
    *,
    alpha: float,
    gamma: float,
) -> Array:
    Q = np.array(q_table, dtype=np.float64)
    s, a, s2 = np.ravel(state), np.ravel(action), np.ravel(next_state)
    r, d = np.ravel(reward), np.ravel(terminated)
    Q[s, a] = Q[s, a] + alpha * (r + gamma * (1 - d) * Q[s2].max(axis=1) - Q[s, a])
    return Q


# --- DQN targets --------------------------------------------------------------------------------


def dqn_no_terminal(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        return reward + gamma * next_q_values.max(dim=1).values


def dqn_argmax_as_max(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        return reward + gamma * (1 - terminated.float()) * next_q_values.argmax(dim=1)


def dqn_mask_added(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        return reward + gamma * (1 - terminated.float()) + next_q_values.max(dim=1).values


def dqn_inverted_mask(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        return reward + gamma * terminated.float() * next_q_values.max(dim=1).values


def dqn_max_batch_axis(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        return reward + gamma * (1 - terminated.float()) * next_q_values.max(dim=0).values


def dqn_min(reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float) -> Tensor:
    with torch.no_grad():
        return reward + gamma * (1 - terminated.float()) * next_q_values.min(dim=1).values


def dqn_mean(reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float) -> Tensor:
    with torch.no_grad():
        return reward + gamma * (1 - terminated.float()) * next_q_values.mean(dim=1)


def dqn_discounted_reward(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        return gamma * (reward + (1 - terminated.float()) * next_q_values.max(dim=1).values)


def dqn_keepdim(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        best = next_q_values.max(dim=1, keepdim=True).values  # [B, 1]
        return reward + gamma * (1 - terminated.float()) * best


def dqn_with_gradient(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    return reward + gamma * (1 - terminated.float()) * next_q_values.max(dim=1).values


def dqn_squeeze(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        best = next_q_values.max(dim=1, keepdim=True).values
        y = reward[:, None] + gamma * (1 - terminated.float()[:, None]) * best
        return y.squeeze()


def dqn_numpy_ignores_gamma(
    reward: Array, next_q_values: Array, terminated: Array, *, gamma: float
) -> Array:
    return np.asarray(reward + (1 - terminated) * next_q_values.max(axis=1), dtype=np.float64)


def double_selects_with_target(
    reward: Tensor,
    next_q_online: Tensor,
    next_q_target: Tensor,
    terminated: Tensor,
    *,
    gamma: float,
) -> Tensor:
    with torch.no_grad():
        chosen = next_q_target.argmax(dim=1, keepdim=True)
        return reward + gamma * (~terminated) * next_q_target.gather(1, chosen).squeeze(1)


def double_evaluates_with_online(
    reward: Tensor,
    next_q_online: Tensor,
    next_q_target: Tensor,
    terminated: Tensor,
    *,
    gamma: float,
) -> Tensor:
    with torch.no_grad():
        chosen = next_q_online.argmax(dim=1, keepdim=True)
        return reward + gamma * (~terminated) * next_q_online.gather(1, chosen).squeeze(1)


def double_swapped(
    reward: Tensor,
    next_q_online: Tensor,
    next_q_target: Tensor,
    terminated: Tensor,
    *,
    gamma: float,
) -> Tensor:
    with torch.no_grad():
        chosen = next_q_target.argmax(dim=1, keepdim=True)
        return reward + gamma * (~terminated) * next_q_online.gather(1, chosen).squeeze(1)


def double_numpy_no_terminal(
    reward: Array,
    next_q_online: Array,
    next_q_target: Array,
    terminated: Array,
    *,
    gamma: float,
) -> Array:
    chosen = next_q_online.argmax(axis=1)
    value = next_q_target[np.arange(len(chosen)), chosen]
    return np.asarray(reward + gamma * value, dtype=np.float64)


# --- losses -------------------------------------------------------------------------------------


def _taken(q_values: Tensor, action: Tensor) -> Tensor:
    return q_values.gather(1, action.long().unsqueeze(1)).squeeze(1)


def dqn_loss_sum(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    return ((_taken(q_values, action) - target.detach()) ** 2).sum()


def dqn_loss_half(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    return 0.5 * F.mse_loss(_taken(q_values, action), target.detach())


def dqn_loss_unsqueezed(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    q_taken = q_values.gather(1, action.long().unsqueeze(1))  # [B, 1], never squeezed
    return ((q_taken - target.detach()) ** 2).mean()


def dqn_loss_no_detach(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    return ((_taken(q_values, action) - target) ** 2).mean()


def dqn_loss_all_actions(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    return ((q_values - target.detach()[:, None]) ** 2).mean()


def dqn_loss_max_instead_of_taken(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    return F.mse_loss(q_values.max(dim=1).values, target.detach())


def dqn_loss_huber(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    return F.smooth_l1_loss(_taken(q_values, action), target.detach())


def dqn_loss_numpy_as_printed(q_values: Array, action: NDArray[np.int64], target: Array) -> float:
    q_taken = q_values[np.arange(len(action)), action]
    return float(np.mean(q_taken - target**2))  # the handout's parenthesis, taken literally


def huber_sum(q_values: Tensor, action: Tensor, target: Tensor, *, delta: float = 1.0) -> Tensor:
    return F.huber_loss(_taken(q_values, action), target.detach(), delta=delta, reduction="sum")


def huber_smooth_l1_beta(
    q_values: Tensor, action: Tensor, target: Tensor, *, delta: float = 1.0
) -> Tensor:
    return F.smooth_l1_loss(_taken(q_values, action), target.detach(), beta=delta)


def huber_no_detach(
    q_values: Tensor, action: Tensor, target: Tensor, *, delta: float = 1.0
) -> Tensor:
    return F.huber_loss(_taken(q_values, action), target, delta=delta)


def huber_default_delta(
    q_values: Tensor, action: Tensor, target: Tensor, *, delta: float = 1.0
) -> Tensor:
    return F.smooth_l1_loss(_taken(q_values, action), target.detach())


def huber_numpy_squared(
    q_values: Array, action: NDArray[np.int64], target: Array, *, delta: float
) -> float:
    return float(np.mean((q_values[np.arange(len(action)), action] - target) ** 2))


def clip_per_tensor(gradients: Sequence[Tensor], *, max_norm: float) -> None:
    for g in gradients:
        torch.nn.utils.clip_grad_norm_([_with_grad(g)], max_norm)


def _with_grad(g: Tensor) -> Tensor:
    holder = torch.zeros_like(g, requires_grad=True)
    holder.grad = g
    return holder


def clip_by_value(gradients: Sequence[Tensor], *, max_norm: float) -> None:
    torch.nn.utils.clip_grad_value_([_with_grad(g) for g in gradients], max_norm)


def clip_always_rescales(gradients: Sequence[Tensor], *, max_norm: float) -> None:
    total = torch.sqrt(sum((g**2).sum() for g in gradients))  # type: ignore[arg-type]
    for g in gradients:
        g.mul_(max_norm / (total + 1e-6))


def clip_numpy_without_sqrt(gradients: list[Array], *, max_norm: float) -> list[Array]:
    squared = sum(float(np.sum(g**2)) for g in gradients)
    return [g * min(1.0, max_norm / (squared + 1e-6)) for g in gradients]


def _td3(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    noise: Tensor,
    target_actor: ActorFn,
    target_critics: Sequence[CriticFn],
    gamma: float,
    noise_clip: float,
    *,
    clip_noise: bool = True,
    reduce: str = "min",
) -> Tensor:
    with torch.no_grad():
        eps = noise.clamp(-noise_clip, noise_clip) if clip_noise else noise
        action = (target_actor(next_state) + eps).clamp(-1.0, 1.0)
        q = torch.stack([critic(next_state, action).reshape(-1) for critic in target_critics])
        best = q.min(dim=0).values if reduce == "min" else q.max(dim=0).values
        return reward + gamma * (~terminated) * best


def td3_max(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    noise: Tensor,
    *,
    target_actor: ActorFn,
    target_critics: Sequence[CriticFn],
    gamma: float,
    noise_clip: float,
) -> Tensor:
    args = (reward, next_state, terminated, noise, target_actor, target_critics, gamma, noise_clip)
    return _td3(*args, reduce="max")


def td3_unclipped_noise(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    noise: Tensor,
    *,
    target_actor: ActorFn,
    target_critics: Sequence[CriticFn],
    gamma: float,
    noise_clip: float,
) -> Tensor:
    args = (reward, next_state, terminated, noise, target_actor, target_critics, gamma, noise_clip)
    return _td3(*args, clip_noise=False)


def td3_numpy_no_smoothing(
    reward: Array,
    next_state: Array,
    terminated: Array,
    noise: Array,
    *,
    target_actor: Callable[[Array], Array],
    target_critics: Sequence[Callable[[Array, Array], Array]],
    gamma: float,
    noise_clip: float,
) -> Array:
    action = target_actor(next_state)
    q = np.min([np.reshape(critic(next_state, action), -1) for critic in target_critics], axis=0)
    return np.asarray(reward + gamma * (1 - terminated) * q, dtype=np.float64)


def critic_loss_sum(q_values: Tensor, target: Tensor) -> Tensor:
    return ((q_values - target.detach()) ** 2).sum()


def critic_loss_half(q_values: Tensor, target: Tensor) -> Tensor:
    return 0.5 * ((q_values - target.detach()) ** 2).mean()


def critic_loss_column(q_values: Tensor, target: Tensor) -> Tensor:
    q = q_values.view(-1, 1)  # the critic's [B, 1] layout
    return ((q - target.detach()) ** 2).mean()


def critic_loss_mse_no_detach(q_values: Tensor, target: Tensor) -> Tensor:
    return F.mse_loss(q_values, target)


def critic_loss_numpy_as_printed(q_values: Array, target: Array) -> float:
    return float(np.mean(q_values - target**2))


# --- DDPG ---------------------------------------------------------------------------------------


def _q(critic: CriticFn, states: Tensor, actions: Tensor) -> Tensor:
    return critic(states, actions).reshape(-1)


def ddpg_no_terminal(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    target_actor: ActorFn,
    target_critic: CriticFn,
    gamma: float,
) -> Tensor:
    with torch.no_grad():
        return reward + gamma * _q(target_critic, next_state, target_actor(next_state))


def ddpg_swapped_critic_arguments(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    target_actor: ActorFn,
    target_critic: CriticFn,
    gamma: float,
) -> Tensor:
    with torch.no_grad():
        q_next = _q(target_critic, target_actor(next_state), next_state)
        return reward + gamma * (~terminated) * q_next


def ddpg_noisy_target_action(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    target_actor: ActorFn,
    target_critic: CriticFn,
    gamma: float,
) -> Tensor:
    with torch.no_grad():
        action = target_actor(next_state)
        noise = torch.randn(action.shape, generator=torch.Generator().manual_seed(0))
        action = (action + 0.2 * noise.to(action.dtype)).clamp(-1, 1)  # TD3's smoothing, not DDPG
        return reward + gamma * (~terminated) * _q(target_critic, next_state, action)


def ddpg_column_critic(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    target_actor: ActorFn,
    target_critic: CriticFn,
    gamma: float,
) -> Tensor:
    with torch.no_grad():
        q_next = target_critic(next_state, target_actor(next_state))  # [B, 1] for most critics
        return reward + gamma * (1 - terminated.float()) * q_next


def ddpg_with_gradient(
    reward: Tensor,
    next_state: Tensor,
    terminated: Tensor,
    *,
    target_actor: ActorFn,
    target_critic: CriticFn,
    gamma: float,
) -> Tensor:
    q_next = _q(target_critic, next_state, target_actor(next_state))
    return reward + gamma * (1 - terminated.float()) * q_next


def ddpg_numpy_discounted_reward(
    reward: Array,
    next_state: Array,
    terminated: Array,
    *,
    target_actor: Callable[[Array], Array],
    target_critic: Callable[[Array, Array], Array],
    gamma: float,
) -> Array:
    q_next = np.asarray(target_critic(next_state, target_actor(next_state))).reshape(-1)
    return np.asarray(gamma * (reward + (1 - terminated) * q_next), dtype=np.float64)


def actor_loss_sign(states: Tensor, *, actor: ActorFn, critic: CriticFn) -> Tensor:
    return _q(critic, states, actor(states)).mean()


def actor_loss_detached(states: Tensor, *, actor: ActorFn, critic: CriticFn) -> Tensor:
    return -_q(critic, states, actor(states).detach()).mean()


def actor_loss_sum(states: Tensor, *, actor: ActorFn, critic: CriticFn) -> Tensor:
    return -_q(critic, states, actor(states)).sum()


def dpg_loss_gradient(states: Tensor, *, actor: torch.nn.Module, critic: CriticFn) -> list[Tensor]:
    loss = -_q(critic, states, actor(states)).mean()
    return list(torch.autograd.grad(loss, list(actor.parameters())))  # the descent direction


def dpg_backward(states: Tensor, *, actor: torch.nn.Module, critic: CriticFn) -> list[Tensor]:
    loss = -_q(critic, states, actor(states)).mean()
    loss.backward()  # fills the critic's .grad as well
    return [
        -p.grad.clone() if p.grad is not None else torch.zeros_like(p) for p in actor.parameters()
    ]


def dpg_sum(states: Tensor, *, actor: torch.nn.Module, critic: CriticFn) -> list[Tensor]:
    objective = _q(critic, states, actor(states)).sum()
    return list(torch.autograd.grad(objective, list(actor.parameters())))


# --- target updates -----------------------------------------------------------------------------


def soft_tau_swapped(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> None:
    with torch.no_grad():
        for t, o in zip(target, online, strict=True):
            t.copy_((1 - tau) * o + tau * t)


def soft_mixes_target_with_itself(
    target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float
) -> None:
    for t, o in zip(target, target, strict=True):  # the shipped bug: target zipped with itself
        t.data.copy_(tau * o.data + (1 - tau) * t.data)


class _Polyak:
    tau = 0.005


def soft_tau_from_attribute(
    target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float
) -> None:
    with torch.no_grad():
        for t, o in zip(target, online, strict=True):
            t.lerp_(o, _Polyak.tau)


def soft_updates_online(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> None:
    with torch.no_grad():
        for t, o in zip(target, online, strict=True):
            o.copy_(tau * o + (1 - tau) * t)


def soft_rebinds(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> list[Tensor]:
    new = []
    for t, o in zip(target, online, strict=True):
        t = tau * o + (1 - tau) * t  # rebinding the loop name is the bug
        new.append(t)
    return new


def soft_returns_early(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> None:
    with torch.no_grad():
        for t, o in zip(target, online, strict=True):
            t.mul_(1 - tau).add_(tau * o)
            return


def soft_numpy_ignores_tau(
    target: Sequence[Array], online: Sequence[Array], *, tau: float
) -> list[Array]:
    return [np.array(o, dtype=np.float64) for o in online]


def soft_numpy_wrong_order(target: list[Array], online: list[Array], *, tau: float) -> None:
    for t, o in zip(online, target, strict=True):  # the two lists swapped
        t *= 1 - tau
        t += tau * o


def hard_updates_online(target: Sequence[Tensor], online: Sequence[Tensor]) -> None:
    with torch.no_grad():
        for t, o in zip(target, online, strict=True):
            o.copy_(t)


def hard_replaces_entries(target: list[Tensor], online: Sequence[Tensor]) -> None:
    target[:] = [o.clone() for o in online]


# --- exploration --------------------------------------------------------------------------------


def eps_inverted(q_values: Tensor, *, epsilon: float, rng: torch.Generator | None) -> Tensor:
    B, A = q_values.shape
    explore = torch.rand(B, generator=rng) > epsilon
    return torch.where(explore, torch.randint(A, (B,), generator=rng), q_values.argmax(dim=1))


def eps_argmin(q_values: Tensor, *, epsilon: float, rng: torch.Generator | None) -> Tensor:
    B, A = q_values.shape
    explore = torch.rand(B, generator=rng) < epsilon
    return torch.where(explore, torch.randint(A, (B,), generator=rng), q_values.argmin(dim=1))


def eps_excludes_greedy(q_values: Tensor, *, epsilon: float, rng: torch.Generator | None) -> Tensor:
    B, A = q_values.shape
    greedy = q_values.argmax(dim=1)
    explore = torch.rand(B, generator=rng) < epsilon
    if A == 1:
        return greedy
    other = (greedy + 1 + torch.randint(A - 1, (B,), generator=rng)) % A
    return torch.where(explore, other, greedy)


def eps_numpy_never_explores(
    q_values: Array, *, epsilon: float, rng: np.random.Generator
) -> NDArray[np.int64]:
    return np.asarray(np.argmax(q_values, axis=1), dtype=np.int64)


def schedule_no_clip(start: float, end: float, duration: int, step: int) -> float:
    return start + (end - start) * step / duration


def schedule_integer_division(start: float, end: float, duration: int, step: int) -> float:
    return start + (end - start) * min(step // duration, 1)


def schedule_one_step_ahead(start: float, end: float, duration: int, step: int) -> float:
    step += 1  # the counter was incremented before the schedule was read
    return start + (end - start) * min(step / duration, 1.0)


def schedule_numpy_swapped(start: float, end: float, duration: int, step: int) -> float:
    return end + (start - end) * min(step / duration, 1.0)


CATALOGUE: tuple[Bug, ...] = (
    Bug("q_learning_update", "no_terminal_mask", q_no_terminal),
    Bug("q_learning_update", "ignored_alpha", q_ignores_alpha),
    Bug("q_learning_update", "modifies_input", q_in_place),
    Bug("q_learning_update", "simultaneous_update", q_vectorised_accumulate),
    Bug("q_learning_update", "inverted_terminal_mask", q_numpy_inverted_mask, "numpy"),
    Bug("q_learning_update", "simultaneous_update", q_numpy_fancy_index, "numpy"),
    Bug("dqn_td_target", "no_terminal_mask", dqn_no_terminal),
    Bug("dqn_td_target", "inverted_terminal_mask", dqn_inverted_mask),
    Bug("dqn_td_target", "max_wrong_axis", dqn_max_batch_axis),
    Bug("dqn_td_target", "min_instead_of_max", dqn_min),
    Bug("dqn_td_target", "argmax_as_max", dqn_argmax_as_max),
    Bug("dqn_td_target", "mask_added_not_multiplied", dqn_mask_added),
    Bug("dqn_td_target", "mean_instead_of_max", dqn_mean),
    Bug("dqn_td_target", "discounted_reward", dqn_discounted_reward),
    Bug("dqn_td_target", "broadcast", dqn_keepdim),
    Bug("dqn_td_target", "target_with_gradient", dqn_with_gradient, hazards="fail"),
    Bug("dqn_td_target", "batch_of_one", dqn_squeeze),
    Bug("dqn_td_target", "ignored_gamma", dqn_numpy_ignores_gamma, "numpy"),
    Bug("double_dqn_td_target", "selects_with_target_network", double_selects_with_target),
    Bug("double_dqn_td_target", "evaluates_with_online_network", double_evaluates_with_online),
    Bug("double_dqn_td_target", "networks_swapped", double_swapped),
    Bug("double_dqn_td_target", "no_terminal_mask", double_numpy_no_terminal, "numpy"),
    Bug("dqn_loss", "sum_instead_of_mean", dqn_loss_sum),
    Bug("dqn_loss", "half_scaled", dqn_loss_half),
    Bug("dqn_loss", "broadcast", dqn_loss_unsqueezed),
    Bug("dqn_loss", "gradient_into_target", dqn_loss_no_detach, hazards="fail"),
    Bug("dqn_loss", "all_actions", dqn_loss_all_actions),
    Bug("dqn_loss", "max_instead_of_taken", dqn_loss_max_instead_of_taken),
    Bug("dqn_loss", "huber_loss", dqn_loss_huber),
    Bug("dqn_loss", "misplaced_square", dqn_loss_numpy_as_printed, "numpy"),
    Bug("huber_td_loss", "sum_instead_of_mean", huber_sum),
    Bug("huber_td_loss", "smooth_l1_with_beta", huber_smooth_l1_beta),
    Bug("huber_td_loss", "gradient_into_target", huber_no_detach, hazards="fail"),
    Bug("huber_td_loss", "ignored_delta", huber_default_delta),
    Bug("huber_td_loss", "squared_error", huber_numpy_squared, "numpy"),
    Bug("clip_grad_norm", "per_tensor_norm", clip_per_tensor),
    Bug("clip_grad_norm", "clip_by_value", clip_by_value),
    Bug("clip_grad_norm", "scales_up", clip_always_rescales),
    Bug("clip_grad_norm", "squared_norm", clip_numpy_without_sqrt, "numpy"),
    Bug("td3_critic_target", "max_over_critics", td3_max),
    Bug("td3_critic_target", "noise_not_clipped", td3_unclipped_noise),
    Bug("td3_critic_target", "no_target_smoothing", td3_numpy_no_smoothing, "numpy"),
    Bug("critic_loss", "sum_instead_of_mean", critic_loss_sum),
    Bug("critic_loss", "half_scaled", critic_loss_half),
    Bug("critic_loss", "broadcast", critic_loss_column),
    Bug("critic_loss", "gradient_into_target", critic_loss_mse_no_detach, hazards="fail"),
    Bug("critic_loss", "misplaced_square", critic_loss_numpy_as_printed, "numpy"),
    Bug("ddpg_critic_target", "no_terminal_mask", ddpg_no_terminal),
    Bug(
        "ddpg_critic_target",
        "critic_arguments_swapped",
        ddpg_swapped_critic_arguments,
        also=("wrong_action",),
    ),
    Bug("ddpg_critic_target", "wrong_action", ddpg_noisy_target_action),
    Bug("ddpg_critic_target", "broadcast", ddpg_column_critic),
    Bug("ddpg_critic_target", "target_with_gradient", ddpg_with_gradient, hazards="fail"),
    Bug("ddpg_critic_target", "discounted_reward", ddpg_numpy_discounted_reward, "numpy"),
    Bug("actor_loss", "sign_flipped", actor_loss_sign),
    Bug("actor_loss", "no_gradient", actor_loss_detached),
    Bug("actor_loss", "sum_instead_of_mean", actor_loss_sum),
    Bug("deterministic_policy_gradient", "sign_flipped", dpg_loss_gradient),
    Bug("deterministic_policy_gradient", "grad_written", dpg_backward),
    Bug("deterministic_policy_gradient", "sum_instead_of_mean", dpg_sum),
    Bug("soft_update", "tau_swapped", soft_tau_swapped),
    Bug("soft_update", "updates_online", soft_updates_online),
    Bug("soft_update", "updates_online", soft_numpy_wrong_order, "numpy"),
    Bug("soft_update", "target_not_updated", soft_rebinds),
    Bug("soft_update", "partial_update", soft_returns_early),
    Bug("soft_update", "target_mixed_with_itself", soft_mixes_target_with_itself),
    Bug("soft_update", "tau_not_the_argument", soft_tau_from_attribute),
    Bug("soft_update", "ignored_tau", soft_numpy_ignores_tau, "numpy"),
    Bug("hard_update", "updates_online", hard_updates_online),
    Bug("hard_update", "target_not_updated", hard_replaces_entries),
    Bug("epsilon_greedy", "inverted_epsilon", eps_inverted),
    Bug("epsilon_greedy", "argmin", eps_argmin),
    Bug("epsilon_greedy", "excludes_greedy_when_exploring", eps_excludes_greedy),
    Bug("epsilon_greedy", "ignored_epsilon", eps_numpy_never_explores, "numpy"),
    Bug("linear_schedule", "no_clip", schedule_no_clip),
    Bug("linear_schedule", "integer_division", schedule_integer_division),
    Bug("linear_schedule", "off_by_one_step", schedule_one_step_ahead),
    Bug("linear_schedule", "start_end_swapped", schedule_numpy_swapped, "numpy"),
)
