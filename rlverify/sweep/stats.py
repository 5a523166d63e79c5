"""The statistics of a sweep's report, after Agarwal et al. (NeurIPS 2021).

"Deep Reinforcement Learning at the Edge of the Statistical Precipice" recommends, for a handful of
runs, the interquartile mean (IQM: the mean of the middle 50 % of scores) with a stratified
percentile-bootstrap confidence interval, rather than a mean or median of a few seeds. Here every
aggregate is over the runs of one (algorithm, environment), so the bootstrap resamples runs. Success
rates get the exact (Clopper-Pearson) binomial interval. All of it is scipy: rliable, the paper's
library, is archived and pins old dependencies.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

BOOTSTRAP_RESAMPLES = 2_000
"""Bootstrap resamples of every interval in a report (stated in the report itself)."""

BOOTSTRAP_SEED = 0
"""Seed of the bootstrap's generator: a report rebuilt from the same runs is the same report."""

CONFIDENCE = 0.95


def _iqm_axis(sample: npt.NDArray[np.float64], axis: int = -1) -> npt.NDArray[np.float64]:
    result: npt.NDArray[np.float64] = stats.trim_mean(sample, 0.25, axis=axis)
    return result


def _bootstrap_iqm(
    sample: npt.NDArray[np.float64], *, resamples: int, seed: int
) -> tuple[Any, Any]:
    """The percentile-bootstrap interval of the IQM over the first axis (runs)."""
    with warnings.catch_warnings():
        # Resamples that are all equal make scipy warn about a degenerate distribution (and a
        # point where every run scored the same, about a division); the percentile interval is
        # still the right one.
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.bootstrap(
            (sample,),
            _iqm_axis,
            axis=0,
            vectorized=True,
            confidence_level=CONFIDENCE,
            n_resamples=resamples,
            method="percentile",
            rng=np.random.default_rng(seed),
        )
    low, high = result.confidence_interval
    return low, high


def iqm(values: Sequence[float] | npt.NDArray[np.float64]) -> float:
    """Interquartile mean, ``scipy.stats.trim_mean(x, 0.25)``: the mean once the lowest and
    highest quarter of the values are cut (for n not divisible by 4, scipy cuts
    ``int(0.25 n)`` from each end)."""
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        raise ValueError("iqm needs at least one value, got none")
    return float(stats.trim_mean(array, 0.25))


def iqm_ci(
    values: Sequence[float] | npt.NDArray[np.float64],
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the IQM over the runs (``scipy.stats.bootstrap``).

    One run, or runs that all scored the same, have no spread to resample: the interval is that
    value at both ends.
    """
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        raise ValueError("iqm_ci needs at least one value, got none")
    if array.size == 1 or np.all(array == array[0]):
        return float(array[0]), float(array[0])
    low, high = _bootstrap_iqm(array, resamples=resamples, seed=seed)
    return float(low), float(high)


def iqm_band(
    curves: npt.NDArray[np.float64],
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """IQM over runs at each point of ``curves[run, point]``, with the bootstrap band (resampling
    whole runs, so the band is over learning curves, not over independent points)."""
    runs = np.asarray(curves, dtype=np.float64)
    if runs.ndim != 2 or runs.shape[0] == 0:
        raise ValueError(f"curves must be [runs, points] with runs >= 1, got shape {runs.shape}")
    centre = _iqm_axis(runs, axis=0)
    if runs.shape[0] == 1:
        return centre, centre.copy(), centre.copy()
    low, high = _bootstrap_iqm(runs, resamples=resamples, seed=seed)
    same = np.all(runs == runs[0], axis=0)
    return centre, np.where(same, centre, low), np.where(same, centre, high)


def success_ci(successes: int, trials: int) -> tuple[float, float]:
    """Clopper-Pearson 95 % interval of a success rate:
    ``scipy.stats.binomtest(k, n).proportion_ci(method="exact")``."""
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(
            f"need 0 <= successes <= trials and trials >= 1, got {successes} of {trials}"
        )
    interval = stats.binomtest(successes, trials).proportion_ci(
        confidence_level=CONFIDENCE, method="exact"
    )
    return float(interval.low), float(interval.high)


def finite_or_none(value: float) -> float | None:
    """JSON has no infinity: a median of times where most runs never got there is ``None``."""
    return value if math.isfinite(value) else None
