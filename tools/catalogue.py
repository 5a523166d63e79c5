"""The catalogue run: the kit on every buggy implementation of tests/testing/catalogue.py, one line
a bug (caught or missed, diagnosed as expected or not, the time to the first counterexample), then
the detection rate and the median times.

``python -m tools.catalogue [EXAMPLES]`` (``nox -s catalogue``), from the repository root; 200
examples per dtype by default. Exit status 1 unless every bug is caught and named as expected.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

from tests.testing.catalogue import CATALOGUE, Bug


@dataclass(frozen=True)
class Detection:
    bug: Bug
    caught: bool
    bugs: tuple[str, ...]
    seconds_to_counterexample: float
    seconds: float


def detect(bug: Bug, max_examples: int) -> Detection:
    """Run the kit on one buggy implementation."""
    from rlverify.testing import EquationMismatch, check_equation

    started = time.perf_counter()
    try:
        check_equation(
            bug.equation,
            bug.implementation,
            backend=bug.backend,  # type: ignore[arg-type]
            max_examples=max_examples,
            hazards=bug.hazards,  # type: ignore[arg-type]
        )
    except EquationMismatch as mismatch:
        return Detection(
            bug, True, mismatch.bugs, mismatch.seconds_to_counterexample, mismatch.seconds
        )
    seconds = time.perf_counter() - started
    return Detection(bug, False, (), seconds, seconds)


def main(argv: Sequence[str]) -> int:
    max_examples = int(argv[0]) if argv else 200
    results = [detect(bug, max_examples) for bug in CATALOGUE]
    for r in results:
        verdict = "caught" if r.caught else "MISSED"
        right = "ok" if r.bugs == (r.bug.bug, *r.bug.also) else f"diagnosed {r.bugs}"
        print(
            f"{r.bug.id:60s} {verdict} {right:10s} first counterexample "
            f"{r.seconds_to_counterexample:6.3f} s, total {r.seconds:6.2f} s"
        )
    caught = [r for r in results if r.caught]
    named = [r for r in caught if r.bugs == (r.bug.bug, *r.bug.also)]
    print(
        f"\n{len(caught)}/{len(results)} caught, {len(named)}/{len(results)} diagnosed as "
        f"expected; median time to the first counterexample "
        f"{statistics.median(r.seconds_to_counterexample for r in caught):.3f} s "
        f"(max {max(r.seconds_to_counterexample for r in caught):.3f} s); "
        f"median total {statistics.median(r.seconds for r in results):.2f} s"
    )
    return 0 if len(named) == len(results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
