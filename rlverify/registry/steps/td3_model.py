"""TD3's step, its structure and its numbers: the networks, the optimiser layouts, the wiring and
the reference's prediction of one call (the record, its bugs and its cases are in
:mod:`rlverify.registry.steps.td3`).

This module uses NumPy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from rlverify import reference
from rlverify.registry.cases import MLPParams
from rlverify.registry.steps.cases import Arrays, StepCase, actor_updates, with_parameters
from rlverify.registry.steps.ddpg import DDPGWiring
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
from rlverify.registry.steps.record import StepForm
from rlverify.registry.steps.trajectory import CallRecord

__all__ = [
    "ACTORS",
    "FORMS",
    "NETWORKS",
    "TARGETS",
    "TD3Wiring",
    "critic_optimizer_of",
    "predict_td3_call",
    "td3_actor_gradient",
    "td3_target",
]

NETWORKS = (
    "actor",
    "critic_1",
    "critic_2",
    "actor_target",
    "critic_1_target",
    "critic_2_target",
)
TARGETS = {
    "actor": "actor_target",
    "critic_1": "critic_1_target",
    "critic_2": "critic_2_target",
}
ACTORS = ("actor", "actor_target")
_DELAYED = (
    "stepped once per call, actor_optimizer once on each delayed call and never in between, and "
    "no other optimiser"
)
FORMS = (
    # One critic optimiser over both critics, critic_1's parameters first (Stable-Baselines3's,
    # CleanRL's, TorchRL's).
    StepForm(
        {"critic_optimizer": ("critic_1", "critic_2"), "actor_optimizer": ("actor",)},
        stepped="critic_optimizer " + _DELAYED,
    ),
    # One optimiser per critic (Tianshou's critic_optim and critic2_optim).
    StepForm(
        {
            "critic_1_optimizer": ("critic_1",),
            "critic_2_optimizer": ("critic_2",),
            "actor_optimizer": ("actor",),
        },
        declared_by=frozenset({"critic_1_optimizer", "critic_2_optimizer"}),
        stepped="critic_1_optimizer and critic_2_optimizer each " + _DELAYED,
    ),
)


@dataclass(frozen=True)
class TD3Wiring(DDPGWiring):
    """DDPG's wiring, with TD3's twin critics, target smoothing and delay."""

    twin: Literal["min", "first", "max", "own"] = "min"
    """How the target critics' values combine: their minimum, the first alone, their maximum, or
    not at all (``"own"``: each critic bootstraps from its own target critic)."""
    smoothing: Literal["clipped", "unclipped", "none"] = "clipped"
    """The smoothing noise on the target action: clipped to ``[-c, c]``, not clipped, left out."""
    action_clip: bool = True
    """The smoothed target action is clipped to ``[-1, 1]``."""
    noise_clip: float | None = None
    """The noise bound used; ``None`` is the argument."""
    actor_critic: Literal["first", "second", "min"] = "first"
    """The critic the actor ascends: ``Q_1``, ``Q_2``, or ``min(Q_1, Q_2)`` per row."""
    train_critic_2: bool = True
    """The critic loss includes the second critic's."""
    delayed_targets: bool = True
    """The targets move only when the actor does (``False``: after every call)."""
    critic_2_target: bool = True
    """The soft update includes the second critic's target."""


def critic_optimizer_of(case: StepCase, critic: str) -> str:
    """The optimiser that owns ``critic`` in ``case``'s form."""
    optimizers = FORMS[case.form].optimizers
    return next(name for name, owned in optimizers.items() if critic in owned)


