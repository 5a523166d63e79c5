"""Known wiring bugs of whole update steps, as *step hypotheses*.

A function-level check hands a target function one ``terminated`` array and one target network, so
it cannot see the bugs that live between the functions: the flag that was stored, the network that
was passed, the ``zero_grad`` that is missing, the soft update that runs too early. Each hypothesis
is the handout's step with one such thing changed, written as the fields of the algorithm's
:class:`~rlverify.registry.steps.wiring.Wiring` it changes; the diagnosis of
:func:`rlverify.testing.check_update` names the hypotheses whose predictions reproduce everything
the step did (every applied gradient, every network after every call) on the failing case and on a
dozen more. Each algorithm's record lists its own (``StepAlgorithm.bugs``); :data:`STEP_BUGS`
gathers them.

Bugs that are not a different formula (no optimiser step, a parameter written outside the
optimiser, the batch modified in place, ...) are found by the checks themselves:
:data:`STEP_CONTRACT_BUGS` names them.

Some bugs change no wiring but what an optimiser applies: a gradient exactly B, 2 or ½ times the
reference's, or its negative (:data:`GRADIENT_SCALES`), or the reference's clamped element-wise to a
bound (:data:`GRADIENT_CLAMPED`). The diagnosis tests them on each optimiser, on the same cases.

The public trackers where each bug shipped are cited in the docs page "Verify your own update step".

This module uses NumPy only.
"""

from __future__ import annotations

from dataclasses import dataclass

from rlverify.registry.steps.algorithms import STEP_ALGORITHMS, step_algorithm
from rlverify.registry.steps.common import (
    COMMON_BUGS,
    STEP_CONTRACT_BUGS,
    StepBug,
    StepContractBug,
)
from rlverify.registry.steps.wiring import Wiring

__all__ = [
    "GRADIENT_CLAMPED",
    "GRADIENT_SCALES",
    "STEP_BUGS",
    "STEP_CONTRACT_BUGS",
    "GradientScale",
    "StepBug",
    "StepContractBug",
    "Wiring",
    "library_fix",
    "step_bugs",
]


def _gathered() -> tuple[StepBug, ...]:
    common = set(map(id, COMMON_BUGS))
    own = {
        id(bug): bug
        for record in STEP_ALGORITHMS.values()
        for bug in record.bugs
        if id(bug) not in common
    }
    return (*own.values(), *COMMON_BUGS)


STEP_BUGS: tuple[StepBug, ...] = _gathered()
"""Every step hypothesis of every registered algorithm: each algorithm's own, then the common
ones."""


def library_fix(bug: str, library: str) -> str | None:
    """The fix of ``bug`` in ``library``'s own terms (``"stable-baselines3"``, ``"tianshou"``,
    ``"torchrl"`` or ``"cleanrl"``), where its record has one."""
    known: list[StepBug | StepContractBug] = [*STEP_BUGS, *STEP_CONTRACT_BUGS.values()]
    for record in known:
        if record.bug == bug and library in record.fixes:
            return record.fixes[library]
    return None


def step_bugs(algorithm: str, base: Wiring) -> list[StepBug]:
    """The hypotheses that apply to ``algorithm``'s step and differ from the ``base`` wiring."""
    return step_algorithm(algorithm).bugs_for(base)


@dataclass(frozen=True)
class GradientScale:
    """An optimiser's gradient exactly ``factor`` times the reference's, whatever the wiring."""

    bug: str
    factor_text: str
    """The factor as the report prints it: ``"B"`` (the batch size), ``"2"``, ``"½"``, ``"−1"``."""
    title: str
    """What the step does, with ``{network}`` for the network whose gradient it is."""
    fix: str
    what: str
    """The usual cause, for the evidence: ``"a sum where the mean belongs"``."""

    def factor(self, batch_size: int) -> float:
        return {"B": float(batch_size), "2": 2.0, "½": 0.5, "−1": -1.0}[self.factor_text]


GRADIENT_SCALES: tuple[GradientScale, ...] = (
    GradientScale(
        "gradient_times_batch_size",
        "B",
        "applies B times the reference gradient to {network}: its loss is summed over the batch "
        "where the mean belongs",
        "average the loss over the batch: .mean(), not .sum()",
        "a sum where the mean belongs",
    ),
    GradientScale(
        "gradient_doubled",
        "2",
        "applies twice the reference gradient to {network}: the loss is counted twice, or has a "
        "factor 2 in front of it",
        "compute the loss once, without a factor 2 (one backward() of it per step)",
        "the loss counted twice or doubled",
    ),
    GradientScale(
        "gradient_halved",
        "½",
        "applies half the reference gradient to {network}: the loss has a factor ½ in front of "
        "it (rlax's convention for squared errors)",
        "drop the factor 0.5 in front of the loss",
        "a ½ in front of the loss",
    ),
    GradientScale(
        "gradient_sign_flipped",
        "−1",
        "applies the negative of the reference gradient to {network}: the loss's sign is flipped, "
        "so the step ascends what it should descend",
        "negate the loss (for an actor: actor_loss = -critic(s, actor(s)).mean())",
        "a sign flip",
    ),
)
"""The scalings the diagnosis tests, in this order, on an optimiser's gradient no wiring explains."""

GRADIENT_CLAMPED = StepContractBug(
    "gradient_clamped_by_value",
    "clamps {network}'s gradient element-wise (p.grad.clamp_(-c, c) or "
    "torch.nn.utils.clip_grad_value_): a bound the check was not told of",
    "declare it: check_update(..., conventions=Conventions(clip_grad_value=c)); or drop the clamp",
)
"""A gradient that is the reference's clamped element-wise: named when the clamp is undeclared."""
