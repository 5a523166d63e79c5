"""``check_update``: drive a user's whole update step against the reference.

Hypothesis draws step cases (:mod:`rlverify.registry.steps.cases`); the kit builds the networks and
optimisers, calls the user's step twice (on two batches: the second call shows gradients left over
from the first), records every optimiser step (:mod:`rlverify.testing.update.runner`) and judges,
in float64 against the reference (:mod:`rlverify.registry.steps.model`):

1. the structure: each optimiser stepped exactly once per call, and no other optimiser;
2. the gradient each optimiser applied: the reference loss's gradient with respect to its own
   parameters (the critic's first; the actor's at the updated or at the old critic, both accepted);
3. that the online networks changed only by their optimiser's step;
4. the target networks after each call: untouched by a DQN step, the soft update of the *updated*
   online networks after a DDPG step;
5. that nothing else was written: the batch, the optimisers' settings.

A failure is shrunk to a minimal case and diagnosed by the step hypotheses
(:mod:`rlverify.registry.steps.hypotheses`) that reproduce everything the step did.
"""

from __future__ import annotations

import contextlib
import inspect
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from hypothesis import HealthCheck, Phase, Verbosity, given, settings
from hypothesis.errors import Flaky

from rlverify.errors import ConfigError
from rlverify.registry.steps.cases import (
    ALGORITHMS,
    CONTINUOUS,
    Algorithm,
    Arrays,
    BatchArrays,
    StepCase,
    actor_updates,
    optimizers_of,
    step_cases,
)
from rlverify.registry.steps.hypotheses import STEP_CONTRACT_BUGS, step_bugs
from rlverify.registry.steps.model import (
    Alternative,
    CallPrediction,
    Trajectory,
    Wiring,
    max_excess,
    observed_predictions,
    predict,
    within,
)
from rlverify.testing.signature import SignatureMismatch, signature_mismatch
from rlverify.testing.strategies import MLPParams
from rlverify.testing.update.batch import Conventions
from rlverify.testing.update.runner import (
    FOREIGN,
    OptimizerFactory,
    Run,
    default_optimizer,
    run_step,
)

__all__ = ["StepDiagnosis", "UpdateMismatch", "UpdateReport", "check_update"]

DIAGNOSIS_SAMPLES = 12
"""How many fresh cases beyond the failing ones a step hypothesis must also explain."""
HYPOTHESIS_SLACK = 64.0
"""A hypothesis is compared with what the step did at this many times the rounding tolerance: a
buggy step rounds differently from its formula, and naming a bug needs no ulp precision."""

Kind = Literal["signature", "crash", "structure", "value", "contract"]

CONTRACT: dict[Algorithm, tuple[str, ...]] = {
    "dqn": ("q_network", "target_network", "optimizer", "gamma"),
    "double_dqn": ("q_network", "target_network", "optimizer", "gamma"),
    "ddpg": (
        "actor",
        "critic",
        "actor_target",
        "critic_target",
        "actor_optimizer",
        "critic_optimizer",
        "gamma",
        "tau",
    ),
    "td3": (
        "actor",
        "critic_1",
        "critic_2",
        "actor_target",
        "critic_1_target",
        "critic_2_target",
        "actor_optimizer",
        "critic_optimizer",
        "gamma",
        "tau",
        "noise",
        "noise_clip",
        "policy_delay",
        "n_updates",
    ),
}
"""The keyword arguments each algorithm's step receives, after the batch."""

TD3_TWO_CRITIC_OPTIMIZERS: tuple[str, ...] = tuple(
    name
    for keyword in CONTRACT["td3"]
    for name in (
        ("critic_1_optimizer", "critic_2_optimizer")
        if keyword == "critic_optimizer"
        else (keyword,)
    )
)
"""TD3's other form: ``critic_1_optimizer`` and ``critic_2_optimizer`` (one optimiser per critic, as
Tianshou's) in place of ``critic_optimizer``."""


def critic_optimizers(algorithm: Algorithm, step: Callable[..., Any]) -> int:
    """The TD3 form ``step`` declares: 2 if its signature names ``critic_1_optimizer`` or
    ``critic_2_optimizer`` (one optimiser per critic), else 1 (one over both critics; also for a
    step that takes ``**kwargs`` only, and for every other algorithm)."""
    if algorithm != "td3":
        return 1
    try:
        parameters = inspect.signature(step).parameters
    except (TypeError, ValueError):
        return 1
    return 2 if {"critic_1_optimizer", "critic_2_optimizer"} & set(parameters) else 1


def _contract_of(algorithm: Algorithm, optimizers: int) -> tuple[str, ...]:
    return TD3_TWO_CRITIC_OPTIMIZERS if optimizers == 2 else CONTRACT[algorithm]


