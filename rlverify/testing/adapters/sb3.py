"""Stable-Baselines3 (tested with 2.9.2): ``polyak_update``, and the real ``DQN``, ``TD3``/``DDPG``
and ``SAC`` ``train`` steps (a ``TD3`` as a ``"td3"`` step, or as a ``"ddpg"`` one to show how it
deviates from DDPG).

The step adapters drive the library's own ``train(gradient_steps=1)`` on a model you built (any env
with the right spaces): for each call they put the kit's networks and optimisers into the model,
set its ``gamma`` (and ``tau``), give it a constant learning-rate schedule at the kit optimiser's
rate (``train`` rewrites every optimiser's learning rate from the schedule), and replace its replay
buffer by one that returns the kit's batch as a ``ReplayBufferSamples``. SB3's conventions are
declared, not adapted away: ``[B, 1]`` float columns, Huber loss and gradient clipping for DQN;
for SAC its ``0.5 · Σ_k MSE(Q_k, y)`` critic loss (``Conventions(critic_loss_scale=0.5)``) and its
``log(1 − tanh² u + 1e-6)`` in the log-density (``log_det_epsilon``, read from its
``SquashedDiagGaussianDistribution``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from rlverify.testing.adapters import StepAdapter
from rlverify.testing.update import Batch, Conventions, StepContext

__all__ = ["COLUMNS", "ddpg", "dqn", "hard_update", "sac", "soft_update", "td3"]

COLUMNS = Conventions(columns=True, flags="float")
"""SB3's ``ReplayBufferSamples`` layout: ``[B, 1]`` columns, float dones."""


def _sb3() -> Any:
    try:
        import stable_baselines3
    except ImportError as error:  # pragma: no cover - the conformance session installs it
        raise ImportError(
            "rlverify.testing.adapters.sb3 needs stable-baselines3 (pip install stable-baselines3)"
        ) from error
    return stable_baselines3


