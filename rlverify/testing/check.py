"""``check_equation``: drive your implementation of a handout equation against the reference.

Hypothesis draws inputs from the registry's strategy (:mod:`rlverify.testing.strategies`), runs the
implementation and the NumPy reference on each, and checks more than the values: the shapes, that no
input is modified (or, for a target update, that the target and only the target is), and on torch that
targets carry no gradient, that no gradient reaches a loss's target, that the gradient an optimiser
follows is the right one, and that the critic is evaluated at the actor's action. Critics are fed in
both layouts the contract allows, ``[B]`` and ``[B, 1]``, and batches of one are drawn often.

On a failure Hypothesis shrinks the input to a minimal one, and the kit names the bug where it can: it
evaluates the equation's *bug hypotheses* (:mod:`rlverify.testing.bugs`) on the minimal input and on
a few dozen more, and reports those that reproduce the implementation's outputs on all of them.
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from hypothesis import HealthCheck, Phase, Verbosity, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Flaky
from numpy.typing import NDArray

from rlverify.errors import ConfigError
from rlverify.reference.networks import MLPActor, MLPCritic
from rlverify.registry import (
    Backend,
    BinomialTolerance,
    DType,
    Equation,
    Outputs,
    Tolerance,
    get_equation,
)
from rlverify.registry.bugs import CONTRACT_BUGS, BugHypothesis
from rlverify.registry.cases import Case, MLPParams

__all__ = ["CheckReport", "Diagnosis", "EquationMismatch", "Failure", "check_equation"]

Layout = Literal["[B, 1]", "[B]"]

DIAGNOSIS_SAMPLES = 20
"""How many inputs beyond the failing ones a bug hypothesis must also explain."""
HYPOTHESIS_SLACK = 64.0
"""A bug formula is compared with the implementation's outputs at this many times the equation's
rounding tolerance: naming a bug needs no ulp precision, and a buggy formula may round differently
from the reference (a sum rounds B times more than a mean)."""


# --- results ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Diagnosis:
    """A known bug that explains a failure."""

    bug: str
    """Identifier, as in :mod:`rlverify.testing.bugs`."""
    title: str
    fix: str
    evidence: str


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check_equation` checked when the implementation agreed with the reference."""

    equation: str
    backend: Backend
    dtypes: tuple[DType, ...]
    examples: int
    max_abs_error: float
    seconds: float
    checks: tuple[str, ...]

    def __str__(self) -> str:
        return (
            f"{self.equation} ({self.backend}, {', '.join(self.dtypes)}): agrees with the reference "
            f"on {self.examples} examples in {self.seconds:.2f} s, max abs error "
            f"{self.max_abs_error:.2g}.\nChecked: {'; '.join(self.checks)}."
        )


@dataclass(frozen=True)
class Failure:
    """One way an implementation fails, on its own minimal input."""

    kind: str
    """``"value"``, ``"shape"``, ``"contract"`` or ``"crash"``."""
    problem: str
    case: Case
    layout: Layout | None
    expected: Outputs | None
    got: Outputs | None
    diagnosis: tuple[Diagnosis, ...]


