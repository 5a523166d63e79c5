"""The conformance kit: check your own implementation of a handout equation against the reference.

- :func:`check_equation` drives an implementation with the registry's Hypothesis strategies, checks
  its values and its contract (shapes, gradients, in-place updates) and raises
  :class:`EquationMismatch`, with the minimal failing input and a diagnosis, when it disagrees.
- :mod:`rlverify.testing.strategies` holds the public Hypothesis strategies of the equations' inputs
  (transitions, Q-value batches, MLP parameter sets, ...), for properties of your own.
- :mod:`rlverify.testing.bugs` lists the known bugs the diagnosis can name.

The checker loads lazily: :mod:`rlverify.equations` imports :mod:`rlverify.testing.strategies`, and the
checker imports :mod:`rlverify.equations`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from rlverify.testing import strategies

if TYPE_CHECKING:
    from rlverify.testing.check import (
        CheckReport,
        Diagnosis,
        EquationMismatch,
        Failure,
        check_equation,
    )

_LAZY = {
    "CheckReport": "rlverify.testing.check",
    "Diagnosis": "rlverify.testing.check",
    "EquationMismatch": "rlverify.testing.check",
    "Failure": "rlverify.testing.check",
    "check_equation": "rlverify.testing.check",
}

__all__ = [
    "CheckReport",
    "Diagnosis",
    "EquationMismatch",
    "Failure",
    "check_equation",
    "strategies",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rlverify.testing' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
