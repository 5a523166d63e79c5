"""Bug hypotheses: plausible wrong versions of an equation, written as alternative formulas.

When an implementation disagrees with the reference, :func:`rlverify.testing.check_equation`
evaluates every hypothesis of the equation (its record's :attr:`~rlverify.registry.Equation.bugs`)
on the failing cases, and on a few dozen more, and names the bug whose formula reproduces the
implementation's outputs everywhere. A formula that only fits the minimal case is not enough: shrunk
cases are degenerate (zeros, one transition), where many bugs coincide.

Each formula reads a case and returns the outputs that an implementation with that bug produces, in
NumPy float64. A formula may raise where the bug would crash (for example a max over the batch axis
that does not broadcast); it then explains nothing.

Bugs that are not a different formula (gradient into the target, an input modified in place, a
``[B, B]`` broadcast, ...) are found by the kit's contract checks; :data:`CONTRACT_BUGS` names them.

Besides the types, this module holds the wrong formulas several equations share (a missing terminal
mask, a loss summed instead of averaged, ...), which the records build their bugs from.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlverify.registry.cases import Case
from rlverify.registry.tolerance import Tolerance

__all__ = ["CONTRACT_BUGS", "BugHypothesis", "ContractBug"]

Outputs = list[NDArray[np.float64]]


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
    tolerance: Tolerance | None = None
    """The bound the kit compares this formula at, where the bug itself rounds worse than the
    equation (a cancellation that the right formula avoids); by default the equation's."""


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
            "signature",
            "the function does not take the arguments of the contract (other names, or another "
            "order)",
            "write the two-line adapter shown, or rename the parameters",
        ),
        ContractBug(
            "wrong_shape",
            "the result does not have the shape of the contract",
            "compare the result's shape with the signature in the equation's docs",
        ),
        ContractBug(
            "crash",
            "raises on a valid input",
            "run the minimal input above by hand to see where it raises",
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
            "draws_from_global_generator",
            "draws from a global random generator (torch's, NumPy's np.random or Python's random) "
            "instead of the rng it is given: the same seed no longer gives the same actions, and "
            "every other user of that generator is shifted",
            "draw every random number from rng: torch.rand(B, generator=rng) and "
            "torch.randint(n, (B,), generator=rng) in torch, rng.random(B) and rng.integers(n, "
            "size=B) in NumPy",
        ),
        ContractBug(
            "result_aliases_input",
            "returns an input array (or a view of one) as its result: the result and that input "
            "are one memory, so changing one changes the other (a target network that is the "
            "online network)",
            "return new arrays: [p.copy() for p in online] for a copy, x.copy() or "
            "np.array(x, copy=True) for anything else",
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
            "target_mixed_with_itself",
            "writes into the target's tensors a blend of the target with itself (τθ′ + (1 − τ)θ′, "
            "zip(target, target)?): the tensors were written, but their values did not move",
            "blend with the online parameters: target_param.lerp_(online_param, tau), zipping "
            "target and online",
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


# --- wrong formulas that several equations share -----------------------------------------


def flat(value: Any) -> NDArray[np.float64]:
    return np.asarray(value, dtype=np.float64).reshape(-1)


def bootstrap(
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


def td_error(case: Case, q: NDArray[np.float64]) -> NDArray[np.float64]:
    target: NDArray[np.float64] = np.asarray(case["target"], dtype=np.float64)
    return q - target


def huber(x: NDArray[np.float64], delta: float) -> NDArray[np.float64]:
    """h_δ(x), elementwise."""
    a = np.abs(x)
    return np.where(a <= delta, 0.5 * x**2, delta * (a - 0.5 * delta))


def taken(case: Case) -> NDArray[np.float64]:
    q = case["q_values"]
    return np.asarray(q[np.arange(q.shape[0]), case["action"]], dtype=np.float64)


def loss_bugs(
    q_of: Callable[[Case], NDArray[np.float64]], *, all_actions: bool
) -> list[BugHypothesis]:
    def scalar(x: Any) -> Outputs:
        return [np.array(float(x))]

    bugs = [
        BugHypothesis(
            "sum_instead_of_mean",
            "sums the squared errors over the batch instead of averaging them",
            "use .mean(), not .sum()",
            lambda c: scalar(np.sum(td_error(c, q_of(c)) ** 2)),
        ),
        BugHypothesis(
            "half_scaled",
            "scales the loss by ½ (rlax's convention); the handout's loss has no ½",
            "drop the factor 0.5",
            lambda c: scalar(0.5 * np.mean(td_error(c, q_of(c)) ** 2)),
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
            lambda c: scalar(np.mean(huber(td_error(c, q_of(c)), 1.0))),
        ),
    ]
    if all_actions:
        bugs.append(
            BugHypothesis(
                "max_instead_of_taken",
                "regresses the maximum Q over the actions on the target instead of Q of the action "
                "taken",
                "select Q(s, a) of the taken action: q_values.gather(1, action[:, None]).squeeze(1)",
                lambda c: scalar(
                    np.mean(
                        (
                            np.asarray(c["q_values"], dtype=np.float64).max(axis=1)
                            - np.asarray(c["target"], dtype=np.float64)
                        )
                        ** 2
                    )
                ),
            )
        )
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
    return lambda c: bootstrap(c, values(c), mask=mask)


def _mask_added(case: Case, values: NDArray[np.float64]) -> Outputs:
    r = np.asarray(case["reward"], dtype=np.float64)
    d = np.asarray(case["terminated"], dtype=np.float64)
    return [np.asarray(r + case["gamma"] * (1.0 - d) + values, dtype=np.float64)]


def target_bugs(values: Callable[[Case], NDArray[np.float64]]) -> list[BugHypothesis]:
    bugs = [
        BugHypothesis(bug, title, fix, _masked(values, mask))
        for bug, mask, title, fix in _TERMINAL_BUGS
    ]
    bugs.append(
        BugHypothesis(
            "discounted_reward",
            "discounts the reward too: γ(r + (1 − d)·Q′) instead of r + γ(1 − d)·Q′",
            "only the bootstrap term is discounted",
            lambda c: bootstrap(c, values(c), discount_reward=True),
        )
    )
    bugs.append(
        BugHypothesis(
            "mask_added_not_multiplied",
            "adds the next value to γ·(1 − d) instead of multiplying: r + γ(1 − d) + Q′ instead "
            "of r + γ(1 − d)·Q′",
            "multiply: reward + gamma * (1 - terminated) * next_value",
            lambda c: _mask_added(c, values(c)),
        )
    )
    bugs.append(
        BugHypothesis(
            "ignored_gamma",
            "ignores γ: the bootstrap term is not discounted",
            "multiply the bootstrap term by gamma",
            lambda c: bootstrap(c, values(c), gamma=1.0),
        )
    )
    return bugs
