"""The registry of equations, as it was first named: :data:`EQUATIONS` and :func:`get_equation`.

The registry itself is :mod:`rlverify.registry` (the record types, the input strategies, the bug
hypotheses and the records); this module re-exports what it used to define, so code written against
``rlverify.equations`` keeps working.
"""

from __future__ import annotations

from rlverify.registry import (
    EQUATIONS,
    Backend,
    BinomialTolerance,
    Comparison,
    Contract,
    DType,
    Equation,
    GradientCheck,
    Outputs,
    Symbol,
    Tolerance,
    UlpTolerance,
    as_outputs,
    equation_names,
    get_equation,
)

__all__ = [
    "EQUATIONS",
    "Backend",
    "BinomialTolerance",
    "Comparison",
    "Contract",
    "DType",
    "Equation",
    "GradientCheck",
    "Outputs",
    "Symbol",
    "Tolerance",
    "UlpTolerance",
    "as_outputs",
    "equation_names",
    "get_equation",
]
