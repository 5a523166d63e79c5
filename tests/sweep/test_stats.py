"""The report's statistics against values worked out by hand."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from rlverify.sweep import stats


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    """Of 1..8 the quarter at each end (1, 2 and 7, 8) is cut: (3 + 4 + 5 + 6) / 4 = 4.5."""
    assert stats.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5


def test_iqm_of_ten_cuts_two_at_each_end() -> None:
    """int(0.25 * 10) = 2 values cut from each end: the outliers -1000 and 1000 leave no trace,
    (3 + 4 + 5 + 6 + 7 + 8) / 6 = 5.5."""
    assert stats.iqm([-1000, 2, 3, 4, 5, 6, 7, 8, 9, 1000]) == 5.5


def test_iqm_ci_holds_the_iqm_and_is_reproducible() -> None:
    scores = [93.1, 93.5, 92.8, 94.0, 88.1, 93.7, 93.3, 93.9, 88.2, 93.6]
    low, high = stats.iqm_ci(scores)
    assert low <= stats.iqm(scores) <= high
    assert low < high
    assert stats.iqm_ci(scores) == (low, high)  # fixed seed: the same report twice
    assert stats.iqm_ci(scores, seed=1) != (low, high)
    # Every resample's IQM lies between the sample's extremes.
    assert min(scores) <= low and high <= max(scores)


def test_iqm_ci_of_identical_scores_is_that_score() -> None:
    assert stats.iqm_ci([500.0] * 5) == (500.0, 500.0)
    assert stats.iqm_ci([42.0]) == (42.0, 42.0)


def test_iqm_ci_is_the_percentile_bootstrap_of_scipy() -> None:
    """Same generator seed, same resamples: the interval is the 2.5th and 97.5th percentiles of the
    resampled IQMs, which this recomputes by hand from scipy's own resampling scheme."""
    from scipy import stats as scipy_stats

    scores = np.array([1.0, 4.0, 2.0, 8.0, 5.0, 7.0])
    rng = np.random.default_rng(stats.BOOTSTRAP_SEED)
    picks = rng.integers(0, len(scores), size=(stats.BOOTSTRAP_RESAMPLES, len(scores)))
    iqms = scipy_stats.trim_mean(scores[picks], 0.25, axis=1)
    expected = np.percentile(iqms, [2.5, 97.5])
    np.testing.assert_allclose(stats.iqm_ci(scores), expected, rtol=1e-12)


def test_clopper_pearson_of_k_of_n() -> None:
    """0 of 10: the upper end solves (1 - p)^10 = 0.025, p = 1 - 0.025^(1/10); 10 of 10 mirrors it;
    7 of 10: the exact interval (0.3475, 0.9333) of the binomial tables."""
    upper = 1 - 0.025 ** (1 / 10)
    assert stats.success_ci(0, 10) == pytest.approx((0.0, upper), abs=1e-12)
    assert stats.success_ci(10, 10) == pytest.approx((1 - upper, 1.0), abs=1e-12)
    assert stats.success_ci(7, 10) == pytest.approx((0.3475471499, 0.9332604888), abs=1e-9)
    assert stats.success_ci(5, 5)[0] == pytest.approx(0.025 ** (1 / 5), abs=1e-12)


def _binomial_cdf(k: int, n: int, p: float) -> float:
    return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))


def _root(f: Callable[[float], float]) -> float:
    """The p in [0, 1] where the decreasing function f crosses zero, by bisection."""
    low, high = 0.0, 1.0
    for _ in range(100):
        middle = (low + high) / 2
        low, high = (middle, high) if f(middle) > 0 else (low, middle)
    return low


@pytest.mark.parametrize(("k", "n"), [(1, 4), (3, 5), (9, 10), (2, 20)])
def test_clopper_pearson_is_the_inverted_binomial_test(k: int, n: int) -> None:
    """By definition the lower end solves P(X >= k | p) = 0.025 and the upper end
    P(X <= k | p) = 0.025, X ~ Binomial(n, p): solved here by bisection on the sum itself."""
    lower = _root(lambda p: 0.025 - (1 - _binomial_cdf(k - 1, n, p)))
    upper = _root(lambda p: _binomial_cdf(k, n, p) - 0.025)
    assert stats.success_ci(k, n) == pytest.approx((lower, upper), abs=1e-9)


@pytest.mark.parametrize(("k", "n"), [(-1, 5), (6, 5), (0, 0)])
def test_success_ci_rejects_impossible_counts(k: int, n: int) -> None:
    with pytest.raises(ValueError, match=f"got {k} of {n}"):
        stats.success_ci(k, n)


def test_iqm_band_over_runs() -> None:
    """Per point, the IQM over runs; one run is its own band; where every run agrees the band
    has no width; elsewhere it holds the IQM."""
    curves = np.array([[1.0, 5.0, 0.0], [2.0, 5.0, 10.0], [3.0, 5.0, 20.0], [4.0, 5.0, 90.0]])
    centre, low, high = stats.iqm_band(curves)
    np.testing.assert_array_equal(centre, [2.5, 5.0, 15.0])
    assert (low[1], high[1]) == (5.0, 5.0)
    assert np.all(low <= centre) and np.all(centre <= high)
    one = stats.iqm_band(curves[:1])
    for part in one:
        np.testing.assert_array_equal(part, curves[0])
    with pytest.raises(ValueError, match="curves must be"):
        stats.iqm_band(np.zeros((0, 3)))