@dataclass(frozen=True)
class StepDiagnosis:
    """A known bug that explains a failure of a step."""

    bug: str
    title: str
    fix: str
    evidence: str


@dataclass(frozen=True)
class UpdateReport:
    """What :func:`check_update` checked when the step agreed with the reference."""

    algorithm: Algorithm
    examples: int
    seconds: float
    checks: tuple[str, ...]
    conventions: str
    order: str
    """The order of the optimiser steps, e.g. ``"critic_optimizer, then actor_optimizer"``."""
    actor_gradient_at: str | None
    """DDPG and TD3: at which critic the actor's gradient was taken: ``"the updated critic"``, ``"the old
    critic"``, or ``"either"`` when the critic moved too little to tell; ``None`` for DQN."""
    warnings: tuple[str, ...] = ()
    """Things harmless in this step that are worth knowing (a ``.grad`` written on a target)."""

    def __str__(self) -> str:
        lines = [
            f"{self.algorithm} step: agrees with the reference on {self.examples} examples in "
            f"{self.seconds:.2f} s (batch layout: {self.conventions}).",
            f"Checked: {'; '.join(self.checks)}.",
            f"Optimiser steps: {self.order}.",
        ]
        if self.actor_gradient_at is not None:
            lines.append(f"The actor's gradient was taken at {self.actor_gradient_at}.")
        lines += [f"Warning: {w}" for w in self.warnings]
        return "\n".join(lines)


@dataclass
class _Problem:
    kind: Kind
    text: str
    call: int = 0
    details: list[str] = field(default_factory=list)
    named: list[StepDiagnosis] = field(default_factory=list)


def _contract(bug: str, evidence: str) -> StepDiagnosis:
    known = STEP_CONTRACT_BUGS[bug]
    return StepDiagnosis(bug, known.title, known.fix, evidence)


class UpdateMismatch(AssertionError):
    """A user's update step disagrees with the reference.

    ``problem`` says what differs first, ``case`` is the minimal step case (the batches, the
    networks' initial weights, γ and τ), ``details`` lists expected against got for each parameter
    group that differs, ``diagnosis`` the known bugs that explain it (:attr:`bugs`: their
    identifiers), ``kind`` what failed (``"signature"``, ``"crash"``, ``"structure"``: the
    optimiser steps, ``"value"`` or ``"contract"``: something written that the step may not
    write), and ``seconds_to_counterexample`` how long the search took to find it.
    """

    def __init__(
        self,
        *,
        algorithm: Algorithm,
        kind: Kind,
        problem: str,
        case: StepCase | None,
        details: Sequence[str],
        diagnosis: Sequence[StepDiagnosis],
        examples: int,
        seconds_to_counterexample: float,
        seconds: float,
        conventions: str,
        flaky: bool = False,
        note: str | None = None,
    ) -> None:
        self.algorithm: Algorithm = algorithm
        self.kind: Kind = kind
        self.problem = problem
        self.case = case
        self.details = tuple(details)
        self.diagnosis = tuple(diagnosis)
        self.examples = examples
        self.seconds_to_counterexample = seconds_to_counterexample
        self.seconds = seconds
        self.conventions = conventions
        self.flaky = flaky
        self.note = note
        super().__init__(self.report())

    @property
    def bugs(self) -> tuple[str, ...]:
        """The identifiers of the diagnosed bugs, in order, without repeats."""
        return tuple(dict.fromkeys(d.bug for d in self.diagnosis))

    def report(self) -> str:
        lines = [f"{self.algorithm} step does not match the reference: {self.problem}"]
        if self.kind != "signature":
            lines.append(
                f"  {self.examples} examples run (shrinking included); first counterexample after "
                f"{self.seconds_to_counterexample:.2f} s; batch layout: {self.conventions}."
            )
        if self.case is not None:
            lines += ["", "Minimal failing case:", *_format_case(self.case)]
        if self.details:
            lines += ["", "Expected against got:", *self.details]
        lines.append("")
        bugs = dict.fromkeys(d.bug for d in self.diagnosis)
        if not self.diagnosis:
            lines.append("Diagnosis: no known step bug explains what the step did.")
        else:
            lines.append("Diagnosis:" if len(bugs) == 1 else f"Diagnosis ({len(bugs)} fit):")
            for d in self.diagnosis:
                lines += [
                    f"  [{d.bug}] {d.title}",
                    f"    evidence: {d.evidence}",
                    f"    fix: {d.fix}",
                ]
        if self.note:
            lines += ["", f"Note: {self.note}"]
        if self.flaky:
            lines += [
                "",
                "Note: the failure did not reproduce on a second run; is the step random?",
            ]
        return "\n".join(lines)


