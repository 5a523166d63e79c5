"""Tests of the linear schedule ε_t = ε_0 + min(t/T, 1)(ε_end − ε_0)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify.registry import Case
from rlverify.testing.strategies import linear_schedule_cases
from tests.helpers import TORCH_DTYPES, assert_cross_check, needs_torch

NAME = "linear_schedule"
verifies = pytest.mark.verifies(NAME)

IMPLEMENTATIONS = [
    pytest.param("numpy", id="reference"),
    pytest.param("torch", id="torch", marks=needs_torch),
]


def _schedule(library: str):  # type: ignore[no-untyped-def]
    if library == "numpy":
        from rlverify.reference import linear_schedule
    else:
        from rlverify.torch import linear_schedule
    return linear_schedule


@verifies
@pytest.mark.parametrize("dtype", [TORCH_DTYPES[1]])
def test_torch_matches_reference(dtype: str) -> None:
    """The torch backend's schedule (plain Python floats) agrees with the reference."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("library", IMPLEMENTATIONS)
@given(case=linear_schedule_cases())
def test_starts_at_start_and_ends_at_end(library: str, case: Case) -> None:
    """ε_0 at t = 0, and ε_end for every t ≥ T: min(t/T, 1) is 0, then 1."""
    schedule = _schedule(library)
    assert schedule(case["start"], case["end"], case["duration"], 0) == case["start"]
    later = case["duration"] + case["step"]
    assert schedule(case["start"], case["end"], case["duration"], later) == case["end"]


@verifies
@pytest.mark.parametrize("library", IMPLEMENTATIONS)
@given(case=linear_schedule_cases(), more=st.integers(1, 100))
def test_moves_monotonically_from_start_to_end(library: str, case: Case, more: int) -> None:
    """Between the ends the value moves toward ε_end and never overshoots it.

    A linear interpolation with a non-decreasing fraction min(t/T, 1) ∈ [0, 1].
    """
    schedule = _schedule(library)
    start, end, T, t = case["start"], case["end"], case["duration"], case["step"]
    now, later = schedule(start, end, T, t), schedule(start, end, T, t + more)
    low, high = min(start, end), max(start, end)
    assert low <= now <= high and low <= later <= high
    if end <= start:
        assert later <= now
    else:
        assert later >= now


@verifies
@pytest.mark.parametrize("library", IMPLEMENTATIONS)
@given(case=linear_schedule_cases())
def test_decaying_schedule_is_the_clipped_line_of_the_dqn_paper(library: str, case: Case) -> None:
    """For ε_end ≤ ε_0 the value is max(ε_end, ε_0 + t(ε_end − ε_0)/T), the DESIGN's form."""
    start, end = max(case["start"], case["end"]), min(case["start"], case["end"])
    T, t = case["duration"], case["step"]
    value = _schedule(library)(start, end, T, t)
    assert value == pytest.approx(max(end, start + t * (end - start) / T), abs=1e-12)


@verifies
@pytest.mark.parametrize("library", IMPLEMENTATIONS)
def test_worked_example(library: str) -> None:
    """From 1.0 to 0.05 over 1000 steps: 0.525 half way, 0.05 at and after step 1000."""
    schedule = _schedule(library)
    assert schedule(1.0, 0.05, 1000, 500) == pytest.approx(0.525)
    assert schedule(1.0, 0.05, 1000, 1000) == 0.05
    assert schedule(1.0, 0.05, 1000, 10**9) == 0.05


@verifies
@pytest.mark.parametrize("library", IMPLEMENTATIONS)
@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        ((1.0, 0.1, 0, 5), r"duration must be >= 1, got 0"),
        ((1.0, 0.1, 10, -1), r"step must be >= 0, got -1"),
        ((1.0, 0.1, 10.5, 1), r"duration must be an integer, got 10.5"),
        ((float("nan"), 0.1, 10, 1), r"start must be finite, got nan"),
        ((1.0, float("inf"), 10, 1), r"end must be finite, got inf"),
    ],
)
def test_rejects_bad_arguments(
    library: str, args: tuple[float, float, int, int], pattern: str
) -> None:
    """A non-positive duration, a negative step, a fractional count or a non-finite end point is
    refused, naming the argument and its value."""
    with pytest.raises(ValueError, match=pattern):
        _schedule(library)(*args)


@verifies
@pytest.mark.parametrize("library", IMPLEMENTATIONS)
@pytest.mark.parametrize(("argument", "position"), [("start", 0), ("end", 1)])
def test_rejects_end_points_that_are_not_numbers(
    library: str, argument: str, position: int
) -> None:
    """A boolean or a string is not an end point: refused, naming the argument and the value."""
    for bad in (True, "1.0"):
        args: list[object] = [1.0, 0.1, 10, 1]
        args[position] = bad
        with pytest.raises(
            ValueError, match=rf"^{argument} must be a finite real number, got {bad!r}"
        ):
            _schedule(library)(*args)


@verifies
@pytest.mark.parametrize("library", IMPLEMENTATIONS)
@pytest.mark.parametrize(("start", "end"), [(1.0, 2.0**-70), (-1.0, -(2.0**-70))])
def test_rounding_never_carries_the_value_past_the_end(
    library: str, start: float, end: float
) -> None:
    """The value stays between ε_0 and ε_end even where rounding would carry the line past ε_end.

    In exact arithmetic ε_0 + (t/T)(ε_end − ε_0) lies between the end points for t < T. In floating
    point, at T = 2⁶⁰ and t = T − 1 the fraction t/T rounds to 1 and ε_end − ε_0 rounds to −ε_0,
    so the rounded line lands on 0, past ε_end = ±2⁻⁷⁰ (below a decaying schedule's end, above a
    rising one's): the value is clipped to ε_end."""
    T, t = 2**60, 2**60 - 1
    unclipped = start + (end - start) * (t / T)
    assert unclipped == 0.0 and not min(start, end) <= unclipped <= max(start, end)
    assert _schedule(library)(start, end, T, t) == end
