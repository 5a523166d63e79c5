"""The registry: one record per equation, the layer between the implementations and everything
that is driven by them.

:mod:`rlverify.reference` and :mod:`rlverify.torch` lie below it and know nothing of it; the
conformance kit (:mod:`rlverify.testing`), ``rlverify verify``, the docs and the benchmarks lie above
and read it. A record (:class:`Equation`) holds an equation's formula, symbols and citation, the
Hypothesis strategy of its inputs, the tolerance of its cross-check with the reason, the torch
contract beyond values, the bugs the kit can name, and the inputs to time it on. Adding an equation is
a reference function, a torch function, one record and a test module; the rest is derived from
:data:`EQUATIONS`.

- ``rlverify.registry.record``: the record types;
- ``rlverify.registry.tolerance``: tolerances and their scales;
- ``rlverify.registry.cases``: cases and their conversion to each backend's arguments;
- ``rlverify.registry.strategies``: the Hypothesis building blocks of the input strategies;
- ``rlverify.registry.bugs``: bug hypotheses and the contract bugs;
- ``rlverify.registry.equations``: the records, by topic.

Nothing here imports torch at import time, nor anything of rlverify above the implementations.
"""

from __future__ import annotations

from rlverify.registry.bugs import CONTRACT_BUGS, BugHypothesis, ContractBug
from rlverify.registry.cases import Case, MLPParams, as_outputs
from rlverify.registry.equations import EQUATIONS
from rlverify.registry.record import (
    Backend,
    Benchmark,
    Contract,
    Equation,
    GradientCheck,
    RepeatedCalls,
    Symbol,
)
from rlverify.registry.tolerance import (
    BinomialTolerance,
    Comparison,
    DType,
    Outputs,
    Tolerance,
    UlpTolerance,
)

__all__ = [
    "CONTRACT_BUGS",
    "EQUATIONS",
    "Backend",
    "Benchmark",
    "BinomialTolerance",
    "BugHypothesis",
    "Case",
    "Comparison",
    "Contract",
    "ContractBug",
    "DType",
    "Equation",
    "GradientCheck",
    "MLPParams",
    "Outputs",
    "RepeatedCalls",
    "Symbol",
    "Tolerance",
    "UlpTolerance",
    "as_outputs",
    "equation_names",
    "get_equation",
]

_BY_NAME = {equation.name: equation for equation in EQUATIONS}


def get_equation(name: str) -> Equation:
    """The record called ``name``; a clear error lists the known names otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        known = ", ".join(sorted(_BY_NAME))
        raise KeyError(f"no equation named {name!r}; known: {known}") from None


def equation_names() -> list[str]:
    """The names of every registered equation, in the order of :data:`EQUATIONS`."""
    return [equation.name for equation in EQUATIONS]
