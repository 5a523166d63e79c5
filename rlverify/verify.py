"""``rlverify verify``: the cross-check of every torch implementation against the NumPy reference.

For each equation and dtype, Hypothesis draws cases from the registry's strategy; the torch
implementation runs on them in that dtype and is compared with the expected outputs (the reference's,
in float64) under the equation's tolerance. On a failure Hypothesis shrinks the case to a minimal one.
The search is the conformance kit's driver (:mod:`rlverify.testing.equation.search`), so both shrink
and report failures the same way.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rlverify.errors import ConfigError
from rlverify.registry import (
    EQUATIONS,
    Backend,
    BinomialTolerance,
    Comparison,
    DType,
    Equation,
    get_equation,
)
from rlverify.registry.cases import Case
from rlverify.testing.equation.search import drive


@dataclass
class CrossCheckResult:
    """The outcome of one equation's cross-check in one dtype."""

    equation: str
    dtype: DType
    examples: int
    max_abs_error: float
    max_rel_error: float
    passed: bool
    seconds: float
    failure: str | None = None
    """What went wrong on the minimal failing case."""
    minimal_case: Case | None = None


def cross_check(
    equation: Equation,
    dtype: DType,
    *,
    max_examples: int = 100,
    implementation: Callable[..., Any] | None = None,
    backend: Backend = "torch",
    derandomize: bool = True,
) -> CrossCheckResult:
    """Run ``implementation`` (default: the torch one) against the expected outputs on
    ``max_examples`` Hypothesis cases and summarise the worst errors.

    The search is the conformance kit's (:func:`rlverify.testing.equation.search.drive`): on a
    mismatch or an exception, Hypothesis shrinks to a minimal case, which the result holds.
    """
    impl = implementation if implementation is not None else equation.implementation(backend)
    worst = {"abs": 0.0, "rel": 0.0}

    def examine(case: Case) -> tuple[str, str] | None:
        try:
            expected = equation.expected(case)
            got = equation.run(impl, case, backend, dtype)
            comparison: Comparison = equation.compare(case, dtype, expected, got)
        except Exception as error:  # the implementation crashed on a valid input
            return "crash", f"{type(error).__name__}: {error}"
        if comparison.within_tolerance:
            worst["abs"] = max(worst["abs"], comparison.max_abs_error)
            worst["rel"] = max(worst["rel"], comparison.max_rel_error)
            return None
        return "value", (
            f"max abs error {comparison.max_abs_error:.3g} exceeds the tolerance "
            f"({equation.tolerance.describe()}) by {comparison.worst_excess:.3g}; "
            f"expected {[e.tolist() for e in expected]}, got {[g.tolist() for g in got]}"
        )

    start = time.perf_counter()
    search = drive(equation.cases(), examine, max_examples=max_examples, derandomize=derandomize)
    seconds = time.perf_counter() - start
    first = search.minimal[0] if search.minimal else None
    return CrossCheckResult(
        equation=equation.name,
        dtype=dtype,
        examples=search.examples,
        max_abs_error=worst["abs"],
        max_rel_error=worst["rel"],
        passed=first is None,
        seconds=seconds,
        failure=None if first is None else str(first.detail),
        minimal_case=None if first is None else first.drawn,
    )


def _format_error(value: float) -> str:
    return "0" if value == 0 else f"{value:.1e}" if math.isfinite(value) else "inf"


def _is_sampler(name: str) -> bool:
    return isinstance(get_equation(name).tolerance, BinomialTolerance)


TOLERANCE_NOTE = (
    "\nA row passes when every absolute error is within its equation's bound: a few units of the"
    "\ndtype's rounding, scaled by the size of the inputs (each equation's docs page gives it)."
    "\nThe relative error is for reading only: next to an exact zero, a rounding-sized error is a"
    "\nlarge relative one, and passes. A sampler's row (—) is judged by its frequencies."
)
"""Printed under the table: why a relative error of 1 can pass."""


def format_table(results: Sequence[CrossCheckResult]) -> str:
    """The results as a fixed-width table."""
    header = ("equation", "dtype", "examples", "max abs err", "max rel err", "verdict")
    rows = [
        (
            r.equation,
            r.dtype,
            str(r.examples),
            _format_error(r.max_abs_error),
            # A sampler's frequencies have no meaningful relative error next to tiny probabilities.
            "—" if _is_sampler(r.equation) else _format_error(r.max_rel_error),
            "pass" if r.passed else "FAIL",
        )
        for r in results
    ]
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in [header, *rows]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def verify_command(names: Sequence[str], *, examples: int) -> int:
    """Cross-check the named equations (all by default), print the table, return the exit code."""
    try:
        selected = [get_equation(name) for name in names] if names else list(EQUATIONS)
    except KeyError as error:
        raise ConfigError(error.args[0]) from None
    import torch

    # Every case is a tiny tensor: one thread avoids the thread pool's hand-off latency.
    torch.set_num_threads(1)
    results = [
        cross_check(equation, dtype, max_examples=examples)
        for equation in selected
        for dtype in equation.dtypes
    ]
    print(format_table(results))
    print(TOLERANCE_NOTE)
    failed = [r for r in results if not r.passed]
    for r in failed:
        print(f"\n{r.equation} ({r.dtype}) failed: {r.failure}", file=sys.stderr)
        print(f"  minimal case: {r.minimal_case}", file=sys.stderr)
    total = sum(r.examples for r in results)
    verdict = "all agree" if not failed else f"{len(failed)} failed"
    print(f"\n{len(results)} cross-checks, {total} examples: {verdict}")
    return 1 if failed else 0