class EquationMismatch(AssertionError):
    """An implementation disagrees with the reference.

    :attr:`failures` holds each distinct way it fails (wrong values, a wrong shape, a broken contract,
    a crash), each with its own shrunk minimal input, expected and got, and the known bugs that
    explain it. The first one is also :attr:`case`, :attr:`expected`, :attr:`got` and :attr:`problem`.
    Wrong values are looked for before a broken contract; ``also_broke`` says what the contract
    check found on inputs whose values were right, if anything.
    """

    def __init__(
        self,
        *,
        equation: Equation,
        backend: Backend,
        dtype: DType,
        failures: Sequence[Failure],
        examples: int,
        seconds_to_counterexample: float,
        seconds: float,
        flaky: bool = False,
        also_broke: str | None = None,
    ) -> None:
        self.equation = equation
        # What a run with right values broke, if one did: wrong values are looked for first.
        self.also_broke = also_broke
        self.backend: Backend = backend
        self.dtype: DType = dtype
        self.failures = tuple(failures)
        first = self.failures[0]
        self.case = first.case
        self.layout = first.layout
        self.problem = first.problem
        self.expected = first.expected
        self.got = first.got
        self.examples = examples
        self.seconds_to_counterexample = seconds_to_counterexample
        self.seconds = seconds
        self.flaky = flaky
        super().__init__(self.report())

    @property
    def diagnosis(self) -> tuple[Diagnosis, ...]:
        """The known bugs that explain the failures, the first failure's first."""
        return tuple(d for failure in self.failures for d in failure.diagnosis)

    @property
    def bugs(self) -> tuple[str, ...]:
        """The identifiers of the diagnosed bugs, in order, without repeats."""
        return tuple(dict.fromkeys(d.bug for d in self.diagnosis))

    def report(self) -> str:
        """The failure, as the command line prints it."""
        eq = self.equation
        lines = [
            f"{eq.name} ({self.backend}, {self.dtype}) does not match the reference: {self.problem}",
            f"  {eq.title}: {eq.formula}",
            f"  {self.examples} examples run (shrinking included); first counterexample after "
            f"{self.seconds_to_counterexample:.2f} s.",
        ]
        for index, failure in enumerate(self.failures):
            lines.append("")
            if len(self.failures) > 1:
                lines.append(f"Failure {index + 1} of {len(self.failures)}: {failure.problem}")
            lines += _format_failure(eq, failure)
        if self.also_broke:
            lines += [
                "",
                f"Note: on other inputs the values were right but the contract was broken "
                f"({self.also_broke}); run the check again after fixing the values.",
            ]
        if self.flaky:
            lines += ["", "Note: the failure did not reproduce on a second run; is it random?"]
        return "\n".join(lines)


def _format_failure(equation: Equation, failure: Failure) -> list[str]:
    lines = ["Minimal failing input:"]
    lines += _format_case(equation, failure.case, failure.layout)
    listed = equation.in_place is not None
    if failure.expected is not None:
        lines.append(f"expected: {_format_outputs(failure.expected, listed)}")
    if failure.got is not None:
        lines.append(f"got:      {_format_outputs(failure.got, listed)}")
    bugs = dict.fromkeys(d.bug for d in failure.diagnosis)
    if not failure.diagnosis:
        lines.append("Diagnosis: no known bug of this equation explains these outputs.")
    else:
        lines.append("Diagnosis:" if len(bugs) == 1 else f"Diagnosis ({len(bugs)} known bugs fit):")
        for d in failure.diagnosis:
            lines += [f"  [{d.bug}] {d.title}", f"    evidence: {d.evidence}", f"    fix: {d.fix}"]
    return lines


# --- formatting ---------------------------------------------------------------------------------


def _array(value: Any) -> str:
    array = np.asarray(value)
    if array.ndim >= 2:  # one line, not one line per row
        return "[" + ", ".join(_array(row) for row in array) + "]"
    return np.array2string(array, precision=6, separator=", ", threshold=64, max_line_width=10_000)


def _format_value(value: Any) -> str:
    if isinstance(value, MLPParams):
        sizes = [value.in_features, *[w.shape[0] for w in value.weights]]
        layers = ", ".join(
            f"W{i + 1}={_array(w)} b{i + 1}={_array(b)}"
            for i, (w, b) in enumerate(zip(value.weights, value.biases, strict=True))
        )
        kind = "critic Q([s, a])" if value.is_critic else "actor"
        return (
            f"{kind} MLP {'→'.join(map(str, sizes))} ({value.hidden_activation} hidden, "
            f"{value.output_activation} output): {layers}"
        )
    if isinstance(value, list):
        return "[" + ", ".join(_array(item) for item in value) + "]"
    if isinstance(value, np.ndarray):
        return _array(value)
    return repr(value)