# --- formatting ---------------------------------------------------------------------------------


def _array(value: Any) -> str:
    array = np.asarray(value)
    if array.ndim >= 2:
        return "[" + ", ".join(_array(row) for row in array) + "]"
    return np.array2string(array, precision=8, separator=", ", threshold=64, max_line_width=10_000)


def _format_network(params: MLPParams) -> str:
    sizes = [params.in_features, *[w.shape[0] for w in params.weights]]
    layers = ", ".join(
        f"W{i + 1}={_array(w)} b{i + 1}={_array(b)}"
        for i, (w, b) in enumerate(zip(params.weights, params.biases, strict=True))
    )
    hidden = f"{params.hidden_activation} hidden" if len(params.weights) > 1 else "no hidden layer"
    return (
        f"MLP {'→'.join(map(str, sizes))} ({hidden}, {params.output_activation} output): {layers}"
    )


def _format_batch(batch: BatchArrays) -> list[str]:
    return [
        f"    observations      = {_array(batch.observations)}",
        f"    actions           = {_array(batch.actions)}",
        f"    rewards           = {_array(batch.rewards)}",
        f"    next_observations = {_array(batch.next_observations)}",
        f"    terminated        = {_array(batch.terminated)}",
        f"    truncated         = {_array(batch.truncated)}",
    ]


def _format_case(case: StepCase) -> list[str]:
    lines = []
    for index, batch in enumerate(case.batches):
        lines.append(f"  batch of call {index + 1}:")
        lines += _format_batch(batch)
    width = max(len(n) for n in case.networks)
    lines += [f"  {n.ljust(width)} = {_format_network(p)}" for n, p in case.networks.items()]
    lines.append(
        f"  gamma = {case.gamma!r}" + (f", tau = {case.tau!r}" if case.tau is not None else "")
    )
    if case.noises is not None:
        lines.append(f"  noise_clip = {case.noise_clip!r}, policy_delay = {case.policy_delay!r}")
        lines += [
            f"  noise of call {index + 1} (n_updates = {index + 1}) = {_array(noise)}"
            for index, noise in enumerate(case.noises)
        ]
    return lines


def _parameter_names(case: StepCase, network: str) -> list[str]:
    params = case.networks[network]
    prefix = "network." if params.is_critic else ""
    return [
        f"{network}.{prefix}{2 * layer}.{kind}"
        for layer in range(len(params.weights))
        for kind in ("weight", "bias")
    ]


def _compare_lines(
    names: Sequence[str], got: Arrays, want: Alternative, missing: Sequence[int] = ()
) -> list[str]:
    lines = []
    for index, (name, g, e, b) in enumerate(
        zip(names, got, want.expected, want.bound, strict=True)
    ):
        error = np.abs(g - e)
        if not (np.any(np.isnan(error)) or np.any(error > b)):
            continue
        note = " (.grad was None: no gradient reached it)" if index in missing else ""
        lines += [
            f"  {name}: max abs error {float(np.nanmax(error)):.3g} (tolerance "
            f"{float(np.max(b)):.3g}){note}",
            f"    expected {_array(e)}",
            f"    got      {_array(g)}",
        ]
    return lines


# --- judging one run ----------------------------------------------------------------------------


@dataclass
class _Verdict:
    problem: _Problem | None
    actor_labels: list[set[str]] = field(default_factory=list)
    order: tuple[str, ...] = ()
    target_grads: tuple[str, ...] = ()


def _delay(case: StepCase, run: Run) -> _Problem | None:
    """TD3: whether the actor stepped on exactly the calls whose ``n_updates`` is a multiple of
    ``policy_delay``."""
    calls = run.trajectory.calls
    stepped = [i + 1 for i, c in enumerate(calls) if c.event("actor_optimizer") is not None]
    expected = [i + 1 for i in range(len(calls)) if actor_updates(case, i)]
    if stepped == expected or not stepped:
        return None
    wrong = next(i for i in range(1, len(calls) + 1) if (i in stepped) != (i in expected))
    evidence = (
        f"with policy_delay = {case.policy_delay}, actor_optimizer stepped at n_updates = "
        f"{', '.join(map(str, stepped))}; expected at {', '.join(map(str, expected))}"
    )
    bug = "policy_delay_ignored" if len(stepped) == len(calls) else "policy_delay_miscounted"
    return _Problem(
        "structure",
        f"in call {wrong} (n_updates = {wrong}), actor_optimizer "
        + ("stepped although it should not" if wrong in stepped else "did not step"),
        wrong - 1,
        named=[_contract(bug, evidence)],
    )


