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

The public trackers where each bug shipped are cited in the docs page "Verify your own update step".

This module uses NumPy only.
"""

from __future__ import annotations

from rlverify.registry.steps.algorithms import STEP_ALGORITHMS, step_algorithm
from rlverify.registry.steps.common import (
    COMMON_BUGS,
    STEP_CONTRACT_BUGS,
    StepBug,
    StepContractBug,
)
from rlverify.registry.steps.wiring import Wiring

__all__ = ["STEP_BUGS", "STEP_CONTRACT_BUGS", "StepBug", "StepContractBug", "Wiring", "step_bugs"]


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


def step_bugs(algorithm: str, base: Wiring) -> list[StepBug]:
    """The hypotheses that apply to ``algorithm``'s step and differ from the ``base`` wiring."""
    return step_algorithm(algorithm).bugs_for(base)
