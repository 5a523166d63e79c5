"""One run of an implementation on one case, checked against the contract.

A run is four steps, one method each: call the implementation on the case's arguments
(:meth:`Runner.run`), read its result (:meth:`Runner._read`), compare the values with the reference
(:meth:`Runner._judge_values`) and, where they agree, check the rest of the contract
(:meth:`Runner._judge_contract`). The rules themselves are in
:mod:`rlverify.testing.equation.contract`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlverify.registry import Backend, DType, Equation, Outputs
from rlverify.registry.cases import Case
from rlverify.testing import _generators as generators
from rlverify.testing._core import Diagnosis, WriteWatch, warned
from rlverify.testing._remote import RemoteFunction
from rlverify.testing.conventions import Conventions
from rlverify.testing.equation.contract import (
    HAZARD_REASON,
    Hazards,
    contract_diagnosis,
    crash_diagnosis,
    critic_arguments,
    critic_probe,
    gradient_problem,
    shape_diagnosis,
    within,
)
from rlverify.testing.equation.recording import RecordingNumpyCritic, changed, is_tensor, state_of
from rlverify.testing.equation.results import Layout

__all__ = ["Outcome", "Runner"]


@dataclass
class Outcome:
    """One run of the implementation on one case."""

    expected: Outputs
    got: Outputs | None = None
    problem: str | None = None
    """Why the case fails; None when it passes."""
    diagnosis: list[Diagnosis] = field(default_factory=list)
    """Contract bugs seen on this case."""
    kind: str = "value"
    abs_error: float = 0.0
    warnings: list[Diagnosis] = field(default_factory=list)
    """Hazards seen on this case that are harmless in context (``hazards="warn"``)."""


@dataclass
class _Call:
    """What a call saw: its arguments (by name, as the kit built them), their numbers before it,
    the in-place argument's tensors, the write watch, the warnings and the result."""

    args: list[Any]
    kwargs: dict[str, Any]
    named: dict[str, Any]
    before: dict[str, list[NDArray[np.float64]]]
    originals: list[Any] | None
    writes: WriteWatch | None
    caught: list[warnings.WarningMessage] = field(default_factory=list)
    result: Any = None
    generators: list[str] = field(default_factory=list)
    """The global generators the call drew from (watched where the contract hands it an rng)."""


def _arrays(value: Any) -> list[NDArray[Any]]:
    """The NumPy arrays in ``value``, an array or a (nested) list or tuple of them."""
    if isinstance(value, np.ndarray):
        return [value]
    if isinstance(value, (list, tuple)):
        return [array for item in value for array in _arrays(item)]
    return []


def aliased_inputs(result: Any, named: dict[str, Any]) -> list[str]:
    """The arguments (by name) whose arrays share memory with an array of ``result``."""
    returned = _arrays(result)
    return [
        name
        for name, value in named.items()
        if any(np.shares_memory(r, a) for r in returned for a in _arrays(value))
    ]