def _structure(case: StepCase, run: Run) -> _Problem | None:
    optimizers = optimizers_of(case)
    if case.policy_delay is not None:
        delay = _delay(case, run)
        if delay is not None:
            return delay
    for index, call in enumerate(run.trajectory.calls):
        foreign = [e for e in call.events if e.optimizer == FOREIGN]
        if foreign:
            return _Problem(
                "structure",
                f"in call {index + 1} an optimiser the step was not given took a step",
                index,
                named=[
                    _contract("another_optimizer", "a step() of an optimiser the kit did not pass")
                ],
            )
        for name in optimizers:
            count = sum(e.optimizer == name for e in call.events)
            if name == "actor_optimizer" and not actor_updates(case, index):
                continue  # TD3, between delayed updates: _delay judged it
            if count == 0:
                return _Problem(
                    "structure",
                    f"in call {index + 1}, {name}.step() was never called",
                    index,
                    named=[
                        _contract("no_optimizer_step", f"{name} took no step in call {index + 1}")
                    ],
                )
            if count > 1:
                return _Problem(
                    "structure",
                    f"in call {index + 1}, {name}.step() was called {count} times",
                    index,
                    named=[
                        _contract(
                            "extra_optimizer_step", f"{name} stepped {count} times in one update"
                        )
                    ],
                )
    return None


def _judge(case: StepCase, run: Run, wiring: Wiring) -> _Verdict:
    verdict = _Verdict(None)
    trajectory = run.trajectory
    if trajectory.calls:
        verdict.order = tuple(e.optimizer for e in trajectory.calls[0].events)
        verdict.target_grads = tuple(
            dict.fromkeys(t for call in trajectory.calls for t in call.target_grads)
        )
    if run.crash is not None:
        error = run.crash
        text = f"call {run.crash_call + 1} raised {type(error).__name__}: {error}"
        verdict.problem = _Problem("crash", text, run.crash_call, named=[_contract("crash", text)])
        return verdict
    structure = _structure(case, run)
    if structure is not None:
        verdict.problem = structure
        return verdict
    predictions = predict(case, trajectory, wiring)
    for index, (call, prediction) in enumerate(zip(trajectory.calls, predictions, strict=True)):
        problem = _judge_call(case, index, call, prediction, verdict)
        if problem is not None:
            verdict.problem = problem
            return verdict
    if run.modified_batch:
        at, name = run.modified_batch[0]
        verdict.problem = _Problem(
            "contract",
            f"call {at + 1} modified batch.{name} in place",
            at,
            named=[_contract("modifies_batch", f"batch.{name} changed during call {at + 1}")],
        )
    elif run.settings_changed:
        at, name, key = run.settings_changed[0]
        verdict.problem = _Problem(
            "contract",
            f"call {at + 1} changed {name}'s {key!r}",
            at,
            named=[_contract("optimizer_settings_changed", f"{name}.param_groups[...][{key!r}]")],
        )
    return verdict


def _judge_call(
    case: StepCase, index: int, call: Any, prediction: CallPrediction, verdict: _Verdict
) -> _Problem | None:
    where = f"call {index + 1}"
    for optimizer, alternatives in prediction.gradients.items():
        networks = optimizers_of(case)[optimizer]
        network = " and ".join(networks)
        event = call.event(optimizer)
        assert event is not None
        matched = {alt.label for alt in alternatives if within(event.gradient, alt)}
        if optimizer == "actor_optimizer":
            verdict.actor_labels.append(matched)
        if not matched:
            best = min(alternatives, key=lambda alt: max_excess(event.gradient, alt)[1])
            names = [p for n in networks for p in _parameter_names(case, n)]
            details = _compare_lines(names, event.gradient, best, event.missing)
            if len(alternatives) > 1:
                details.insert(
                    0,
                    f"  (expected: the gradient at the {best.label} critic; the other "
                    "one does not fit either)",
                )
            return _Problem(
                "value",
                f"in {where}, the gradient {optimizer} applied to {network} is not the reference "
                "loss's gradient",
                index,
                details,
            )
        if event.missing and not all(
            np.all(alt.expected[i] == 0) for alt in alternatives for i in event.missing
        ):
            return _Problem(
                "value",
                f"in {where}, some of {network}'s parameters had no gradient",
                index,
                named=[
                    _contract("online_gradient_missing", f"{network} parameters {event.missing}")
                ],
            )
        if not all(
            np.array_equal(b, s)
            for n in networks
            for b, s in zip(event.before[n], call.start[n], strict=True)
        ):
            return _Problem(
                "value",
                f"in {where}, {network}'s parameters changed before {optimizer}.step()",
                index,
                named=[
                    _contract(
                        "online_written_outside_step",
                        f"{network} differed from its starting weights at its optimiser's step",
                    )
                ],
            )
    for network, want in prediction.online.items():
        if not within(call.end[network], want):
            return _Problem(
                "value",
                f"in {where}, {network}'s parameters changed outside its optimiser's step",
                index,
                _compare_lines(_parameter_names(case, network), call.end[network], want),
                named=[
                    _contract(
                        "online_written_outside_step",
                        f"{network} after the call differs from {network} after its step()",
                    )
                ],
            )
    for network, want in prediction.targets.items():
        if not within(call.end[network], want):
            named = []
            if case.algorithm not in CONTINUOUS:
                named.append(_contract("target_changed", f"{network} changed during {where}"))
            what = "gradient step"
            if case.algorithm in CONTINUOUS:
                what = "soft update" if actor_updates(case, index) else "call (no update here)"
            return _Problem(
                "value",
                f"after {where}, {network} is not what the {what} leaves",
                index,
                _compare_lines(_parameter_names(case, network), call.end[network], want),
                named=named,
            )
    return None


