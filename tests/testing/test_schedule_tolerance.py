"""The linear schedule's tolerance follows its conditioning (the registry record's reason).

A correct schedule may be written many ways: ε₀ + f·(ε_end − ε₀) (the reference), with
Stable-Baselines3's ``1 − (1 − step/total)``, as the weighted mean (1 − f)·ε₀ + f·ε_end, from the end
ε_end + (1 − f)(ε₀ − ε_end). Each rounds a few times, every intermediate at most 2·max(|ε₀|, |ε_end|):
the record bounds each form at 5.5 ulps of M = max(|ε₀|, |ε_end|) from the exact value and any two
within 9. These tests hold the bound against exact rational arithmetic, pass the rearranged forms at
3,000 examples, and still fail (and name) a schedule one step off.
"""

from __future__ import annotations

from collections.abc import Callable
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rlverify.reference import linear_schedule
from rlverify.registry import get_equation
from rlverify.registry.equations.exploration import SCHEDULE_ULPS
from rlverify.testing import EquationMismatch, check_equation

Schedule = Callable[[float, float, int, int], float]
EPS = float(np.finfo(np.float64).eps)


def sb3_style(start: float, end: float, duration: int, step: int) -> float:
    """Stable-Baselines3's get_linear_fn: the fraction as 1 − progress_remaining."""
    progress_remaining = 1.0 - step / duration
    if 1.0 - progress_remaining > 1.0:
        return end
    return start + (1.0 - progress_remaining) * (end - start)


def weighted_mean(start: float, end: float, duration: int, step: int) -> float:
    fraction = min(step / duration, 1.0)
    return (1.0 - fraction) * start + fraction * end


def from_the_end(start: float, end: float, duration: int, step: int) -> float:
    remaining = max(0.0, 1.0 - step / duration)
    return end + (start - end) * remaining


def one_step_ahead(start: float, end: float, duration: int, step: int) -> float:
    return start + (end - start) * min((step + 1) / duration, 1.0)


FORMS: dict[str, Schedule] = {
    "reference": linear_schedule,
    "sb3_style": sb3_style,
    "weighted_mean": weighted_mean,
    "from_the_end": from_the_end,
}

ends = st.floats(-10.0, 10.0, width=32, allow_subnormal=False)


@pytest.mark.parametrize("form", list(FORMS))
@settings(max_examples=400, deadline=None)
@given(start=ends, end=ends, duration=st.integers(1, 10_000), step=st.integers(0, 20_000))
def test_every_form_is_within_five_and_a_half_ulps_of_the_exact_ramp(
    form: str, start: float, end: float, duration: int, step: int
) -> None:
    """Against the exact value (rational arithmetic), each form's error is at most 5.5 ulps of
    max(|ε₀|, |ε_end|): at most 5.5 roundings of values no larger than 2M, each carried forward
    by a factor of at most 1. So two correct forms differ by at most 5.5 + 3.5 = 9 ulps of M."""
    exact = Fraction(start) + min(Fraction(step, duration), Fraction(1)) * (
        Fraction(end) - Fraction(start)
    )
    got = FORMS[form](start, end, duration, step)
    M = max(abs(start), abs(end))
    assert abs(Fraction(got) - exact) <= Fraction(5.5) * Fraction(EPS) * Fraction(M)


def test_the_record_bounds_two_forms_by_both_errors_relative_to_the_ends() -> None:
    """The tolerance is 9 ulps (5.5 + 3.5) of max(|ε₀|, |ε_end|), with no floor at 1: ends near zero
    are judged at their own scale."""
    record = get_equation("linear_schedule")
    assert SCHEDULE_ULPS >= 5.5 + 3.5
    (bound,) = record.tolerance.bound(
        {"start": 1e-3, "end": -2e-3, "duration": 10, "step": 3}, "float64", [np.zeros(())]
    )
    assert float(bound) == pytest.approx(SCHEDULE_ULPS * EPS * 2e-3, rel=1e-9, abs=0.0)
    assert "max(|ε₀|, |ε_end|)" in record.tolerance.why


@pytest.mark.slow
@pytest.mark.parametrize("form", ["sb3_style", "weighted_mean", "from_the_end"])
def test_rearranged_forms_pass_at_3000_examples(form: str) -> None:
    """No false alarm on the correct forms, at the example count the issue measured."""
    report = check_equation("linear_schedule", FORMS[form], max_examples=3000)
    assert report.examples >= 3000


def test_a_schedule_one_step_ahead_still_fails_and_is_named() -> None:
    """The counter read after its increment: ε at step + 1, |ε_end − ε₀|/T off on the ramp,
    far above 9 ulps of the ends."""
    with pytest.raises(EquationMismatch) as caught:
        check_equation("linear_schedule", one_step_ahead, max_examples=3000)
    assert caught.value.bugs == ("off_by_one_step",)