def _format_case(equation: Equation, case: Case, layout: Layout | None) -> list[str]:
    names = [name for name in (*equation.positional, *equation.keyword) if name in case]
    names += [name for name in case if name not in names]
    width = max(len(name) for name in names)
    lines = [f"  {name.ljust(width)} = {_format_value(case[name])}" for name in names]
    if layout is not None and equation.contract.critic_at is not None:
        lines.append(f"  ({equation.contract.critic_at[0]} returned values of shape {layout})")
    return lines


def _format_outputs(outputs: Outputs, listed: bool = False) -> str:
    if len(outputs) == 1 and not listed:
        return _array(outputs[0])
    return "[" + ", ".join(_array(o) for o in outputs) + "]"


# --- probes -------------------------------------------------------------------------------------


class _RecordingNumpyCritic:
    """The NumPy side of :class:`rlverify.testing.torch_networks.RecordingCritic`."""

    def __init__(self, critic: MLPCritic, *, column: bool) -> None:
        self.critic = critic
        self.column = column
        self.calls: list[tuple[Any, Any]] = []

    def __call__(self, states: Any, actions: Any) -> NDArray[np.float64]:
        self.calls.append((_as_float(states), _as_float(actions)))
        values = self.critic(states, actions)
        return values[:, None] if self.column else values

    def action_gradient(self, state: Any, action: Any) -> NDArray[np.float64]:
        return self.critic.action_gradient(state, action)


def _as_float(value: Any) -> NDArray[np.float64] | None:
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None


def _is_tensor(value: Any) -> bool:
    return type(value).__module__.startswith("torch") and hasattr(value, "detach")


def _state(value: Any) -> list[NDArray[np.float64]]:
    """Every number an argument holds, copied, to tell later whether it changed."""
    if _is_tensor(value):
        return [value.detach().cpu().double().numpy().copy()]
    if hasattr(value, "state_dict") and callable(value.state_dict):  # a torch module
        return [t.detach().cpu().double().numpy().copy() for t in value.state_dict().values()]
    if isinstance(value, _RecordingNumpyCritic):
        value = value.critic
    if isinstance(value, (MLPActor, MLPCritic)):
        return [np.array(p, dtype=np.float64) for p in value.network.parameters()]
    if isinstance(value, np.ndarray):
        return [np.array(value, dtype=np.float64)]
    if isinstance(value, (list, tuple)):
        return [array for item in value for array in _state(item)]
    return []


def _changed(before: list[NDArray[np.float64]], after: list[NDArray[np.float64]]) -> bool:
    if len(before) != len(after):
        return True
    return any(
        b.shape != a.shape or not np.array_equal(b, a, equal_nan=True)
        for b, a in zip(before, after, strict=True)
    )


def _within(
    tolerance: Tolerance, case: Case, dtype: DType, expected: Outputs, got: Outputs, slack: float
) -> bool:
    if len(expected) != len(got) or any(
        e.shape != g.shape for e, g in zip(expected, got, strict=True)
    ):
        return False
    # A sampler's bound is statistical already; widening it would blur the bug formulas together.
    slack = 1.0 if isinstance(tolerance, BinomialTolerance) else max(slack, 1.0)
    bounds = tolerance.bound(case, dtype, expected)
    for e, g, b in zip(expected, got, bounds, strict=True):
        with np.errstate(invalid="ignore"):  # equal infinities agree, and so do NaNs
            error = np.where((g == e) | (np.isnan(g) & np.isnan(e)), 0.0, np.abs(g - e))
        if np.any(np.isnan(error)) or np.any(error > slack * b):
            return False
    return True


@dataclass
class _Outcome:
    """One run of the implementation on one case."""

    expected: Outputs
    got: Outputs | None = None
    problem: str | None = None
    """Why the case fails; None when it passes."""
    diagnosis: list[Diagnosis] = field(default_factory=list)
    """Contract bugs seen on this case."""
    kind: str = "value"
    abs_error: float = 0.0


