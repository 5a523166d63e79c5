"""What :func:`~rlverify.testing.check_update` reports: :class:`UpdateReport` when a step agrees
with the reference, :class:`UpdateMismatch` when it does not, and the :class:`StepDiagnosis` of a
known bug that explains it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

from rlverify.registry.steps.cases import StepCase
from rlverify.registry.steps.common import STEP_CONTRACT_BUGS
from rlverify.registry.steps.hypotheses import library_fix
from rlverify.testing._core import Diagnosis
from rlverify.testing.update.describe import format_case

__all__ = [
    "Deviation",
    "Kind",
    "Problem",
    "StepDiagnosis",
    "UpdateMismatch",
    "UpdateReport",
    "contract",
    "in_library",
]

Kind = Literal["signature", "crash", "structure", "value", "contract"]


StepDiagnosis = Diagnosis
"""A known bug that explains a failure of a step: the same type as the equation kit's."""


@dataclass(frozen=True)
class UpdateReport:
    """What :func:`check_update` checked when the step agreed with the reference."""

    algorithm: str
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
class Problem:
    """What differs first in one run, with the contract bugs that name it."""

    kind: Kind
    text: str
    call: int = 0
    details: list[str] = field(default_factory=list)
    named: list[StepDiagnosis] = field(default_factory=list)
    optimizer: str | None = None
    """The optimiser whose applied gradient differs, when that is the problem."""


@dataclass(frozen=True)
class Deviation:
    """A further deviation, found once the ones before it were absorbed in the model: what
    differed, the known bugs that explain it (none: not a known bug), and expected against got."""

    kind: Kind
    problem: str
    diagnosis: tuple[StepDiagnosis, ...]
    details: tuple[str, ...] = ()
    absorbed: tuple[str, ...] = ()
    """The bugs absorbed in the model when it was found."""


def in_library(diagnosis: Sequence[StepDiagnosis], library: str | None) -> list[StepDiagnosis]:
    """Each diagnosis with its fix in ``library``'s own terms, where its bug's record has one."""
    if library is None:
        return list(diagnosis)
    return [replace(d, fix=library_fix(d.bug, library) or d.fix) for d in diagnosis]


def contract(bug: str, evidence: str) -> StepDiagnosis:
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

    Once a bug is named, the check absorbs it in its model and looks again: :attr:`deviations`
    holds what it found then, in the order found, and :attr:`diagnosis` (hence :attr:`bugs`) the
    first problem's bugs followed by theirs.
    """

    def __init__(
        self,
        *,
        algorithm: str,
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
        deviations: Sequence[Deviation] = (),
    ) -> None:
        self.algorithm: str = algorithm
        self.kind: Kind = kind
        self.problem = problem
        self.case = case
        self.details = tuple(details)
        self.deviations = tuple(deviations)
        self.diagnosis = (*diagnosis, *(d for dev in self.deviations for d in dev.diagnosis))
        self._first = tuple(diagnosis)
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
            lines += ["", "Minimal failing case:", *format_case(self.case)]
        if self.details:
            lines += ["", "Expected against got:", *self.details]
        lines.append("")
        lines += _diagnosis_lines(self._first, "what the step did")
        for index, deviation in enumerate(self.deviations):
            absorbed = ", ".join(f"[{b}]" for b in deviation.absorbed)
            lines += [
                "",
                f"Deviation {index + 2}, found with {absorbed} absorbed in the model: "
                f"{deviation.problem}",
            ]
            if deviation.details:
                lines += ["Expected against got:", *deviation.details]
            lines += _diagnosis_lines(deviation.diagnosis, "this deviation")
        if self.note:
            lines += ["", f"Note: {self.note}"]
        if self.flaky:
            lines += [
                "",
                "Note: the failure did not reproduce on a second run; is the step random?",
            ]
        return "\n".join(lines)


def _diagnosis_lines(diagnosis: Sequence[StepDiagnosis], what: str) -> list[str]:
    bugs = dict.fromkeys(d.bug for d in diagnosis)
    if not diagnosis:
        return [f"Diagnosis: no known step bug explains {what}."]
    lines = ["Diagnosis:" if len(bugs) == 1 else f"Diagnosis ({len(bugs)} fit):"]
    for d in diagnosis:
        lines += [f"  [{d.bug}] {d.title}", f"    evidence: {d.evidence}", f"    fix: {d.fix}"]
    return lines
