"""The diagnosis of a failed step check: which known step bugs reproduce everything the step
did, on the minimal case and on a dozen more.

In this order: the record's wiring bugs; then, on the optimiser whose gradient differs, a gradient
exactly B, 2 or ½ times the reference's, or its negative, or clamped element-wise to a bound
(:data:`~rlverify.registry.steps.hypotheses.GRADIENT_SCALES`); then the record's siblings (a
Double DQN step checked as DQN is a correct step of another algorithm). A step that the reference
explains within the hypotheses' slack, but not within the rounding tolerance itself, is named by
a wiring bug that fits within the tolerance itself (a constant ε inside a logarithm), if one
does. Each :class:`Finding` carries the model with its bug absorbed, so that the check can look
again for what else differs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from rlverify.registry.steps.algorithms import STEP_ALGORITHMS
from rlverify.registry.steps.cases import StepCase
from rlverify.registry.steps.hypotheses import GRADIENT_CLAMPED, GRADIENT_SCALES, GradientScale
from rlverify.registry.steps.model import observed_predictions, within
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.trajectory import Trajectory
from rlverify.testing._core import HYPOTHESIS_SLACK
from rlverify.testing.update.expectation import (
    Expectation,
    GradientChange,
    is_critic_optimizer,
    predict,
)
from rlverify.testing.update.judge import structure
from rlverify.testing.update.report import Problem, StepDiagnosis
from rlverify.testing.update.runner import Run, run_step
from rlverify.testing.update.search import Counterexample, Options, samples

__all__ = [
    "DIAGNOSIS_SAMPLES",
    "Finding",
    "absorb_structure",
    "diagnose",
    "diagnose_case",
    "explains",
]

DIAGNOSIS_SAMPLES = 12
"""How many fresh cases beyond the failing ones a step hypothesis must also explain."""


@dataclass(frozen=True)
class Finding:
    """A known bug that explains a failure, and the model with it absorbed (``None``: one the
    check cannot look past)."""

    diagnosis: StepDiagnosis
    model: Expectation | None


def explains(
    record: StepAlgorithm,
    case: StepCase,
    trajectory: Trajectory,
    model: Expectation,
    only: str | None = None,
    slack: float = HYPOTHESIS_SLACK,
) -> bool:
    """Whether a step judged by ``model`` reproduces ``trajectory`` within ``slack`` (by default
    :data:`HYPOTHESIS_SLACK`) times the rounding tolerance (``only``: the gradients of that one
    optimiser)."""
    try:
        predictions = predict(record, case, trajectory, model)
    except (ValueError, FloatingPointError, IndexError):
        return False
    if only is None:
        return observed_predictions(trajectory, predictions, slack)
    for call, prediction in zip(trajectory.calls, predictions, strict=True):
        event = call.event(only)
        alternatives = prediction.gradients.get(only)
        if alternatives is None:
            continue
        if event is None or not any(within(event.gradient, alt, slack) for alt in alternatives):
            return False
    return True


def _usable(
    record: StepAlgorithm, runs: Sequence[tuple[StepCase, Run]], model: Expectation
) -> list[tuple[StepCase, Run]]:
    return [
        (case, run)
        for case, run in runs
        if run.crash is None and structure(record, case, run, model.counted_from) is None
    ]


def diagnose(
    options: Options,
    minimal: Counterexample,
    failures: Sequence[tuple[StepCase, Run, Problem]],
) -> tuple[list[Finding], str | None]:
    """The step hypotheses that reproduce what the step did on the minimal case, the last failing
    cases and :data:`DIAGNOSIS_SAMPLES` fresh ones (those on which it ran to the end with one step
    per optimiser)."""
    record = options.record
    base = options.expectation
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
    usable = _usable(record, runs, base)
    if not usable or usable[0][0] is not minimal.case:
        return [], None
    if all(explains(record, case, run.trajectory, base) for case, run in usable):
        small = _small_wiring_bugs(record, base, usable, len(usable) - 1)
        if small:
            return small, None
        return [], (
            f"within {HYPOTHESIS_SLACK:g} times the rounding tolerance the step agrees with the "
            "reference on every case the diagnosis ran: a rounding difference, or a bug that "
            "changes very little"
        )
    others = len(usable) - 1
    found = _wiring_bugs(record, base, usable, others)
    if not found:
        found = _gradient_changes(record, base, usable, minimal.problem.optimizer, others)
    if not found:
        found = _siblings(record, base, usable, others)
    failing = minimal.problem.optimizer
    if not found and failing is not None:
        # One of two deviations: what reproduces every gradient of the optimiser that differs.
        found = _wiring_bugs(record, base, usable, others, only=failing)
        if not found:
            found = _gradient_changes(record, base, usable, failing, others, only=failing)
        if not found:
            found = _clamped_too(record, base, usable, failing, others)
    return found, None


def _clamped_too(
    record: StepAlgorithm,
    base: Expectation,
    usable: Sequence[tuple[StepCase, Run]],
    optimizer: str,
    others: int,
) -> list[Finding]:
    """A wiring bug or a scaled gradient whose gradient is also clamped element-wise (PyTorch's
    DQN tutorial: a Huber loss, then ``clip_grad_value_``): both named, both absorbed."""
    case = usable[0][0]
    network = _networks(record, case, optimizer)
    candidates: list[tuple[StepDiagnosis, Expectation]] = []
    for bug in record.bugs_for(base.wiring):
        evidence = (
            f"this wiring, with {optimizer}'s gradient clamped (named next), reproduces every "
            f"gradient and every network on the minimal case and on {others} other cases"
        )
        model = base.with_wiring(bug.wiring(base.wiring))
        candidates.append((StepDiagnosis(bug.bug, bug.title, bug.fix, evidence), model))
    for scale in GRADIENT_SCALES:
        evidence = (
            f"the gradient {optimizer} applied to {network}, before its clamp (named next), is "
            f"exactly {scale.factor_text}× the reference's on the minimal case and on {others} "
            f"other cases: {scale.what}"
        )
        fix = _scale_fix(scale, optimizer, base.critic_scale)
        diagnosis = StepDiagnosis(scale.bug, scale.title.format(network=network), fix, evidence)
        candidates.append((diagnosis, base.with_change(GradientChange(optimizer, scale=scale))))
    seen: set[str] = set()
    for diagnosis, model in candidates:
        if diagnosis.bug in seen:
            continue
        seen.add(diagnosis.bug)
        clamped = _clamp(record, model, usable, optimizer, others)
        if clamped is not None and clamped.model is not None:
            return [Finding(diagnosis, clamped.model), clamped]
    return []


def _absorbed(model: Expectation) -> Expectation:
    return replace(model, slack=HYPOTHESIS_SLACK)


def _wiring_bugs(
    record: StepAlgorithm,
    base: Expectation,
    usable: Sequence[tuple[StepCase, Run]],
    others: int,
    only: str | None = None,
) -> list[Finding]:
    """The wiring bugs that reproduce everything (``only``: every gradient of that optimiser, when
    nothing reproduces everything: one of two deviations)."""
    found: list[Finding] = []
    for bug in record.bugs_for(base.wiring):
        model = base.with_wiring(bug.wiring(base.wiring))
        if any(f.diagnosis.bug == bug.bug for f in found):
            continue
        if all(explains(record, case, run.trajectory, model, only) for case, run in usable):
            evidence = (
                f"this wiring reproduces every gradient and every network after each call on the "
                f"minimal case and on {others} other cases"
            )
            if only is not None:
                evidence = (
                    f"this wiring reproduces every gradient {only} applied on the minimal case "
                    f"and on {others} other cases; something else differs too (see below)"
                )
            found.append(
                Finding(StepDiagnosis(bug.bug, bug.title, bug.fix, evidence), _absorbed(model))
            )
    return found


def _small_wiring_bugs(
    record: StepAlgorithm,
    base: Expectation,
    usable: Sequence[tuple[StepCase, Run]],
    others: int,
) -> list[Finding]:
    """The wiring bugs that reproduce everything within the rounding tolerance itself, for a step
    that is off by less than :data:`HYPOTHESIS_SLACK` times it (a constant ε in a logarithm): a
    formula that fits as closely as a right step must, where the reference does not."""
    found: list[Finding] = []
    for bug in record.bugs_for(base.wiring):
        model = base.with_wiring(bug.wiring(base.wiring))
        if any(f.diagnosis.bug == bug.bug for f in found):
            continue
        if all(explains(record, c, r.trajectory, model, slack=1.0) for c, r in usable):
            evidence = (
                "this wiring reproduces every gradient and every network after each call within "
                f"the rounding tolerance itself on the minimal case and on {others} other cases "
                f"(the reference is off by less than {HYPOTHESIS_SLACK:g} times it)"
            )
            found.append(
                Finding(StepDiagnosis(bug.bug, bug.title, bug.fix, evidence), _absorbed(model))
            )
    return found


def _networks(record: StepAlgorithm, case: StepCase, optimizer: str) -> str:
    return " and ".join(record.forms[case.form].optimizers[optimizer])


def _gradient_changes(
    record: StepAlgorithm,
    base: Expectation,
    usable: Sequence[tuple[StepCase, Run]],
    failing: str | None,
    others: int,
    only: str | None = None,
) -> list[Finding]:
    """A gradient scaled by a known factor, or clamped element-wise: on the optimiser whose
    gradient differs (on each, when the problem is elsewhere); ``only``: reproducing that
    optimiser's gradients alone."""
    case = usable[0][0]
    optimizers = [failing] if failing is not None else list(record.forms[case.form].optimizers)
    for optimizer in optimizers:
        network = _networks(record, case, optimizer)
        for scale in GRADIENT_SCALES:
            model = base.with_change(GradientChange(optimizer, scale=scale))
            if all(explains(record, c, r.trajectory, model, only) for c, r in usable):
                times = {
                    "B": f"{case.batch_size}× the reference's (B = {case.batch_size})",
                    "2": "2× the reference's",
                    "½": "½× the reference's",
                    "−1": "the negative of the reference's",
                }[scale.factor_text]
                evidence = (
                    f"the gradient {optimizer} applied to {network} is exactly {times} on the "
                    f"minimal case, and {scale.factor_text}× on {others} other cases: {scale.what}"
                )
                title = scale.title.format(network=network)
                fix = _scale_fix(scale, optimizer, base.critic_scale)
                return [Finding(StepDiagnosis(scale.bug, title, fix, evidence), _absorbed(model))]
        clamped = _clamp(record, base, usable, optimizer, others, only)
        if clamped is not None:
            return [clamped]
    return []