class Runner:
    """Runs an implementation on cases and checks each run against the contract."""

    def __init__(
        self,
        equation: Equation,
        implementation: Callable[..., Any],
        backend: Backend,
        hazards: Hazards = "fail",
        conventions: Conventions | None = None,
    ) -> None:
        self.hazards: Hazards = hazards
        self.conventions = conventions or Conventions()
        """The layout the implementation takes its arguments in (rlverify's by default)."""
        self.equation = equation
        self.implementation = implementation
        self.backend: Backend = backend

    # building the arguments

    def arguments(
        self, case: Case, layout: Layout | None, dtype: DType
    ) -> tuple[list[Any], dict[str, Any]]:
        args, kwargs = self.equation.arguments(case, self.backend, dtype)
        one = self._wrap_critic_torch if self.backend == "torch" else self._wrap_critic_numpy

        def wrap(value: Any) -> Any:
            if isinstance(value, list):  # a sequence of critics: each meets the layout
                return [one(item, layout) for item in value]
            return one(value, layout)

        for name in critic_arguments(self.equation):
            if name in kwargs:
                kwargs[name] = wrap(kwargs[name])
            else:
                where = self.equation.positional.index(name)
                args[where] = wrap(args[where])
        return args, kwargs

    @staticmethod
    def _wrap_critic_torch(critic: Any, layout: Layout | None) -> Any:
        from rlverify.registry.torch_networks import RecordingCritic

        return RecordingCritic(critic, squeeze=layout == "[B]")

    @staticmethod
    def _wrap_critic_numpy(critic: Any, layout: Layout | None) -> Any:
        return RecordingNumpyCritic(critic, column=layout == "[B, 1]")

    def _given(self, named: dict[str, Any]) -> tuple[list[Any], dict[str, Any]]:
        """The arguments as the implementation receives them, in :attr:`conventions`' layout."""
        given = self.conventions.arguments(self.equation, named)
        return (
            [given[name] for name in self.equation.positional],
            {name: given[name] for name in self.equation.keyword},
        )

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
            if is_tensor(value) and value.is_floating_point():
                value.requires_grad_(True)

    # one run

    def run(self, case: Case, layout: Layout | None, dtype: DType) -> Outcome:
        equation = self.equation
        outcome = Outcome(equation.expected(case))
        args, kwargs = self.arguments(case, layout, dtype)
        named = dict(zip(equation.positional, args, strict=True)) | kwargs
        if self.backend == "torch":
            self._require_grad(named)
        in_place = equation.in_place
        originals = list(named[in_place]) if in_place is not None else None
        call = _Call(
            args,
            kwargs,
            named,
            before={name: state_of(value) for name, value in named.items()},
            originals=originals,
            # Writes are watched in a target update's target only: clipping may rightly leave a
            # gradient as it was.
            writes=(
                WriteWatch.on(originals)
                if self.backend == "torch" and in_place == "target"
                else None
            ),
        )
        given_args, given_kwargs = self._given(named)
        watched = generators.states() if "rng" in named else None
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                if call.writes is None:
                    result = self.implementation(*given_args, **given_kwargs)
                else:
                    with call.writes:
                        result = self.implementation(*given_args, **given_kwargs)
            if watched is not None:
                call.generators = [generators.NAMES[name] for name in generators.moved(watched)]
            call.result = self.conventions.result(equation, result)
        except Exception as error:
            outcome.kind = "crash"
            outcome.problem = f"it raised {type(error).__name__}: {error}{warned(caught)}"
            outcome.diagnosis.append(crash_diagnosis(error, outcome.problem))
            return outcome
        call.caught = caught
        if not self._read(case, call, outcome):
            return outcome
        if not self._judge_values(case, layout, dtype, call, outcome):
            return outcome
        self._judge_contract(case, dtype, call, outcome)
        return outcome

    def _written_in_place(self, call: _Call) -> bool:
        return self.equation.in_place is not None and (
            self.backend == "torch" or call.result is None
        )

    def _read(self, case: Case, call: _Call, outcome: Outcome) -> bool:
        """Read the outputs into ``outcome.got``; ``False`` (with the problem) where the result is
        missing, unreadable or of the wrong shape."""
        equation = self.equation
        if self._written_in_place(call):
            where = equation.positional.index(equation.in_place or "")
            call_args = list(call.args)
            call_args[where] = call.originals
            result_for_outputs = None
        else:
            call_args, result_for_outputs = list(call.args), call.result
            if call.result is None:
                outcome.kind = "shape"
                outcome.problem = "it returned None"
                outcome.diagnosis.append(contract_diagnosis("returns_nothing", outcome.problem))
                return False
        try:
            got = equation.outputs(case, result_for_outputs, call_args, call.kwargs)
        except Exception as error:
            outcome.kind = "shape"
            outcome.problem = f"its result could not be read: {error}"
            outcome.diagnosis.append(contract_diagnosis("wrong_shape", outcome.problem))
            return False
        outcome.got = got
        shape_problem = shape_diagnosis(outcome.expected, got)
        if shape_problem is not None:
            outcome.kind = "shape"
            outcome.problem = shape_problem.evidence + warned(call.caught)
            outcome.diagnosis.append(shape_problem)
            return False
        return True

    def _modified(self, call: _Call) -> list[str]:
        """The arguments the call changed. The target of an update is its output (NumPy code may
        also update it in place): only the other arguments must be left alone."""
        return [
            name
            for name, value in call.named.items()
            if name != self.equation.in_place and changed(call.before[name], state_of(value))
        ]

    def _judge_values(
        self, case: Case, layout: Layout | None, dtype: DType, call: _Call, outcome: Outcome
    ) -> bool:
        """Compare the outputs with the reference's; ``False`` (with the problem and the contract
        bugs that explain it) where they disagree."""
        equation = self.equation
        expected, got = outcome.expected, outcome.got
        assert got is not None
        comparison = equation.compare(case, dtype, expected, got)
        over = ""
        if not comparison.within_tolerance and equation.repeated_calls is not None:
            # a sampler may draw one random number per call: judge it over calls instead
            repeated = self._over_calls(case, layout, dtype)
            if repeated is not None:
                got = outcome.got = repeated
                comparison = equation.compare(case, dtype, expected, got)
                over = f" over {equation.repeated_calls.calls} calls on the same rows"
        outcome.abs_error = comparison.max_abs_error
        if comparison.within_tolerance:
            return True
        modified = self._modified(call)
        outcome.problem = (
            f"max abs error {comparison.max_abs_error:.3g}{over} exceeds the tolerance "
            f"({equation.tolerance.describe()}) by {comparison.worst_excess:.3g}"
        ) + warned(call.caught)
        in_place = equation.in_place
        written = call.writes is not None and call.writes.seen
        if written and not modified and self._kept(case, dtype, got):
            # τθ′ + (1 − τ)θ′ rounds back to about θ′: written, but not moved
            outcome.diagnosis.append(
                contract_diagnosis(
                    "target_mixed_with_itself",
                    "the target tensors were written in place, but keep their old values "
                    "(to rounding)",
                )
            )
        elif (
            self._written_in_place(call)
            and in_place is not None
            and not changed(call.before[in_place], state_of(call.originals))
        ):
            bug = "updates_online" if modified else "target_not_updated"
            evidence = "after the call the target tensors hold their old values"
            if modified:
                evidence += f"; {', '.join(modified)} changed"
            outcome.diagnosis.append(contract_diagnosis(bug, evidence))
        outcome.diagnosis += critic_probe(equation, case, call.named)
        return False

    def _judge_contract(self, case: Case, dtype: DType, call: _Call, outcome: Outcome) -> None:
        """With the values right: the inputs left alone, and on torch the gradients."""
        outcome.kind = "contract"
        modified = self._modified(call)
        if modified:
            bug = "updates_online" if self.equation.in_place is not None else "modifies_input"
            outcome.problem = f"it modified {', '.join(modified)} in place"
            outcome.diagnosis.append(contract_diagnosis(bug, outcome.problem))
            return
        if call.generators:
            outcome.problem = (
                f"it drew from {' and '.join(call.generators)} global generator, not only from "
                f"the rng it was given"
            )
            outcome.diagnosis.append(
                contract_diagnosis("draws_from_global_generator", outcome.problem)
            )
            return
        if self.backend == "numpy":
            # An update may write into its target and return it; any other input it returns
            # is the same memory as the result (a target that is the online network).
            aliased = [
                name
                for name in aliased_inputs(call.result, call.named)
                if name != self.equation.in_place
            ]
            if aliased:
                outcome.problem = f"its result shares memory with {', '.join(aliased)}"
                outcome.diagnosis.append(
                    contract_diagnosis("result_aliases_input", outcome.problem)
                )
                return
        if self.backend == "torch":
            problem = gradient_problem(
                self.equation,
                case,
                dtype,
                call.named,
                call.result,
                lambda bug, evidence: self._hazard(bug, evidence, outcome.warnings),
            )
            if problem is not None:
                outcome.problem = problem.evidence
                outcome.diagnosis.append(problem)
        if outcome.problem is None:
            outcome.kind = "value"

    def _kept(self, case: Case, dtype: DType, got: Outputs) -> bool:
        """Whether ``got`` is the in-place argument's old value, to rounding."""
        old = [np.asarray(t, dtype=np.float64) for t in case[self.equation.in_place or ""]]
        return within(self.equation.tolerance, case, dtype, old, got, 4.0)

    def _hazard(self, bug: str, evidence: str, warned_of: list[Diagnosis]) -> Diagnosis | None:
        """A hazard as a failure, or (``hazards="warn"``) as a warning with the reason."""
        if self.hazards == "fail":
            return contract_diagnosis(bug, evidence)
        warned_of.append(contract_diagnosis(bug, f"{evidence}; {HAZARD_REASON}"))
        return None

    def _over_calls(self, case: Case, layout: Layout | None, dtype: DType) -> Outputs | None:
        """The outputs of :attr:`~rlverify.registry.Equation.repeated_calls` calls on the case's
        rows (one generator, advancing), or ``None`` where a call raises or returns what cannot
        be read: then the one call's verdict stands."""
        equation = self.equation
        repeated = equation.repeated_calls
        assert repeated is not None
        once = repeated.case(case)
        args, kwargs = self.arguments(once, layout, dtype)
        given_args, given_kwargs = self._given(
            dict(zip(equation.positional, args, strict=True)) | kwargs
        )
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the first call's warnings are reported already
                if isinstance(self.implementation, RemoteFunction):  # one exchange, not thousands
                    raw = self.implementation.repeat(repeated.calls, given_args, given_kwargs)
                    results = [self.conventions.result(equation, each) for each in raw]
                else:
                    results = [
                        self.conventions.result(
                            equation, self.implementation(*given_args, **given_kwargs)
                        )
                        for _ in range(repeated.calls)
                    ]
            return repeated.outputs(case, results)
        except Exception:
            return None