def _contract(bug: str, evidence: str) -> Diagnosis:
    known = CONTRACT_BUGS[bug]
    return Diagnosis(bug, known.title, known.fix, evidence)


class _Runner:
    """Runs an implementation on cases and checks each run against the contract."""

    def __init__(
        self, equation: Equation, implementation: Callable[..., Any], backend: Backend
    ) -> None:
        self.equation = equation
        self.implementation = implementation
        self.backend: Backend = backend

    # building the arguments

    def arguments(
        self, case: Case, layout: Layout | None, dtype: DType
    ) -> tuple[list[Any], dict[str, Any]]:
        args, kwargs = self.equation.arguments(case, self.backend, dtype)
        critic_at = self.equation.contract.critic_at
        if critic_at is not None:
            name = critic_at[0]
            wrap = self._wrap_critic_torch if self.backend == "torch" else self._wrap_critic_numpy
            if name in kwargs:
                kwargs[name] = wrap(kwargs[name], layout)
            else:
                where = self.equation.positional.index(name)
                args[where] = wrap(args[where], layout)
        return args, kwargs

    @staticmethod
    def _wrap_critic_torch(critic: Any, layout: Layout | None) -> Any:
        from rlverify.registry.torch_networks import RecordingCritic

        return RecordingCritic(critic, squeeze=layout == "[B]")

    @staticmethod
    def _wrap_critic_numpy(critic: Any, layout: Layout | None) -> Any:
        return _RecordingNumpyCritic(critic, column=layout == "[B, 1]")

    # one run

    def run(self, case: Case, layout: Layout | None, dtype: DType) -> _Outcome:
        equation = self.equation
        expected = equation.expected(case)
        outcome = _Outcome(expected)
        args, kwargs = self.arguments(case, layout, dtype)
        named = dict(zip(equation.positional, args, strict=True)) | kwargs
        torch_backend = self.backend == "torch"
        if torch_backend:
            self._require_grad(named)
        before = {name: _state(value) for name, value in named.items()}
        in_place = equation.in_place
        originals = list(named[in_place]) if in_place is not None else None

        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                result = self.implementation(*args, **kwargs)
        except Exception as error:
            outcome.kind = "crash"
            outcome.problem = f"it raised {type(error).__name__}: {error}{_warned(caught)}"
            outcome.diagnosis.append(_contract("crash", outcome.problem))
            return outcome

        written_in_place = in_place is not None and (torch_backend or result is None)
        if written_in_place:
            where = equation.positional.index(equation.in_place or "")
            call_args = list(args)
            call_args[where] = originals
            result_for_outputs = None
        else:
            call_args, result_for_outputs = list(args), result
            if result is None:
                outcome.kind = "shape"
                outcome.problem = "it returned None"
                outcome.diagnosis.append(_contract("returns_nothing", outcome.problem))
                return outcome
        try:
            got = equation.outputs(case, result_for_outputs, call_args, kwargs)
        except Exception as error:
            outcome.kind = "shape"
            outcome.problem = f"its result could not be read: {error}"
            outcome.diagnosis.append(_contract("wrong_shape", outcome.problem))
            return outcome
        outcome.got = got

        shape_problem = self._shapes(expected, got)
        if shape_problem is not None:
            outcome.kind = "shape"
            outcome.problem = shape_problem.evidence + _warned(caught)
            outcome.diagnosis.append(shape_problem)
            return outcome

        comparison = equation.compare(case, dtype, expected, got)
        outcome.abs_error = comparison.max_abs_error
        # The target of an update is its output (NumPy code may also update it in place): only the
        # other arguments must be left alone.
        modified = [
            name
            for name, value in named.items()
            if name != in_place and _changed(before[name], _state(value))
        ]
        if not comparison.within_tolerance:
            outcome.problem = (
                f"max abs error {comparison.max_abs_error:.3g} exceeds the tolerance "
                f"({equation.tolerance.describe()}) by {comparison.worst_excess:.3g}"
            ) + _warned(caught)
            if written_in_place and not _changed(before[in_place], _state(originals)):  # type: ignore[index]
                bug = "updates_online" if modified else "target_not_updated"
                evidence = "after the call the target tensors hold their old values"
                if modified:
                    evidence += f"; {', '.join(modified)} changed"
                outcome.diagnosis.append(_contract(bug, evidence))
            outcome.diagnosis += self._critic_probe(case, named)
            return outcome

        outcome.kind = "contract"
        if modified:
            bug = "updates_online" if in_place is not None else "modifies_input"
            outcome.problem = f"it modified {', '.join(modified)} in place"
            outcome.diagnosis.append(_contract(bug, outcome.problem))
            return outcome
        if torch_backend:
            problem = self._gradients(case, dtype, named, result)
            if problem is not None:
                outcome.problem = problem.evidence
                outcome.diagnosis.append(problem)
        if outcome.problem is None:
            outcome.kind = "value"
        return outcome

    def _shapes(self, expected: Outputs, got: Outputs) -> Diagnosis | None:
        want = [e.shape for e in expected]
        have = [g.shape for g in got]
        if want == have:
            return None
        evidence = f"the result has shape {_shapes(have)}, the contract's is {_shapes(want)}"
        if len(want) == len(have) == 1 and len(want[0]) == 1:
            (B,) = want[0]
            if have[0] in {(B, B), (B, 1)}:
                return _contract("broadcast", evidence)
            if have[0] == ():
                return _contract("batch_of_one", evidence)
        return _contract("wrong_shape", evidence)

    def _require_grad(self, named: dict[str, Any]) -> None:
        contract = self.equation.contract
        wanted: list[str] = []
        if contract.result_without_gradient:
            wanted += list(named)
        wanted += list(contract.no_gradient_into)
        if contract.gradient is not None:
            wanted.append(contract.gradient.argument)
        for name in wanted:
            value = named[name]
            if _is_tensor(value) and value.is_floating_point():
                value.requires_grad_(True)

    def _gradients(
        self, case: Case, dtype: DType, named: dict[str, Any], result: Any
    ) -> Diagnosis | None:
        import torch

        contract = self.equation.contract
        tensors = [result] if isinstance(result, torch.Tensor) else []
        if isinstance(result, (list, tuple)):
            tensors = [t for t in result if isinstance(t, torch.Tensor)]
        for name in contract.grad_untouched:
            module = named[name]
            if any(p.grad is not None for p in module.parameters()):
                return _contract("grad_written", f"after the call {name}'s parameters have a .grad")
        if contract.result_without_gradient and any(t.requires_grad for t in tensors):
            return _contract(
                "target_with_gradient", "the result requires grad although it is a target"
            )
        for name in contract.no_gradient_into:
            if tensors and tensors[0].requires_grad:
                (grad,) = torch.autograd.grad(
                    tensors[0].sum(), [named[name]], allow_unused=True, retain_graph=True
                )
                if grad is not None:
                    return _contract(
                        "gradient_into_target",
                        f"the result's gradient reaches {name} (d loss / d {name} is not None)",
                    )
        check = contract.gradient
        if check is None:
            return None
        target = named[check.argument]
        params = list(target.parameters()) if isinstance(target, torch.nn.Module) else [target]
        if not tensors or not tensors[0].requires_grad:
            return _contract(
                "no_gradient", f"the result does not require grad w.r.t. {check.argument}"
            )
        grads = torch.autograd.grad(tensors[0].sum(), params, allow_unused=True)
        if all(g is None for g in grads):
            return _contract("no_gradient", f"no gradient reaches {check.argument}")
        got = [
            np.zeros(tuple(p.shape)) if g is None else g.detach().cpu().double().numpy()
            for g, p in zip(grads, params, strict=True)
        ]
        expected = check.expected(case)
        if not _within(check.tolerance, case, dtype, expected, got, 1.0):
            return _contract(
                "wrong_gradient",
                f"d result / d {check.argument}: expected {_format_outputs(expected)}, "
                f"got {_format_outputs(got)}",
            )
        return None

    def _critic_probe(self, case: Case, named: dict[str, Any]) -> list[Diagnosis]:
        critic_at = self.equation.contract.critic_at
        if critic_at is None:
            return []
        critic_name, actor_name, states_name = critic_at
        calls = named[critic_name].calls
        states = np.asarray(case[states_name], dtype=np.float64)
        actions = case[actor_name].numpy_actor()(states)
        if not calls:
            return [_contract("wrong_action", f"{critic_name} was never called")]
        for s, a in calls:
            if (
                s is not None
                and a is not None
                and s.shape == states.shape
                and a.shape == actions.shape
                and np.allclose(s, states, rtol=1e-3, atol=1e-3)
                and np.allclose(a, actions, rtol=1e-3, atol=1e-3)
            ):
                return []
        s, a = calls[0]
        return [
            _contract(
                "wrong_action",
                f"{critic_name} was called with states of shape {np.shape(s)} and actions "
                f"{_format_value(a)}; expected {states_name} and {actor_name}({states_name}) = "
                f"{_format_value(actions)}",
            )
        ]