def soft_update(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> None:
    """``soft_update`` for :func:`~rlverify.testing.check_equation`: SB3's ``polyak_update`` takes
    the online parameters first."""
    from stable_baselines3.common.utils import polyak_update

    polyak_update(online, target, tau)


def hard_update(target: Sequence[Tensor], online: Sequence[Tensor]) -> None:
    """``hard_update``: ``polyak_update`` with τ = 1 ("tau=1 corresponds to copying")."""
    from stable_baselines3.common.utils import polyak_update

    polyak_update(online, target, 1.0)


class _OneBatch:
    """A replay buffer whose ``sample`` returns the kit's batch."""

    def __init__(self, batch: Batch) -> None:
        from stable_baselines3.common.type_aliases import ReplayBufferSamples

        self.samples = ReplayBufferSamples(
            observations=batch.observations,
            actions=batch.actions,
            next_observations=batch.next_observations,
            dones=batch.terminated,
            rewards=batch.rewards,
        )

    def sample(self, batch_size: int, env: Any = None) -> Any:  # noqa: ARG002 (SB3 signature)
        return self.samples


def _prepare(model: Any, batch: Batch, lr: float) -> None:
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    model.lr_schedule = lambda _progress: lr
    model.replay_buffer = _OneBatch(batch)


def dqn(model: Any) -> StepAdapter:
    """The ``train`` step of a ``stable_baselines3.DQN`` model, as a ``"dqn"`` step: Huber loss and
    the model's ``max_grad_norm`` declared, batches in :data:`COLUMNS`."""
    sb3 = _sb3()
    if not isinstance(model, sb3.DQN):
        raise TypeError(f"model must be a stable_baselines3.DQN, got {type(model).__name__}")

    def step(
        batch: Batch,
        *,
        q_network: nn.Module,
        target_network: nn.Module,
        optimizer: torch.optim.Optimizer,
        gamma: float,
    ) -> None:
        # train reads the aliases, clips over policy.parameters() and steps policy.optimizer
        model.q_net = model.policy.q_net = _QNetwork(q_network)
        model.q_net_target = model.policy.q_net_target = _QNetwork(target_network)
        model.policy.optimizer = optimizer
        model.gamma = gamma
        _prepare(model, batch, optimizer.param_groups[0]["lr"])
        model.train(gradient_steps=1, batch_size=len(batch))

    return StepAdapter(
        f"stable-baselines3 {sb3.__version__}",
        "dqn",
        step,
        {"loss": "huber", "max_grad_norm": float(model.max_grad_norm), "conventions": COLUMNS},
    )


class _QNetwork(nn.Module):
    """The kit's Q-network as SB3's ``QNetwork`` (which has ``set_training_mode``)."""

    def __init__(self, network: nn.Module) -> None:
        super().__init__()
        self.network = network

    def forward(self, observations: Tensor) -> Tensor:
        out: Tensor = self.network(observations)
        return out

    def set_training_mode(self, mode: bool) -> None:
        self.train(mode)


class _Critic(nn.Module):
    """The kit's critic as SB3's ``ContinuousCritic``: a tuple of one critic's values, and
    ``q1_forward``; its optimiser as ``.optimizer``."""

    def __init__(self, critic: nn.Module, optimizer: torch.optim.Optimizer | None) -> None:
        super().__init__()
        self.critic = critic
        self.optimizer = optimizer

    def forward(self, observations: Tensor, actions: Tensor) -> tuple[Tensor, ...]:
        return (self.critic(observations, actions),)

    def q1_forward(self, observations: Tensor, actions: Tensor) -> Tensor:
        out: Tensor = self.critic(observations, actions)
        return out


class _Actor(nn.Module):
    def __init__(self, actor: nn.Module, optimizer: torch.optim.Optimizer | None) -> None:
        super().__init__()
        self.actor = actor
        self.optimizer = optimizer

    def forward(self, observations: Tensor) -> Tensor:
        out: Tensor = self.actor(observations)
        return out


def ddpg(model: Any) -> StepAdapter:
    """The ``train`` step of a ``stable_baselines3.DDPG`` (or ``TD3``) model, as a ``"ddpg"`` step,
    batches in :data:`COLUMNS`. A TD3 model's target policy smoothing, twin critics and delayed
    actor are deviations by design (:attr:`StepAdapter.deviations`); DDPG is TD3 with one critic,
    no delay and zero-clipped noise."""
    sb3 = _sb3()
    if not isinstance(model, sb3.TD3):
        raise TypeError(
            f"model must be a stable_baselines3.DDPG or TD3, got {type(model).__name__}"
        )
    deviations: list[str] = []
    if model.policy_delay != 1:
        deviations.append(f"the actor and the targets update every {model.policy_delay} steps")
    if model.target_noise_clip > 0:
        deviations.append("target policy smoothing: clipped noise on the target action")
    critics = int(model.policy.critic_kwargs["n_critics"])
    if critics > 1:
        deviations.append(f"{critics} critics, the target from their minimum")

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
        model.actor, model.actor_target = _Actor(actor, actor_optimizer), _Actor(actor_target, None)
        model.critic = _Critic(critic, critic_optimizer)
        model.critic_target = _Critic(critic_target, None)
        model.actor_batch_norm_stats = model.actor_batch_norm_stats_target = []
        model.critic_batch_norm_stats = model.critic_batch_norm_stats_target = []
        model.gamma, model.tau = gamma, tau
        _prepare(model, batch, critic_optimizer.param_groups[0]["lr"])
        model.train(gradient_steps=1, batch_size=len(batch))

    name = type(model).__name__
    return StepAdapter(
        f"stable-baselines3 {sb3.__version__} ({name})",
        "ddpg",
        step,
        {"conventions": COLUMNS},
        tuple(deviations),
    )


class _Critics(nn.Module):
    """The kit's two critics as SB3's ``ContinuousCritic`` with ``n_critics=2``: a tuple of both
    critics' values, ``q1_forward`` on the first, the optimiser as ``.optimizer``; its
    ``parameters()`` are ``critic_1``'s then ``critic_2``'s, so that ``polyak_update`` pairs each
    critic with its target."""

    def __init__(
        self, critics: tuple[nn.Module, nn.Module], optimizer: torch.optim.Optimizer | None
    ) -> None:
        super().__init__()
        self.q_networks = nn.ModuleList(critics)
        self.optimizer = optimizer

    def forward(self, observations: Tensor, actions: Tensor) -> tuple[Tensor, ...]:
        return tuple(q(observations, actions) for q in self.q_networks)

    def q1_forward(self, observations: Tensor, actions: Tensor) -> Tensor:
        out: Tensor = self.q_networks[0](observations, actions)
        return out


def td3(model: Any) -> StepAdapter:
    """The ``train`` step of a ``stable_baselines3.TD3`` model (two critics), as a ``"td3"`` step,
    batches in :data:`COLUMNS`. For each call the adapter sets the model's ``policy_delay``,
    ``target_noise_clip``, ``gamma`` and ``tau`` from the kit's, its update counter to the
    context's ``call − 1`` (``train`` adds one before its ``_n_updates % policy_delay == 0``; SB3
    has no public setter for it), and installs the kit's smoothing noise where ``train`` draws
    its own (``actions.clone().data.normal_(0, target_policy_noise)``)."""
    sb3 = _sb3()
    if not isinstance(model, sb3.TD3) or isinstance(model, sb3.DDPG):
        raise TypeError(f"model must be a stable_baselines3.TD3, got {type(model).__name__}")
    critics = int(model.policy.critic_kwargs["n_critics"])
    if critics != 2:
        raise ValueError(f"a td3 step has two critics; the model has n_critics={critics}")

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
        critic_optimizer: torch.optim.Optimizer,
        gamma: float,
        tau: float,
        noise: Tensor,  # noqa: ARG001 (the contract's; the context carries it)
        noise_clip: float,
        policy_delay: int,
        n_updates: int,  # noqa: ARG001 (the contract's; the context carries it)
        context: StepContext,
    ) -> None:
        model.actor, model.actor_target = _Actor(actor, actor_optimizer), _Actor(actor_target, None)
        model.critic = _Critics((critic_1, critic_2), critic_optimizer)
        model.critic_target = _Critics((critic_1_target, critic_2_target), None)
        model.actor_batch_norm_stats = model.actor_batch_norm_stats_target = []
        model.critic_batch_norm_stats = model.critic_batch_norm_stats_target = []
        model.gamma, model.tau = gamma, tau
        model.target_noise_clip, model.policy_delay = noise_clip, policy_delay
        model._n_updates = context.call - 1
        _prepare(model, batch, critic_optimizer.param_groups[0]["lr"])
        assert context.noise is not None
        with context.noise.install():
            model.train(gradient_steps=1, batch_size=len(batch))

    return StepAdapter(
        f"stable-baselines3 {sb3.__version__} (TD3)", "td3", step, {"conventions": COLUMNS}
    )