# --- the search ---------------------------------------------------------------------------------


def _settings(max_examples: int, phases: Sequence[Phase]) -> settings:
    return settings(
        max_examples=max_examples,
        deadline=None,
        database=None,
        derandomize=True,
        phases=phases,
        suppress_health_check=list(HealthCheck),
        print_blob=False,
        report_multiple_bugs=False,
        verbosity=Verbosity.quiet,
    )


class _Counterexample(AssertionError):
    def __init__(self, case: StepCase, run: Run, problem: _Problem) -> None:
        super().__init__(problem.text)
        self.case = case
        self.run = run
        self.problem = problem


class _ValueCounterexample(_Counterexample):
    pass


class _StructureCounterexample(_Counterexample):
    pass


class _ContractCounterexample(_Counterexample):
    pass


class _CrashCounterexample(_Counterexample):
    pass


_KINDS: dict[str, type[_Counterexample]] = {
    "value": _ValueCounterexample,
    "structure": _StructureCounterexample,
    "contract": _ContractCounterexample,
    "crash": _CrashCounterexample,
}


@dataclass
class _Options:
    algorithm: Algorithm
    step: Callable[..., Any]
    wiring: Wiring
    optimizer: OptimizerFactory
    conventions: Conventions
    critic_optimizers: int = 1

    def run(self, case: StepCase) -> tuple[Run, _Verdict]:
        run = run_step(case, self.step, optimizer=self.optimizer, conventions=self.conventions)
        return run, _judge(case, run, self.wiring)


@dataclass
class _Search:
    examples: int = 0
    first_failure: float | None = None
    failures: list[tuple[StepCase, Run, _Problem]] = field(default_factory=list)
    minimal: list[_Counterexample] = field(default_factory=list)
    flaky: bool = False
    verdicts: list[_Verdict] = field(default_factory=list)


def _counterexamples(error: BaseException) -> list[_Counterexample]:
    if isinstance(error, _Counterexample):
        return [error]
    found: list[_Counterexample] = []
    for inner in getattr(error, "exceptions", ()):
        found += _counterexamples(inner)
    return found


def _search(options: _Options, max_examples: int, started: float, shrink: bool) -> _Search:
    search = _Search()
    phases = [Phase.explicit, Phase.generate, *([Phase.shrink] if shrink else [])]

    @_settings(max_examples, phases)
    @given(step_cases(options.algorithm, critic_optimizers=options.critic_optimizers))
    def check(case: StepCase) -> None:
        run, verdict = options.run(case)
        search.examples += 1
        problem = verdict.problem
        if problem is None:
            search.verdicts.append(verdict)
            return
        if search.first_failure is None:
            search.first_failure = time.perf_counter() - started
        search.failures.append((case, run, problem))
        raise _KINDS[problem.kind](case, run, problem)

    try:
        check()
    except Exception as error:
        found = _counterexamples(error)
        if isinstance(error, Flaky):
            search.flaky = True
            if not found and search.failures:
                found = [_Counterexample(*search.failures[-1])]
        elif not found:
            raise
        order = list(_KINDS)
        search.minimal = sorted(found, key=lambda c: order.index(c.problem.kind))
    return search


def _samples(algorithm: Algorithm, count: int, critic_optimizers: int = 1) -> list[StepCase]:
    drawn: list[StepCase] = []

    @_settings(count, [Phase.generate])
    @given(step_cases(algorithm, critic_optimizers=critic_optimizers))
    def collect(case: StepCase) -> None:
        drawn.append(case)

    collect()
    return drawn


