"""``check_equation``: drive your implementation of an equation against the reference.

Hypothesis draws inputs from the registry's strategy (:mod:`rlverify.testing.strategies`), runs the
implementation and the NumPy reference on each, and checks more than the values: the shapes, that no
input is modified (or, for an in-place update, that the updated argument and only it is), and on torch
that targets carry no gradient, that no gradient reaches a loss's target, that the gradient an
optimiser follows is the right one, and that the critic is evaluated at the actor's action. Critics are
fed in both layouts the contract allows, ``[B]`` and ``[B, 1]``, and batches of one are drawn often.

Each distinct way the implementation fails (wrong values, a wrong shape, a crash; a broken contract
when the values are right) is shrunk to its own minimal input, and the kit names the bug where it can
(:mod:`rlverify.testing.equation.diagnosis`). The pieces, all in ``rlverify/testing/equation/``:
:mod:`~rlverify.testing.equation.results` (what a check returns or raises),
:mod:`~rlverify.testing.equation.runner` (one run) and :mod:`~rlverify.testing.equation.contract`
(how it is judged), :mod:`~rlverify.testing.equation.search` (the Hypothesis driver, shared with
``rlverify verify``), :mod:`~rlverify.testing.equation.formatting`, on the core both kits share
(:mod:`rlverify.testing._core`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from rlverify.errors import ConfigError
from rlverify.registry import Backend, DType, Equation, get_equation
from rlverify.registry.cases import Case
from rlverify.testing._core import signature_mismatch, single_threaded
from rlverify.testing.conventions import Conventions
from rlverify.testing.equation.contract import (
    Hazards,
    checks_done,
    contract_diagnosis,
    equation_inputs,
)
from rlverify.testing.equation.diagnosis import ABSENCES, diagnose
from rlverify.testing.equation.results import (
    CheckReport,
    Diagnosis,
    EquationMismatch,
    Failure,
    Layout,
)
from rlverify.testing.equation.runner import Outcome, Runner
from rlverify.testing.equation.search import Search, drive

__all__ = ["check_equation"]


def check_equation(
    name: str,
    implementation: Callable[..., Any],
    *,
    backend: Backend = "torch",
    max_examples: int = 200,
    dtypes: Sequence[DType] | None = None,
    shrink: bool = True,
    hazards: Hazards = "warn",
    conventions: Conventions | None = None,
) -> CheckReport:
    """Check ``implementation`` of the equation ``name`` against rlverify's reference.

    ``implementation`` takes the arguments of ``rlverify.<backend>.<name>``: the same names, order
    and keyword-only parameters. A function whose parameters have other names or come in another
    order is reported first, before any value is compared, with the two-line adapter to write.
    A target update (``soft_update``, ``hard_update``) gets lists of tensors (or arrays) and, on
    torch, must update the target's tensors in place; with NumPy it may also return new arrays.

    Args:
        name: the equation's name in :data:`rlverify.registry.EQUATIONS`.
        implementation: the function to check.
        backend: ``"torch"`` (tensors in) or ``"numpy"`` (float64 arrays in).
        max_examples: Hypothesis examples per dtype.
        dtypes: the torch dtypes to run (default: the equation's, float32 and float64).
        shrink: shrink each kind of failure to a minimal input of its own (the default). Without
            it the check is several times faster on a failure, and the counterexample is the first
            failing input found (one kind of failure only); the diagnosis is made the same way.
        hazards: what to do with the contract hazards that are harmless in context (a target
            that carries gradient, ``target_with_gradient``; a loss through which gradient reaches
            its target, ``gradient_into_target``): in a loop whose target is made under
            ``torch.no_grad()`` upstream, or whose loss detaches it, neither does harm.
            ``"warn"`` (the default) passes such an implementation and lists them in
            :attr:`CheckReport.warnings`, each with the reason; ``"fail"`` raises on them.
            :func:`~rlverify.testing.check_update` judges them in the whole step.
        conventions: the layout the implementation takes its arguments in, for code written to
            another library's conventions (:class:`~rlverify.testing.Conventions`, the type
            ``check_update`` takes): ``[B, 1]`` columns in and out, float or int dones, a
            ``done_mask = 1 − d``, modules for a target update. Default: rlverify's layout. When a
            check fails in one layout and its failing inputs pass in another, the report says
            which option to pass.

    Returns:
        A :class:`CheckReport` when every example agrees.

    Raises:
        EquationMismatch: on the first disagreement, with the shrunk minimal input, expected and
            got, and a diagnosis where a known bug explains it.
        rlverify.errors.ConfigError: for an unknown equation or backend, an implementation
            that is not callable, or conventions that do not apply to the equation.
    """
    __tracebackhide__ = True  # pytest shows the report, not the kit's frames and locals
    try:
        equation = get_equation(name)
    except KeyError as error:
        raise ConfigError(error.args[0]) from None
    if backend not in ("torch", "numpy"):
        raise ConfigError(f"backend must be 'torch' or 'numpy', got {backend!r}")
    if not callable(implementation):
        raise ConfigError(
            f"the implementation must be callable, got {type(implementation).__name__}"
        )
    if backend == "numpy":
        chosen: tuple[DType, ...] = ("float64",)
    else:
        chosen = tuple(dtypes) if dtypes else equation.dtypes
    if hazards not in ("warn", "fail"):
        raise ConfigError(f"hazards must be 'warn' or 'fail', got {hazards!r}")
    if conventions is not None and not isinstance(conventions, Conventions):
        raise ConfigError(
            f"conventions must be a rlverify.testing.Conventions, got {type(conventions).__name__}"
        )
    layout = conventions or Conventions()
    unfit = layout.unfit(equation)
    if layout.modules and backend == "numpy":
        unfit.append("modules=True: modules are torch's; the numpy backend takes lists of arrays")
    if unfit:
        raise ConfigError(f"conventions do not apply to {name}: {'; '.join(unfit)}")
    mismatch = signature_mismatch(implementation, equation.positional, equation.keyword)
    if mismatch is not None:  # before any value: a value check would only crash or mislead
        raise EquationMismatch(
            equation=equation,
            backend=backend,
            dtype=chosen[0],
            failures=[
                Failure(
                    "signature",
                    mismatch.message(),
                    {},
                    None,
                    None,
                    None,
                    (contract_diagnosis("signature", mismatch.reason),),
                )
            ],
            examples=0,
            seconds_to_counterexample=0.0,
            seconds=0.0,
        )
    runner = Runner(equation, implementation, backend, hazards, layout)
    with single_threaded(backend == "torch"):
        return _check(equation, runner, backend, chosen, max_examples, shrink)


@dataclass
class _Deferred:
    """Runs with the right values that broke the contract, while contract failures are deferred."""

    seen: int = 0
    warnings: dict[str, Diagnosis] = field(default_factory=dict)
    """The hazards the passing runs showed (``hazards="warn"``), the first of each kind."""
    problem: str | None = None
    """What the first of them broke."""
    first: float | None = None
    """Seconds to the first of them."""


def _search(
    runner: Runner,
    dtype: DType,
    max_examples: int,
    started: float,
    *,
    contract: bool,
    shrink: bool,
) -> tuple[Search[tuple[Case, Layout | None]], _Deferred, float]:
    """One search; also what was deferred and the largest error of the passing runs. Without
    ``contract``, a run with the right values that breaks the contract is only counted: a wrong value,
    shape or crash is looked for first, since it usually tells more (and the same code often breaks
    the contract too)."""
    deferred = _Deferred()
    largest = [0.0]

    def examine(drawn: tuple[Case, Layout | None]) -> tuple[str, Outcome] | None:
        case, layout = drawn
        outcome = runner.run(case, layout, dtype)
        if outcome.problem is None:
            largest[0] = max(largest[0], outcome.abs_error)
            for warning in outcome.warnings:
                deferred.warnings.setdefault(warning.bug, warning)
            return None
        if outcome.kind == "contract" and not contract:
            deferred.seen += 1
            if deferred.first is None:
                deferred.first = time.perf_counter() - started
            if deferred.problem is None and outcome.diagnosis:
                first = outcome.diagnosis[0]
                deferred.problem = f"[{first.bug}] {first.title}"
            return None
        return outcome.kind, outcome

    search = drive(
        equation_inputs(runner.equation),
        examine,
        max_examples=max_examples,
        shrink=shrink,
        started=started,
    )
    return search, deferred, largest[0]


def _diagnosed(
    runner: Runner, dtype: DType, search: Search[tuple[Case, Layout | None]]
) -> list[Failure]:
    """Each kind of failure the search found, with the bugs that explain it."""
    others = [(case, layout, outcome) for (case, layout), outcome in search.failing]
    failures = []
    for counterexample in search.minimal:
        case, layout = counterexample.drawn
        outcome: Outcome = counterexample.detail
        diagnosis: list[Diagnosis] = list(outcome.diagnosis)
        if outcome.kind in ("value", "shape"):
            formulas, observed, refuted = diagnose(runner, dtype, (case, layout, outcome), others)
            diagnosis = [d for d in diagnosis if d.bug not in refuted]
            named = {d.bug for d in diagnosis}
            diagnosis += [d for d in observed if d.bug not in named]
            if formulas:  # a formula that explains the shape says more than "wrong shape"
                diagnosis = [d for d in diagnosis if d.bug != "wrong_shape"]
            diagnosis = formulas + diagnosis
            if any(d.bug == "updates_online" for d in diagnosis):
                # the stronger finding: the target stayed put because the online side moved
                diagnosis = [d for d in diagnosis if d.bug not in ABSENCES]
        if search.flaky:
            diagnosis.append(
                contract_diagnosis("nondeterministic", "the minimal input passed on replay")
            )
        failures.append(
            Failure(
                outcome.kind,
                outcome.problem or "",
                case,
                layout,
                outcome.expected,
                outcome.got,
                tuple(diagnosis),
            )
        )
    return failures


def _other_layout(
    runner: Runner, dtype: DType, search: Search[tuple[Case, Layout | None]]
) -> Conventions | None:
    """The layout closest to the one checked (fewest options changed) in which every failing input
    the search met, and each kind's minimal one, passes: code written to another library's
    conventions fails in rlverify's layout for that reason alone."""
    drawn = [c.drawn for c in search.minimal]
    drawn += [failing for failing, _ in search.failing[-8:]]
    for candidate in runner.conventions.alternatives(
        runner.equation, modules=runner.backend == "torch"
    ):
        other = Runner(
            runner.equation, runner.implementation, runner.backend, runner.hazards, candidate
        )
        if all(other.run(case, layout, dtype).problem is None for case, layout in drawn):
            return candidate
    return None


