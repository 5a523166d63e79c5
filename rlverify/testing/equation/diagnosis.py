"""Naming the bug: which of an equation's bug hypotheses reproduce the implementation's outputs.

When none of the record's formulas does, the diagnosis tries what any equation can get wrong: the
reference's result exactly B (the batch size), 2 or ½ times over, negated, or clamped to a bound
(:data:`SCALES`, :func:`clamped`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from rlverify.registry import DType, Equation, Outputs
from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case
from rlverify.testing._core import HYPOTHESIS_SLACK
from rlverify.testing.equation.contract import equation_inputs, within
from rlverify.testing.equation.results import Diagnosis, Layout
from rlverify.testing.equation.runner import Outcome, Runner
from rlverify.testing.equation.search import samples

DIAGNOSIS_SAMPLES = 20
"""How many inputs beyond the failing ones a bug hypothesis must also explain."""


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
    if not found and not observed and not outcome.diagnosis and runs and outcome.kind == "value":
        found = _generic(equation, runs, dtype)
    return found, [d for bug, d in observed.items() if bug not in refuted], refuted


def batch_size(equation: Equation, case: Case) -> int:
    """The leading dimension of the equation's first array argument (1 if none has one)."""
    for name in (*equation.positional, *equation.keyword):
        value = case.get(name)
        if isinstance(value, np.ndarray) and value.ndim >= 1:
            return int(value.shape[0])
    return 1


SCALES: tuple[tuple[str, str, Callable[[int], float], str, str], ...] = (
    (
        "result_times_batch_size",
        "B",
        float,
        "returns B times the reference's result: a sum over the batch where the mean belongs",
        "average over the batch: .mean(), not .sum()",
    ),
    (
        "result_doubled",
        "2",
        lambda _: 2.0,
        "returns twice the reference's result",
        "drop the factor 2 (or the term counted twice)",
    ),
    (
        "result_halved",
        "½",
        lambda _: 0.5,
        "returns half the reference's result: a factor ½ the formula does not have",
        "drop the factor 0.5",
    ),
    (
        "result_sign_flipped",
        "−1",
        lambda _: -1.0,
        "returns the negative of the reference's result: a sign flip",
        "flip the sign back (check which term the formula subtracts)",
    ),
)
"""Each scaling the diagnosis tries: its identifier, the factor as printed, the factor for a batch
size, its title and its fix."""


def _generic(
    equation: Equation, runs: Sequence[tuple[Case, Outputs]], dtype: DType
) -> list[Diagnosis]:
    """A scaling or a clamp of the reference's result that reproduces every run; else a scaling
    of one of the equation's bug formulas (two deviations: the formula's bug, then the scale)."""
    B = batch_size(equation, runs[0][0])
    bases: list[BugHypothesis | None] = [None, *equation.bugs]
    for base in bases:
        outputs = equation.expected if base is None else base.outputs
        for bug, text, factor, title, fix in SCALES:
            hypothesis = BugHypothesis(bug, title, fix, _scaled(equation, factor, outputs))
            if base is not None and base.tolerance is not None:
                hypothesis = BugHypothesis(bug, title, fix, hypothesis.outputs, base.tolerance)
            if not all(explains(equation, hypothesis, c, dtype, g) for c, g in runs):
                continue
            times = f"{B}× " if text == "B" else f"{text}× "
            if text == "−1":
                times = "the negative of "
            of = "the reference's" if base is None else f"what the [{base.bug}] formula gives"
            evidence = (
                f"your outputs are exactly {times}{of} on the minimal input"
                + (f" (B = {B})" if text == "B" else "")
                + f", and {text}× on {len(runs) - 1} other inputs"
            )
            scaled = Diagnosis(bug, title, fix, evidence)
            if base is None:
                return [scaled]
            return [
                Diagnosis(
                    base.bug,
                    base.title,
                    base.fix,
                    f"this formula, its result scaled by {text} (named next), reproduces your "
                    f"outputs on the minimal input and on {len(runs) - 1} other inputs",
                ),
                scaled,
            ]
        if base is None:
            clamp = _clamp(equation, runs, dtype)
            if clamp:
                return clamp
    return []


def _clamp(
    equation: Equation, runs: Sequence[tuple[Case, Outputs]], dtype: DType
) -> list[Diagnosis]:
    """The reference's result clamped to the largest output of the minimal input."""
    got = runs[0][1]
    values = np.concatenate(
        [np.ravel(np.asarray(g, dtype=np.float64)) for g in got] or [np.zeros(0)]
    )
    if not values.size or not np.all(np.isfinite(values)) or not np.any(values):
        return []
    bound = float(np.max(np.abs(values)))
    hypothesis = clamped(equation, bound)
    if not all(explains(equation, hypothesis, c, dtype, g) for c, g in runs):
        return []
    on_bound = int(np.sum(np.abs(values) == bound))
    evidence = (
        f"{on_bound} of your outputs sit on ±{bound:g} on the minimal input, where the reference's "
        f"lie beyond it; the reference clamped to [−{bound:g}, {bound:g}] reproduces your outputs "
        f"on {len(runs) - 1} other inputs"
    )
    return [Diagnosis(hypothesis.bug, hypothesis.title, hypothesis.fix, evidence)]


def _scaled(
    equation: Equation, factor: Callable[[int], float], of: Callable[[Case], Outputs]
) -> Callable[[Case], Outputs]:
    def outputs(case: Case) -> Outputs:
        k = factor(batch_size(equation, case))
        return [k * np.asarray(e, dtype=np.float64) for e in of(case)]

    return outputs


def clamped(equation: Equation, bound: float) -> BugHypothesis:
    """The reference's result clamped element-wise to ``[−bound, bound]``."""
    return BugHypothesis(
        "result_clamped",
        f"clamps its result to [−{bound:g}, {bound:g}]: the formula has no such bound",
        "remove the clamp (a clamp of a gradient belongs to the update step, declared there)",
        lambda c: [np.clip(e, -bound, bound) for e in equation.expected(c)],
    )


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