def _explains(case: StepCase, trajectory: Trajectory, wiring: Wiring) -> bool:
    try:
        predictions = predict(case, trajectory, wiring)
    except (ValueError, FloatingPointError, IndexError):
        return False
    return observed_predictions(trajectory, predictions, HYPOTHESIS_SLACK)


def _diagnose(
    options: _Options,
    minimal: _Counterexample,
    failures: Sequence[tuple[StepCase, Run, _Problem]],
) -> tuple[list[StepDiagnosis], str | None]:
    """The step hypotheses that reproduce what the step did on the minimal case, the last failing
    cases and :data:`DIAGNOSIS_SAMPLES` fresh ones (those on which it ran to the end with one step
    per optimiser)."""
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
                case, options.step, optimizer=options.optimizer, conventions=options.conventions
            ),
        )
        for case in _samples(options.algorithm, DIAGNOSIS_SAMPLES, options.critic_optimizers)
    ]
    usable = [
        (case, run) for case, run in runs if run.crash is None and _structure(case, run) is None
    ]
    if not usable or usable[0][0] is not minimal.case:
        return [], None
    base = options.wiring
    if all(_explains(case, run.trajectory, base) for case, run in usable):
        return [], (
            f"within {HYPOTHESIS_SLACK:g} times the rounding tolerance the step agrees with the "
            "reference on every case the diagnosis ran: a rounding difference, or a bug that "
            "changes very little"
        )
    found: list[StepDiagnosis] = []
    for bug in step_bugs(options.algorithm, base):
        wiring = bug.wiring(base)
        if all(_explains(case, run.trajectory, wiring) for case, run in usable):
            if any(d.bug == bug.bug for d in found):
                continue
            evidence = (
                f"this wiring reproduces every gradient and every network after each call on the "
                f"minimal case and on {len(usable) - 1} other cases"
            )
            found.append(StepDiagnosis(bug.bug, bug.title, bug.fix, evidence))
    return found, None


def _checks_done(algorithm: Algorithm, wiring: Wiring, optimizers: int = 1) -> tuple[str, ...]:
    loss = "Huber (δ = 1)" if wiring.loss == "huber" else "mean squared"
    stepped = "each optimiser stepped once per call, and no other optimiser"
    if algorithm == "td3":
        critic = (
            "critic_1_optimizer and critic_2_optimizer each"
            if optimizers == 2
            else "critic_optimizer"
        )
        stepped = (
            f"{critic} stepped once per call, actor_optimizer once on each delayed call "
            "and never in between, and no other optimiser"
        )
    checks = [
        stepped,
        f"the gradient each optimiser applied: the reference {loss} loss's gradient"
        + (f", clipped to norm {wiring.clip:g}" if wiring.clip is not None else ""),
        "online parameters changed by their optimiser only",
    ]
    if algorithm == "ddpg":
        checks.append("both targets soft-updated from the updated online networks")
        checks.append("the actor's gradient at the updated or the old critic")
    elif algorithm == "td3":
        checks += [
            "both critics trained toward the clipped double-Q target with clipped smoothing noise",
            "the actor stepped on Q_1 and the three targets soft-updated on the calls whose "
            "n_updates is a multiple of policy_delay, and left alone in between",
            "the actor's gradient at the updated or the old critic",
        ]
    else:
        checks.append("the target network left alone")
    checks += [
        "no gradient carried over into the second call",
        "the batch and the optimisers' settings left alone",
        "time-limit truncations bootstrap, terminations (also at the time limit) do not",
    ]
    return tuple(checks)


def _step_signature(algorithm: Algorithm, step: Callable[..., Any]) -> SignatureMismatch | None:
    contract = _contract_of(algorithm, critic_optimizers(algorithm, step))
    return signature_mismatch(step, ("batch",), contract, adapter_name="step")


def _warm_up() -> None:
    """Building the first optimiser of a process imports torch's compiler stack (seconds): do it
    before the clock starts, so that the time to a counterexample is the search's."""
    import torch

    torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=0.1)