def _warned(caught: Sequence[warnings.WarningMessage]) -> str:
    if not caught:
        return ""
    first = caught[0]
    return f" (it warned: {first.category.__name__}: {first.message})"


def _shapes(shapes: list[tuple[int, ...]]) -> str:
    return ", ".join(str(list(s)) for s in shapes) if len(shapes) != 1 else str(list(shapes[0]))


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


def _strategy(equation: Equation) -> st.SearchStrategy[tuple[Case, Layout | None]]:
    layouts: st.SearchStrategy[Layout | None] = (
        st.sampled_from(("[B, 1]", "[B]")) if equation.contract.critic_at is not None else st.none()
    )
    return st.tuples(equation.cases(), layouts)


class _Counterexample(AssertionError):
    """Raised in the Hypothesis test; one subclass per kind of failure, so that Hypothesis shrinks
    each kind on its own (a wrong value is not hidden behind a contract failure, or the reverse)."""

    def __init__(self, case: Case, layout: Layout | None, outcome: _Outcome) -> None:
        super().__init__(outcome.problem)
        self.case = case
        self.layout = layout
        self.outcome = outcome


class _ValueCounterexample(_Counterexample):
    pass


class _ShapeCounterexample(_Counterexample):
    pass


class _ContractCounterexample(_Counterexample):
    pass


