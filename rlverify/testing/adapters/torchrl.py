"""TorchRL (tested with 0.15.0): ``SoftUpdate`` for ``check_equation``, and one optimiser step of
its ``DQNLoss`` and ``DDPGLoss`` for ``check_update``.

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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from rlverify.testing.adapters import StepAdapter
from rlverify.testing.update import Batch

__all__ = ["ddpg", "dqn", "soft_update"]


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
    ) -> None:
        n = int(q_network(batch.observations[:1]).shape[1])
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