def td3_target(
    case: StepCase,
    index: int,
    call: CallRecord,
    wiring: TD3Wiring,
    actor: MLPParams,
    critics: list[MLPParams],
    own: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The TD3 target a step wired so computes on call ``index``: ``y``, the smoothed next actions,
    and each row's bound on the size of the bootstrapped value (for the rounding tolerance); with
    ``twin = "own"``, the target of critic ``own`` (0 or 1), from its own target critic alone."""
    batch = case.batches[index]
    assert case.noises is not None
    assert case.noise_clip is not None
    target_actor = (
        actor if wiring.target_actor == "online" else network_at(case, call, "actor_target")
    )
    target_critics = [
        critic if wiring.target_critic == "online" else network_at(case, call, f"{name}_target")
        for name, critic in zip(("critic_1", "critic_2"), critics, strict=True)
    ]
    if wiring.twin == "first":
        target_critics = target_critics[:1]
    elif wiring.twin == "own":
        target_critics = [target_critics[own]]
    s_next = batch.next_observations if wiring.next_states == "next" else batch.observations
    reward = batch.rewards if wiring.reward == "reward" else np.zeros_like(batch.rewards)
    gamma = case.gamma if wiring.gamma is None else wiring.gamma
    flags = mask_flags(batch, wiring.mask)
    noise = case.noises[index]
    if wiring.smoothing == "none":
        noise = np.zeros_like(noise)
    clip = case.noise_clip if wiring.noise_clip is None else wiring.noise_clip
    if wiring.smoothing == "unclipped":
        clip = float(np.max(np.abs(noise), initial=0.0))  # a bound no noise reaches: no clipping
    if wiring.twin != "max" and wiring.action_clip:
        # The handout's TD3 target, from the reference.
        y = reference.td3_critic_target(
            reward,
            s_next,
            flags,
            noise,
            target_actor=target_actor.numpy_actor(),
            target_critics=[c.numpy_critic() for c in target_critics],
            gamma=gamma,
            noise_clip=clip,
        )
        actions = np.clip(forward(target_actor, s_next) + np.clip(noise, -clip, clip), -1, 1)
    else:
        # The same steps, with the maximum or without the action clip (no reference for those).
        actions = forward(target_actor, s_next) + np.clip(noise, -clip, clip)
        if wiring.action_clip:
            actions = np.clip(actions, -1.0, 1.0)
        inputs = np.concatenate([s_next, actions], axis=1)
        values = np.stack([forward(c, inputs)[:, 0] for c in target_critics])
        bootstrap = np.max(values, axis=0) if wiring.twin == "max" else np.min(values, axis=0)
        y = reward + gamma * (1.0 - flags.astype(np.float64)) * bootstrap
    inputs = np.concatenate([s_next, actions], axis=1)
    size = np.max(np.stack([abs_forward(c, inputs)[:, 0] for c in target_critics]), axis=0)
    mask = 1.0 - flags.astype(np.float64)
    return y, actions, np.abs(reward) + gamma * mask * size


def predict_td3_call(
    case: StepCase,
    index: int,
    call: CallRecord,
    previous: CallRecord | None,
    wiring: TD3Wiring,
) -> CallPrediction:
    """One call of a TD3 step: the critic step on the sum of both critics' losses to the clipped
    double-Q target; on the calls :func:`~rlverify.registry.steps.cases.actor_updates` names, the actor step on ``−Q_1(s, π(s))``
    (at the updated or at the old critic) and the soft update of the three targets."""
    batch = case.batches[index]
    actor = network_at(case, call, "actor")
    critics = [network_at(case, call, name) for name in ("critic_1", "critic_2")]
    names = ("critic_1", "critic_2")
    targets_y = [td3_target(case, index, call, wiring, actor, critics)]
    if wiring.twin == "own":
        targets_y.append(td3_target(case, index, call, wiring, actor, critics, own=1))
    s, a = batch.observations, np.asarray(batch.actions, dtype=np.float64)
    B = batch.size
    critic_inputs = np.concatenate([s, a], axis=1)
    # Each critic's gradient of its own loss, with its rounding scale.
    per_critic: list[tuple[Arrays, Arrays]] = []
    for k, critic in enumerate(critics):
        y, _, target_size = targets_y[min(k, len(targets_y) - 1)]
        q = forward(critic, critic_inputs)[:, 0]
        du = loss_derivative(q, y, wiring.loss)
        sizes = (
            np.abs(q - y) + abs_forward(critic, critic_inputs)[:, 0] + target_size
        ) * derivative_scale(wiring.loss, B)
        if k == 1 and not wiring.train_critic_2:
            du = np.zeros_like(du)
        per_critic.append(vjp(critic, critic_inputs, du[:, None], sizes[:, None]))
    gradients: dict[str, list[Alternative]] = {}
    # One optimiser over both critics (critic_1's parameters first), or one per critic; a missing
    # zero_grad of "critic_optimizer" is one of every critic optimiser.
    groups = (
        [("critic_optimizer", [0, 1])]
        if case.form == 0
        else [(critic_optimizer_of(case, name), [k]) for k, name in enumerate(names)]
    )
    for optimizer, members in groups:
        critic_gradient = [g for k in members for g in per_critic[k][0]]
        critic_scale = [x for k in members for x in per_critic[k][1]]
        if optimizer in wiring.accumulate or "critic_optimizer" in wiring.accumulate:
            left = [x for k in members for x in leftover(previous, names[k], call.start[names[k]])]
            critic_gradient = add(critic_gradient, left)
            critic_scale = add(critic_scale, [np.abs(x) for x in left])
        critic_gradient, critic_bound = clip_gradient(
            critic_gradient, tolerance(critic_scale), wiring.clip
        )
        gradients[optimizer] = [Alternative("", critic_gradient, critic_bound)]

    delayed = actor_updates(case, index)
    if delayed:
        policy = forward(actor, s)
        alternatives = []
        for label in ("updated", "old"):
            at = [
                with_parameters(
                    case.networks[name],
                    call.after(critic_optimizer_of(case, name), name)
                    if label == "updated"
                    else call.start[name],
                )
                for name in names
            ]
            gradient, magnitude = td3_actor_gradient(actor, at, s, wiring)
            weights = np.full((B, policy.shape[1]), magnitude / B)
            _, scale = vjp(actor, s, np.zeros_like(policy), weights)
            if "actor_optimizer" in wiring.accumulate:
                left = leftover(previous, "actor", gradient)
                gradient, scale = add(gradient, left), add(scale, [np.abs(x) for x in left])
            alternatives.append(Alternative(label, gradient, tolerance(scale)))
        gradients["actor_optimizer"] = alternatives

    tau = case.tau if wiring.tau is None else wiring.tau
    assert tau is not None
    moves = delayed or not wiring.delayed_targets
    targets: dict[str, Alternative] = {}
    online: dict[str, Alternative] = {}
    for name in ("actor", "critic_1", "critic_2"):
        optimizer = "actor_optimizer" if name == "actor" else critic_optimizer_of(case, name)
        new, old = call.after(optimizer, name), call.start[TARGETS[name]]
        skipped = wiring.soft == "none" or (not wiring.critic_2_target and name == "critic_2")
        if moves and not skipped:
            end = blend(new, old, tau)
            targets[TARGETS[name]] = Alternative("", end, blend_bound(new, old))
        else:
            targets[TARGETS[name]] = Alternative("", old, zero_bound(old))
        online[name] = Alternative("", new, zero_bound(new))
    return CallPrediction(gradients=gradients, targets=targets, online=online)


def td3_actor_gradient(
    actor: MLPParams, critics: list[MLPParams], s: NDArray[np.float64], wiring: TD3Wiring
) -> tuple[Arrays, float]:
    """The gradient of the actor loss ``−mean Q(s, π(s))`` (the reference's deterministic policy
    gradient, negated) on the critic the wiring ascends; and that critic's amplification."""
    sign = -wiring.actor_sign
    if wiring.actor_critic != "min":
        critic = critics[0 if wiring.actor_critic == "first" else 1]
        ascent = reference.deterministic_policy_gradient(
            s, actor=actor.numpy_actor(), critic=critic.numpy_critic()
        )
        return [sign * g for g in ascent], critic.magnitude()
    # min(Q_1, Q_2) per row: each row's gradient is that of the smaller critic there.
    inputs = np.concatenate([s, forward(actor, s)], axis=1)
    first = forward(critics[0], inputs)[:, 0] <= forward(critics[1], inputs)[:, 0]
    total = [np.zeros_like(p) for p in actor.parameters()]
    B = s.shape[0]
    for rows, critic in ((first, critics[0]), (~first, critics[1])):
        if np.any(rows):
            ascent = reference.deterministic_policy_gradient(
                s[rows], actor=actor.numpy_actor(), critic=critic.numpy_critic()
            )
            share = float(np.sum(rows)) / B
            total = [t + sign * share * g for t, g in zip(total, ascent, strict=True)]
    return total, max(c.magnitude() for c in critics)