def _scale_fix(scale: GradientScale, optimizer: str, declared: float) -> str:
    """The fix of a scaled gradient; for a critic's factor 2 or ½, also how to declare it (the
    factor times the one ``declared`` already)."""
    if not is_critic_optimizer(optimizer) or scale.factor_text not in ("2", "½"):
        return scale.fix
    factor = declared * (0.5 if scale.factor_text == "½" else 2.0)
    if factor == 1.0:
        return f"{scale.fix}; or drop the declared Conventions(critic_loss_scale={declared:g})"
    return (
        f"{scale.fix}; or, if the factor is meant (Stable-Baselines3's SAC minimises 0.5 · Σ_k "
        f"MSE(Q_k, y)), declare it: check_update(..., conventions=Conventions("
        f"critic_loss_scale={factor:g}))"
    )


def _clamp(
    record: StepAlgorithm,
    base: Expectation,
    usable: Sequence[tuple[StepCase, Run]],
    optimizer: str,
    others: int,
    only: str | None = None,
) -> Finding | None:
    """The reference's gradient clamped to ``[−c, c]``, ``c`` the largest value the step applied,
    when some of the reference's values lie beyond it and the step's sit on it."""
    case, run = usable[0]
    applied = [e.gradient for call in run.trajectory.calls if (e := call.event(optimizer))]
    values = np.concatenate([g.ravel() for gradient in applied for g in gradient] or [np.zeros(0)])
    if not values.size or not np.all(np.isfinite(values)):
        return None
    bound = float(np.max(np.abs(values)))
    if bound == 0.0:
        return None
    on_bound = int(np.sum(np.abs(values) == bound))
    model = base.with_change(GradientChange(optimizer, clamp=bound))
    if not all(explains(record, c, r.trajectory, model, only) for c, r in usable):
        return None
    if all(explains(record, c, r.trajectory, base, only) for c, r in usable[:1]):
        return None  # the bound was never reached: nothing to say about a clamp
    network = _networks(record, case, optimizer)
    evidence = (
        f"the gradient {optimizer} applied to {network} is the reference's clamped element-wise to "
        f"[−{bound:g}, {bound:g}]: {on_bound} of its values sit on ±{bound:g} on the minimal case, "
        f"and the clamp reproduces every gradient on {others} other cases"
    )
    fix = GRADIENT_CLAMPED.fix.replace("clip_grad_value=c", f"clip_grad_value={bound:g}")
    return Finding(
        StepDiagnosis(
            GRADIENT_CLAMPED.bug, GRADIENT_CLAMPED.title.format(network=network), fix, evidence
        ),
        _absorbed(model),
    )


