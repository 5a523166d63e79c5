"""The Hypothesis driver of the kit and of ``rlverify verify``: draw inputs, examine each, and shrink
every distinct kind of failure to its own minimal input.

:func:`drive` runs one search. The caller's ``examine`` looks at one drawn input and says whether it
fails and how (a *kind*: ``"value"``, ``"shape"``, ``"contract"`` or ``"crash"``). Each kind is raised
as its own exception class, so Hypothesis keeps the kinds apart (``report_multiple_bugs``): a function
wrong in shape at B = 1 and in value at B ≥ 3 comes back with two minimal inputs, one of each kind.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Flaky

from rlverify.testing._core import (
    Counterexample,
    counterexamples,
    kind_classes,
    search_settings,
    without_local_constants,
)

__all__ = ["KINDS", "Counterexample", "Search", "drive", "samples"]

T = TypeVar("T")

KINDS = ("value", "shape", "contract", "crash")
"""The kinds of failure, in the order a report lists them."""


_BY_KIND = kind_classes(KINDS)


def _settings(max_examples: int, phases: Sequence[Phase], derandomize: bool) -> settings:
    # Hypothesis seeds a derandomised search from the test function's source, decorators included:
    # the decorator lines below keep this spelling so that every search draws what it drew before.
    return search_settings(max_examples, phases, derandomize=derandomize)


@dataclass
class Search(Generic[T]):
    """What one search found."""

    examples: int = 0
    """Inputs examined, shrinking included."""
    first_failure: float | None = None
    """Seconds from the start to the first failing input."""
    failing: list[tuple[T, Any]] = field(default_factory=list)
    """Every failing input with what ``examine`` said of it, in order."""
    minimal: list[Counterexample] = field(default_factory=list)
    """The shrunk counterexample of each kind that occurred, in :data:`KINDS` order."""
    flaky: bool = False
    """A failure did not reproduce when Hypothesis replayed it."""


def drive(
    strategy: st.SearchStrategy[T],
    examine: Callable[[T], tuple[str, Any] | None],
    *,
    max_examples: int,
    shrink: bool = True,
    derandomize: bool = True,
    started: float | None = None,
) -> Search[T]:
    """Examine up to ``max_examples`` inputs drawn from ``strategy``.

    ``examine`` returns ``None`` for an input that passes, or ``(kind, detail)`` for one that fails.
    With ``shrink``, each kind that occurs is shrunk to a minimal input (Hypothesis keeps searching a
    little after the first failure, for other kinds); without it, the search stops at the first
    failure. An exception that ``examine`` raises is not a failure of the checked code: it propagates.
    """
    search: Search[T] = Search()
    clock = time.perf_counter() if started is None else started
    phases = [Phase.explicit, Phase.generate, *([Phase.shrink] if shrink else [])]

    @_settings(max_examples, phases, derandomize)
    @given(strategy)
    def test(drawn: T) -> None:
        verdict = examine(drawn)
        search.examples += 1
        if verdict is None:
            return
        kind, detail = verdict
        if search.first_failure is None:
            search.first_failure = time.perf_counter() - clock
        search.failing.append((drawn, detail))
        raise _BY_KIND[kind](drawn, detail)

    try:
        with without_local_constants():
            test()
    except Exception as error:
        found = counterexamples(error)
        if isinstance(error, Flaky):
            search.flaky = True
            if not found and search.failing:
                drawn, detail = search.failing[-1]
                found = [_BY_KIND[_kind_of(detail)](drawn, detail)]
        elif not found:
            raise
        search.minimal = sorted(found, key=lambda c: KINDS.index(c.kind))
    return search


def _kind_of(detail: Any) -> str:
    kind = getattr(detail, "kind", "value")
    return kind if kind in _BY_KIND else "value"


def samples(strategy: st.SearchStrategy[T], count: int) -> list[T]:
    """``count`` inputs drawn from ``strategy``, the same ones on every call (derandomised)."""
    drawn: list[T] = []

    @_settings(count, [Phase.generate], True)
    @given(strategy)
    def collect(sample: T) -> None:
        drawn.append(sample)

    with without_local_constants():
        collect()
    return drawn
