"""TorchRL (tested with 0.15.0): ``SoftUpdate`` for ``check_equation``, and one optimiser step of
its ``DQNLoss``, ``DDPGLoss``, ``TD3Loss`` and ``SACLoss`` for ``check_update``.

TorchRL's losses are modules that hold the online parameters (shared with the network they wrap)
and their own copy of the target parameters, and read a TensorDict batch (``"observation"``,
``"action"``, and ``("next", "reward" | "done" | "terminated" | "observation")`` as ``[B, 1]``
columns). For each call the step adapters build the loss around the kit's online networks, load the
kit's target weights into the loss's target parameters, run the library's loss on the kit's batch
as a TensorDict, step the kit's optimisers, and (DDPG) run ``SoftUpdate`` and write the loss's
target parameters back into the kit's target networks. What the library computes is its own: γ is
set by ``make_value_estimator(ValueEstimators.TD0, gamma=...)``, DQN's actions go in one-hot, and
DDPG follows TorchRL's recipe of one backward through the summed losses (the actor loss reads the
critic through detached parameters, so the actor's gradient is the one at the old critic).

``TD3Loss`` keeps its two critics as one stacked copy of the critic's parameters (``[2, ...]``,
its ``num_qvalue_nets = 2``), not as the kit's two modules: for each call the TD3 adapter loads
the kit's ``critic_1`` and ``critic_2`` into rows 0 and 1 of it (and their targets into the target
rows), runs the library's ``value_loss``, hands the gradient of each row to the kit's critic
parameters and steps the kit's one ``critic_optimizer``, then loads the stepped critics back. The
rest follows TorchRL's own TD3 script: the actor loss (``actor_loss``, on row 0, through detached
critic parameters) after the critic step and ``SoftUpdate``, both only when the context's ``call %
policy_delay == 0`` (the delay is the training loop's in TorchRL); the kit's smoothing noise is
installed where ``value_loss`` draws ``torch.randn_like`` (``policy_noise = 1``).

``SACLoss`` keeps its critics stacked the same way and is loaded and read back the same way; its
actor is a ``ProbabilisticActor`` with TorchRL's ``TanhNormal`` on the kit actor's ``(mean,
exp(log_std))``, and its ``log_alpha`` is the kit's parameter itself. The step is TorchRL's own SAC
script's: one backward through the sum of ``loss_actor``, ``loss_qvalue`` and ``loss_alpha`` (the
actor loss reads the critics through detached parameters, the temperature loss a detached log π:
each gradient is its own loss's), the three optimisers stepped, then ``SoftUpdate``. Its two
``rsample`` draws get the kit's ``next_noise`` (the target, computed first) and ``noise``. DQN's
one-hot action spec has the context's ``action_count``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from rlverify.testing.adapters import StepAdapter
from rlverify.testing.update import Batch, StepContext

__all__ = ["ddpg", "dqn", "sac", "soft_update", "td3"]


def _torchrl() -> Any:
    try:
        import torchrl
    except ImportError as error:  # pragma: no cover - the conformance session installs it
        raise ImportError(
            "rlverify.testing.adapters.torchrl needs torchrl (pip install torchrl)"
        ) from error
    return torchrl


def soft_update(target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float) -> None:
    """``soft_update`` for :func:`~rlverify.testing.check_equation` through TorchRL's
    ``SoftUpdate`` (``eps = 1 − τ``; its step is ``target.lerp_(online, 1 − eps)``). TorchRL's
    updaters work on the target parameters a loss module keeps (``convert_to_functional(...,
    create_target_params=True)``): the adapter makes a minimal loss module over the online tensors,
    loads the kit's targets into its target parameters, steps the updater, and copies them back."""
    _torchrl()
    from torchrl.objectives import LossModule, SoftUpdate

    class _Online(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            # Parameters that share the online tensors' storage.
            self.tensors = nn.ParameterList([nn.Parameter(t) for t in online])

    class _Pair(LossModule):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__()
            self.convert_to_functional(_Online(), "value_network", create_target_params=True)

        def forward(self, tensordict: Any) -> Any:  # pragma: no cover - never called
            return tensordict

    pair = _Pair()
    updater = SoftUpdate(pair, tau=tau)
    leaves = list(pair.target_value_network_params.values(include_nested=True, leaves_only=True))
    with torch.no_grad():
        for leaf, t in zip(leaves, target, strict=True):
            leaf.copy_(t)
        updater.step()
        for leaf, t in zip(leaves, target, strict=True):
            t.copy_(leaf)


def _td(batch: Batch, actions: Tensor) -> Any:
    from tensordict import TensorDict

    B = len(batch)
    column = {"reward": batch.rewards.reshape(B, 1), "terminated": batch.terminated.reshape(B, 1)}
    return TensorDict(
        {
            "observation": batch.observations,
            "action": actions,
            "next": {
                "observation": batch.next_observations,
                "reward": column["reward"],
                "terminated": column["terminated"],
                "done": (batch.terminated | batch.truncated).reshape(B, 1),
            },
        },
        batch_size=[B],
    )


def _load(params: Any, module: nn.Module) -> None:
    """Copy ``module``'s parameters into a loss's parameter TensorDict, in order."""
    leaves = list(params.values(include_nested=True, leaves_only=True))
    with torch.no_grad():
        for leaf, p in zip(leaves, module.parameters(), strict=True):
            leaf.copy_(p)


def _store(params: Any, module: nn.Module) -> None:
    leaves = list(params.values(include_nested=True, leaves_only=True))
    with torch.no_grad():
        for leaf, p in zip(leaves, module.parameters(), strict=True):
            p.copy_(leaf)


def dqn(*, double_dqn: bool = False, loss_function: str = "l2") -> StepAdapter:
    """One optimiser step of ``torchrl.objectives.DQNLoss(value_network, delay_value=True,
    double_dqn=...)`` as a ``"dqn"`` (or ``"double_dqn"``) step. ``loss_function="smooth_l1"`` is
    TorchRL's Huber option, declared as such."""
    torchrl = _torchrl()
    from torchrl.data import OneHot
    from torchrl.modules import QValueActor
    from torchrl.objectives import DQNLoss, ValueEstimators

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
        n = context.action_count
        actor = QValueActor(q_network, in_keys=["observation"], spec=OneHot(n))
        loss = DQNLoss(actor, delay_value=True, double_dqn=double_dqn, loss_function=loss_function)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        _load(loss.target_value_network_params, target_network)
        one_hot = torch.nn.functional.one_hot(batch.actions, n)
        values = loss(_td(batch, one_hot))
        optimizer.zero_grad()
        values["loss"].backward()
        optimizer.step()

    huber = loss_function == "smooth_l1"
    return StepAdapter(
        f"torchrl {torchrl.__version__}",
        "double_dqn" if double_dqn else "dqn",
        step,
        {"loss": "huber"} if huber else {},
    )


class _Critic(nn.Module):
    def __init__(self, critic: nn.Module) -> None:
        super().__init__()
        self.critic = critic

    def forward(self, observation: Tensor, action: Tensor) -> Tensor:
        out: Tensor = self.critic(observation, action)
        return out


def ddpg(*, delay_actor: bool = True) -> StepAdapter:
    """One step of ``torchrl.objectives.DDPGLoss(actor, critic, delay_actor=..., delay_value=True)``
    with ``SoftUpdate``, as TorchRL's own DDPG script runs it (``delay_actor=True``). With TorchRL's
    default ``delay_actor=False`` the loss has no target actor: the target uses the online actor,
    and only the critic's target is soft-updated (a deviation the check names)."""
    torchrl = _torchrl()
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ValueOperator
    from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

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
        policy = TensorDictModule(actor, in_keys=["observation"], out_keys=["action"])
        value = ValueOperator(_Critic(critic), in_keys=["observation", "action"])
        loss = DDPGLoss(policy, value, delay_actor=delay_actor, delay_value=True)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        updater = SoftUpdate(loss, tau=tau)
        if delay_actor:
            _load(loss.target_actor_network_params, actor_target)
        _load(loss.target_value_network_params, critic_target)
        values = loss(_td(batch, batch.actions))
        critic_optimizer.zero_grad()
        actor_optimizer.zero_grad()
        (values["loss_actor"] + values["loss_value"]).backward()
        critic_optimizer.step()
        actor_optimizer.step()
        updater.step()
        if delay_actor:
            _store(loss.target_actor_network_params, actor_target)
        _store(loss.target_value_network_params, critic_target)

    deviations = () if delay_actor else ("no target actor: the target uses the online actor",)
    return StepAdapter(f"torchrl {torchrl.__version__}", "ddpg", step, {}, deviations)


def _load_rows(params: Any, modules: Sequence[nn.Module]) -> None:
    """Copy each module's parameters into its row of a stacked parameter TensorDict."""
    leaves = list(params.values(include_nested=True, leaves_only=True))
    with torch.no_grad():
        for row, module in enumerate(modules):
            for leaf, p in zip(leaves, module.parameters(), strict=True):
                leaf[row].copy_(p)


def _store_rows(params: Any, modules: Sequence[nn.Module]) -> None:
    leaves = list(params.values(include_nested=True, leaves_only=True))
    with torch.no_grad():
        for row, module in enumerate(modules):
            for leaf, p in zip(leaves, module.parameters(), strict=True):
                p.copy_(leaf[row])


def td3(*, loss_function: str = "l2") -> StepAdapter:
    """One update of ``torchrl.objectives.TD3Loss(actor, critic, bounds=(-1, 1), delay_actor=True,
    delay_qvalue=True)`` as a ``"td3"`` step (one critic optimiser over both critics), as TorchRL's
    own TD3 script runs it (``loss_function="l2"`` there; TD3Loss's default ``"smooth_l1"`` is
    declared as Huber)."""
    torchrl = _torchrl()
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ValueOperator
    from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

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
        policy = TensorDictModule(actor, in_keys=["observation"], out_keys=["action"])
        value = ValueOperator(_Critic(critic_1), in_keys=["observation", "action"])
        loss = TD3Loss(
            policy,
            value,
            bounds=(-1.0, 1.0),
            num_qvalue_nets=2,
            policy_noise=1.0,
            noise_clip=noise_clip,
            loss_function=loss_function,
            delay_actor=True,
            delay_qvalue=True,
        )
        loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        updater = SoftUpdate(loss, tau=tau)
        critics, targets = (critic_1, critic_2), (critic_1_target, critic_2_target)
        _load(loss.target_actor_network_params, actor_target)
        _load_rows(loss.qvalue_network_params, critics)
        _load_rows(loss.target_qvalue_network_params, targets)
        td = _td(batch, batch.actions)
        assert context.noise is not None
        with context.noise.install():  # value_loss draws torch.randn_like(action)
            q_loss, *_ = loss.value_loss(td)
        q_loss.backward()
        critic_optimizer.zero_grad()
        leaves = list(loss.qvalue_network_params.values(include_nested=True, leaves_only=True))
        for row, critic in enumerate(critics):
            for leaf, p in zip(leaves, critic.parameters(), strict=True):
                p.grad = None if leaf.grad is None else leaf.grad[row].clone()
        critic_optimizer.step()
        _load_rows(loss.qvalue_network_params, critics)
        if context.call % policy_delay == 0:
            actor_loss, *_ = loss.actor_loss(td)
            actor_optimizer.zero_grad()
            actor_loss.backward()
            actor_optimizer.step()
            updater.step()
        _store(loss.target_actor_network_params, actor_target)
        _store_rows(loss.target_qvalue_network_params, targets)

    huber = loss_function == "smooth_l1"
    return StepAdapter(
        f"torchrl {torchrl.__version__}", "td3", step, {"loss": "huber"} if huber else {}
    )


class _LocScale(nn.Module):
    """The kit's actor as TorchRL's ``TanhNormal`` parameters: ``(loc, scale) = (mean,
    exp(log_std))``."""

    def __init__(self, actor: nn.Module) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, observation: Tensor) -> tuple[Tensor, Tensor]:
        mean, log_std = self.actor(observation)
        return mean, log_std.exp()


