"""What the kit observes of one run of an update step, and what the reference says it should be.

The kit cannot see inside a user's step; it sees what the step does to the objects it is handed. For
each call it records (:class:`CallRecord`) every network's parameters at the start and at the end,
and, for every ``optimizer.step()``, the gradient that optimiser applied (each parameter's ``.grad``
as the step ran, by a pre-step hook) and every network's parameters just before and just after.

A *wiring* (:class:`Wiring`) describes one way to connect the handout's equations into a step: which
network makes the target, which flag masks the bootstrap, what the loss is, when the targets move.
:func:`predict` turns a wiring and the recorded run into what the step should have done: the
gradient each optimiser should have applied, and each target network's parameters after each call.
The default wiring is the handout's; a bug hypothesis is a wiring with one thing changed (see
:mod:`rlverify.registry.steps.hypotheses`). The predictions are computed from the reference
(:mod:`rlverify.reference`: the targets, the deterministic policy gradient, the soft update, and the
networks' Jacobians) in float64, at the parameters the step actually started from; where a
prediction depends on what an optimiser did (the targets follow the *updated* online network, the
actor may be differentiated at the updated critic), it reads the recorded parameters after that
optimiser's step, so that any optimiser, SGD or Adam or another, can be used inside the step.

This module uses NumPy only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from rlverify import reference
from rlverify.reference.networks import MLP
from rlverify.registry.cases import MLPParams
from rlverify.registry.steps.cases import (
    TARGET_OF,
    Arrays,
    BatchArrays,
    StepCase,
    actor_updates,
    critic_optimizer_of,
    with_parameters,
)

__all__ = [
    "GRADIENT_ULPS",
    "UPDATE_ULPS",
    "Alternative",
    "CallPrediction",
    "CallRecord",
    "StepEvent",
    "Trajectory",
    "Wiring",
    "max_excess",
    "observed_predictions",
    "predict",
    "within",
]

EPS32 = float(np.finfo(np.float32).eps)

GRADIENT_ULPS = 8.0
"""The gradient tolerance, in float32 epsilons times the gradient's *term scale*: the sum over the
batch of each row's loss-derivative size (``|δ|`` plus the absolute forward passes that make the
prediction and the target) times the Jacobian of the absolute network (``|W|``, ``|b|``, no
activation, at ``|x|``). That scale bounds every product and sum the float32 forward and backward
passes round, so the error is a few epsilons of it; over 4,000 calls of correct steps (CleanRL- and
hand-written losses, seeds not chosen) the largest error was 0.9 of one epsilon of it (DQN) and 0.6
(DDPG's critic), so 8 leaves a margin of nine, while every wiring bug changes whole terms."""

UPDATE_ULPS = 8.0
"""The target-update tolerance, in float32 epsilons times ``|θ| + |θ'|``: a blend
``τθ + (1−τ)θ'`` rounds two products and a sum (three epsilons at most), whichever way it is
written (``lerp_``, ``mul_`` then ``add_``, a fresh tensor copied in); ``lerp_`` stayed below 0.06
of one epsilon over 4,000 updates."""


# --- what the kit records -----------------------------------------------------------------------


@dataclass
class StepEvent:
    """One ``step()`` of one optimiser, inside one call of the user's step."""

    optimizer: str
    """The keyword the optimiser was passed under, or ``"another optimiser"``."""
    gradient: Arrays
    """The ``.grad`` of each parameter the optimiser owns, as it stepped (zeros where ``None``)."""
    missing: tuple[int, ...]
    """The parameters whose ``.grad`` was ``None`` (the optimiser skips them)."""
    before: dict[str, Arrays]
    """Every network's parameters just before the step."""
    after: dict[str, Arrays] | None = None
    """... and just after; ``None`` if the step raised."""


@dataclass
class CallRecord:
    """One call of the user's step."""

    start: dict[str, Arrays]
    events: list[StepEvent] = field(default_factory=list)
    end: dict[str, Arrays] = field(default_factory=dict)
    leftover: dict[str, Arrays] = field(default_factory=dict)
    """The ``.grad`` each online network holds after the call (zeros where ``None``)."""
    target_grads: tuple[str, ...] = ()
    """Target networks whose parameters hold a ``.grad`` after the call."""

    def event(self, optimizer: str) -> StepEvent | None:
        """The first step of ``optimizer`` in this call."""
        return next((e for e in self.events if e.optimizer == optimizer), None)

    def after(self, optimizer: str, network: str) -> Arrays:
        """``network``'s parameters after ``optimizer`` stepped (at the start, if it did not)."""
        event = self.event(optimizer)
        if event is None or event.after is None:
            return self.start[network]
        return event.after[network]


@dataclass
class Trajectory:
    """Every call of one run."""

    calls: list[CallRecord] = field(default_factory=list)


# --- wirings ------------------------------------------------------------------------------------

Mask = Literal["terminated", "done", "none", "inverted", "terminal_before_limit", "truncated"]
Loss = Literal["mse", "huber", "sum", "broadcast"]
SoftUpdate = Literal[
    "after",
    "before",
    "hard",
    "none",
    "actor_only",
    "critic_only",
    "swapped",
    "into_online",
    "not_critic_2",
]


@dataclass(frozen=True)
class Wiring:
    """How a step connects the equations. The defaults are the handout's; a bug hypothesis changes
    one field."""

    mask: Mask = "terminated"
    """The bootstrap mask ``m`` in ``y = r + γ·m·V``: ``1 − terminated`` (right); ``1 − (terminated ∨
    truncated)`` (``"done"``); 1 (``"none"``); ``terminated`` (``"inverted"``); ``1 − (terminated
    ∧ ¬truncated)`` (``"terminal_before_limit"``: a terminal state reached at the time limit
    bootstraps); ``1 − truncated`` (``"truncated"``)."""
    next_states: Literal["next", "current"] = "next"
    """Where the bootstrap value is read: at ``s'``, or at ``s``."""
    reward: Literal["reward", "zero"] = "reward"
    gamma: float | None = None
    """The discount used; ``None`` is the argument."""
    loss: Loss = "mse"
    """Mean squared TD error; Huber (δ = 1); the sum instead of the mean; ``"broadcast"``: a ``[B, 1]``
    prediction against a ``[B]`` target, averaged over all ``B²`` pairs."""
    clip: float | None = None
    """Gradient-norm clipping of the (critic's) gradient, ``g · min(1, c / (‖g‖ + 1e-6))``."""
    accumulate: frozenset[str] = frozenset()
    """Optimisers whose ``.grad`` is not cleared before the backward pass: they apply the gradient
    left over from the previous call plus this one's."""
    target_gradient: bool = False
    """The target is computed with gradient and back-propagated into whatever makes it."""
    # DQN
    evaluator: Literal["target", "online"] = "target"
    """Which network's next-state values make the target."""
    selector: Literal["evaluator", "online_next", "target_next", "online_current"] = "evaluator"
    """Which network picks the bootstrap action: the evaluator's own max (DQN), the online network
    at ``s'`` (Double DQN), the target network at ``s'``, or the online network at ``s``."""
    value: Literal["max", "argmax", "global_max"] = "max"
    """What is bootstrapped: the value of the picked action, its index, or one max over the batch."""
    prediction: Literal["taken", "max"] = "taken"
    """What the target is regressed against: Q of the action taken, or the max over actions."""
    dqn_target: Literal["unchanged", "hard"] = "unchanged"
    """What a DQN step does to the target network: nothing, or a copy of the updated online one."""
    # DDPG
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
    blend written into the online network (TD3: ``"not_critic_2"``, every target but the second
    critic's)."""
    tau: float | None = None
    """The τ used; ``None`` is the argument."""
    # TD3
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


# --- the reference's numbers --------------------------------------------------------------------


def _forward(params: MLPParams, inputs: NDArray[np.float64]) -> NDArray[np.float64]:
    return params.numpy_network().forward(inputs)


def _vjp(
    params: MLPParams,
    inputs: NDArray[np.float64],
    upstream: NDArray[np.float64],
    size: NDArray[np.float64] | None = None,
) -> tuple[Arrays, Arrays]:
    """``Σ_i upstream_i · ∂net(inputs_i)/∂θ``, one array per parameter, by the reference's
    Jacobians; and, for its rounding tolerance, ``Σ_i size_i · J⁺_i`` (zeros without ``size``),
    where ``J⁺`` is the Jacobian of the *absolute network* (``|W|``, ``|b|``, no activation) at
    ``|x|``: a bound on every term the float32 backward pass multiplies and adds, including the
    pre-activations whose cancellation a plain ``|J|`` would hide."""
    network = params.numpy_network()
    absolute = MLP(
        [np.abs(w) for w in params.weights],
        [np.abs(b) for b in params.biases],
        hidden_activation="identity",
        output_activation="identity",
    )
    total = [np.zeros_like(p) for p in params.parameters()]
    scale = [np.zeros_like(p) for p in params.parameters()]
    for index, (x, u) in enumerate(zip(inputs, upstream, strict=True)):
        if np.any(u):
            jacobians, _ = network.jacobian(x)
            for j, jacobian in enumerate(jacobians):
                total[j] += np.tensordot(u, jacobian, axes=(0, 0))
        if size is not None and np.any(size[index]):
            bounds, _ = absolute.jacobian(np.abs(x))
            for j, jacobian in enumerate(bounds):
                scale[j] += np.tensordot(size[index], jacobian, axes=(0, 0))
    return total, scale


def _abs_forward(params: MLPParams, inputs: NDArray[np.float64]) -> NDArray[np.float64]:
    """The network evaluated with ``|W|``, ``|b|``, ``|x|`` and no activation: a bound on the size of
    every sum a float32 forward pass adds up (``|tanh z| ≤ |z|``), hence on its rounding."""
    a = np.abs(inputs)
    for w, b in zip(params.weights, params.biases, strict=True):
        a = a @ np.abs(w).T + np.abs(b)
    return a


def _mask_flags(batch: BatchArrays, mask: Mask) -> NDArray[np.bool_]:
    """The ``terminated`` array whose ``1 − d`` is the wiring's mask, for the reference's targets."""
    term, trunc = batch.terminated, batch.truncated
    flags = {
        "terminated": term,
        "done": term | trunc,
        "none": np.zeros_like(term),
        "inverted": ~term,
        "terminal_before_limit": term & ~trunc,
        "truncated": trunc,
    }
    return np.asarray(flags[mask], dtype=np.bool_)


def _loss_derivative(
    q: NDArray[np.float64], y: NDArray[np.float64], loss: Loss
) -> NDArray[np.float64]:
    """``∂L/∂q_i`` of each prediction."""
    B = q.shape[0]
    if loss == "broadcast":  # mean over all pairs (i, j) of (q_i − y_j)²
        return np.asarray(2.0 * (q - np.mean(y)) / B, dtype=np.float64)
    delta = q - y
    if loss == "huber":
        return np.asarray(np.clip(delta, -1.0, 1.0) / B, dtype=np.float64)
    if loss == "sum":
        return np.asarray(2.0 * delta, dtype=np.float64)
    return np.asarray(2.0 * delta / B, dtype=np.float64)


def _derivative_scale(loss: Loss, B: int) -> float:
    """How a loss derivative scales the size of its TD error: ``2/B`` for the mean squared error."""
    return {"mse": 2.0 / B, "huber": 1.0 / B, "sum": 2.0, "broadcast": 2.0 / B}[loss]


def _tolerance(scale: Arrays) -> Arrays:
    """:data:`GRADIENT_ULPS` · eps(float32) · the largest term scale in each parameter tensor."""
    return [
        np.full(t.shape, GRADIENT_ULPS * EPS32 * (float(np.max(t)) if t.size else 0.0))
        for t in scale
    ]


def _clip(gradient: Arrays, bound: Arrays, max_norm: float | None) -> tuple[Arrays, Arrays]:
    if max_norm is None:
        return gradient, bound
    norm = float(np.sqrt(sum(float(np.sum(g * g)) for g in gradient)))
    factor = min(1.0, max_norm / (norm + 1e-6))
    return [g * factor for g in gradient], [b * factor for b in bound]


def _add(a: Arrays, b: Arrays) -> Arrays:
    return [x + y for x, y in zip(a, b, strict=True)]


def _blend(online: Arrays, target: Arrays, tau: float) -> Arrays:
    return reference.soft_update(target, online, tau=tau)


def _blend_bound(online: Arrays, target: Arrays) -> Arrays:
    return [UPDATE_ULPS * EPS32 * (np.abs(o) + np.abs(t)) for o, t in zip(online, target)]


# --- predictions --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Alternative:
    """One acceptable value of an observed quantity, with its tolerance."""

    label: str
    expected: Arrays
    bound: Arrays


@dataclass
class CallPrediction:
    """What one call should have done."""

    gradients: dict[str, list[Alternative]]
    """For each optimiser, the gradients it may apply (any one of them is right)."""
    targets: dict[str, Alternative]
    """Each target network's parameters after the call."""
    online: dict[str, Alternative]
    """Each online network's parameters after the call."""


def predict(case: StepCase, trajectory: Trajectory, wiring: Wiring) -> list[CallPrediction]:
    """What a step wired as ``wiring`` does on each recorded call of ``trajectory``."""
    predictions = []
    previous: CallRecord | None = None
    for index, (batch, call) in enumerate(zip(case.batches, trajectory.calls)):
        if case.algorithm == "td3":
            prediction = _td3_call(case, index, call, previous, wiring)
        elif case.algorithm == "ddpg":
            prediction = _ddpg_call(case, batch, call, previous, wiring)
        else:
            prediction = _dqn_call(case, batch, call, previous, wiring)
        predictions.append(prediction)
        previous = call
    return predictions


def _network(case: StepCase, call: CallRecord, name: str) -> MLPParams:
    return with_parameters(case.networks[name], call.start[name])


def _leftover(previous: CallRecord | None, network: str, like: Arrays) -> Arrays:
    if previous is None or network not in previous.leftover:
        return [np.zeros_like(p) for p in like]
    return previous.leftover[network]


def _dqn_call(
    case: StepCase,
    batch: BatchArrays,
    call: CallRecord,
    previous: CallRecord | None,
    wiring: Wiring,
) -> CallPrediction:
    online = _network(case, call, "q_network")
    target = _network(case, call, "target_network")
    evaluator = target if wiring.evaluator == "target" else online
    s = batch.observations
    s_next = batch.next_observations if wiring.next_states == "next" else s
    next_q = _forward(evaluator, s_next)
    selector = wiring.selector
    if selector == "evaluator" and case.algorithm == "double_dqn":
        selector = "online_next"
    if selector == "evaluator":
        picked = np.argmax(next_q, axis=1)
    else:
        chooser, at = {
            "online_next": (online, s_next),
            "target_next": (target, s_next),
            "online_current": (online, s),
        }[selector]
        picked = np.argmax(_forward(chooser, at), axis=1)
    rows = np.arange(batch.size)
    values: NDArray[np.float64] = next_q[rows, picked]
    if wiring.value == "argmax":
        values = picked.astype(np.float64)
    elif wiring.value == "global_max":
        values = np.full(batch.size, float(np.max(next_q)))
    reward = batch.rewards if wiring.reward == "reward" else np.zeros_like(batch.rewards)
    gamma = case.gamma if wiring.gamma is None else wiring.gamma
    flags = _mask_flags(batch, wiring.mask)
    # The reference's target, fed the values the wiring bootstraps from (the max of one column is
    # its entry).
    y = reference.dqn_td_target(reward, values[:, None], flags, gamma=gamma)

    q_all = _forward(online, s)
    chosen = np.asarray(batch.actions, dtype=np.int64)
    if wiring.prediction == "max":
        chosen = np.argmax(q_all, axis=1)
    q = q_all[rows, chosen]
    du = _loss_derivative(q, y, wiring.loss)
    upstream = np.zeros_like(q_all)
    upstream[rows, chosen] = du
    # The size of what each row's loss derivative is computed from: the prediction's and the
    # target's sums (their absolute forward passes), so that its float32 rounding is bounded.
    mask = 1.0 - flags.astype(np.float64)
    sizes = (
        np.abs(q - y)
        + _abs_forward(online, s)[rows, chosen]
        + np.abs(reward)
        + gamma * mask * np.max(_abs_forward(evaluator, s_next), axis=1)
    ) * _derivative_scale(wiring.loss, batch.size)
    weights = np.zeros_like(q_all)
    weights[rows, chosen] = sizes
    gradient, scale = _vjp(online, s, upstream, weights)
    if wiring.target_gradient and wiring.evaluator == "online" and wiring.value == "max":
        back = np.zeros_like(next_q)
        back[rows, picked] = -du * gamma * mask
        if wiring.loss == "broadcast":  # ∂L/∂y_j = −(2/B²) Σ_i (q_i − y_j)
            back[rows, picked] = -2.0 * (np.mean(q) - y) / batch.size * gamma * mask
        back_sizes = np.zeros_like(next_q)
        back_sizes[rows, picked] = sizes * gamma * mask
        through, through_scale = _vjp(online, s_next, back, back_sizes)
        gradient, scale = _add(gradient, through), _add(scale, through_scale)
    if "optimizer" in wiring.accumulate:  # added before clipping, as clip_grad_norm_ sees .grad
        left = _leftover(previous, "q_network", gradient)
        gradient, scale = _add(gradient, left), _add(scale, [np.abs(x) for x in left])
    gradient, bound = _clip(gradient, _tolerance(scale), wiring.clip)

    online_after = call.after("optimizer", "q_network")
    target_start = call.start["target_network"]
    target_end = online_after if wiring.dqn_target == "hard" else target_start
    return CallPrediction(
        gradients={"optimizer": [Alternative("", gradient, bound)]},
        targets={"target_network": Alternative("", target_end, _zero_bound(target_end))},
        online={"q_network": Alternative("", online_after, _zero_bound(online_after))},
    )


def _zero_bound(arrays: Arrays) -> Arrays:
    return [np.zeros_like(a) for a in arrays]


def _ddpg_call(
    case: StepCase,
    batch: BatchArrays,
    call: CallRecord,
    previous: CallRecord | None,
    wiring: Wiring,
) -> CallPrediction:
    actor = _network(case, call, "actor")
    critic = _network(case, call, "critic")
    target_actor = (
        actor if wiring.target_actor == "online" else _network(case, call, "actor_target")
    )
    target_critic = (
        critic if wiring.target_critic == "online" else _network(case, call, "critic_target")
    )
    s, a = batch.observations, np.asarray(batch.actions, dtype=np.float64)
    s_next = batch.next_observations if wiring.next_states == "next" else s
    reward = batch.rewards if wiring.reward == "reward" else np.zeros_like(batch.rewards)
    gamma = case.gamma if wiring.gamma is None else wiring.gamma
    flags = _mask_flags(batch, wiring.mask)
    y = reference.ddpg_critic_target(
        reward,
        s_next,
        flags,
        target_actor=target_actor.numpy_actor(),
        target_critic=target_critic.numpy_critic(),
        gamma=gamma,
    )
    critic_inputs = np.concatenate([s, a], axis=1)
    q = _forward(critic, critic_inputs)[:, 0]
    du = _loss_derivative(q, y, wiring.loss)
    mask = 1.0 - flags.astype(np.float64)
    next_inputs = np.concatenate([s_next, _forward(target_actor, s_next)], axis=1)
    sizes = (
        np.abs(q - y)
        + _abs_forward(critic, critic_inputs)[:, 0]
        + np.abs(reward)
        + gamma * mask * _abs_forward(target_critic, next_inputs)[:, 0]
    ) * _derivative_scale(wiring.loss, batch.size)
    critic_gradient, critic_scale = _vjp(critic, critic_inputs, du[:, None], sizes[:, None])
    policy = _forward(actor, s)
    policy_inputs = np.concatenate([s, policy], axis=1)
    B = batch.size
    if wiring.target_gradient and wiring.target_critic == "online":
        back = -du * gamma * mask
        if wiring.loss == "broadcast":
            back = -2.0 * (np.mean(q) - y) / B * gamma * mask
        through, through_scale = _vjp(
            critic, next_inputs, back[:, None], (sizes * gamma * mask)[:, None]
        )
        critic_gradient = _add(critic_gradient, through)
        critic_scale = _add(critic_scale, through_scale)
    if wiring.actor_into_critic:
        per_row = np.full((B, 1), 1.0 / B)
        leak, leak_scale = _vjp(critic, policy_inputs, -wiring.actor_sign * per_row, per_row)
        critic_gradient = _add(critic_gradient, leak)
        critic_scale = _add(critic_scale, leak_scale)
    if "critic_optimizer" in wiring.accumulate:
        left = _leftover(previous, "critic", critic_gradient)
        critic_gradient = _add(critic_gradient, left)
        critic_scale = _add(critic_scale, [np.abs(x) for x in left])
    critic_gradient, critic_bound = _clip(critic_gradient, _tolerance(critic_scale), wiring.clip)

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
        _, scale = _vjp(actor, s, np.zeros_like(policy), weights)
        if "actor_optimizer" in wiring.accumulate:
            left = _leftover(previous, "actor", gradient)
            gradient, scale = _add(gradient, left), _add(scale, [np.abs(x) for x in left])
        actor_alternatives.append(Alternative(label, gradient, _tolerance(scale)))

    online_after = {
        "actor": call.after("actor_optimizer", "actor"),
        "critic": critic_after,
    }
    targets: dict[str, Alternative] = {}
    online: dict[str, Alternative] = {}
    tau = case.tau if wiring.tau is None else wiring.tau
    assert tau is not None
    for name in ("actor", "critic"):
        target_name = TARGET_OF[name]
        new, old = online_after[name], call.start[target_name]
        bound = _blend_bound(new, old)
        soft = wiring.soft
        moved = soft in ("after", "before", "hard", "swapped") or soft == f"{name}_only"
        if not moved or soft == "into_online":
            end = old
        elif soft == "before":
            end = _blend(call.start[name], old, tau)
        elif soft == "hard":
            end = [n.copy() for n in new]
        elif soft == "swapped":
            end = _blend(new, old, 1.0 - tau)
        else:
            end = _blend(new, old, tau)
        targets[target_name] = Alternative("", end, bound if end is not old else _zero_bound(old))
        # Into the online network: the blend's roles swapped, θ ← τ·θ' + (1 − τ)·θ.
        online_end = _blend(old, new, tau) if soft == "into_online" else new
        online[name] = Alternative(
            "", online_end, bound if soft == "into_online" else _zero_bound(new)
        )
    return CallPrediction(
        gradients={"critic_optimizer": [Alternative("", critic_gradient, critic_bound)]}
        | {"actor_optimizer": actor_alternatives},
        targets=targets,
        online=online,
    )


def _td3_target(
    case: StepCase,
    index: int,
    call: CallRecord,
    wiring: Wiring,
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
        actor if wiring.target_actor == "online" else _network(case, call, "actor_target")
    )
    target_critics = [
        critic if wiring.target_critic == "online" else _network(case, call, f"{name}_target")
        for name, critic in zip(("critic_1", "critic_2"), critics, strict=True)
    ]
    if wiring.twin == "first":
        target_critics = target_critics[:1]
    elif wiring.twin == "own":
        target_critics = [target_critics[own]]
    s_next = batch.next_observations if wiring.next_states == "next" else batch.observations
    reward = batch.rewards if wiring.reward == "reward" else np.zeros_like(batch.rewards)
    gamma = case.gamma if wiring.gamma is None else wiring.gamma
    flags = _mask_flags(batch, wiring.mask)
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
        actions = np.clip(_forward(target_actor, s_next) + np.clip(noise, -clip, clip), -1, 1)
    else:
        # The same steps, with the maximum or without the action clip (no reference for those).
        actions = _forward(target_actor, s_next) + np.clip(noise, -clip, clip)
        if wiring.action_clip:
            actions = np.clip(actions, -1.0, 1.0)
        inputs = np.concatenate([s_next, actions], axis=1)
        values = np.stack([_forward(c, inputs)[:, 0] for c in target_critics])
        bootstrap = np.max(values, axis=0) if wiring.twin == "max" else np.min(values, axis=0)
        y = reward + gamma * (1.0 - flags.astype(np.float64)) * bootstrap
    inputs = np.concatenate([s_next, actions], axis=1)
    size = np.max(np.stack([_abs_forward(c, inputs)[:, 0] for c in target_critics]), axis=0)
    mask = 1.0 - flags.astype(np.float64)
    return y, actions, np.abs(reward) + gamma * mask * size


def _td3_call(
    case: StepCase,
    index: int,
    call: CallRecord,
    previous: CallRecord | None,
    wiring: Wiring,
) -> CallPrediction:
    """One call of a TD3 step: the critic step on the sum of both critics' losses to the clipped
    double-Q target; on the calls :func:`actor_updates` names, the actor step on ``−Q_1(s, π(s))``
    (at the updated or at the old critic) and the soft update of the three targets."""
    batch = case.batches[index]
    actor = _network(case, call, "actor")
    critics = [_network(case, call, name) for name in ("critic_1", "critic_2")]
    names = ("critic_1", "critic_2")
    targets_y = [_td3_target(case, index, call, wiring, actor, critics)]
    if wiring.twin == "own":
        targets_y.append(_td3_target(case, index, call, wiring, actor, critics, own=1))
    s, a = batch.observations, np.asarray(batch.actions, dtype=np.float64)
    B = batch.size
    critic_inputs = np.concatenate([s, a], axis=1)
    # Each critic's gradient of its own loss, with its rounding scale.
    per_critic: list[tuple[Arrays, Arrays]] = []
    for k, critic in enumerate(critics):
        y, _, target_size = targets_y[min(k, len(targets_y) - 1)]
        q = _forward(critic, critic_inputs)[:, 0]
        du = _loss_derivative(q, y, wiring.loss)
        sizes = (
            np.abs(q - y) + _abs_forward(critic, critic_inputs)[:, 0] + target_size
        ) * _derivative_scale(wiring.loss, B)
        if k == 1 and not wiring.train_critic_2:
            du = np.zeros_like(du)
        per_critic.append(_vjp(critic, critic_inputs, du[:, None], sizes[:, None]))
    gradients: dict[str, list[Alternative]] = {}
    # One optimiser over both critics (critic_1's parameters first), or one per critic; a missing
    # zero_grad of "critic_optimizer" is one of every critic optimiser.
    groups = (
        [("critic_optimizer", [0, 1])]
        if case.critic_optimizers == 1
        else [(critic_optimizer_of(case, name), [k]) for k, name in enumerate(names)]
    )
    for optimizer, members in groups:
        critic_gradient = [g for k in members for g in per_critic[k][0]]
        critic_scale = [x for k in members for x in per_critic[k][1]]
        if optimizer in wiring.accumulate or "critic_optimizer" in wiring.accumulate:
            left = [x for k in members for x in _leftover(previous, names[k], call.start[names[k]])]
            critic_gradient = _add(critic_gradient, left)
            critic_scale = _add(critic_scale, [np.abs(x) for x in left])
        critic_gradient, critic_bound = _clip(
            critic_gradient, _tolerance(critic_scale), wiring.clip
        )
        gradients[optimizer] = [Alternative("", critic_gradient, critic_bound)]

    delayed = actor_updates(case, index)
    if delayed:
        policy = _forward(actor, s)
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
            gradient, magnitude = _td3_actor_gradient(actor, at, s, wiring)
            weights = np.full((B, policy.shape[1]), magnitude / B)
            _, scale = _vjp(actor, s, np.zeros_like(policy), weights)
            if "actor_optimizer" in wiring.accumulate:
                left = _leftover(previous, "actor", gradient)
                gradient, scale = _add(gradient, left), _add(scale, [np.abs(x) for x in left])
            alternatives.append(Alternative(label, gradient, _tolerance(scale)))
        gradients["actor_optimizer"] = alternatives

    tau = case.tau if wiring.tau is None else wiring.tau
    assert tau is not None
    moves = delayed or not wiring.delayed_targets
    targets: dict[str, Alternative] = {}
    online: dict[str, Alternative] = {}
    for name in ("actor", "critic_1", "critic_2"):
        optimizer = "actor_optimizer" if name == "actor" else critic_optimizer_of(case, name)
        new, old = call.after(optimizer, name), call.start[TARGET_OF[name]]
        skipped = wiring.soft == "none" or (wiring.soft == "not_critic_2" and name == "critic_2")
        if moves and not skipped:
            end = _blend(new, old, tau)
            targets[TARGET_OF[name]] = Alternative("", end, _blend_bound(new, old))
        else:
            targets[TARGET_OF[name]] = Alternative("", old, _zero_bound(old))
        online[name] = Alternative("", new, _zero_bound(new))
    return CallPrediction(gradients=gradients, targets=targets, online=online)


def _td3_actor_gradient(
    actor: MLPParams, critics: list[MLPParams], s: NDArray[np.float64], wiring: Wiring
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
    inputs = np.concatenate([s, _forward(actor, s)], axis=1)
    first = _forward(critics[0], inputs)[:, 0] <= _forward(critics[1], inputs)[:, 0]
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


# --- comparing ----------------------------------------------------------------------------------


def within(got: Sequence[NDArray[np.float64]], want: Alternative, slack: float = 1.0) -> bool:
    """Whether ``got`` matches ``want`` within ``slack`` times its tolerance (NaN never does)."""
    if len(got) != len(want.expected):
        return False
    for g, e, b in zip(got, want.expected, want.bound, strict=True):
        if g.shape != e.shape:
            return False
        error = np.abs(g - e)
        if np.any(np.isnan(error)) or np.any(error > slack * b):
            return False
    return True


def max_excess(got: Sequence[NDArray[np.float64]], want: Alternative) -> tuple[int, float, float]:
    """The parameter tensor with the largest error beyond tolerance: its index, that error, and the
    tolerance there."""
    worst = (0, 0.0, 0.0)
    best_excess = -np.inf
    for index, (g, e, b) in enumerate(zip(got, want.expected, want.bound, strict=True)):
        error = np.abs(g - e)
        excess = np.where(np.isnan(error), np.inf, error - b)
        at = int(np.argmax(excess)) if excess.size else 0
        if excess.size and float(excess.flat[at]) > best_excess:
            best_excess = float(excess.flat[at])
            worst = (index, float(error.flat[at]), float(b.flat[at]))
    return worst


def observed_predictions(
    trajectory: Trajectory, predictions: Sequence[CallPrediction], slack: float = 1.0
) -> bool:
    """Whether every observed quantity of ``trajectory`` matches ``predictions``: each optimiser's
    gradient (one of its alternatives), every target and online network after each call."""
    for call, prediction in zip(trajectory.calls, predictions, strict=True):
        for optimizer, alternatives in prediction.gradients.items():
            event = call.event(optimizer)
            if event is None:
                return False
            if not any(within(event.gradient, alt, slack) for alt in alternatives):
                return False
        for name, want in (prediction.targets | prediction.online).items():
            if not within(call.end[name], want, slack):
                return False
    return True