class _CrashCounterexample(_Counterexample):
    pass


_KINDS: dict[str, type[_Counterexample]] = {
    "value": _ValueCounterexample,
    "shape": _ShapeCounterexample,
    "contract": _ContractCounterexample,
    "crash": _CrashCounterexample,
}
_ORDER = tuple(_KINDS)


@dataclass
class _Search:
    examples: int = 0
    max_abs_error: float = 0.0
    first_failure: float | None = None
    failures: list[tuple[Case, Layout | None, _Outcome]] = field(default_factory=list)
    """Every failing run, in order."""
    minimal: list[_Counterexample] = field(default_factory=list)
    """The shrunk counterexample of each kind of failure."""
    flaky: bool = False
    contract_seen: int = 0
    """Runs with the right values that broke the contract, while contract failures were deferred."""
    contract_problem: str | None = None
    """What the first of them broke."""


def _counterexamples(error: BaseException) -> list[_Counterexample]:
    if isinstance(error, _Counterexample):
        return [error]
    found: list[_Counterexample] = []
    for inner in getattr(error, "exceptions", ()):  # an exception group, one per distinct failure
        found += _counterexamples(inner)
    return found


def _search(
    runner: _Runner,
    dtype: DType,
    max_examples: int,
    started: float,
    *,
    contract: bool,
    shrink: bool,
) -> _Search:
    """One Hypothesis search. Without ``contract``, a run with the right values that breaks the
    contract is only counted: a wrong value, shape or crash is looked for first, since it usually
    tells more (and the same code often breaks the contract too)."""
    search = _Search()

    phases = [Phase.explicit, Phase.generate, *([Phase.shrink] if shrink else [])]

    @_settings(max_examples, phases)
    @given(_strategy(runner.equation))
    def check(drawn: tuple[Case, Layout | None]) -> None:
        case, layout = drawn
        outcome = runner.run(case, layout, dtype)
        search.examples += 1
        if outcome.problem is None:
            search.max_abs_error = max(search.max_abs_error, outcome.abs_error)
            return
        if search.first_failure is None:
            search.first_failure = time.perf_counter() - started
        if outcome.kind == "contract" and not contract:
            search.contract_seen += 1
            if search.contract_problem is None and outcome.diagnosis:
                first = outcome.diagnosis[0]
                search.contract_problem = f"[{first.bug}] {first.title}"
            return
        search.failures.append((case, layout, outcome))
        raise _KINDS[outcome.kind](case, layout, outcome)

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
        search.minimal = sorted(found, key=lambda c: _ORDER.index(c.outcome.kind))
    return search


