"""How close an implementation must come to the expected outputs, and the scales the bounds use."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rlverify.registry.cases import Case, MLPParams

__all__ = [
    "BinomialTolerance",
    "Comparison",
    "DType",
    "Outputs",
    "Tolerance",
    "UlpTolerance",
    "network_scale",
    "scale_of",
    "sum_scale",
]

DType = Literal["float32", "float64"]
"""The floating dtype a torch implementation is run in (the reference always works in float64)."""
Outputs = list[NDArray[np.float64]]
"""An implementation's results, normalised: a list of float64 arrays (one per returned value or
updated tensor)."""

_EPS: dict[str, float] = {
    "float32": float(np.finfo(np.float32).eps),
    "float64": float(np.finfo(np.float64).eps),
}


@dataclass(frozen=True)
class UlpTolerance:
    """``|got − expected| ≤ ulps · eps(dtype) · scale(case)``, elementwise.

    The bound is absolute, scaled by the magnitude of the inputs: a TD error can cancel to nearly zero,
    where any relative tolerance would fail on rounding alone.
    """

    ulps: float
    scale: Callable[[Case], float]
    why: str
    """The reason for the bound, from the formula's arithmetic."""

    def bound(self, case: Case, dtype: DType, expected: Outputs) -> list[NDArray[np.float64]]:
        atol = self.ulps * _EPS[dtype] * self.scale(case)
        return [np.full(np.shape(e), atol) for e in expected]

    def describe(self) -> str:
        return f"{self.ulps:g} · eps(dtype) · scale" if self.ulps else "exact"


@dataclass(frozen=True)
class BinomialTolerance:
    """For a sampler: each empirical frequency over ``draws`` samples lies within ``z`` standard errors
    of its exact probability, ``|f − p| ≤ z·sqrt(p(1 − p)/draws) + 1/draws``."""

    draws: int
    z: float
    why: str
    """The reason for the bound."""

    def bound(
        self,
        case: Case,  # noqa: ARG002 (every tolerance takes the same arguments)
        dtype: DType,  # noqa: ARG002
        expected: Outputs,
    ) -> list[NDArray[np.float64]]:
        # A hypothesis may predict a "probability" outside [0, 1] (a doubled or negated one): the
        # variance term is taken at the nearest probability, so no frequency fits it by accident.
        bounds = []
        for p in expected:
            q = np.clip(p, 0.0, 1.0)
            bounds.append(self.z * np.sqrt(q * (1.0 - q) / self.draws) + 1.0 / self.draws)
        return bounds

    def describe(self) -> str:
        return f"{self.z:g} standard errors over {self.draws} draws"


Tolerance = UlpTolerance | BinomialTolerance
"""How close an implementation must come to the expected outputs: in ulps for a formula, in standard
errors for a sampler."""


@dataclass(frozen=True)
class Comparison:
    """How far one implementation's outputs are from the expected ones on one case."""

    max_abs_error: float
    max_rel_error: float
    within_tolerance: bool
    worst_excess: float
    """The largest ``|error| − bound``: positive when the tolerance is broken."""


def scale_of(values: Sequence[Any]) -> float:
    """The largest magnitude among the given arrays and numbers, at least 1."""
    largest = 1.0
    for value in values:
        array = np.asarray(value, dtype=np.float64)
        if array.size:
            largest = max(largest, float(np.max(np.abs(array))))
    return largest


def sum_scale(*names: str) -> Callable[[Case], float]:
    """``Σ scale_of(case[name])``: what a sum or difference of those arguments can reach."""
    return lambda case: sum(scale_of([case[name]]) for name in names)


def network_scale(*names: str) -> Callable[[Case], float]:
    """The product of the magnitudes of the named arguments: an MLP's amplification bound
    (:meth:`~rlverify.registry.cases.MLPParams.magnitude`), an array's largest entry."""

    def scale(case: Case) -> float:
        bound = 1.0
        for name in names:
            value = case[name]
            if isinstance(value, MLPParams):
                bound *= value.magnitude()
            elif isinstance(value, (list, tuple)) and value and isinstance(value[0], MLPParams):
                bound *= max(params.magnitude() for params in value)
            else:
                bound *= scale_of([value])
        return bound

    return scale
