"""Tianshou (tested with 2.1.0): ``polyak_parameter_update`` for ``check_equation``, and one update
of its real ``DQN``, ``TD3`` and ``SAC`` algorithms for ``check_update``.

Tianshou's target updates take *modules*, target first; the adapter gives it modules whose
parameters share the kit's tensors. Its DQN keeps its own copy of the target network (a "lagged
network") and its own optimiser wrapper; for each call the step adapter builds the algorithm around
the kit's Q-network with an optimiser factory that returns the kit's optimiser, loads the kit's
target weights into the lagged copy, puts the kit's batch into a Tianshou ``ReplayBuffer`` and runs
``algorithm.update(buffer, sample_size=0)`` (the whole buffer) within a training step. Two of
Tianshou's conventions are declared in the adapter: Double DQN is its default (``is_double``), and
its first update copies the online network into the target (``_iter % target_update_freq == 0`` at
``_iter = 0``); the adapter starts the counter at 1 so that a gradient step leaves the target alone,
as the step contract says (the copy is the loop's job).

Its ``TD3`` has one optimiser per critic (``critic_optim``, ``critic2_optim``): the adapter is a
``"td3"`` step in the kit's two-optimiser form (``critic_1_optimizer``, ``critic_2_optimizer``). It
builds the algorithm the same way around the kit's actor and critics, loads the kit's three targets
into its lagged copies (and writes them back after the update), sets its actor-update counter
``_cnt`` to what Tianshou's own TD3 holds after the ``call − 1`` updates before this one (it
counts from 0 and increments after its ``_cnt % update_actor_freq == 0`` check, so the actor steps
on calls 1, 1 + policy_delay, ...: the kit names that ``policy_delay_miscounted``, as shipped), and
installs the kit's smoothing noise where it draws ``torch.randn`` (``policy_noise = 1``); the
policies' action spaces are the step context's.

Its ``SAC`` (with ``AutoAlpha``) also steps each critic with its own optimiser, one after the
other, each on its own MSE; the kit's SAC step has one ``critic_optimizer`` over both, so the
adapter hands Tianshou two stand-in optimisers: the first clears and keeps ``critic_1``'s
gradient, the second clears ``critic_2``'s and then steps the kit's ``critic_optimizer`` once on
both (the critics' losses are independent: the same update). Its ``AutoAlpha`` steps the kit's
``log_alpha`` with the kit's ``alpha_optimizer``; its actor is the kit's ``(mean, exp(log_std))``;
its two ``Normal.rsample`` draws get the kit's ``next_noise`` (the target, computed first, in
``_preprocess_batch``) and ``noise``. Its log-density subtracts ``log(1 − tanh² u + ε)`` with ε
float32's machine epsilon (``correct_log_prob_gaussian_tanh``), declared.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from rlverify.testing.adapters import StepAdapter
from rlverify.testing.conventions import tensor_module
from rlverify.testing.update import Batch, StepContext

__all__ = ["dqn", "sac", "soft_update", "td3"]


def _tianshou() -> Any:
    try:
        import tianshou
    except ImportError as error:  # pragma: no cover - the conformance session installs it
        raise ImportError(
            "rlverify.testing.adapters.tianshou needs tianshou (pip install tianshou)"
        ) from error
    return tianshou


def soft_update(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> None:
    """``soft_update`` for :func:`~rlverify.testing.check_equation`:
    ``tianshou.utils.lagged_network.polyak_parameter_update(tgt, src, tau)``, target first."""
    _tianshou()
    from tianshou.utils.lagged_network import polyak_parameter_update

    polyak_parameter_update(tensor_module(target), tensor_module(online), tau)


def _given(optimizer: torch.optim.Optimizer) -> Any:
    """A Tianshou optimiser factory that hands the algorithm the kit's own ``optimizer``."""
    from tianshou.algorithm.optim import OptimizerFactory

    class Given(OptimizerFactory):  # type: ignore[misc]
        def _create_optimizer_for_params(self, params: Any) -> torch.optim.Optimizer:  # noqa: ARG002
            return optimizer

    return Given()


def _buffer(batch: Batch, action: Callable[[Tensor], Any]) -> Any:
    """The kit's batch as a Tianshou ``ReplayBuffer`` holding exactly its transitions, added one at
    a time as a collector adds them; ``action`` turns one row of ``batch.actions`` into Tianshou's
    ``act``."""
    from tianshou.data import Batch as TianshouBatch
    from tianshou.data import ReplayBuffer

    B = len(batch)
    buffer = ReplayBuffer(size=B)
    for i in range(B):
        terminated, truncated = bool(batch.terminated[i]), bool(batch.truncated[i])
        buffer.add(
            TianshouBatch(
                obs=batch.observations[i].numpy(),
                act=action(batch.actions[i]),
                rew=float(batch.rewards[i]),
                terminated=terminated,
                truncated=truncated,
                done=terminated or truncated,
                obs_next=batch.next_observations[i].numpy(),
                info={},
            )
        )
    return buffer


