"""DQN's update step (Mnih et al. 2015): the record the kit checks a DQN step by.

``step(batch, *, q_network, target_network, optimizer, gamma)``: one gradient step of the mean
squared TD error ``(Q(s, a) − y)²`` with ``y = r + γ(1 − terminated)·max_a' Q'(s', a')`` from the
target network; the target network is not updated inside the step. Everything the kit knows about
this step is here: the networks and the optimiser, the wiring and its prediction, the bugs with
their fixes, what is checked, and the cases. Double DQN (:mod:`rlverify.registry.steps.double_dqn`)
is this step with another bootstrap action.

This module uses NumPy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify import reference
from rlverify.registry.steps.cases import (
    STORED_GAMMA,
    STORED_WIDTH,
    Arrays,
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

__all__ = ["DQN", "DQNWiring", "draw_dqn_case", "predict_dqn_call"]

NETWORKS = ("q_network", "target_network")
TARGETS = {"q_network": "target_network"}
FORMS = (StepForm({"optimizer": ("q_network",)}),)


@dataclass(frozen=True)
class DQNWiring(Wiring):
    """How a DQN step makes its target and its prediction."""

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
    declared_update: Literal[
        "as_declared", "skipped", "every_call", "one_minus_tau", "other_order"
    ] = "as_declared"
    """How a step that declares a :attr:`target_update` makes it: as declared; not at all; on
    every call; with τ and 1 − τ swapped; or in the other order (before the gradient step where
    after was declared, or the reverse)."""


def predict_dqn_call(
    case: StepCase,
    index: int,
    call: CallRecord,
    previous: CallRecord | None,
    wiring: DQNWiring,
) -> CallPrediction:
    """One call of a DQN (or Double DQN) step wired as ``wiring``: the optimiser's gradient of the
    loss to the reference's target, and the target network left alone (or copied)."""
    batch = case.batches[index]
    online = network_at(case, call, "q_network")
    declared = _declared_update(wiring, index)
    target_start = call.start["target_network"]
    moved_before: Arrays | None = None
    if declared is not None and declared[1] == "before":
        # Stable-Baselines3's order: the target moves toward the weights the call started with,
        # and this call's target is computed with the moved network.
        moved_before = blend(call.start["q_network"], target_start, declared[0])
        target = with_parameters(case.networks["target_network"], moved_before)
    else:
        target = network_at(case, call, "target_network")
    evaluator = target if wiring.evaluator == "target" else online
    s = batch.observations
    s_next = batch.next_observations if wiring.next_states == "next" else s
    next_q = forward(evaluator, s_next)
    selector = wiring.selector
    if selector == "evaluator":
        picked = np.argmax(next_q, axis=1)
    else:
        chooser, at = {
            "online_next": (online, s_next),
            "target_next": (target, s_next),
            "online_current": (online, s),
        }[selector]
        picked = np.argmax(forward(chooser, at), axis=1)
    rows = np.arange(batch.size)
    values: NDArray[np.float64] = next_q[rows, picked]
    if wiring.value == "argmax":
        values = picked.astype(np.float64)
    elif wiring.value == "global_max":
        values = np.full(batch.size, float(np.max(next_q)))
    reward = batch.rewards if wiring.reward == "reward" else np.zeros_like(batch.rewards)
    gamma = case.gamma if wiring.gamma is None else wiring.gamma
    flags = mask_flags(batch, wiring.mask)
    # The reference's target, fed the values the wiring bootstraps from (the max of one column is
    # its entry).
    y = reference.dqn_td_target(reward, values[:, None], flags, gamma=gamma)

    q_all = forward(online, s)
    chosen = np.asarray(batch.actions, dtype=np.int64)
    if wiring.prediction == "max":
        chosen = np.argmax(q_all, axis=1)
    q = q_all[rows, chosen]
    du = loss_derivative(q, y, wiring.loss)
    upstream = np.zeros_like(q_all)
    upstream[rows, chosen] = du
    # The size of what each row's loss derivative is computed from: the prediction's and the
    # target's sums (their absolute forward passes), so that its float32 rounding is bounded.
    mask = 1.0 - flags.astype(np.float64)
    sizes = (
        np.abs(q - y)
        + abs_forward(online, s)[rows, chosen]
        + np.abs(reward)
        + gamma * mask * np.max(abs_forward(evaluator, s_next), axis=1)
    ) * derivative_scale(wiring.loss, batch.size)
    weights = np.zeros_like(q_all)
    weights[rows, chosen] = sizes
    gradient, scale = vjp(online, s, upstream, weights)
    if wiring.target_gradient and wiring.evaluator == "online" and wiring.value == "max":
        back = np.zeros_like(next_q)
        back[rows, picked] = -du * gamma * mask
        if wiring.loss == "broadcast":  # ∂L/∂y_j = −(2/B²) Σ_i (q_i − y_j)
            back[rows, picked] = -2.0 * (np.mean(q) - y) / batch.size * gamma * mask
        back_sizes = np.zeros_like(next_q)
        back_sizes[rows, picked] = sizes * gamma * mask
        through, through_scale = vjp(online, s_next, back, back_sizes)
        gradient, scale = add(gradient, through), add(scale, through_scale)
    if "optimizer" in wiring.accumulate:  # added before clipping, as clip_grad_norm_ sees .grad
        left = leftover(previous, "q_network", gradient)
        gradient, scale = add(gradient, left), add(scale, [np.abs(x) for x in left])
    gradient, bound = clip_gradient(gradient, tolerance(scale), wiring.clip)

    online_after = call.after("optimizer", "q_network")
    target_end = Alternative("", target_start, zero_bound(target_start))
    if wiring.dqn_target == "hard":
        target_end = Alternative("", online_after, zero_bound(online_after))
    elif declared is not None:
        source = online_after if moved_before is None else call.start["q_network"]
        moved = blend(source, target_start, declared[0]) if moved_before is None else moved_before
        target_end = Alternative("", moved, blend_bound(source, target_start))
    return CallPrediction(
        gradients={"optimizer": [Alternative("", gradient, bound)]},
        targets={"target_network": target_end},
        online={"q_network": Alternative("", online_after, zero_bound(online_after))},
    )


