"""DDPG's update step (Lillicrap et al. 2016): the record the kit checks a DDPG step by.

``step(batch, *, actor, critic, actor_target, critic_target, actor_optimizer, critic_optimizer,
gamma, tau)``: the critic's step on the mean squared error to ``y = r + γ(1 − terminated)·Q'(s',
π'(s'))``, the actor's step on ``−Q(s, π(s)).mean()`` (at the updated or at the old critic, both
accepted), then the soft update ``θ' ← τθ + (1 − τ)θ'`` of both targets. TD3
(:mod:`rlverify.registry.steps.td3`) extends this record.

This module uses NumPy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry.steps.cases import (
    STORED_GAMMA,
    STORED_TAU,
    STORED_WIDTH,
    BatchArrays,
    Shape,
    StepCase,
    batches,
    coefficients,
    distinct_seeds,
    seeded_mlp,
    stored_networks,
    with_parameters,
)
from rlverify.registry.steps.common import StepBug
from rlverify.registry.steps.model import (
    Alternative,
    CallPrediction,
    abs_forward,
    add,
    blend,
    blend_bound,
    clip_gradient,
    derivative_scale,
    forward,
    leftover,
    loss_derivative,
    mask_flags,
    network_at,
    tolerance,
    vjp,
    zero_bound,
)
from rlverify.registry.steps.record import StepAlgorithm, StepForm, with_common
from rlverify.registry.steps.trajectory import CallRecord
from rlverify.registry.steps.wiring import Wiring

__all__ = ["DDPG", "DDPGWiring", "predict_ddpg_call"]

NETWORKS = ("actor", "critic", "actor_target", "critic_target")
TARGETS = {"actor": "actor_target", "critic": "critic_target"}
FORMS = (StepForm({"critic_optimizer": ("critic",), "actor_optimizer": ("actor",)}),)
ACTORS = ("actor", "actor_target")

SoftUpdate = Literal[
    "after",
    "before",
    "hard",
    "none",
    "actor_only",
    "critic_only",
    "swapped",
    "into_online",
]


@dataclass(frozen=True)
class DDPGWiring(Wiring):
    """How an actor-critic step makes its critic's target, its actor's loss and its soft update."""

    target_actor: Literal["target", "online"] = "target"
    target_critic: Literal["target", "online"] = "target"
    actor_into_critic: bool = False
    """The actor loss's gradient reaches the critic's step (one backward of a summed loss, or the
    actor's backward before the critic's ``step()``)."""
    actor_actions: Literal["policy", "buffer"] = "policy"
    """Where the critic is evaluated in the actor loss: at ``π(s)``, or at the batch's actions
    (which carry no gradient to the actor)."""
    actor_sign: float = 1.0
    """``-1`` if the actor loss is ``+mean Q``: gradient ascent on the loss, descent on Q."""
    soft: SoftUpdate = "after"
    """The soft update of both targets: after both optimiser steps (right); before them (from the
    old online parameters); a hard copy; none; of one target only; with τ and 1 − τ swapped; or the
    blend written into the online network."""
    tau: float | None = None
    """The τ used; ``None`` is the argument."""


def predict_ddpg_call(
    case: StepCase,
    index: int,
    call: CallRecord,
    previous: CallRecord | None,
    wiring: DDPGWiring,
) -> CallPrediction:
    """One call of a DDPG step wired as ``wiring``: the critic's gradient of its loss to the
    reference's target; the actor's deterministic policy gradient at the updated and at the old
    critic; the soft update of both targets from the updated online networks."""
    batch = case.batches[index]
    actor = network_at(case, call, "actor")
    critic = network_at(case, call, "critic")
    target_actor = (
        actor if wiring.target_actor == "online" else network_at(case, call, "actor_target")
    )
    target_critic = (
        critic if wiring.target_critic == "online" else network_at(case, call, "critic_target")
    )
    s, a = batch.observations, np.asarray(batch.actions, dtype=np.float64)
    s_next = batch.next_observations if wiring.next_states == "next" else s
    reward = batch.rewards if wiring.reward == "reward" else np.zeros_like(batch.rewards)
    gamma = case.gamma if wiring.gamma is None else wiring.gamma
    flags = mask_flags(batch, wiring.mask)
    y = reference.ddpg_critic_target(
        reward,
        s_next,
        flags,
        target_actor=target_actor.numpy_actor(),
        target_critic=target_critic.numpy_critic(),
        gamma=gamma,
    )
    critic_inputs = np.concatenate([s, a], axis=1)
    q = forward(critic, critic_inputs)[:, 0]
    du = loss_derivative(q, y, wiring.loss)
    mask = 1.0 - flags.astype(np.float64)
    next_inputs = np.concatenate([s_next, forward(target_actor, s_next)], axis=1)
    sizes = (
        np.abs(q - y)
        + abs_forward(critic, critic_inputs)[:, 0]
        + np.abs(reward)
        + gamma * mask * abs_forward(target_critic, next_inputs)[:, 0]
    ) * derivative_scale(wiring.loss, batch.size)
    critic_gradient, critic_scale = vjp(critic, critic_inputs, du[:, None], sizes[:, None])
    policy = forward(actor, s)
    policy_inputs = np.concatenate([s, policy], axis=1)
    B = batch.size
    if wiring.target_gradient and wiring.target_critic == "online":
        back = -du * gamma * mask
        if wiring.loss == "broadcast":
            back = -2.0 * (np.mean(q) - y) / B * gamma * mask
        through, through_scale = vjp(
            critic, next_inputs, back[:, None], (sizes * gamma * mask)[:, None]
        )
        critic_gradient = add(critic_gradient, through)
        critic_scale = add(critic_scale, through_scale)
    if wiring.actor_into_critic:
        per_row = np.full((B, 1), 1.0 / B)
        leak, leak_scale = vjp(critic, policy_inputs, -wiring.actor_sign * per_row, per_row)
        critic_gradient = add(critic_gradient, leak)
        critic_scale = add(critic_scale, leak_scale)
    if "critic_optimizer" in wiring.accumulate:
        left = leftover(previous, "critic", critic_gradient)
        critic_gradient = add(critic_gradient, left)
        critic_scale = add(critic_scale, [np.abs(x) for x in left])
    critic_gradient, critic_bound = clip_gradient(
        critic_gradient, tolerance(critic_scale), wiring.clip
    )

    critic_after = call.after("critic_optimizer", "critic")
    actor_alternatives = []
    for label, values in (("updated", critic_after), ("old", call.start["critic"])):
        at = with_parameters(case.networks["critic"], values)
        if wiring.actor_actions == "buffer":
            gradient = [np.zeros_like(p) for p in actor.parameters()]
        else:
            ascent = reference.deterministic_policy_gradient(
                s, actor=actor.numpy_actor(), critic=at.numpy_critic()
            )
            gradient = [-wiring.actor_sign * g for g in ascent]
        # Each row's ∇_a Q is a float32 backward pass through the critic: bounded by the critic's
        # amplification, it weighs the actor's Jacobian at that row.
        weights = np.full((B, policy.shape[1]), at.magnitude() / B)
        _, scale = vjp(actor, s, np.zeros_like(policy), weights)
        if "actor_optimizer" in wiring.accumulate:
            left = leftover(previous, "actor", gradient)
            gradient, scale = add(gradient, left), add(scale, [np.abs(x) for x in left])
        actor_alternatives.append(Alternative(label, gradient, tolerance(scale)))

    online_after = {
        "actor": call.after("actor_optimizer", "actor"),
        "critic": critic_after,
    }
    targets: dict[str, Alternative] = {}
    online: dict[str, Alternative] = {}
    tau = case.tau if wiring.tau is None else wiring.tau
    assert tau is not None
    for name in ("actor", "critic"):
        target_name = TARGETS[name]
        new, old = online_after[name], call.start[target_name]
        bound = blend_bound(new, old)
        soft = wiring.soft
        moved = soft in ("after", "before", "hard", "swapped") or soft == f"{name}_only"
        if not moved or soft == "into_online":
            end = old
        elif soft == "before":
            end = blend(call.start[name], old, tau)
        elif soft == "hard":
            end = [n.copy() for n in new]
        elif soft == "swapped":
            end = blend(new, old, 1.0 - tau)
        else:
            end = blend(new, old, tau)
        targets[target_name] = Alternative("", end, bound if end is not old else zero_bound(old))
        # Into the online network: the blend's roles swapped, θ ← τ·θ' + (1 − τ)·θ.
        online_end = blend(old, new, tau) if soft == "into_online" else new
        online[name] = Alternative(
            "", online_end, bound if soft == "into_online" else zero_bound(new)
        )
    return CallPrediction(
        gradients={"critic_optimizer": [Alternative("", critic_gradient, critic_bound)]}
        | {"actor_optimizer": actor_alternatives},
        targets=targets,
        online=online,
    )


CRITIC_ZERO_GRAD = StepBug(
    "missing_zero_grad",
    "never clears the critic's gradients: each critic step applies this batch's gradient plus "
    "what .grad held from the previous call (the actor loss's backward writes there too)",
    "call critic_optimizer.zero_grad() right before critic_loss.backward()",
    {"accumulate": {"critic_optimizer"}},
)

ACTOR_ZERO_GRAD = StepBug(
    "missing_zero_grad",
    "never clears the actor's gradients: each actor step applies this batch's gradient plus "
    "the previous call's",
    "call actor_optimizer.zero_grad() right before actor_loss.backward()",
    {"accumulate": {"actor_optimizer"}},
)

TARGET_USES_ONLINE_ACTOR = StepBug(
    "target_uses_online_actor",
    "computes the critic's target with the online actor: Q'(s', π(s')) instead of Q'(s', π'(s'))",
    "use actor_target(next_observations) in the target",
    {"target_actor": "online"},
)

NO_TARGET_ACTOR = StepBug(
    "no_target_actor",
    "has no target actor: the critic's target uses the online actor, and only the critic's "
    "target is soft-updated (TorchRL's DDPGLoss with its default delay_actor=False)",
    "keep a target actor, use it in the target and soft-update it (TorchRL: "
    "DDPGLoss(..., delay_actor=True), as TorchRL's own DDPG script does)",
    {"target_actor": "online", "soft": "critic_only"},
)

TARGET_USES_ONLINE_CRITIC = StepBug(
    "target_uses_online_critic",
    "computes the critic's target with the online critic instead of the target critic",
    "use critic_target(next_observations, actor_target(next_observations)), under no_grad",
    {"target_critic": "online"},
)

TARGET_USES_ONLINE_NETWORKS = StepBug(
    "target_uses_online_networks",
    "computes the critic's target with the online actor and the online critic",
    "use actor_target and critic_target in the target, under torch.no_grad()",
    {"target_actor": "online", "target_critic": "online"},
)

TARGET_WITH_GRADIENT = StepBug(
    "target_with_gradient",
    "computes the critic's target with the online critic and back-propagates through it",
    "compute the target with critic_target under torch.no_grad()",
    {"target_critic": "online", "target_gradient": True},
)

ACTOR_LOSS_IN_CRITIC_STEP = StepBug(
    "actor_loss_in_critic_step",
    "the actor loss's gradient reaches the critic's step (one backward of a summed loss, or "
    "the actor's backward before critic_optimizer.step())",
    "step the critic on its own loss; before the actor's backward, freeze the critic "
    "(requires_grad_(False)) or zero its gradients before its next step",
    {"actor_into_critic": True},
)

ACTOR_AT_BUFFER_ACTIONS = StepBug(
    "actor_at_buffer_actions",
    "evaluates the actor loss at the batch's actions instead of the actor's π(s): no "
    "gradient reaches the actor",
    "actor_loss = -critic(observations, actor(observations)).mean()",
    {"actor_actions": "buffer"},
)

ACTOR_LOSS_SIGN = StepBug(
    "actor_loss_sign",
    "minimises +mean Q: the actor descends the critic instead of ascending it",
    "actor_loss = -critic(observations, actor(observations)).mean()",
    {"actor_sign": -1.0},
)

SOFT_UPDATE_BEFORE_STEP = StepBug(
    "soft_update_before_step",
    "soft-updates the targets before the optimiser steps, from the old online weights",
    "soft-update both targets last, after critic_optimizer.step() and actor_optimizer.step()",
    {"soft": "before"},
)

ACTOR_TARGET_NOT_UPDATED = StepBug(
    "actor_target_not_updated",
    "soft-updates the critic's target but not the actor's",
    "soft-update actor_target from actor as well",
    {"soft": "critic_only"},
)

CRITIC_TARGET_NOT_UPDATED = StepBug(
    "critic_target_not_updated",
    "soft-updates the actor's target but not the critic's",
    "soft-update critic_target from critic as well",
    {"soft": "actor_only"},
)

TARGETS_NOT_UPDATED = StepBug(
    "targets_not_updated",
    "updates neither target network",
    "end the step with a soft update of actor_target and critic_target",
    {"soft": "none"},
)

HARD_COPY_INSTEAD_OF_SOFT = StepBug(
    "hard_copy_instead_of_soft",
    "copies the online networks into the targets instead of blending them by τ",
    "θ' ← τ·θ + (1 − τ)·θ', e.g. target_param.lerp_(param, tau)",
    {"soft": "hard"},
)

TAU_SWAPPED = StepBug(
    "tau_swapped",
    "swaps τ and 1 − τ in the soft update: the target moves almost all the way",
    "θ' ← τ·θ + (1 − τ)·θ', with τ on the online parameters",
    {"soft": "swapped"},
)

TAU_IGNORED: tuple[StepBug, ...] = tuple(
    StepBug(
        "tau_ignored",
        f"soft-updates with a fixed τ = {tau} instead of the tau argument",
        "use the tau the step is given, not a default or an attribute (self.tau)",
        {"tau": tau},
    )
    for tau in (0.005, 0.001, 0.01, 0.02, 0.05, 0.1)
)

SOFT_UPDATE_INTO_ONLINE = StepBug(
    "soft_update_into_online",
    "writes the blend τ·θ + (1 − τ)·θ' into the online networks instead of the targets",
    "write into the target's tensors; check the argument order of your soft update "
    "(Stable-Baselines3's polyak_update takes the online parameters first)",
    {"soft": "into_online"},
)

DDPG_BUGS = (
    CRITIC_ZERO_GRAD,
    ACTOR_ZERO_GRAD,
    TARGET_USES_ONLINE_ACTOR,
    NO_TARGET_ACTOR,
    TARGET_USES_ONLINE_CRITIC,
    TARGET_USES_ONLINE_NETWORKS,
    TARGET_WITH_GRADIENT,
    ACTOR_LOSS_IN_CRITIC_STEP,
    ACTOR_AT_BUFFER_ACTIONS,
    ACTOR_LOSS_SIGN,
    SOFT_UPDATE_BEFORE_STEP,
    ACTOR_TARGET_NOT_UPDATED,
    CRITIC_TARGET_NOT_UPDATED,
    TARGETS_NOT_UPDATED,
    HARD_COPY_INSTEAD_OF_SOFT,
    TAU_SWAPPED,
    *TAU_IGNORED,
    SOFT_UPDATE_INTO_ONLINE,
)
"""DDPG's own bugs, in the order the diagnosis tries them (TD3 shares some)."""