@contextlib.contextmanager
def _single_threaded() -> Iterator[None]:
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def check_update(
    algorithm: str,
    step: Callable[..., Any],
    *,
    max_examples: int = 100,
    loss: Literal["mse", "huber"] = "mse",
    max_grad_norm: float | None = None,
    conventions: Conventions | None = None,
    optimizer: OptimizerFactory | None = None,
    shrink: bool = True,
) -> UpdateReport:
    """Check a whole update step of ``algorithm`` against rlverify's reference.

    The step does one update, called as (the batch positionally, the rest by keyword):

    - ``"dqn"``, ``"double_dqn"``: ``step(batch, *, q_network, target_network, optimizer, gamma)``:
      one gradient step of the mean squared TD error (or Huber, with ``loss="huber"``) on the
      batch; the target network is not updated.
    - ``"ddpg"``: ``step(batch, *, actor, critic, actor_target, critic_target, actor_optimizer,
      critic_optimizer, gamma, tau)``: the critic's step, the actor's step, and the soft update of
      both targets.
    - ``"td3"``: ``step(batch, *, actor, critic_1, critic_2, actor_target, critic_1_target,
      critic_2_target, actor_optimizer, critic_optimizer, gamma, tau, noise, noise_clip,
      policy_delay, n_updates)``: the critic step on the sum of both critics' squared errors to
      ``y = r + γ(1 − terminated)·min_k Q'_k(s', clip(π'(s') + clip(noise, −c, c), −1, 1))``
      (``critic_optimizer`` owns both critics); then, when ``n_updates % policy_delay == 0``, the
      actor step on ``−Q_1(s, π(s)).mean()`` and the soft update of the three targets. ``noise``
      is the smoothing noise ``σ·N(0, 1)``, ``[B, A]``, drawn by the kit (use it where the step
      would call ``randn``); ``n_updates`` counts the calls from 1, as Stable-Baselines3's
      ``_n_updates``. The kit calls a TD3 step ``2 · policy_delay`` times. A TD3 step that
      declares ``critic_1_optimizer`` and ``critic_2_optimizer`` in place of
      ``critic_optimizer`` gets one optimiser per critic (Tianshou's form; read from the
      signature), each judged on its own critic's loss.

    ``batch`` is a :class:`~rlverify.testing.Batch`; the networks are ordinary
    :class:`torch.nn.Module`\\ s (a Q-network maps ``[B, F]`` to ``[B, A]``, an actor ``[B, F]`` to
    ``[B, A]`` in [-1, 1], a critic ``(observations, actions)`` to ``[B, 1]``), the optimisers are
    ordinary torch optimisers over the online networks' parameters.

    Args:
        algorithm: ``"dqn"``, ``"double_dqn"``, ``"ddpg"`` or ``"td3"``.
        step: the update step.
        max_examples: Hypothesis examples (each calls the step twice).
        loss: the TD loss the step minimises: ``"mse"`` (the handout's) or ``"huber"`` (smooth L1
            with δ = 1, as Stable-Baselines3's DQN).
        max_grad_norm: the step clips the (critic's) gradient norm to this value before the step
            (``torch.nn.utils.clip_grad_norm_``); ``None``: no clipping.
        conventions: the batch layout the step expects (default: :class:`~rlverify.testing.Batch`'s).
        optimizer: builds the optimiser of each online network from its parameters (default: SGD,
            lr = 0.1). Any torch optimiser works: the kit judges the gradient each one applied.
        shrink: shrink a failing case to a minimal one (the default).

    Returns:
        An :class:`UpdateReport` when every example agrees.

    Raises:
        UpdateMismatch: on the first disagreement (or a step whose signature does not fit), with
            the minimal case, expected against got per parameter group, and a diagnosis.
        rlverify.errors.ConfigError: for an unknown algorithm, a step that is not callable, or a
            bad option.
    """
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"algorithm must be one of {', '.join(ALGORITHMS)}; got {algorithm!r}")
    if not callable(step):
        raise ConfigError(f"step must be callable, got {type(step).__name__}")
    if loss not in ("mse", "huber"):
        raise ConfigError(f"loss must be 'mse' or 'huber', got {loss!r}")
    if max_grad_norm is not None and not (max_grad_norm > 0):
        raise ConfigError(f"max_grad_norm must be positive or None, got {max_grad_norm!r}")
    if max_examples < 1:
        raise ConfigError(f"max_examples must be at least 1, got {max_examples!r}")
    name: Algorithm = algorithm
    layout = conventions or Conventions()
    _warm_up()
    started = time.perf_counter()
    mismatch = _step_signature(name, step)
    if mismatch is not None:
        raise UpdateMismatch(
            algorithm=name,
            kind="signature",
            problem=mismatch.message(),
            case=None,
            details=(),
            diagnosis=[_contract("signature", mismatch.reason)],
            examples=0,
            seconds_to_counterexample=0.0,
            seconds=time.perf_counter() - started,
            conventions=layout.describe(),
        )
    wiring = Wiring(loss=loss, clip=max_grad_norm)
    forms = critic_optimizers(name, step)
    options = _Options(name, step, wiring, optimizer or default_optimizer, layout, forms)
    with _single_threaded():
        search = _search(options, max_examples, started, shrink)
        if search.minimal:
            counterexample = search.minimal[0]
            problem = counterexample.problem
            diagnosis = list(problem.named)
            note = None
            if problem.kind == "value":
                formulas, note = _diagnose(options, counterexample, search.failures)
                diagnosis = formulas + diagnosis
            raise UpdateMismatch(
                algorithm=name,
                kind=problem.kind,
                problem=problem.text,
                case=counterexample.case,
                details=problem.details,
                diagnosis=diagnosis,
                examples=search.examples,
                seconds_to_counterexample=search.first_failure or math.nan,
                seconds=time.perf_counter() - started,
                conventions=layout.describe(),
                flaky=search.flaky,
                note=note,
            )
    return UpdateReport(
        algorithm=name,
        examples=search.examples,
        seconds=time.perf_counter() - started,
        checks=_checks_done(name, wiring, forms),
        conventions=layout.describe(),
        order=_order(search.verdicts),
        actor_gradient_at=_actor_at(search.verdicts) if name in CONTINUOUS else None,
        warnings=_warnings(search.verdicts),
    )


