"""The Hypothesis search of a step check: draw step cases, run and judge the step on each, and
shrink the first failure to a minimal case."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from hypothesis import Phase, given, settings
from hypothesis.errors import Flaky

from rlverify.registry.steps.cases import StepCase, step_cases
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.wiring import Wiring
from rlverify.testing._core import search_settings, without_local_constants
from rlverify.testing.conventions import Conventions
from rlverify.testing.update.expectation import Expectation
from rlverify.testing.update.judge import Verdict, judge
from rlverify.testing.update.report import Problem
from rlverify.testing.update.runner import OptimizerFactory, Run, run_step

__all__ = ["Counterexample", "Options", "Search", "samples", "search_cases"]


def _settings(max_examples: int, phases: Sequence[Phase]) -> settings:
    # Hypothesis seeds a derandomised search from the test function's source, decorators included:
    # the decorator lines below keep this spelling so that every search draws what it drew before.
    return search_settings(max_examples, phases, report_multiple_bugs=False)


class Counterexample(AssertionError):
    def __init__(self, case: StepCase, run: Run, problem: Problem) -> None:
        super().__init__(problem.text)
        self.case = case
        self.run = run
        self.problem = problem


class _ValueCounterexample(Counterexample):
    pass


class _StructureCounterexample(Counterexample):
    pass


class _ContractCounterexample(Counterexample):
    pass


class _CrashCounterexample(Counterexample):
    pass


_KINDS: dict[str, type[Counterexample]] = {
    "value": _ValueCounterexample,
    "structure": _StructureCounterexample,
    "contract": _ContractCounterexample,
    "crash": _CrashCounterexample,
}


@dataclass
class Options:
    """What one check runs: the algorithm's record, the step, the right wiring, the optimisers, the
    batch layout and the step's optimiser layout; and what the step is judged against, once the
    check has absorbed a bug it named (else the right wiring with the declared conventions)."""

    record: StepAlgorithm
    step: Callable[..., Any]
    wiring: Wiring
    optimizer: OptimizerFactory
    conventions: Conventions
    form: int = 0
    absorbed: Expectation | None = None

    @property
    def expectation(self) -> Expectation:
        if self.absorbed is not None:
            return self.absorbed
        return Expectation(
            self.wiring,
            clamp=self.conventions.clip_grad_value,
            critic_scale=self.conventions.critic_loss_scale,
        )

    def run(self, case: StepCase) -> tuple[Run, Verdict]:
        run = run_step(
            self.record, case, self.step, optimizer=self.optimizer, conventions=self.conventions
        )
        return run, judge(self.record, case, run, self.expectation)


@dataclass
class Search:
    """What the search found."""

    examples: int = 0
    first_failure: float | None = None
    failures: list[tuple[StepCase, Run, Problem]] = field(default_factory=list)
    minimal: list[Counterexample] = field(default_factory=list)
    flaky: bool = False
    verdicts: list[Verdict] = field(default_factory=list)


def _counterexamples(error: BaseException) -> list[Counterexample]:
    if isinstance(error, Counterexample):
        return [error]
    found: list[Counterexample] = []
    for inner in getattr(error, "exceptions", ()):
        found += _counterexamples(inner)
    return found


def search_cases(options: Options, max_examples: int, started: float, shrink: bool) -> Search:
    search = Search()
    phases = [Phase.explicit, Phase.generate, *([Phase.shrink] if shrink else [])]

    @_settings(max_examples, phases)
    @given(step_cases(options.record.name, form=options.form))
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
        with without_local_constants():
            check()
    except Exception as error:
        found = _counterexamples(error)
        if isinstance(error, Flaky):
            search.flaky = True
            if not found and search.failures:
                found = [Counterexample(*search.failures[-1])]
        elif not found:
            raise
        order = list(_KINDS)
        search.minimal = sorted(found, key=lambda c: order.index(c.problem.kind))
    return search


def samples(algorithm: str, count: int, form: int = 0) -> list[StepCase]:
    """``count`` fresh cases of ``algorithm`` for a step of ``form``."""
    drawn: list[StepCase] = []

    @_settings(count, [Phase.generate])
    @given(step_cases(algorithm, form=form))
    def collect(case: StepCase) -> None:
        drawn.append(case)

    with without_local_constants():
        collect()
    return drawn