def draw_ddpg_case(draw: st.DrawFn, shape: Shape) -> StepCase:
    """A DDPG case: 1 or 2 action dimensions; online and target actors and critics from distinct
    seeds."""
    B, F, hidden = shape.batch, shape.features, shape.hidden
    A = draw(st.integers(1, 2))
    seeds = draw(distinct_seeds(4))
    actors = [seeded_mlp(s, [F, *hidden, A], output_activation="tanh") for s in seeds[:2]]
    critics = [seeded_mlp(s, [F + A, *hidden, 1], state_features=F) for s in seeds[2:]]
    networks = {
        "actor": actors[0],
        "critic": critics[0],
        "actor_target": actors[1],
        "critic_target": critics[1],
    }
    drawn = tuple(draw(batches(B, F, actions=None, action_dim=A)) for _ in range(shape.calls))
    tau = draw(coefficients())
    return StepCase("ddpg", drawn, networks, draw(coefficients()), tau)


def stored_ddpg_case(arrays: BatchArrays) -> StepCase:
    """The case a stored batch of continuous transitions is judged on."""
    F, A = arrays.observations.shape[1], arrays.actions.shape[1]
    actor, critic = [F, STORED_WIDTH, A], [F + A, STORED_WIDTH, 1]
    layers = {"actor": actor, "critic": critic, "actor_target": actor, "critic_target": critic}
    networks = stored_networks(layers, actors=ACTORS, features=F)
    return StepCase("ddpg", (arrays, arrays), networks, STORED_GAMMA, STORED_TAU)


def keywords(case: StepCase, index: int) -> Mapping[str, Any]:  # noqa: ARG001 (one per call)
    return {"gamma": case.gamma, "tau": case.tau}


DDPG = StepAlgorithm(
    name="ddpg",
    networks=NETWORKS,
    targets=TARGETS,
    forms=FORMS,
    hyperparameters=("gamma", "tau"),
    keywords=keywords,
    wiring=DDPGWiring,
    predict_call=predict_ddpg_call,
    bugs=with_common(*DDPG_BUGS),
    checks=(
        "both targets soft-updated from the updated online networks",
        "the actor's gradient at the updated or the old critic",
    ),
    draw_case=draw_ddpg_case,
    stored_case=stored_ddpg_case,
    actors=ACTORS,
    updates_targets=True,
    continuous=True,
    siblings=("td3",),
)
"""DDPG's step."""
