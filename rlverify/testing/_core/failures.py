"""A failure as both kits raise it inside Hypothesis, a known bug that explains one, and how
closely a bug hypothesis must reproduce what was seen to explain it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["HYPOTHESIS_SLACK", "Counterexample", "Diagnosis", "counterexamples", "kind_classes"]

HYPOTHESIS_SLACK = 64.0
"""A bug hypothesis (an equation's or a step's) is compared with what the implementation did at this
many times the rounding tolerance: naming a bug needs no ulp precision, and a buggy formula rounds
differently from the reference (a sum rounds B times more than a mean)."""


@dataclass(frozen=True)
class Diagnosis:
    """A known bug that explains a failure."""

    bug: str
    """Identifier, as in :data:`rlverify.registry.CONTRACT_BUGS` and an equation's bugs."""
    title: str
    fix: str
    evidence: str


class Counterexample(AssertionError):
    """A failing input, raised inside the Hypothesis test; one subclass per kind of failure, so that
    Hypothesis shrinks each kind on its own."""

    kind = "value"

    def __init__(self, drawn: Any, detail: Any) -> None:
        super().__init__(f"{self.kind} failure")
        self.drawn = drawn
        self.detail = detail


def kind_classes(kinds: Sequence[str]) -> dict[str, type[Counterexample]]:
    """One :class:`Counterexample` subclass per kind: Hypothesis tells failures apart by their
    exception's class and line, and keeps a minimal input of each."""
    return {
        kind: type(f"{kind.title()}Counterexample", (Counterexample,), {"kind": kind})
        for kind in kinds
    }


def counterexamples(error: BaseException) -> list[Counterexample]:
    """The counterexamples a search raised: one, or one per distinct failure in a group."""
    if isinstance(error, Counterexample):
        return [error]
    found: list[Counterexample] = []
    for inner in getattr(error, "exceptions", ()):
        found += counterexamples(inner)
    return found