def _declared_update(wiring: DQNWiring, index: int) -> tuple[float, str] | None:
    """The τ and the order of the target update that call ``index`` of a step wired so makes, if
    it makes one: the declared update, or the way ``wiring.declared_update`` gets it wrong."""
    declared = wiring.target_update
    if declared is None or wiring.declared_update == "skipped":
        return None
    if not (declared.due(index) or wiring.declared_update == "every_call"):
        return None
    tau = 1.0 - declared.tau if wiring.declared_update == "one_minus_tau" else declared.tau
    order = declared.order
    if wiring.declared_update == "other_order":
        order = "before" if order == "after" else "after"
    return tau, order


MISSING_ZERO_GRAD = StepBug(
    "missing_zero_grad",
    "never clears the gradients: each optimizer.step() applies this batch's gradient plus "
    "everything left in .grad by the previous call",
    "call optimizer.zero_grad() before loss.backward()",
    {"accumulate": {"optimizer"}},
)

TARGET_FROM_ONLINE_NETWORK = StepBug(
    "target_from_online_network",
    "computes the target with the online network instead of the target network",
    "evaluate next_observations with target_network, under torch.no_grad()",
    {"evaluator": "online"},
)

TARGET_WITH_GRADIENT = StepBug(
    "target_with_gradient",
    "computes the target with the online network and back-propagates through it: the "
    "semi-gradient becomes a full gradient",
    "compute the target with target_network under torch.no_grad() (or .detach() it)",
    {"evaluator": "online", "target_gradient": True},
)

ARGMAX_AS_MAX = StepBug(
    "argmax_as_max",
    "bootstraps from the index of the best next action (argmax) instead of its value (max)",
    "use .max(dim=1).values, not .argmax(dim=1)",
    {"value": "argmax"},
)

GLOBAL_MAX = StepBug(
    "global_max",
    "bootstraps every row from one maximum over the whole batch (.max() without a dim)",
    "take the maximum over actions only: .max(dim=1).values",
    {"value": "global_max"},
)

MAX_INSTEAD_OF_TAKEN = StepBug(
    "max_instead_of_taken",
    "regresses the maximum Q over actions toward the target instead of Q of the action taken",
    "gather the taken action: q_network(obs).gather(1, actions.unsqueeze(1)).squeeze(1)",
    {"prediction": "max"},
)