def check_on_case(
    algorithm: str,
    step: Callable[..., Any],
    case: StepCase,
    batches: Sequence[Any],
    *,
    loss: Literal["mse", "huber"] = "mse",
    max_grad_norm: float | None = None,
    optimizer: OptimizerFactory | None = None,
) -> tuple[UpdateReport | None, UpdateMismatch | None]:
    """Run ``step`` on ``batches`` as given (one per call) and judge it by ``case``, whose batches
    are the truth: the report, or the mismatch (not raised), diagnosed on this one case."""
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"algorithm must be one of {', '.join(ALGORITHMS)}; got {algorithm!r}")
    name: Algorithm = algorithm
    _warm_up()
    started = time.perf_counter()
    layout = "as stored"
    mismatch = _step_signature(name, step)
    if mismatch is not None:
        return None, UpdateMismatch(
            algorithm=name,
            kind="signature",
            problem=mismatch.message(),
            case=None,
            details=(),
            diagnosis=[_contract("signature", mismatch.reason)],
            examples=0,
            seconds_to_counterexample=0.0,
            seconds=time.perf_counter() - started,
            conventions=layout,
        )
    wiring = Wiring(loss=loss, clip=max_grad_norm)
    forms = critic_optimizers(name, step)
    case = replace(case, critic_optimizers=forms)
    with _single_threaded():
        run = run_step(case, step, optimizer=optimizer or default_optimizer, batches=batches)
        verdict = _judge(case, run, wiring)
    problem = verdict.problem
    if problem is None:
        report = UpdateReport(
            algorithm=name,
            examples=1,
            seconds=time.perf_counter() - started,
            checks=_checks_done(name, wiring, forms),
            conventions=layout,
            order=_order([verdict]),
            actor_gradient_at=_actor_at([verdict]) if name in CONTINUOUS else None,
            warnings=_warnings([verdict]),
        )
        return report, None
    diagnosis = list(problem.named)
    if problem.kind == "value":
        found = [
            StepDiagnosis(
                bug.bug,
                bug.title,
                bug.fix,
                "this wiring reproduces every gradient and every "
                "network after each call on the stored batch",
            )
            for bug in step_bugs(name, wiring)
            if _explains(case, run.trajectory, bug.wiring(wiring))
        ]
        diagnosis = list({d.bug: d for d in found}.values()) + diagnosis
    return None, UpdateMismatch(
        algorithm=name,
        kind=problem.kind,
        problem=problem.text,
        case=case,
        details=problem.details,
        diagnosis=diagnosis,
        examples=1,
        seconds_to_counterexample=time.perf_counter() - started,
        seconds=time.perf_counter() - started,
        conventions=layout,
    )


def _order(verdicts: Sequence[_Verdict]) -> str:
    orders = dict.fromkeys(v.order for v in verdicts)
    return "; or ".join(", then ".join(order) for order in orders) or "none"


def _actor_at(verdicts: Sequence[_Verdict]) -> str:
    labels = [m for v in verdicts for m in v.actor_labels]
    if labels and all("updated" in m for m in labels) and any(m == {"updated"} for m in labels):
        return "the updated critic"
    if labels and all("old" in m for m in labels) and any(m == {"old"} for m in labels):
        return "the old critic"
    if labels and all(m == {"updated", "old"} for m in labels):
        return "either critic (it moved too little to tell)"
    return "the updated critic on some cases and the old one on others"


def _warnings(verdicts: Sequence[_Verdict]) -> tuple[str, ...]:
    written = dict.fromkeys(t for v in verdicts for t in v.target_grads)
    return tuple(
        f"{target}'s parameters hold a .grad after the step: harmless here, since no optimiser "
        "owns them and the updates were right, but the target was computed with gradient; under "
        "torch.no_grad() it costs less memory and time"
        for target in written
    )