def sac(*, loss_function: str = "l2") -> StepAdapter:
    """One update of ``torchrl.objectives.SACLoss(actor, critic, num_qvalue_nets=2,
    delay_actor=False, delay_qvalue=True, target_entropy=...)`` with ``SoftUpdate``, as a
    ``"sac"`` step (automatic temperature), as TorchRL's own SAC script runs it
    (``loss_function="l2"`` there; SACLoss's default ``"smooth_l1"`` is declared as Huber)."""
    torchrl = _torchrl()
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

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
        module = TensorDictModule(
            _LocScale(actor), in_keys=["observation"], out_keys=["loc", "scale"]
        )
        policy = ProbabilisticActor(
            module,
            in_keys=["loc", "scale"],
            distribution_class=TanhNormal,
            distribution_kwargs={"low": -1.0, "high": 1.0, "tanh_loc": False},
        )
        value = ValueOperator(_Critic(critic_1), in_keys=["observation", "action"])
        loss = SACLoss(
            policy,
            value,
            num_qvalue_nets=2,
            loss_function=loss_function,
            delay_actor=False,
            delay_qvalue=True,
            target_entropy=float(target_entropy),
        )
        loss.log_alpha = log_alpha  # the kit's parameter: its gradient lands where the kit reads
        loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        updater = SoftUpdate(loss, tau=tau)
        critics, targets = (critic_1, critic_2), (critic_1_target, critic_2_target)
        _load_rows(loss.qvalue_network_params, critics)
        _load_rows(loss.target_qvalue_network_params, targets)
        assert context.noise is not None
        with context.noise.install("next_noise", "noise"):
            values = loss(_td(batch, batch.actions))
        (values["loss_actor"] + values["loss_qvalue"] + values["loss_alpha"]).sum().backward()
        leaves = list(loss.qvalue_network_params.values(include_nested=True, leaves_only=True))
        for row, critic in enumerate(critics):
            for leaf, p in zip(leaves, critic.parameters(), strict=True):
                p.grad = None if leaf.grad is None else leaf.grad[row].clone()
        for optimizer in (actor_optimizer, critic_optimizer, alpha_optimizer):
            optimizer.step()
        for optimizer in (actor_optimizer, critic_optimizer, alpha_optimizer):
            optimizer.zero_grad(set_to_none=True)
        _load_rows(loss.qvalue_network_params, critics)
        updater.step()
        _store_rows(loss.target_qvalue_network_params, targets)

    huber = loss_function == "smooth_l1"
    return StepAdapter(
        f"torchrl {torchrl.__version__}", "sac", step, {"loss": "huber"} if huber else {}
    )
