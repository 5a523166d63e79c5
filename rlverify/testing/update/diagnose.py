"""The diagnosis of a failed step check: which known step bugs reproduce everything the step
did, on the minimal case and on a dozen more."""

from __future__ import annotations

from collections.abc import Sequence

from rlverify.registry.steps.cases import StepCase
from rlverify.registry.steps.model import observed_predictions
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.trajectory import Trajectory
from rlverify.registry.steps.wiring import Wiring
from rlverify.testing.update.judge import structure
from rlverify.testing.update.report import Problem, StepDiagnosis
from rlverify.testing.update.runner import Run, run_step
from rlverify.testing.update.search import Counterexample, Options, samples

__all__ = ["DIAGNOSIS_SAMPLES", "HYPOTHESIS_SLACK", "diagnose", "diagnose_case", "explains"]

DIAGNOSIS_SAMPLES = 12
"""How many fresh cases beyond the failing ones a step hypothesis must also explain."""
HYPOTHESIS_SLACK = 64.0
"""A hypothesis is compared with what the step did at this many times the rounding tolerance: a
buggy step rounds differently from its formula, and naming a bug needs no ulp precision."""


def explains(record: StepAlgorithm, case: StepCase, trajectory: Trajectory, wiring: Wiring) -> bool:
    """Whether a step wired as ``wiring`` reproduces ``trajectory`` within
    :data:`HYPOTHESIS_SLACK` times the rounding tolerance."""
    try:
        predictions = record.predict(case, trajectory, wiring)
    except (ValueError, FloatingPointError, IndexError):
        return False
    return observed_predictions(trajectory, predictions, HYPOTHESIS_SLACK)


def diagnose(
    options: Options,
    minimal: Counterexample,
    failures: Sequence[tuple[StepCase, Run, Problem]],
) -> tuple[list[StepDiagnosis], str | None]:
    """The step hypotheses that reproduce what the step did on the minimal case, the last failing
    cases and :data:`DIAGNOSIS_SAMPLES` fresh ones (those on which it ran to the end with one step
    per optimiser)."""
    record = options.record
    runs = [(minimal.case, minimal.run)]
    seen = {id(minimal.case)}
    for case, run, _ in failures[-6:]:
        if id(case) not in seen:
            seen.add(id(case))
            runs.append((case, run))
    runs += [
        (
            case,
            run_step(
                record,
                case,
                options.step,
                optimizer=options.optimizer,
                conventions=options.conventions,
            ),
        )
        for case in samples(record.name, DIAGNOSIS_SAMPLES, options.form)
    ]
    usable = [
        (case, run)
        for case, run in runs
        if run.crash is None and structure(record, case, run) is None
    ]
    if not usable or usable[0][0] is not minimal.case:
        return [], None
    base = options.wiring
    if all(explains(record, case, run.trajectory, base) for case, run in usable):
        return [], (
            f"within {HYPOTHESIS_SLACK:g} times the rounding tolerance the step agrees with the "
            "reference on every case the diagnosis ran: a rounding difference, or a bug that "
            "changes very little"
        )
    found: list[StepDiagnosis] = []
    for bug in record.bugs_for(base):
        wiring = bug.wiring(base)
        if all(explains(record, case, run.trajectory, wiring) for case, run in usable):
            if any(d.bug == bug.bug for d in found):
                continue
            evidence = (
                f"this wiring reproduces every gradient and every network after each call on the "
                f"minimal case and on {len(usable) - 1} other cases"
            )
            found.append(StepDiagnosis(bug.bug, bug.title, bug.fix, evidence))
    return found, None


def diagnose_case(
    record: StepAlgorithm, case: StepCase, run: Run, wiring: Wiring
) -> list[StepDiagnosis]:
    """The step hypotheses that reproduce what the step did on ``case`` alone (a stored batch)."""
    found = [
        StepDiagnosis(
            bug.bug,
            bug.title,
            bug.fix,
            "this wiring reproduces every gradient and every "
            "network after each call on the stored batch",
        )
        for bug in record.bugs_for(wiring)
        if explains(record, case, run.trajectory, bug.wiring(wiring))
    ]
    return list({d.bug: d for d in found}.values())
