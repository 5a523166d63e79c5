"""The kit's results: what a check found, as the user reads it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from rlverify._formula_text import to_unicode
from rlverify.registry import Backend, DType, Equation, Outputs
from rlverify.registry.cases import Case
from rlverify.testing._core import Diagnosis
from rlverify.testing.conventions import Conventions
from rlverify.testing.equation.formatting import format_failure

__all__ = ["CheckReport", "Diagnosis", "EquationMismatch", "Failure", "Layout"]

Layout = Literal["[B, 1]", "[B]"]
"""The layout the critics of a failing input returned values in."""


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
    warnings: tuple[Diagnosis, ...] = ()
    """Contract hazards seen that are harmless in context (``hazards="warn"``), each with the
    reason in its evidence: worth a look, not a failure."""

    def __str__(self) -> str:
        text = (
            f"{self.equation} ({self.backend}, {', '.join(self.dtypes)}): agrees with the reference "
            f"on {self.examples} examples in {self.seconds:.2f} s, max abs error "
            f"{self.max_abs_error:.2g}.\nChecked: {'; '.join(self.checks)}."
        )
        for warning in self.warnings:
            text += f"\nWarning [{warning.bug}]: {warning.title} ({warning.evidence})."
        return text


@dataclass(frozen=True)
class Failure:
    """One way an implementation fails, on its own minimal input."""

    kind: str
    """``"value"``, ``"shape"``, ``"contract"``, ``"crash"``, or ``"signature"`` (checked before
    any value)."""
    problem: str
    case: Case
    layout: Layout | None
    expected: Outputs | None
    got: Outputs | None
    diagnosis: tuple[Diagnosis, ...]


class EquationMismatch(AssertionError):
    """An implementation disagrees with the reference.

    :attr:`failures` holds each distinct way it fails (wrong values, a wrong shape, a crash; or a
    broken contract), each with its own shrunk minimal input, expected and got, and the known bugs
    that explain it: code wrong in shape at B = 1 and in value at B ≥ 3 gets two. The first one is also :attr:`case`, :attr:`expected`, :attr:`got` and :attr:`problem`.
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
        suggested: Conventions | None = None,
    ) -> None:
        self.equation = equation
        self.suggested = suggested
        """A layout in which the failing inputs pass (``conventions=`` to pass), if one does."""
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
        if self.failures[0].kind == "signature":
            return (
                f"{eq.name}: the signature does not fit, so no value was compared: {self.problem}"
            )
        lines = [
            f"{eq.name} ({self.backend}, {self.dtype}) does not match the reference: {self.problem}",
            f"  {eq.title}: {to_unicode(eq.formula)}",
            f"  {self.examples} examples run (shrinking included); first counterexample after "
            f"{self.seconds_to_counterexample:.2f} s.",
        ]
        for index, failure in enumerate(self.failures):
            lines.append("")
            if len(self.failures) > 1:
                lines.append(f"Failure {index + 1} of {len(self.failures)}: {failure.problem}")
            lines += format_failure(eq, failure)
        if self.also_broke:
            lines += [
                "",
                f"Note: on other inputs the values were right but the contract was broken "
                f"({self.also_broke}); run the check again after fixing the values.",
            ]
        if self.suggested is not None:
            lines += [
                "",
                f"Note: every failing input above passes with conventions={self.suggested.code()} "
                f"({self.suggested.describe()}): if your code is written to that layout, pass "
                "that option to check_equation.",
            ]
        if self.flaky:
            lines += ["", "Note: the failure did not reproduce on a second run; is it random?"]
        return "\n".join(lines)