def _samples(equation: Equation, count: int) -> list[tuple[Case, Layout | None]]:
    drawn: list[tuple[Case, Layout | None]] = []

    @_settings(count, [Phase.generate])
    @given(_strategy(equation))
    def collect(sample: tuple[Case, Layout | None]) -> None:
        drawn.append(sample)

    collect()
    return drawn


def _diagnose(
    runner: _Runner,
    dtype: DType,
    minimal: tuple[Case, Layout | None, _Outcome],
    others: Sequence[tuple[Case, Layout | None, _Outcome]],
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
    for sample_case, sample_layout in _samples(equation, DIAGNOSIS_SAMPLES):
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
    refuted = {bug for bug in _ABSENCES if failing and counts.get(bug, 0) < failing}
    found: list[Diagnosis] = []
    for bug in equation.bugs:
        if runs and all(_explains(equation, bug, c, dtype, got) for c, got in runs):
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


_ABSENCES = ("target_not_updated",)
"""Contract bugs that are the absence of a change."""


def _explains(
    equation: Equation, bug: BugHypothesis, case: Case, dtype: DType, got: Outputs
) -> bool:
    try:
        predicted = [np.asarray(p, dtype=np.float64) for p in bug.outputs(case)]
    except Exception:  # the bug would have crashed here, so it does not explain an output
        return False
    return _within(equation.tolerance, case, dtype, predicted, got, HYPOTHESIS_SLACK)


def _checks_done(equation: Equation, backend: Backend) -> tuple[str, ...]:
    checks = ["values against the reference", "result shapes"]
    checks.append(
        "only the target changes" if equation.in_place is not None else "inputs left unmodified"
    )
    contract = equation.contract
    if contract.critic_at is not None:
        checks.append("critics returning [B] and [B, 1]")
    if backend == "torch":
        if contract.result_without_gradient:
            checks.append("result computed without gradient")
        if contract.no_gradient_into:
            checks.append(f"no gradient into {', '.join(contract.no_gradient_into)}")
        if contract.gradient is not None:
            checks.append(f"gradient w.r.t. {contract.gradient.argument}")
        if contract.grad_untouched:
            checks.append(f".grad of {', '.join(contract.grad_untouched)} untouched")
    return tuple(checks)


def check_equation(
    name: str,
    implementation: Callable[..., Any],
    *,
    backend: Backend = "torch",
    max_examples: int = 200,
    dtypes: Sequence[DType] | None = None,
    shrink: bool = True,
) -> CheckReport:
    """Check ``implementation`` of the equation ``name`` against rlverify's reference.

    ``implementation`` takes the arguments of ``rlverify.<backend>.<name>``: the same names, order
    and keyword-only parameters (write a small adapter for a different signature, see the docs).
    A target update (``soft_update``, ``hard_update``) gets lists of tensors (or arrays) and, on
    torch, must update the target's tensors in place; with NumPy it may also return new arrays.

    Args:
        name: the equation's name in :data:`rlverify.equations.EQUATIONS`.
        implementation: the function to check.
        backend: ``"torch"`` (tensors in) or ``"numpy"`` (float64 arrays in).
        max_examples: Hypothesis examples per dtype.
        dtypes: the torch dtypes to run (default: the equation's, float32 and float64).
        shrink: shrink the failing input to a minimal one (the default). Without it the check is
            several times faster on a failure, and the counterexample is the first failing input
            found; the diagnosis is made the same way.

    Returns:
        A :class:`CheckReport` when every example agrees.

    Raises:
        EquationMismatch: on the first disagreement, with the shrunk minimal input, expected and
            got, and a diagnosis where a known bug explains it.
        rlverify.errors.ConfigError: for an unknown equation or backend, or an implementation
            that is not callable.
    """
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
    runner = _Runner(equation, implementation, backend)
    with _single_threaded(backend):
        return _check(equation, runner, backend, chosen, max_examples, shrink)


@contextlib.contextmanager
def _single_threaded(backend: Backend) -> Iterator[None]:
    """Run torch on one thread while checking: the inputs are tiny, and on a loaded machine waking
    a pool of threads costs a thousand times more than the work itself."""
    if backend != "torch":
        yield
        return
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _check(
    equation: Equation,
    runner: _Runner,
    backend: Backend,
    chosen: tuple[DType, ...],
    max_examples: int,
    shrink: bool,
) -> CheckReport:
    started = time.perf_counter()
    examples = 0
    max_abs = 0.0
    for dtype in chosen:
        search = _search(runner, dtype, max_examples, started, contract=False, shrink=shrink)
        examples += search.examples
        max_abs = max(max_abs, search.max_abs_error)
        if not search.minimal and search.contract_seen:
            first = search.first_failure
            search = _search(runner, dtype, max_examples, started, contract=True, shrink=shrink)
            search.first_failure = first
            examples += search.examples
        if not search.minimal:
            continue
        failures = []
        for counterexample in search.minimal:
            outcome = counterexample.outcome
            diagnosis = list(outcome.diagnosis)
            if outcome.kind in ("value", "shape"):
                minimal = (counterexample.case, counterexample.layout, outcome)
                formulas, observed, refuted = _diagnose(runner, dtype, minimal, search.failures)
                diagnosis = [d for d in diagnosis if d.bug not in refuted]
                named = {d.bug for d in diagnosis}
                diagnosis += [d for d in observed if d.bug not in named]
                if formulas:  # a formula that explains the shape says more than "wrong shape"
                    diagnosis = [d for d in diagnosis if d.bug != "wrong_shape"]
                diagnosis = formulas + diagnosis
                if any(d.bug == "updates_online" for d in diagnosis):
                    # the stronger finding: the target stayed put because the online side moved
                    diagnosis = [d for d in diagnosis if d.bug != "target_not_updated"]
            if search.flaky:
                diagnosis.append(
                    _contract("nondeterministic", "the minimal input passed on replay")
                )
            failures.append(
                Failure(
                    outcome.kind,
                    outcome.problem or "",
                    counterexample.case,
                    counterexample.layout,
                    outcome.expected,
                    outcome.got,
                    tuple(diagnosis),
                )
            )
        raise EquationMismatch(
            equation=equation,
            backend=backend,
            dtype=dtype,
            failures=failures,
            examples=examples,
            seconds_to_counterexample=search.first_failure or math.nan,
            seconds=time.perf_counter() - started,
            flaky=search.flaky,
            also_broke=search.contract_problem,
        )
    return CheckReport(
        equation=equation.name,
        backend=backend,
        dtypes=chosen,
        examples=examples,
        max_abs_error=max_abs,
        seconds=time.perf_counter() - started,
        checks=_checks_done(equation, backend),
    )