class _GaussianActor(nn.Module):
    """The kit's actor as SB3's SAC ``Actor``: ``action_log_prob(obs)`` runs SB3's own
    ``SquashedDiagGaussianDistribution`` on the kit actor's ``(mean, log_std)`` (the kit's actor
    bounds its own log σ, as SB3's clamps it to [−20, 2]); its optimiser as ``.optimizer``."""

    def __init__(
        self, actor: nn.Module, optimizer: torch.optim.Optimizer, distribution: Any
    ) -> None:
        super().__init__()
        self.actor = actor
        self.optimizer = optimizer
        self.action_dist = distribution

    def action_log_prob(self, observations: Tensor) -> tuple[Tensor, Tensor]:
        mean, log_std = self.actor(observations)
        actions, log_prob = self.action_dist.log_prob_from_params(mean, log_std)
        return actions, log_prob

    def reset_noise(self, batch_size: int = 1) -> None:  # pragma: no cover - use_sde only
        raise NotImplementedError("the adapter does not cover gSDE (use_sde=True)")


def sac(model: Any) -> StepAdapter:
    """The ``train`` step of a ``stable_baselines3.SAC`` model (two critics), as a ``"sac"`` step,
    batches in :data:`COLUMNS`: with ``ent_coef="auto"`` (the default) in the automatic-temperature
    form, with a number (``ent_coef=0.2``) in the fixed form (``alpha``). For each call the
    adapter puts the kit's networks, optimisers, ``log_alpha`` (or α) and target entropy into the
    model, sets its ``gamma`` and ``tau``, and installs the kit's noise for its two ``rsample``
    draws (``noise`` at the observations, first; ``next_noise`` at the next observations). Its critic
    loss ``0.5 · Σ_k MSE`` and its ``+ ε`` in the log-determinant are declared."""
    sb3 = _sb3()
    if not isinstance(model, sb3.SAC):
        raise TypeError(f"model must be a stable_baselines3.SAC, got {type(model).__name__}")
    critics = int(model.policy.critic_kwargs["n_critics"])
    if critics != 2:
        raise ValueError(f"a sac step has two critics; the model has n_critics={critics}")
    if model.use_sde:
        raise ValueError("the adapter does not cover gSDE: build the model with use_sde=False")
    from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution

    epsilon = float(model.actor.action_dist.epsilon)
    fixed = model.ent_coef_optimizer is None

    def run(
        batch: Batch,
        actor: nn.Module,
        pairs: tuple[tuple[nn.Module, nn.Module], tuple[nn.Module, nn.Module]],
        actor_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        gamma: float,
        tau: float,
        context: StepContext,
    ) -> None:
        assert context.action_shape is not None
        assert context.noise is not None
        distribution = SquashedDiagGaussianDistribution(context.action_shape[0], epsilon=epsilon)
        model.actor = _GaussianActor(actor, actor_optimizer, distribution)
        model.critic = _Critics((pairs[0][0], pairs[1][0]), critic_optimizer)
        model.critic_target = _Critics((pairs[0][1], pairs[1][1]), None)
        model.batch_norm_stats = model.batch_norm_stats_target = []
        model.gamma, model.tau, model.target_update_interval = gamma, tau, 1
        _prepare(model, batch, critic_optimizer.param_groups[0]["lr"])
        with context.noise.install("noise", "next_noise"):
            model.train(gradient_steps=1, batch_size=len(batch))

    def automatic(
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
        model.log_ent_coef, model.ent_coef_optimizer = log_alpha, alpha_optimizer
        model.target_entropy = float(target_entropy)
        pairs = ((critic_1, critic_1_target), (critic_2, critic_2_target))
        run(batch, actor, pairs, actor_optimizer, critic_optimizer, gamma, tau, context)

    def fixed_alpha(
        batch: Batch,
        *,
        actor: nn.Module,
        critic_1: nn.Module,
        critic_2: nn.Module,
        critic_1_target: nn.Module,
        critic_2_target: nn.Module,
        actor_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        gamma: float,
        tau: float,
        noise: Tensor,  # noqa: ARG001 (the contract's; the context carries it)
        next_noise: Tensor,  # noqa: ARG001 (the contract's; the context carries it)
        alpha: float,
        context: StepContext,
    ) -> None:
        model.ent_coef_tensor = torch.tensor(float(alpha))
        pairs = ((critic_1, critic_1_target), (critic_2, critic_2_target))
        run(batch, actor, pairs, actor_optimizer, critic_optimizer, gamma, tau, context)

    layout = Conventions(columns=True, flags="float", critic_loss_scale=0.5)
    return StepAdapter(
        f"stable-baselines3 {sb3.__version__} (SAC)",
        "sac",
        fixed_alpha if fixed else automatic,
        {"conventions": layout, "log_det_epsilon": epsilon},
    )