class _Model(nn.Module):
    """The kit's Q-network as a Tianshou model: NumPy observations in, ``(values, state)`` out."""

    def __init__(self, network: nn.Module) -> None:
        super().__init__()
        self.network = network

    def forward(self, obs: Any, state: Any = None, info: Any = None) -> tuple[Tensor, Any]:  # noqa: ARG002
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        out: Tensor = self.network(x)
        return out, state


def dqn(*, is_double: bool = False, huber_loss_delta: float | None = None) -> StepAdapter:
    """One update of ``tianshou.algorithm.DQN`` (with a target network) as a ``"dqn"`` (or, with
    ``is_double``, ``"double_dqn"``) step; ``huber_loss_delta=1.0`` is declared as Huber."""
    tianshou = _tianshou()
    import gymnasium as gym
    from tianshou.algorithm import DQN
    from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy
    from tianshou.utils.torch_utils import policy_within_training_step

    if huber_loss_delta not in (None, 1.0):
        raise ValueError("the kit's Huber loss has δ = 1: give huber_loss_delta=1.0 or None")

    def step(
        batch: Batch,
        *,
        q_network: nn.Module,
        target_network: nn.Module,
        optimizer: torch.optim.Optimizer,
        gamma: float,
        context: StepContext,
    ) -> None:
        assert context.action_count is not None
        policy = DiscreteQLearningPolicy(
            model=_Model(q_network), action_space=gym.spaces.Discrete(context.action_count)
        )
        algorithm = DQN(
            policy=policy,
            optim=_given(optimizer),
            gamma=gamma,
            target_update_freq=2**31,
            is_double=is_double,
            huber_loss_delta=huber_loss_delta,
        )
        algorithm._iter = 1  # see the module docstring: no copy into the target on update 0
        assert algorithm.model_old is not None
        _copy(target_network, algorithm.model_old.module.network)
        buffer = _buffer(batch, int)
        with policy_within_training_step(policy):
            algorithm.update(buffer=buffer, sample_size=0)

    return StepAdapter(
        f"tianshou {tianshou.__version__}",
        "double_dqn" if is_double else "dqn",
        step,
        {"loss": "huber"} if huber_loss_delta is not None else {},
    )


def _as_tensor(x: Any) -> Tensor:
    if isinstance(x, Tensor):
        return x.to(torch.float32)
    return torch.as_tensor(np.asarray(x), dtype=torch.float32)


class _Actor(nn.Module):
    """The kit's actor as a Tianshou actor: ``(actions, state)`` out, bounded by ``max_action``."""

    max_action = 1.0

    def __init__(self, network: nn.Module) -> None:
        super().__init__()
        self.network = network

    def forward(self, obs: Any, state: Any = None, info: Any = None) -> tuple[Tensor, Any]:  # noqa: ARG002
        out: Tensor = self.network(_as_tensor(obs))
        return out, state


class _Critic(nn.Module):
    """The kit's critic as a Tianshou critic: ``critic(obs, act)``, NumPy or torch in."""

    def __init__(self, network: nn.Module) -> None:
        super().__init__()
        self.network = network

    def forward(self, obs: Any, act: Any = None, info: Any = None) -> Tensor:  # noqa: ARG002
        out: Tensor = self.network(_as_tensor(obs), _as_tensor(act))
        return out


def _box(context: StepContext) -> Any:
    """The step's continuous action space as the Gymnasium ``Box`` a Tianshou policy takes."""
    import gymnasium as gym

    low, high, shape = context.action_low, context.action_high, context.action_shape
    assert low is not None
    assert high is not None
    assert shape is not None
    return gym.spaces.Box(low, high, shape, dtype=np.float32)


def _copy(source: nn.Module, destination: nn.Module) -> None:
    with torch.no_grad():
        for d, p in zip(destination.parameters(), source.parameters(), strict=True):
            d.copy_(p)


