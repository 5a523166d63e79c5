"""Known bugs of the handout's equations, written as alternative formulas: *bug hypotheses*.

When an implementation disagrees with the reference, :func:`rlverify.testing.check_equation`
evaluates every hypothesis of the equation on the failing cases (and on a few dozen more) and names
the bug whose formula reproduces the implementation's outputs everywhere. A formula that only fits
the minimal case is not enough: shrunk cases are degenerate (zeros, one transition), where many bugs
coincide.

Each formula reads a case (see :mod:`rlverify.testing.strategies`) and returns the outputs that an
implementation with that bug produces, in NumPy float64. A formula may raise where the bug would
crash (for example a max over the batch axis that does not broadcast); it then explains nothing.

Bugs that are not a different formula (gradient into the target, an input modified in place, a
``[B, B]`` broadcast, ...) are found by the kit's contract checks; :data:`CONTRACT_BUGS` names them.

This module uses NumPy only, so that :mod:`rlverify.equations` can import it without torch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlverify import reference
from rlverify.testing.strategies import Case, MLPParams

Outputs = list[NDArray[np.float64]]

__all__ = [
    "ACTOR_LOSS",
    "CLIP_GRAD_NORM",
    "CONTRACT_BUGS",
    "CRITIC_LOSS",
    "DDPG_CRITIC_TARGET",
    "DETERMINISTIC_POLICY_GRADIENT",
    "DOUBLE_DQN_TD_TARGET",
    "DQN_LOSS",
    "DQN_TD_TARGET",
    "EPSILON_GREEDY",
    "HARD_UPDATE",
    "HUBER_TD_LOSS",
    "LINEAR_SCHEDULE",
    "Q_LEARNING_UPDATE",
    "SOFT_UPDATE",
    "BugHypothesis",
    "ContractBug",
]


@dataclass(frozen=True)
class BugHypothesis:
    """One plausible wrong version of an equation."""

    bug: str
    """A short identifier, such as ``"no_terminal_mask"``; several formulas may share one."""
    title: str
    """What the implementation does wrong, as a sentence about it."""
    fix: str
    """What to change."""
    outputs: Callable[[Case], Outputs]
    """What an implementation with this bug returns on a case."""


@dataclass(frozen=True)
class ContractBug:
    """A bug found by a contract check rather than by a formula."""

    bug: str
    title: str
    fix: str


CONTRACT_BUGS: dict[str, ContractBug] = {
    bug.bug: bug
    for bug in (
        ContractBug(
            "broadcast",
            "a [B, 1] tensor meets a [B] one and broadcasts: the result is [B, 1] or [B, B] "
            "instead of [B]",
            "squeeze the [B, 1] tensor with .squeeze(1) (or index [:, 0]) before combining it with "
            "[B] tensors; never .squeeze() without a dimension",
        ),
        ContractBug(
            "batch_of_one",
            "a batch of one loses its batch dimension (a squeeze() without a dimension?)",
            "squeeze only the dimension you mean: .squeeze(1), not .squeeze()",
        ),
        ContractBug(
            "wrong_shape",
            "the result does not have the shape of the contract",
            "compare the result's shape with the signature in the equation's docs",
        ),
        ContractBug(
            "crash",
            "raises on a valid input",
            "run the minimal input below by hand; shapes of one are a common cause",
        ),
        ContractBug(
            "returns_nothing",
            "returns None where the contract returns a value",
            "return the result",
        ),
        ContractBug(
            "modifies_input",
            "modifies an input in place that the contract leaves alone",
            "work on a copy (.clone() in torch, .copy() in NumPy)",
        ),
        ContractBug(
            "updates_online",
            "updates the online network instead of the target network",
            "write into the target's tensors, e.g. target_param.lerp_(online_param, tau); "
            "check the order of the arguments (SB3's polyak_update takes the online parameters "
            "first)",
        ),
        ContractBug(
            "target_not_updated",
            "leaves the target's tensors unchanged: the new values were assigned to a name or list "
            "entry, not written into the tensors",
            "update in place: target_param.copy_(...) or .mul_()/.add_() under torch.no_grad()",
        ),
        ContractBug(
            "target_with_gradient",
            "computes the target with gradient: the result requires grad, so the loss would "
            "backpropagate into the target network",
            "compute the target under torch.no_grad() (or .detach() it)",
        ),
        ContractBug(
            "gradient_into_target",
            "lets gradient flow into the regression target",
            "use target.detach() inside the loss",
        ),
        ContractBug(
            "no_gradient",
            "no gradient reaches the parameters being trained (a .detach(), .item() or no_grad "
            "too many?)",
            "keep the graph from the trained parameters to the result",
        ),
        ContractBug(
            "wrong_gradient",
            "the result has the right value but the wrong gradient",
            "check for .detach() or .data on part of the expression",
        ),
        ContractBug(
            "grad_written",
            "writes into the .grad of a network it should leave alone (a .backward() call?)",
            "use torch.autograd.grad(loss, actor.parameters()), which touches no .grad",
        ),
        ContractBug(
            "wrong_action",
            "evaluates the critic at an action that is not the actor's action π(s)",
            "call critic(states, actor(states)) (for the target: target_critic(next_state, "
            "target_actor(next_state))), arguments in that order",
        ),
        ContractBug(
            "nondeterministic",
            "returns different results for the same input",
            "seed or remove the source of randomness",
        ),
    )
}
"""The bugs that contract checks find, by identifier."""


# --- helpers ------------------------------------------------------------------------------------


def _flat(value: Any) -> NDArray[np.float64]:
    return np.asarray(value, dtype=np.float64).reshape(-1)


def _bootstrap(
    case: Case,
    values: NDArray[np.float64],
    *,
    mask: str = "1-d",
    discount_reward: bool = False,
    gamma: float | None = None,
) -> Outputs:
    """``r + γ·m·values`` with the terminal factor ``m`` as named, or ``γ(r + m·values)``."""
    r = np.asarray(case["reward"], dtype=np.float64)
    d = np.asarray(case["terminated"], dtype=np.float64)
    g = case["gamma"] if gamma is None else gamma
    m = {"1-d": 1.0 - d, "none": np.ones_like(d), "d": d}[mask]
    if discount_reward:
        return [np.asarray(g * (r + m * values), dtype=np.float64)]
    return [np.asarray(r + g * m * values, dtype=np.float64)]


def _mse(case: Case, q: NDArray[np.float64]) -> NDArray[np.float64]:
    target: NDArray[np.float64] = np.asarray(case["target"], dtype=np.float64)
    return q - target


def _huber_of(x: NDArray[np.float64], delta: float) -> NDArray[np.float64]:
    """h_δ(x), elementwise."""
    a = np.abs(x)
    return np.where(a <= delta, 0.5 * x**2, delta * (a - 0.5 * delta))


def _taken(case: Case) -> NDArray[np.float64]:
    q = case["q_values"]
    return np.asarray(q[np.arange(q.shape[0]), case["action"]], dtype=np.float64)


def _loss_bugs(
    q_of: Callable[[Case], NDArray[np.float64]], *, all_actions: bool
) -> list[BugHypothesis]:
    def scalar(x: Any) -> Outputs:
        return [np.array(float(x))]

    bugs = [
        BugHypothesis(
            "sum_instead_of_mean",
            "sums the squared errors over the batch instead of averaging them",
            "use .mean(), not .sum()",
            lambda c: scalar(np.sum(_mse(c, q_of(c)) ** 2)),
        ),
        BugHypothesis(
            "half_scaled",
            "scales the loss by ½ (rlax's convention); the handout's loss has no ½",
            "drop the factor 0.5",
            lambda c: scalar(0.5 * np.mean(_mse(c, q_of(c)) ** 2)),
        ),
        BugHypothesis(
            "broadcast",
            "subtracts a [B] target from [B, 1] values: the mean runs over all B×B pairs",
            "squeeze the [B, 1] values (.squeeze(1)) before subtracting the target",
            lambda c: scalar(
                np.mean(
                    (q_of(c)[:, None] - np.asarray(c["target"], dtype=np.float64)[None, :]) ** 2
                )
            ),
        ),
        BugHypothesis(
            "misplaced_square",
            "squares the target alone, as the handout misprints it: mean(Q − y²)",
            "square the whole difference: mean((Q − y)²)",
            lambda c: scalar(np.mean(q_of(c) - np.asarray(c["target"], dtype=np.float64) ** 2)),
        ),
        BugHypothesis(
            "huber_loss",
            "uses the Huber (smooth L1) loss; the handout's loss is the squared error",
            "use the mean squared error, or check against a Huber reference of your own",
            lambda c: scalar(np.mean(_huber_of(_mse(c, q_of(c)), 1.0))),
        ),
    ]
    if all_actions:
        bugs.append(
            BugHypothesis(
                "all_actions",
                "regresses every action's value on the target, not only the taken action's",
                "select Q(s, a) of the taken action first: q_values.gather(1, action[:, None])",
                lambda c: scalar(
                    np.mean(
                        (
                            np.asarray(c["q_values"])
                            - np.asarray(c["target"], dtype=np.float64)[:, None]
                        )
                        ** 2
                    )
                ),
            )
        )
    return bugs


# --- tabular Q-learning -------------------------------------------------------------------------


def _tabular(
    case: Case,
    *,
    mask: str = "1-d",
    use_alpha: bool = True,
    discount_reward: bool = False,
    bootstrap: str = "next",
    mode: str = "sequential",
) -> Outputs:
    Q = np.array(case["q_table"], dtype=np.float64)
    original = Q.copy()
    s, a = _flat(case["state"]).astype(int), _flat(case["action"]).astype(int)
    r, s2 = _flat(case["reward"]), _flat(case["next_state"]).astype(int)
    d = _flat(case["terminated"])
    alpha, gamma = case["alpha"], case["gamma"]
    m = {"1-d": 1.0 - d, "none": np.ones_like(d), "d": d}[mask]

    def target(table: NDArray[np.float64], i: int) -> float:
        if bootstrap == "next":
            value = table[s2[i]].max()
        elif bootstrap == "current":
            value = table[s[i]].max()
        else:  # the whole table
            value = np.max(table)
        if discount_reward:
            return float(gamma * (r[i] + m[i] * value))
        return float(r[i] + gamma * m[i] * value)

    def step(table: NDArray[np.float64], i: int) -> float:
        t = target(table, i)
        return t if not use_alpha else table[s[i], a[i]] + alpha * (t - table[s[i], a[i]])

    if mode == "sequential":
        for i in range(len(s)):
            Q[s[i], a[i]] = step(Q, i)
    elif mode == "last_write":
        for i in range(len(s)):  # every step reads the original table; a later write wins
            Q[s[i], a[i]] = step(original, i)
    else:  # accumulate: np.add.at over increments computed from the original table
        for i in range(len(s)):
            Q[s[i], a[i]] += step(original, i) - original[s[i], a[i]]
    return [Q]


Q_LEARNING_UPDATE: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "no_terminal_mask",
        "bootstraps through terminal states: the target lacks the factor (1 − d)",
        "multiply γ·max Q(s′, ·) by (1 − terminated)",
        lambda c: _tabular(c, mask="none"),
    ),
    BugHypothesis(
        "inverted_terminal_mask",
        "multiplies the bootstrap term by d instead of (1 − d): bootstraps only at terminal states",
        "use (1 − terminated) (in torch: ~terminated or terminated.logical_not())",
        lambda c: _tabular(c, mask="d"),
    ),
    BugHypothesis(
        "ignored_alpha",
        "ignores α: Q(s, a) is replaced by the target instead of moving a fraction α towards it",
        "Q(s, a) += α·(target − Q(s, a))",
        lambda c: _tabular(c, use_alpha=False),
    ),
    BugHypothesis(
        "simultaneous_update",
        "applies the transitions simultaneously, all computed from the original table, instead of "
        "one after another",
        "loop over the transitions in order; a later one must see what an earlier one wrote",
        lambda c: _tabular(c, mode="last_write"),
    ),
    BugHypothesis(
        "simultaneous_update",
        "applies the transitions simultaneously (accumulated increments computed from the original "
        "table) instead of one after another",
        "loop over the transitions in order; a later one must see what an earlier one wrote",
        lambda c: _tabular(c, mode="accumulate"),
    ),
    BugHypothesis(
        "discounted_reward",
        "discounts the reward too: γ(r + max Q(s′, ·)) instead of r + γ max Q(s′, ·)",
        "only the bootstrap term is discounted",
        lambda c: _tabular(c, discount_reward=True),
    ),
    BugHypothesis(
        "bootstraps_from_current_state",
        "bootstraps from the current state's values max Q(s, ·) instead of the next state's",
        "use q_table[next_state]",
        lambda c: _tabular(c, bootstrap="current"),
    ),
    BugHypothesis(
        "max_wrong_axis",
        "takes the max over the whole table instead of over the next state's actions",
        "max over the actions of one row: q_table[next_state].max()",
        lambda c: _tabular(c, bootstrap="table"),
    ),
)


# --- DQN targets --------------------------------------------------------------------------------


def _q(case: Case, name: str) -> NDArray[np.float64]:
    return np.asarray(case[name], dtype=np.float64)


_TERMINAL_BUGS = (
    (
        "no_terminal_mask",
        "none",
        "bootstraps through terminal states: the target lacks (1 − d)",
        "multiply the bootstrap term by (1 − terminated)",
    ),
    (
        "inverted_terminal_mask",
        "d",
        "multiplies the bootstrap term by d instead of (1 − d): bootstraps only at terminal states",
        "use (1 − terminated) (in torch: ~terminated or terminated.logical_not())",
    ),
)


def _masked(values: Callable[[Case], NDArray[np.float64]], mask: str) -> Callable[[Case], Outputs]:
    return lambda c: _bootstrap(c, values(c), mask=mask)


def _target_bugs(values: Callable[[Case], NDArray[np.float64]]) -> list[BugHypothesis]:
    bugs = [
        BugHypothesis(bug, title, fix, _masked(values, mask))
        for bug, mask, title, fix in _TERMINAL_BUGS
    ]
    bugs.append(
        BugHypothesis(
            "discounted_reward",
            "discounts the reward too: γ(r + (1 − d)·Q′) instead of r + γ(1 − d)·Q′",
            "only the bootstrap term is discounted",
            lambda c: _bootstrap(c, values(c), discount_reward=True),
        )
    )
    bugs.append(
        BugHypothesis(
            "ignored_gamma",
            "ignores γ: the bootstrap term is not discounted",
            "multiply the bootstrap term by gamma",
            lambda c: _bootstrap(c, values(c), gamma=1.0),
        )
    )
    return bugs


DQN_TD_TARGET: tuple[BugHypothesis, ...] = (
    *_target_bugs(lambda c: _q(c, "next_q_values").max(axis=1)),
    BugHypothesis(
        "max_wrong_axis",
        "takes the max over the batch axis (dim 0) instead of over the actions",
        "max over the actions: next_q_values.max(dim=1).values",
        lambda c: _bootstrap(c, _q(c, "next_q_values").max(axis=0)),
    ),
    BugHypothesis(
        "min_instead_of_max",
        "takes the min over the actions instead of the max",
        "use the max over the actions",
        lambda c: _bootstrap(c, _q(c, "next_q_values").min(axis=1)),
    ),
    BugHypothesis(
        "mean_instead_of_max",
        "averages the next-state values over the actions instead of taking their max (that is "
        "expected SARSA under a uniform policy, not Q-learning)",
        "use the max over the actions",
        lambda c: _bootstrap(c, _q(c, "next_q_values").mean(axis=1)),
    ),
)


def _double(case: Case, select: str, evaluate: str) -> NDArray[np.float64]:
    chosen = _q(case, select).argmax(axis=1)
    values = _q(case, evaluate)
    return np.asarray(values[np.arange(values.shape[0]), chosen], dtype=np.float64)


DOUBLE_DQN_TD_TARGET: tuple[BugHypothesis, ...] = (
    *_target_bugs(lambda c: _double(c, "next_q_online", "next_q_target")),
    BugHypothesis(
        "selects_with_target_network",
        "selects the next action with the target network (max of Q(s′, ·; θ⁻)): that is the plain "
        "DQN target, not Double DQN",
        "select with the online values: next_q_online.argmax(dim=1), then evaluate with the target",
        lambda c: _bootstrap(c, _q(c, "next_q_target").max(axis=1)),
    ),
    BugHypothesis(
        "evaluates_with_online_network",
        "evaluates the selected action with the online network (max of Q(s′, ·; θ)) instead of the "
        "target network",
        "evaluate with the target values: next_q_target.gather(1, greedy)",
        lambda c: _bootstrap(c, _q(c, "next_q_online").max(axis=1)),
    ),
    BugHypothesis(
        "networks_swapped",
        "selects with the target network and evaluates with the online network: the two roles "
        "are swapped",
        "argmax of next_q_online, evaluated in next_q_target",
        lambda c: _bootstrap(c, _double(c, "next_q_target", "next_q_online")),
    ),
)


# --- losses -------------------------------------------------------------------------------------

DQN_LOSS: tuple[BugHypothesis, ...] = tuple(_loss_bugs(_taken, all_actions=True))
CRITIC_LOSS: tuple[BugHypothesis, ...] = tuple(
    _loss_bugs(lambda c: np.asarray(c["q_values"], dtype=np.float64), all_actions=False)
)


def _huber_mean(case: Case, *, delta: float | None = None, how: str = "huber") -> Outputs:
    d = case["delta"] if delta is None else delta
    x = _mse(case, _taken(case))
    a = np.abs(x)
    per_entry = {
        "huber": _huber_of(x, d),
        "smooth_l1": _huber_of(x, d) / d,  # torch's smooth_l1_loss(beta=δ): h_δ / δ
        "full_square": np.where(a <= d, x**2, d * (a - 0.5 * d)),
        "no_offset": np.where(a <= d, 0.5 * x**2, d * a),
    }[how]
    return [np.array(float(np.mean(per_entry)))]


HUBER_TD_LOSS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "squared_error",
        "uses the squared TD error (the handout's loss) instead of the Huber loss",
        "quadratic only for |x| ≤ δ, linear beyond: torch.nn.functional.huber_loss(q, y, delta=δ)",
        lambda c: [np.array(float(np.mean(_mse(c, _taken(c)) ** 2)))],
    ),
    BugHypothesis(
        "sum_instead_of_mean",
        "sums the Huber losses over the batch instead of averaging them",
        "use .mean(), not .sum()",
        lambda c: [np.array(float(np.sum(_huber_of(_mse(c, _taken(c)), c["delta"]))))],
    ),
    BugHypothesis(
        "ignored_delta",
        "ignores δ: the loss turns linear at |x| = 1 whatever δ is",
        "pass delta on: huber_loss(q, y, delta=delta)",
        lambda c: _huber_mean(c, delta=1.0),
    ),
    BugHypothesis(
        "smooth_l1_with_beta",
        "uses smooth_l1_loss(beta=δ), which is the Huber loss divided by δ",
        "use huber_loss(q, y, delta=δ), or multiply smooth_l1_loss(..., beta=δ) by δ",
        lambda c: _huber_mean(c, how="smooth_l1"),
    ),
    BugHypothesis(
        "quadratic_without_half",
        "uses x² instead of ½x² on the quadratic branch (the loss jumps at |x| = δ)",
        "h_δ(x) = ½x² for |x| ≤ δ",
        lambda c: _huber_mean(c, how="full_square"),
    ),
    BugHypothesis(
        "linear_without_offset",
        "uses δ|x| instead of δ(|x| − ½δ) on the linear branch (the loss jumps at |x| = δ)",
        "h_δ(x) = δ(|x| − ½δ) for |x| > δ",
        lambda c: _huber_mean(c, how="no_offset"),
    ),
    BugHypothesis(
        "broadcast",
        "subtracts a [B] target from [B, 1] values: the mean runs over all B×B pairs",
        "squeeze the [B, 1] values (.squeeze(1)) before subtracting the target",
        lambda c: [
            np.array(
                float(
                    np.mean(
                        _huber_of(
                            _taken(c)[:, None] - np.asarray(c["target"], dtype=np.float64)[None, :],
                            c["delta"],
                        )
                    )
                )
            )
        ],
    ),
    BugHypothesis(
        "all_actions",
        "regresses every action's value on the target, not only the taken action's",
        "select Q(s, a) of the taken action first: q_values.gather(1, action[:, None])",
        lambda c: [
            np.array(
                float(
                    np.mean(
                        _huber_of(
                            np.asarray(c["q_values"], dtype=np.float64)
                            - np.asarray(c["target"], dtype=np.float64)[:, None],
                            c["delta"],
                        )
                    )
                )
            )
        ],
    ),
)


# --- gradient clipping --------------------------------------------------------------------------


def _clip(case: Case, how: str) -> Outputs:
    g = [np.asarray(g_k, dtype=np.float64) for g_k in case["gradients"]]
    c = case["max_norm"]
    norms = [float(np.sqrt(np.sum(g_k**2))) for g_k in g]
    if how == "per_tensor":
        return [g_k * min(1.0, c / (n + 1e-6)) for g_k, n in zip(g, norms, strict=True)]
    if how == "by_value":
        return [np.clip(g_k, -c, c) for g_k in g]
    norm = {
        "uncapped": float(np.sqrt(sum(n**2 for n in norms))),
        "squared": float(sum(n**2 for n in norms)),
        "sum_of_norms": float(sum(norms)),
    }[how]
    coefficient = c / (norm + 1e-6)
    if how != "uncapped":
        coefficient = min(1.0, coefficient)
    return [g_k * coefficient for g_k in g]


CLIP_GRAD_NORM: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "per_tensor_norm",
        "clips each gradient by its own norm instead of by the norm of all of them together",
        "compute one total norm sqrt(Σ_k ‖g_k‖²) and scale every gradient by the same coefficient",
        lambda c: _clip(c, "per_tensor"),
    ),
    BugHypothesis(
        "clip_by_value",
        "clamps every entry to [−c, c] (clip_grad_value_) instead of scaling by the global norm",
        "scale every gradient by min(1, c / (‖g‖ + 1e-6)): torch.nn.utils.clip_grad_norm_",
        lambda c: _clip(c, "by_value"),
    ),
    BugHypothesis(
        "scales_up",
        "rescales the gradients to norm c also when they are smaller: the coefficient is not "
        "capped at 1",
        "use min(1, c / (‖g‖ + 1e-6))",
        lambda c: _clip(c, "uncapped"),
    ),
    BugHypothesis(
        "squared_norm",
        "divides by the squared norm Σ_k ‖g_k‖² (a missing square root)",
        "‖g‖ = sqrt(Σ_k ‖g_k‖²)",
        lambda c: _clip(c, "squared"),
    ),
    BugHypothesis(
        "sum_of_norms",
        "adds up the per-gradient norms Σ_k ‖g_k‖ instead of sqrt(Σ_k ‖g_k‖²)",
        "‖g‖ = sqrt(Σ_k ‖g_k‖²), the norm of all gradients as one vector",
        lambda c: _clip(c, "sum_of_norms"),
    ),
)


# --- DDPG ---------------------------------------------------------------------------------------


def _critic_at(
    params: MLPParams, states: Any, actions: Any, *, swapped: bool = False
) -> NDArray[np.float64]:
    first, second = (actions, states) if swapped else (states, actions)
    x = np.concatenate(
        [np.asarray(first, dtype=np.float64), np.asarray(second, dtype=np.float64)], axis=1
    )
    return np.asarray(params.numpy_network().forward(x)[:, 0], dtype=np.float64)


def _ddpg_values(
    case: Case, *, swapped: bool = False, zero_action: bool = False
) -> NDArray[np.float64]:
    s2 = case["next_state"]
    actions = case["target_actor"].numpy_actor()(s2)
    if zero_action:
        actions = np.zeros_like(actions)
    return _critic_at(case["target_critic"], s2, actions, swapped=swapped)


DDPG_CRITIC_TARGET: tuple[BugHypothesis, ...] = (
    *_target_bugs(_ddpg_values),
    BugHypothesis(
        "critic_arguments_swapped",
        "calls the target critic as Q′(π′(s′), s′): the state and action arguments are swapped "
        "(a wrong action)",
        "target_critic(next_state, target_actor(next_state))",
        lambda c: _bootstrap(c, _ddpg_values(c, swapped=True)),
    ),
    BugHypothesis(
        "zero_action",
        "evaluates the target critic at a zero action instead of π′(s′) (a wrong action)",
        "target_critic(next_state, target_actor(next_state))",
        lambda c: _bootstrap(c, _ddpg_values(c, zero_action=True)),
    ),
)


def _actor_values(case: Case, *, swapped: bool = False) -> NDArray[np.float64]:
    states = case["states"]
    return _critic_at(case["critic"], states, case["actor"].numpy_actor()(states), swapped=swapped)


ACTOR_LOSS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "sign_flipped",
        "returns +mean Q instead of −mean Q: minimising it would make the policy worse",
        "the actor loss is -critic(states, actor(states)).mean()",
        lambda c: [np.array(float(np.mean(_actor_values(c))))],
    ),
    BugHypothesis(
        "sum_instead_of_mean",
        "sums over the batch instead of averaging",
        "use .mean(), not .sum()",
        lambda c: [np.array(-float(np.sum(_actor_values(c))))],
    ),
    BugHypothesis(
        "critic_arguments_swapped",
        "calls the critic as Q(π(s), s): the state and action arguments are swapped "
        "(a wrong action)",
        "critic(states, actor(states))",
        lambda c: [np.array(-float(np.mean(_actor_values(c, swapped=True))))],
    ),
)


def _dpg(case: Case) -> Outputs:
    return list(
        reference.deterministic_policy_gradient(
            case["states"], actor=case["actor"].numpy_actor(), critic=case["critic"].numpy_critic()
        )
    )


DETERMINISTIC_POLICY_GRADIENT: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "sign_flipped",
        "returns the gradient of the actor loss, ∇θ(−mean Q), instead of the ascent direction "
        "∇θ mean Q: the sign is flipped",
        "negate it, or differentiate mean Q rather than the loss",
        lambda c: [-g for g in _dpg(c)],
    ),
    BugHypothesis(
        "sum_instead_of_mean",
        "sums the per-sample gradients instead of averaging them",
        "divide by the batch size (differentiate a mean, not a sum)",
        lambda c: [g * np.shape(c["states"])[0] for g in _dpg(c)],
    ),
    BugHypothesis(
        "no_gradient",
        "returns zeros: the action was detached before the critic, so no gradient reaches "
        "the actor",
        "do not detach actor(states) before passing it to the critic",
        lambda c: [np.zeros_like(g) for g in _dpg(c)],
    ),
)


# --- target updates -----------------------------------------------------------------------------


def _params(case: Case) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    return (
        [np.asarray(t, dtype=np.float64) for t in case["target"]],
        [np.asarray(o, dtype=np.float64) for o in case["online"]],
    )


def _soft(case: Case, how: str) -> Outputs:
    target, online = _params(case)
    tau = case.get("tau", 1.0)
    if how == "swapped":
        return [(1.0 - tau) * o + tau * t for t, o in zip(target, online, strict=True)]
    if how == "copy":
        return [o.copy() for o in online]
    if how == "no_decay":
        return [tau * o + t for t, o in zip(target, online, strict=True)]
    # "first": only the first tensor is updated, the loop returned early
    updated = tau * online[0] + (1.0 - tau) * target[0]
    return [updated, *target[1:]]


SOFT_UPDATE: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "tau_swapped",
        "swaps τ and 1 − τ: θ′ ← (1 − τ)θ + τθ′, so the target jumps almost onto the online "
        "network",
        "θ′ ← τθ + (1 − τ)θ′ (τ is small, e.g. 0.005); Spinning Up's ρ is 1 − τ",
        lambda c: _soft(c, "swapped"),
    ),
    BugHypothesis(
        "ignored_tau",
        "ignores τ and copies the online parameters (a hard update)",
        "θ′ ← τθ + (1 − τ)θ′",
        lambda c: _soft(c, "copy"),
    ),
    BugHypothesis(
        "missing_one_minus_tau",
        "adds τθ to the target without scaling it by (1 − τ): θ′ ← τθ + θ′",
        "θ′ ← τθ + (1 − τ)θ′",
        lambda c: _soft(c, "no_decay"),
    ),
    BugHypothesis(
        "partial_update",
        "updates only the first tensor (a return or break inside the loop?)",
        "update every pair of tensors",
        lambda c: _soft(c, "first"),
    ),
)

HARD_UPDATE: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "partial_update",
        "copies only the first tensor (a return or break inside the loop?)",
        "copy every pair of tensors",
        lambda c: _soft(c, "first"),
    ),
)


# --- exploration --------------------------------------------------------------------------------


def _greedy_mix(case: Case, *, explore: float, greedy: NDArray[np.float64]) -> Outputs:
    """With probability ``explore`` a uniform action, otherwise one drawn from ``greedy`` [B, A]."""
    A = np.shape(case["q_values"])[1]
    return [explore / A + (1.0 - explore) * greedy]


def _onehot(index: NDArray[np.int64], A: int) -> NDArray[np.float64]:
    out = np.zeros((len(index), A))
    out[np.arange(len(index)), index] = 1.0
    return out


def _argmax(case: Case) -> NDArray[np.float64]:
    q = np.asarray(case["q_values"])
    return _onehot(q.argmax(axis=1), q.shape[1])


def _exclusive(case: Case) -> Outputs:
    q = np.asarray(case["q_values"])
    A = q.shape[1]
    eps = case["epsilon"]
    greedy = _onehot(q.argmax(axis=1), A)
    if A == 1:
        return [greedy]
    return [(1.0 - eps) * greedy + eps * (1.0 - greedy) / (A - 1)]


def _random_ties(case: Case) -> NDArray[np.float64]:
    q = np.asarray(case["q_values"])
    best = (q == q.max(axis=1, keepdims=True)).astype(np.float64)
    return np.asarray(best / best.sum(axis=1, keepdims=True), dtype=np.float64)


EPSILON_GREEDY: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "inverted_epsilon",
        "explores with probability 1 − ε and exploits with probability ε",
        "explore when rand() < epsilon",
        lambda c: _greedy_mix(c, explore=1.0 - c["epsilon"], greedy=_argmax(c)),
    ),
    BugHypothesis(
        "argmin",
        "exploits the action of lowest value (argmin) instead of the highest",
        "argmax over the actions",
        lambda c: _greedy_mix(
            c,
            explore=c["epsilon"],
            greedy=_onehot(np.asarray(c["q_values"]).argmin(axis=1), np.shape(c["q_values"])[1]),
        ),
    ),
    BugHypothesis(
        "ignored_epsilon",
        "never explores: always greedy",
        "draw a uniform action with probability ε",
        lambda c: [_argmax(c)],
    ),
    BugHypothesis(
        "always_explores",
        "always picks a uniform random action",
        "take the greedy action with probability 1 − ε",
        lambda c: _greedy_mix(c, explore=1.0, greedy=_argmax(c)),
    ),
    BugHypothesis(
        "excludes_greedy_when_exploring",
        "explores among the non-greedy actions only; the contract draws uniformly over all actions",
        "draw the random action from all A actions",
        _exclusive,
    ),
    BugHypothesis(
        "random_tie_break",
        "breaks ties between maximal actions at random; the contract takes the lowest index",
        "argmax (the first maximal index), or document the different convention",
        lambda c: _greedy_mix(c, explore=c["epsilon"], greedy=_random_ties(c)),
    ),
)


def _schedule(case: Case, how: str) -> Outputs:
    start, end, T, t = case["start"], case["end"], case["duration"], case["step"]
    if how == "no_clip":
        return [np.array(start + (end - start) * t / T)]
    if how == "integer_division":
        return [np.array(start + (end - start) * min(t // T, 1))]
    return [np.array(end + (start - end) * min(t / T, 1.0))]  # swapped ends


LINEAR_SCHEDULE: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "no_clip",
        "keeps going past the end of the ramp: the fraction t/T is not clipped at 1",
        "fraction = min(step / duration, 1)",
        lambda c: _schedule(c, "no_clip"),
    ),
    BugHypothesis(
        "integer_division",
        "divides with // : the fraction is 0 until the end of the ramp, then 1",
        "use true division, step / duration",
        lambda c: _schedule(c, "integer_division"),
    ),
    BugHypothesis(
        "start_end_swapped",
        "runs from end to start: the two ends are swapped",
        "start + fraction · (end − start)",
        lambda c: _schedule(c, "swapped"),
    ),
)
