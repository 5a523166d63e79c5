"""Helpers shared by the equation tests: run an equation on a case in any backend."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from rlverify.equations import DType, get_equation
from rlverify.testing.strategies import Case
from rlverify.verify import cross_check

needs_torch = pytest.mark.needs_torch

BACKENDS = [
    pytest.param(("numpy", "float64"), id="reference"),
    pytest.param(("torch", "float32"), id="torch-float32", marks=needs_torch),
    pytest.param(("torch", "float64"), id="torch-float64", marks=needs_torch),
]
"""Every implementation of an equation: the reference, and torch in both dtypes."""

TORCH_DTYPES = [
    pytest.param("float32", marks=needs_torch),
    pytest.param("float64", marks=needs_torch),
]

EPS = {"float32": float(np.finfo(np.float32).eps), "float64": float(np.finfo(np.float64).eps)}


def run(name: str, backend: tuple[str, str], case: Case) -> list[NDArray[np.float64]]:
    """The outputs of ``name``'s implementation in ``backend`` = (library, dtype) on ``case``."""
    equation = get_equation(name)
    library, dtype = backend
    impl = equation.reference if library == "numpy" else equation.torch
    return equation.run(impl, case, library, dtype)  # type: ignore[arg-type]


def assert_cross_check(name: str, dtype: DType) -> None:
    """The torch implementation agrees with the reference on the registry's strategy."""
    from hypothesis import settings

    profile = settings()  # the profile loaded by conftest
    result = cross_check(
        get_equation(name),
        dtype,
        max_examples=profile.max_examples,
        derandomize=profile.derandomize,
    )
    assert result.passed, f"{result.failure}\nminimal case: {result.minimal_case}"
    assert result.examples > 0


def close(a: Any, b: Any, dtype: str, scale: float = 1.0, ulps: float = 8.0) -> bool:
    """``a`` and ``b`` agree to ``ulps`` units of ``dtype``'s epsilon, scaled by ``scale``."""
    atol = ulps * EPS[dtype] * max(1.0, scale)
    return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=0.0, atol=atol))