def td3() -> StepAdapter:
    """One update of ``tianshou.algorithm.TD3`` (two critics, one optimiser each) as a ``"td3"``
    step in the two-optimiser form, with the kit's noise, delay, γ, τ and noise clip."""
    tianshou = _tianshou()
    from tianshou.algorithm import TD3
    from tianshou.algorithm.modelfree.ddpg import ContinuousDeterministicPolicy
    from tianshou.utils.torch_utils import policy_within_training_step

    def step(
        batch: Batch,
        *,
        actor: nn.Module,
        critic_1: nn.Module,
        critic_2: nn.Module,
        actor_target: nn.Module,
        critic_1_target: nn.Module,
        critic_2_target: nn.Module,
        actor_optimizer: torch.optim.Optimizer,
        critic_1_optimizer: torch.optim.Optimizer,
        critic_2_optimizer: torch.optim.Optimizer,
        gamma: float,
        tau: float,
        noise: Tensor,  # noqa: ARG001 (the contract's; the context carries it)
        noise_clip: float,
        policy_delay: int,
        n_updates: int,  # noqa: ARG001 (the contract's; the context carries it)
        context: StepContext,
    ) -> None:
        policy = ContinuousDeterministicPolicy(actor=_Actor(actor), action_space=_box(context))
        algorithm = TD3(
            policy=policy,
            policy_optim=_given(actor_optimizer),
            critic=_Critic(critic_1),
            critic_optim=_given(critic_1_optimizer),
            critic2=_Critic(critic_2),
            critic2_optim=_given(critic_2_optimizer),
            tau=tau,
            gamma=gamma,
            policy_noise=1.0,
            update_actor_freq=policy_delay,
            noise_clip=noise_clip,
        )
        algorithm._cnt = context.call - 1  # its own count after the updates before: see above
        lagged = (
            (algorithm.actor_old.module.network, actor_target),
            (algorithm.critic_old.module.network, critic_1_target),
            (algorithm.critic2_old.module.network, critic_2_target),
        )
        for copy, target in lagged:
            _copy(target, copy)
        buffer = _buffer(batch, Tensor.numpy)
        assert context.noise is not None
        with policy_within_training_step(policy), context.noise.install():
            algorithm.update(buffer=buffer, sample_size=0)
        for copy, target in lagged:
            _copy(copy, target)

    return StepAdapter(f"tianshou {tianshou.__version__}", "td3", step, {})


class _ProbabilisticActor(nn.Module):
    """The kit's actor as a Tianshou probabilistic actor: ``((loc, scale), state)`` with ``scale =
    exp(log_std)``."""

    def __init__(self, network: nn.Module) -> None:
        super().__init__()
        self.network = network

    def forward(
        self,
        obs: Any,
        state: Any = None,
        info: Any = None,  # noqa: ARG002
    ) -> tuple[tuple[Tensor, Tensor], Any]:
        mean, log_std = self.network(_as_tensor(obs))
        return (mean, log_std.exp()), state


class _Share:
    """A stand-in optimiser for one of Tianshou's two critic optimisers: ``zero_grad`` clears its
    critic's gradients, ``step`` keeps them (the first) or steps the kit's one
    ``critic_optimizer`` on both critics (the second)."""

    def __init__(self, critic: nn.Module, then: torch.optim.Optimizer | None) -> None:
        self.critic = critic
        self.then = then

    def zero_grad(self, set_to_none: bool = True) -> None:
        for p in self.critic.parameters():
            p.grad = None if set_to_none else (None if p.grad is None else p.grad.zero_())

    def step(self) -> None:
        if self.then is not None:
            self.then.step()

    def state_dict(self) -> dict[str, Any]:  # pragma: no cover - Tianshou saves, the kit does not
        return {}


def _shared(share: _Share) -> Any:
    from tianshou.algorithm.optim import OptimizerFactory

    class Shared(OptimizerFactory):  # type: ignore[misc]
        def _create_optimizer_for_params(self, params: Any) -> Any:  # noqa: ARG002
            return share

    return Shared()


def sac() -> StepAdapter:
    """One update of ``tianshou.algorithm.SAC`` with ``AutoAlpha`` (two critics) as a ``"sac"``
    step in the automatic-temperature form, with the kit's noises, γ, τ and target entropy; its
    ε in the log-determinant declared (``log_det_epsilon``)."""
    tianshou = _tianshou()
    from tianshou.algorithm import SAC
    from tianshou.algorithm.modelfree.sac import AutoAlpha, SACPolicy
    from tianshou.utils.torch_utils import policy_within_training_step

    epsilon = float(np.finfo(np.float32).eps)

    def step(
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
        noise: Tensor,  # noqa: ARG001 (the contract's; the context carries it)
        next_noise: Tensor,  # noqa: ARG001 (the contract's; the context carries it)
        context: StepContext,
    ) -> None:
        policy = SACPolicy(actor=_ProbabilisticActor(actor), action_space=_box(context))
        alpha = AutoAlpha(float(target_entropy), float(log_alpha), _given(alpha_optimizer))
        alpha._log_alpha = log_alpha  # the kit's parameter, which alpha_optimizer owns
        algorithm = SAC(
            policy=policy,
            policy_optim=_given(actor_optimizer),
            critic=_Critic(critic_1),
            critic_optim=_shared(_Share(critic_1, None)),
            critic2=_Critic(critic_2),
            critic2_optim=_shared(_Share(critic_2, critic_optimizer)),
            tau=tau,
            gamma=gamma,
            alpha=alpha,
        )
        lagged = (
            (algorithm.critic_old.module.network, critic_1_target),
            (algorithm.critic2_old.module.network, critic_2_target),
        )
        for copy, target in lagged:
            _copy(target, copy)
        buffer = _buffer(batch, Tensor.numpy)
        assert context.noise is not None
        with policy_within_training_step(policy), context.noise.install("next_noise", "noise"):
            algorithm.update(buffer=buffer, sample_size=0)
        for copy, target in lagged:
            _copy(copy, target)

    return StepAdapter(
        f"tianshou {tianshou.__version__}", "sac", step, {"log_det_epsilon": epsilon}
    )
