"""Naming the bug: which of an equation's bug hypotheses reproduce the implementation's outputs."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rlverify.registry import DType, Equation, Outputs
from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case
from rlverify.testing.contract import equation_inputs, within
from rlverify.testing.results import Diagnosis, Layout
from rlverify.testing.runner import Outcome, Runner
from rlverify.testing.search import samples

DIAGNOSIS_SAMPLES = 20
"""How many inputs beyond the failing ones a bug hypothesis must also explain."""

HYPOTHESIS_SLACK = 64.0
"""A bug formula is compared with the implementation's outputs at this many times the equation's
rounding tolerance: naming a bug needs no ulp precision, and a buggy formula may round differently
from the reference (a sum rounds B times more than a mean)."""


def diagnose(
    runner: Runner,
    dtype: DType,
    minimal: tuple[Case, Layout | None, Outcome],
    others: Sequence[tuple[Case, Layout | None, Outcome]],
) -> tuple[list[Diagnosis], list[Diagnosis], set[str]]:
    """The bug hypotheses that reproduce the implementation's outputs on the minimal case, on the
    other failing cases and on :data:`DIAGNOSIS_SAMPLES` fresh ones; and the contract bugs seen on
    the fresh cases that fail (a shrunk case can hide them: at τ = 1 writing into the online network
    changes nothing); and the contract bugs of the minimal case that the fresh cases refute."""
    equation = runner.equation
    case, _, outcome = minimal
    runs: list[tuple[Case, Outputs]] = []
    if outcome.got is not None:
        runs.append((case, outcome.got))
    seen = {id(case)}
    for other_case, _, other in others[-8:]:
        if other.got is not None and id(other_case) not in seen:
            seen.add(id(other_case))
            runs.append((other_case, other.got))
    observed: dict[str, Diagnosis] = {}
    counts: dict[str, int] = {}
    failing = 0
    for sample_case, sample_layout in samples(equation_inputs(equation), DIAGNOSIS_SAMPLES):
        result = runner.run(sample_case, sample_layout, dtype)
        if result.problem is not None and result.kind == outcome.kind:
            failing += 1
            for d in result.diagnosis:
                observed.setdefault(d.bug, d)
                counts[d.bug] = counts.get(d.bug, 0) + 1
        if result.got is not None:
            runs.append((sample_case, result.got))
    # Something that did not happen (the target did not move) may be an accident of a degenerate
    # input, where the right update is no change either: it must hold on every failing sample.
    refuted = {bug for bug in ABSENCES if failing and counts.get(bug, 0) < failing}
    found: list[Diagnosis] = []
    for bug in equation.bugs:
        if runs and all(explains(equation, bug, c, dtype, got) for c, got in runs):
            if any(d.bug == bug.bug for d in found):
                continue
            found.append(
                Diagnosis(
                    bug.bug,
                    bug.title,
                    bug.fix,
                    f"this formula reproduces your outputs on the minimal input and on "
                    f"{len(runs) - 1} other inputs",
                )
            )
    return found, [d for bug, d in observed.items() if bug not in refuted], refuted


ABSENCES = ("target_not_updated", "target_mixed_with_itself")
"""Contract bugs that are the absence of a change."""


def explains(
    equation: Equation, bug: BugHypothesis, case: Case, dtype: DType, got: Outputs
) -> bool:
    try:
        predicted = [np.asarray(p, dtype=np.float64) for p in bug.outputs(case)]
    except Exception:  # the bug would have crashed here, so it does not explain an output
        return False
    tolerance = bug.tolerance or equation.tolerance
    return within(tolerance, case, dtype, predicted, got, HYPOTHESIS_SLACK)
