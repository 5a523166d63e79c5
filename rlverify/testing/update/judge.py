"""Judging one run of a user's update step: the structure of its optimiser steps, then every
gradient and every network after each call against the reference's prediction, then what it may
not write (the batch, the optimisers' settings)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlverify.registry.steps.cases import StepCase
from rlverify.registry.steps.model import CallPrediction, max_excess, within
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.wiring import TargetUpdate
from rlverify.testing.update.describe import compare_lines, parameter_names
from rlverify.testing.update.expectation import Expectation, actor_due, predict
from rlverify.testing.update.report import Problem, contract
from rlverify.testing.update.runner import FOREIGN, Run

__all__ = ["Verdict", "judge", "structure"]


@dataclass
class Verdict:
    """What one run showed: its first problem, and what the report says of a passing run."""

    problem: Problem | None
    actor_labels: list[set[str]] = field(default_factory=list)
    order: tuple[str, ...] = ()
    target_grads: tuple[str, ...] = ()


def _delay(case: StepCase, run: Run, optimizer: str, counted_from: int) -> Problem | None:
    """Whether a delayed ``optimizer`` stepped on exactly the calls whose ``n_updates`` is a
    multiple of ``policy_delay`` (a counter that starts at ``counted_from``)."""
    calls = run.trajectory.calls
    stepped = [i + 1 for i, c in enumerate(calls) if c.event(optimizer) is not None]
    expected = [i + 1 for i in range(len(calls)) if actor_due(case, i, counted_from)]
    if stepped == expected or not stepped:
        return None
    wrong = next(i for i in range(1, len(calls) + 1) if (i in stepped) != (i in expected))
    evidence = (
        f"with policy_delay = {case.policy_delay}, {optimizer} stepped at n_updates = "
        f"{', '.join(map(str, stepped))}; expected at {', '.join(map(str, expected))}"
    )
    bug = "policy_delay_ignored" if len(stepped) == len(calls) else "policy_delay_miscounted"
    return Problem(
        "structure",
        f"in call {wrong} (n_updates = {wrong}), {optimizer} "
        + ("stepped although it should not" if wrong in stepped else "did not step"),
        wrong - 1,
        named=[contract(bug, evidence)],
    )


def structure(
    record: StepAlgorithm, case: StepCase, run: Run, counted_from: int = 1
) -> Problem | None:
    """Whether each optimiser stepped exactly once per call (the delayed one on its calls, by a
    counter that starts at ``counted_from``), and no other optimiser."""
    optimizers = record.forms[case.form].optimizers
    if case.policy_delay is not None:
        for delayed in record.delayed:
            delay = _delay(case, run, delayed, counted_from)
            if delay is not None:
                return delay
    for index, call in enumerate(run.trajectory.calls):
        foreign = [e for e in call.events if e.optimizer == FOREIGN]
        if foreign:
            return Problem(
                "structure",
                f"in call {index + 1} an optimiser the step was not given took a step",
                index,
                named=[
                    contract("another_optimizer", "a step() of an optimiser the kit did not pass")
                ],
            )
        for name in optimizers:
            count = sum(e.optimizer == name for e in call.events)
            if name in record.delayed and not actor_due(case, index, counted_from):
                continue  # between delayed updates: _delay judged it
            if count == 0:
                return Problem(
                    "structure",
                    f"in call {index + 1}, {name}.step() was never called",
                    index,
                    named=[
                        contract("no_optimizer_step", f"{name} took no step in call {index + 1}")
                    ],
                )
            if count > 1:
                return Problem(
                    "structure",
                    f"in call {index + 1}, {name}.step() was called {count} times",
                    index,
                    named=[
                        contract(
                            "extra_optimizer_step", f"{name} stepped {count} times in one update"
                        )
                    ],
                )
    return None


def judge(record: StepAlgorithm, case: StepCase, run: Run, expectation: Expectation) -> Verdict:
    """Judge one run of a step on ``case`` against the reference's prediction for
    ``expectation``."""
    verdict = Verdict(None)
    trajectory = run.trajectory
    if trajectory.calls:
        verdict.order = tuple(e.optimizer for e in trajectory.calls[0].events)
        verdict.target_grads = tuple(
            dict.fromkeys(t for call in trajectory.calls for t in call.target_grads)
        )
    if run.crash is not None:
        error = run.crash
        text = f"call {run.crash_call + 1} raised {type(error).__name__}: {error}"
        verdict.problem = Problem("crash", text, run.crash_call, named=[contract("crash", text)])
        return verdict
    shape = structure(record, case, run, expectation.counted_from)
    if shape is not None:
        verdict.problem = shape
        return verdict
    predictions = predict(record, case, trajectory, expectation)
    for index, (call, prediction) in enumerate(zip(trajectory.calls, predictions, strict=True)):
        problem = _judge_call(
            record,
            case,
            index,
            call,
            prediction,
            verdict,
            expectation.wiring.target_update,
            expectation.slack,
            actor_due(case, index, expectation.counted_from),
        )
        if problem is not None:
            verdict.problem = problem
            return verdict
    if run.modified_batch:
        at, name, during = run.modified_batch[0]
        text = f"call {during + 1} modified batch.{name} in place"
        evidence = f"batch.{name} changed during call {during + 1}"
        if during != at:
            text = f"call {during + 1} modified batch.{name} of call {at + 1} in place"
            evidence = (
                f"the batch of call {at + 1} was whole after that call and changed during call "
                f"{during + 1}: the step keeps a reference to an earlier batch and writes into it"
            )
        verdict.problem = Problem(
            "contract", text, during, named=[contract("modifies_batch", evidence)]
        )
    elif run.settings_changed:
        at, name, key = run.settings_changed[0]
        verdict.problem = Problem(
            "contract",
            f"call {at + 1} changed {name}'s {key!r}",
            at,
            named=[contract("optimizer_settings_changed", f"{name}.param_groups[...][{key!r}]")],
        )
    elif run.altered_steps:
        at, name, difference = run.altered_steps[0]
        text = (
            f"in call {at + 1}, {name}.step() moved the parameters otherwise than {name} with its "
            f"settings makes of the gradients it was called with"
        )
        verdict.problem = Problem(
            "contract",
            text,
            at,
            named=[
                contract(
                    "optimizer_step_altered",
                    f"the same optimiser, replayed on a copy with the same gradients, state and "
                    f"settings, moves them differently (by up to {difference:.3g})",
                )
            ],
        )
    return verdict


def _judge_call(
    record: StepAlgorithm,
    case: StepCase,
    index: int,
    call: Any,
    prediction: CallPrediction,
    verdict: Verdict,
    declared: TargetUpdate | None,
    slack: float,
    due: bool,
) -> Problem | None:
    where = f"call {index + 1}"
    for optimizer, alternatives in prediction.gradients.items():
        networks = record.forms[case.form].optimizers[optimizer]
        network = " and ".join(networks)
        event = call.event(optimizer)
        assert event is not None
        matched = {alt.label for alt in alternatives if within(event.gradient, alt, slack)}
        if optimizer == "actor_optimizer":
            verdict.actor_labels.append(matched)
        if not matched:
            best = min(alternatives, key=lambda alt: max_excess(event.gradient, alt)[1])
            names = [p for n in networks for p in parameter_names(case, n)]
            details = compare_lines(names, event.gradient, best, event.missing)
            if len(alternatives) > 1:
                details.insert(
                    0,
                    f"  (expected: the gradient at the {best.label} critic; the other "
                    "one does not fit either)",
                )
            return Problem(
                "value",
                f"in {where}, the gradient {optimizer} applied to {network} is not the reference "
                "loss's gradient",
                index,
                details,
                optimizer=optimizer,
            )
        if event.missing and not all(
            np.all(alt.expected[i] == 0) for alt in alternatives for i in event.missing
        ):
            return Problem(
                "value",
                f"in {where}, some of {network}'s parameters had no gradient",
                index,
                named=[
                    contract("online_gradient_missing", f"{network} parameters {event.missing}")
                ],
            )
        if not all(
            np.array_equal(b, s)
            for n in networks
            for b, s in zip(event.before[n], call.start[n], strict=True)
        ):
            return Problem(
                "value",
                f"in {where}, {network}'s parameters changed before {optimizer}.step()",
                index,
                named=[
                    contract(
                        "online_written_outside_step",
                        f"{network} differed from its starting weights at its optimiser's step",
                    )
                ],
            )
    for network, want in prediction.online.items():
        if not within(call.end[network], want, slack):
            return Problem(
                "value",
                f"in {where}, {network}'s parameters changed outside its optimiser's step",
                index,
                compare_lines(parameter_names(case, network), call.end[network], want),
                named=[
                    contract(
                        "online_written_outside_step",
                        f"{network} after the call differs from {network} after its step()",
                    )
                ],
            )
    for network, want in prediction.targets.items():
        if not within(call.end[network], want, slack):
            named = []
            if not record.updates_targets and declared is None:
                evidence = f"{network} changed during {where}"
                online = next((o for o, t in record.targets.items() if t == network), None)
                if online is not None:
                    evidence += _blend_seen(
                        call.start[network], call.end[network], call.end[online]
                    )
                named.append(contract("target_changed", evidence))
            what = "gradient step"
            if record.updates_targets:
                what = "soft update" if due else "call (no update here)"
            elif declared is not None:
                what = "declared target update" if declared.due(index) else "call (no update here)"
            return Problem(
                "value",
                f"after {where}, {network} is not what the {what} leaves",
                index,
                compare_lines(parameter_names(case, network), call.end[network], want),
                named=named,
            )
    return None


def _blend_seen(start: Sequence[NDArray[np.float64]], end: Sequence[NDArray[np.float64]],
                online: Sequence[NDArray[np.float64]]) -> str:  # fmt: skip
    """What the target's change looks like: a blend ``start + τ(online − start)`` toward the online
    network's weights after the call, with the least-squares τ, when that explains the change to
    a thousandth of its size; else nothing."""
    moved = np.concatenate([(e - s).ravel() for s, e in zip(start, end, strict=True)])
    toward = np.concatenate([(o - s).ravel() for s, o in zip(start, online, strict=True)])
    reach = float(toward @ toward)
    if not moved.size or reach == 0.0 or not np.all(np.isfinite(moved)):
        return ""
    tau = float(moved @ toward) / reach
    if not (0.0 < tau <= 1.0 + 1e-6) or np.linalg.norm(
        moved - tau * toward
    ) > 1e-3 * np.linalg.norm(moved):
        return ""
    if abs(tau - 1.0) < 1e-6:
        return (
            "; it became a copy of the online network after the call "
            "(declare TargetUpdate(every=N) if that is by design)"
        )
    return (
        f"; it moved toward the online network after the call as a soft update with "
        f"τ ≈ {tau:.4g} would (declare TargetUpdate(tau={tau:.2g}) if that is by design)"
    )