HARD_COPY_EVERY_STEP = StepBug(
    "hard_copy_every_step",
    "copies the online network into the target network at every step",
    "leave the target network alone in the gradient step; copy it every N steps, outside",
    {"dqn_target": "hard"},
)

DECLARED_UPDATE_SKIPPED = StepBug(
    "declared_target_update_skipped",
    "declares a target update inside the step (target_update=) but leaves the target network alone",
    "after optimizer.step(), blend each target parameter toward its online one: "
    "target.lerp_(online, tau) (or copy it on every N-th call), or check the step without "
    "target_update",
    {"declared_update": "skipped"},
)

DECLARED_UPDATE_EVERY_CALL = StepBug(
    "declared_target_update_every_call",
    "updates the target network on every call, not once every N calls as declared",
    "count the calls and update only when calls % N == 0 (counting from 1)",
    {"declared_update": "every_call"},
)

DECLARED_UPDATE_SWAPPED_TAU = StepBug(
    "declared_target_update_swapped_tau",
    "blends the target with τ and 1 − τ swapped: θ' ← (1 − τ)θ + τθ'",
    "θ' ← τθ + (1 − τ)θ': target.lerp_(online, tau), or "
    "target.mul_(1 - tau).add_(online, alpha=tau)",
    {"declared_update": "one_minus_tau"},
)

DECLARED_UPDATE_OTHER_ORDER = StepBug(
    "declared_target_update_order",
    "updates the target network on the other side of the gradient step than declared",
    "declare the order the step uses: TargetUpdate(..., order='before') when the target moves "
    "before optimizer.step() (Stable-Baselines3's order), order='after' when it moves after it",
    {"declared_update": "other_order"},
)

VALUE_BUGS = (
    ARGMAX_AS_MAX,
    GLOBAL_MAX,
    MAX_INSTEAD_OF_TAKEN,
    DECLARED_UPDATE_SKIPPED,
    DECLARED_UPDATE_EVERY_CALL,
    DECLARED_UPDATE_SWAPPED_TAU,
    DECLARED_UPDATE_OTHER_ORDER,
    HARD_COPY_EVERY_STEP,
)
"""The bugs of what a DQN or Double DQN step bootstraps, regresses and copies. The four
``declared_target_update_*`` apply to a step that declares a target update, and come before the
hard copy, which a step copying on every call where a copy every N calls was declared also fits."""


def draw_dqn_case(draw: st.DrawFn, shape: Shape, algorithm: str = "dqn") -> StepCase:
    """A DQN case: 2 to 4 actions (one makes every max and argmax trivial), online and target
    Q-networks from distinct seeds."""
    B, F, hidden = shape.batch, shape.features, shape.hidden
    n = draw(st.integers(2, 4))
    seeds = draw(distinct_seeds(2))
    q, target = (seeded_mlp(s, [F, *hidden, n]) for s in seeds)
    networks = {"q_network": q, "target_network": target}
    drawn = tuple(draw(batches(B, F, actions=n, action_dim=None)) for _ in range(shape.calls))
    return StepCase(algorithm, drawn, networks, draw(coefficients()), None)


def stored_dqn_case(arrays: BatchArrays, algorithm: str = "dqn") -> StepCase:
    """The case a stored batch of two-action transitions is judged on."""
    F = arrays.observations.shape[1]
    layers = {name: [F, STORED_WIDTH, 2] for name in NETWORKS}
    networks = stored_networks(layers, actors=(), features=F)
    return StepCase(algorithm, (arrays, arrays), networks, STORED_GAMMA, None)


def keywords(case: StepCase, index: int) -> Mapping[str, Any]:  # noqa: ARG001 (one per call)
    return {"gamma": case.gamma}


DQN = StepAlgorithm(
    name="dqn",
    networks=NETWORKS,
    targets=TARGETS,
    forms=FORMS,
    hyperparameters=("gamma",),
    keywords=keywords,
    wiring=DQNWiring,
    predict_call=predict_dqn_call,
    bugs=with_common(
        MISSING_ZERO_GRAD, TARGET_FROM_ONLINE_NETWORK, TARGET_WITH_GRADIENT, *VALUE_BUGS
    ),
    checks=("the target network left alone",),
    draw_case=draw_dqn_case,
    stored_case=stored_dqn_case,
    siblings=("double_dqn",),
)
"""DQN's step."""