def _siblings(
    record: StepAlgorithm,
    base: Expectation,
    usable: Sequence[tuple[StepCase, Run]],
    others: int,
) -> list[Finding]:
    """A sibling record (same networks and optimisers) whose correct step reproduces the run."""
    found = []
    for name in record.siblings:
        sibling = STEP_ALGORITHMS.get(name)
        if sibling is None or not _same_step(record, sibling):
            continue
        wiring = sibling.wiring(
            loss=base.wiring.loss, clip=base.wiring.clip, target_update=base.wiring.target_update
        )
        model = replace(base, wiring=wiring)
        if all(explains(sibling, c, r.trajectory, model) for c, r in usable):
            evidence = (
                f"{name}'s reference reproduces every gradient and every network after each call "
                f"on the minimal case and on {others} other cases"
            )
            found.append(
                Finding(
                    StepDiagnosis(
                        "wrong_algorithm",
                        f"this step is what a correct {name} step does, not a {record.name} step",
                        f'check it as check_update("{name}", ...); or, if it is meant as '
                        f"{record.name}, make its target {record.name}'s",
                        evidence,
                    ),
                    None,
                )
            )
    return found


def _same_step(record: StepAlgorithm, sibling: StepAlgorithm) -> bool:
    """Whether a case of ``record`` is one of ``sibling`` too: the same networks and optimisers."""
    return record.networks == sibling.networks and [dict(f.optimizers) for f in record.forms] == [
        dict(f.optimizers) for f in sibling.forms
    ]


def absorb_structure(
    record: StepAlgorithm, model: Expectation, case: StepCase, run: Run, problem: Problem
) -> Expectation | None:
    """The model with a miscounted policy delay absorbed, when a counter that starts at 0 gives
    the optimiser steps the run shows."""
    if not problem.named or problem.named[0].bug != "policy_delay_miscounted":
        return None
    if model.counted_from != 1 or structure(record, case, run, 0) is not None:
        return None
    return replace(model, counted_from=0, slack=HYPOTHESIS_SLACK)


def diagnose_case(
    record: StepAlgorithm, case: StepCase, run: Run, model: Expectation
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
        for bug in record.bugs_for(model.wiring)
        if explains(record, case, run.trajectory, model.with_wiring(bug.wiring(model.wiring)))
    ]
    return list({d.bug: d for d in found}.values())