def _check(
    equation: Equation,
    runner: Runner,
    backend: Backend,
    chosen: tuple[DType, ...],
    max_examples: int,
    shrink: bool,
) -> CheckReport:
    __tracebackhide__ = True
    started = time.perf_counter()
    examples = 0
    max_abs = 0.0
    warned_of: dict[str, Diagnosis] = {}
    for dtype in chosen:
        search, deferred, largest = _search(
            runner, dtype, max_examples, started, contract=False, shrink=shrink
        )
        examples += search.examples
        max_abs = max(max_abs, largest)
        for bug, warning in deferred.warnings.items():
            warned_of.setdefault(bug, warning)
        first_failure = search.first_failure
        if not search.minimal and deferred.seen:
            search, _, _ = _search(
                runner, dtype, max_examples, started, contract=True, shrink=shrink
            )
            examples += search.examples
            first_failure = deferred.first
        if not search.minimal:
            continue
        raise EquationMismatch(
            equation=equation,
            backend=backend,
            dtype=dtype,
            failures=_diagnosed(runner, dtype, search),
            suggested=_other_layout(runner, dtype, search),
            examples=examples,
            seconds_to_counterexample=first_failure if first_failure is not None else math.nan,
            seconds=time.perf_counter() - started,
            flaky=search.flaky,
            also_broke=deferred.problem if search.minimal[0].kind != "contract" else None,
        )
    return CheckReport(
        equation=equation.name,
        backend=backend,
        dtypes=chosen,
        examples=examples,
        max_abs_error=max_abs,
        seconds=time.perf_counter() - started,
        checks=checks_done(equation, backend),
        warnings=tuple(warned_of.values()),
    )
