"""How the equation kit writes inputs and outputs: one line per argument, arrays on one line
(:func:`array_text`, :func:`warned` and :func:`shape_list` are the shared core's)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rlverify.registry import Equation, Outputs
from rlverify.registry.cases import Case, MLPParams
from rlverify.testing._core import array_text, shape_list, warned

__all__ = [
    "array_text",
    "format_case",
    "format_failure",
    "format_outputs",
    "format_value",
    "shape_list",
    "warned",
]

if TYPE_CHECKING:
    from rlverify.testing.equation.results import Failure, Layout


def format_failure(equation: Equation, failure: Failure) -> list[str]:
    lines = ["Minimal failing input:"]
    lines += format_case(equation, failure.case, failure.layout)
    listed = equation.in_place is not None
    exact = False
    if failure.expected is not None and failure.got is not None:
        # a mismatch at rounding level prints alike at 6 digits: print every digit then
        exact = format_outputs(failure.expected, listed) == format_outputs(failure.got, listed)
    if failure.expected is not None:
        lines.append(f"expected: {format_outputs(failure.expected, listed, exact=exact)}")
    if failure.got is not None:
        lines.append(f"got:      {format_outputs(failure.got, listed, exact=exact)}")
    if exact:
        lines.append("(every digit printed: the two differ beyond the sixth)")
    bugs = dict.fromkeys(d.bug for d in failure.diagnosis)
    if not failure.diagnosis:
        lines.append("Diagnosis: no known bug of this equation explains these outputs.")
    else:
        lines.append("Diagnosis:" if len(bugs) == 1 else f"Diagnosis ({len(bugs)} known bugs fit):")
        for d in failure.diagnosis:
            lines += [f"  [{d.bug}] {d.title}", f"    evidence: {d.evidence}", f"    fix: {d.fix}"]
    return lines


def format_value(value: Any) -> str:
    if isinstance(value, MLPParams):
        sizes = [value.in_features, *[w.shape[0] for w in value.weights]]
        layers = ", ".join(
            f"W{i + 1}={array_text(w)} b{i + 1}={array_text(b)}"
            for i, (w, b) in enumerate(zip(value.weights, value.biases, strict=True))
        )
        kind = "critic Q([s, a])" if value.is_critic else "actor"
        return (
            f"{kind} MLP {'→'.join(map(str, sizes))} ({value.hidden_activation} hidden, "
            f"{value.output_activation} output): {layers}"
        )
    if isinstance(value, list):
        if any(isinstance(item, MLPParams) for item in value):
            return "[" + "; ".join(format_value(item) for item in value) + "]"
        return "[" + ", ".join(array_text(item) for item in value) + "]"
    if isinstance(value, np.ndarray):
        return array_text(value)
    return repr(value)


def format_case(equation: Equation, case: Case, layout: Layout | None) -> list[str]:
    names = [name for name in (*equation.positional, *equation.keyword) if name in case]
    names += [name for name in case if name not in names]
    width = max(len(name) for name in names)
    lines = [f"  {name.ljust(width)} = {format_value(case[name])}" for name in names]
    contract = equation.contract
    critics = contract.critics or ((contract.critic_at[0],) if contract.critic_at else ())
    if layout is not None and critics:
        lines.append(f"  ({', '.join(critics)} returned values of shape {layout})")
    return lines


def format_outputs(outputs: Outputs, listed: bool = False, *, exact: bool = False) -> str:
    if len(outputs) == 1 and not listed:
        return array_text(outputs[0], exact=exact)
    return "[" + ", ".join(array_text(o, exact=exact) for o in outputs) + "]"
