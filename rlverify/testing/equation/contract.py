"""How one run is judged against an equation's contract: values within the tolerance, the shapes,
the gradients, the critic's action; the diagnosis each broken rule gives; and what was checked.

:class:`rlverify.testing.equation.runner.Runner` makes the run; these functions judge what it saw.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from hypothesis import strategies as st

from rlverify.registry import Backend, BinomialTolerance, DType, Equation, Outputs, Tolerance
from rlverify.registry.bugs import CONTRACT_BUGS
from rlverify.registry.cases import Case
from rlverify.testing._core import Diagnosis, shape_list
from rlverify.testing.equation.formatting import format_outputs, format_value
from rlverify.testing.equation.results import Layout

__all__ = [
    "HAZARDS",
    "HAZARD_REASON",
    "Hazards",
    "checks_done",
    "contract_diagnosis",
    "crash_diagnosis",
    "critic_arguments",
    "critic_probe",
    "equation_inputs",
    "gradient_problem",
    "shape_diagnosis",
    "within",
]

Hazards = Literal["warn", "fail"]

HAZARDS = ("target_with_gradient", "gradient_into_target")
"""Contract bugs that are harmless in a loop whose target is made under ``torch.no_grad()``
upstream (the usual way): a loss without ``.detach()`` given such a target, and a target function
without ``no_grad`` whose result only meets a loss that detaches it."""

HAZARD_REASON = (
    "harmless where the target is made under torch.no_grad() upstream, or the loss detaches it, "
    "as in most training loops; check_update judges it in the whole step "
    '(hazards="fail" makes it a failure here)'
)


def within(
    tolerance: Tolerance, case: Case, dtype: DType, expected: Outputs, got: Outputs, slack: float
) -> bool:
    if len(expected) != len(got) or any(
        e.shape != g.shape for e, g in zip(expected, got, strict=True)
    ):
        return False
    # A sampler's bound is statistical already; widening it would blur the bug formulas together.
    slack = 1.0 if isinstance(tolerance, BinomialTolerance) else max(slack, 1.0)
    bounds = tolerance.bound(case, dtype, expected)
    for e, g, b in zip(expected, got, bounds, strict=True):
        with np.errstate(invalid="ignore"):  # equal infinities agree, and so do NaNs
            error = np.where((g == e) | (np.isnan(g) & np.isnan(e)), 0.0, np.abs(g - e))
        if np.any(np.isnan(error)) or np.any(error > slack * b):
            return False
    return True


def contract_diagnosis(bug: str, evidence: str) -> Diagnosis:
    known = CONTRACT_BUGS[bug]
    return Diagnosis(bug, known.title, known.fix, evidence)


# Words in an error message that say what kind of mismatch made the implementation raise.
_DTYPE_WORDS = ("dtype", "scalar type", "expected type", "float", "double", "long", "bool", "int64")
_SHAPE_WORDS = ("shape", "size", "dimension", "dim ", "broadcast", "index", "out of range", "match")


def crash_diagnosis(error: Exception, evidence: str) -> Diagnosis:
    """The ``crash`` diagnosis, its fix fitted to the error: a dtype error points at the dtypes of
    the minimal input, a shape or index error at sizes of one (the minimal input is printed above
    the diagnosis in the report)."""
    known = CONTRACT_BUGS["crash"]
    message = f"{type(error).__name__} {error}".lower()
    fix = known.fix
    if isinstance(error, TypeError) or any(word in message for word in _DTYPE_WORDS):
        fix += "; the error is about types: compare the dtypes it expects with the input's"
    elif isinstance(error, IndexError) or any(word in message for word in _SHAPE_WORDS):
        fix += "; a size of one (B = 1, one action, one feature) is a common cause"
    return Diagnosis("crash", known.title, fix, evidence)


def shape_diagnosis(expected: Outputs, got: Outputs) -> Diagnosis | None:
    """The shape bug the result's shapes show, or ``None`` where they are the contract's."""
    want = [e.shape for e in expected]
    have = [g.shape for g in got]
    if want == have:
        return None
    evidence = f"the result has shape {shape_list(have)}, the contract's is {shape_list(want)}"
    if len(want) == len(have) == 1 and len(want[0]) == 1:
        (B,) = want[0]
        if have[0] in {(B, B), (B, 1)}:
            return contract_diagnosis("broadcast", evidence)
        if have[0] == ():
            return contract_diagnosis("batch_of_one", evidence)
    return contract_diagnosis("wrong_shape", evidence)


def gradient_problem(
    equation: Equation,
    case: Case,
    dtype: DType,
    named: dict[str, Any],
    result: Any,
    hazard: Callable[[str, str], Diagnosis | None],
) -> Diagnosis | None:
    """The first gradient rule of the torch contract that the run broke: a ``.grad`` written, a
    target with gradient or a gradient into one (through ``hazard``, which may turn them into
    warnings), no gradient or a wrong one where an optimiser follows it."""
    import torch

    contract = equation.contract
    tensors = [result] if isinstance(result, torch.Tensor) else []
    if isinstance(result, (list, tuple)):
        tensors = [t for t in result if isinstance(t, torch.Tensor)]
    for name in contract.grad_untouched:
        value = named[name]
        modules = value if isinstance(value, (list, tuple)) else [value]
        if any(p.grad is not None for module in modules for p in module.parameters()):
            return contract_diagnosis(
                "grad_written", f"after the call {name}'s parameters have a .grad"
            )
    if contract.result_without_gradient and any(t.requires_grad for t in tensors):
        found = hazard("target_with_gradient", "the result requires grad although it is a target")
        if found is not None:
            return found
    for name in contract.no_gradient_into:
        if tensors and tensors[0].requires_grad:
            (grad,) = torch.autograd.grad(
                tensors[0].sum(), [named[name]], allow_unused=True, retain_graph=True
            )
            if grad is not None:
                found = hazard(
                    "gradient_into_target",
                    f"the result's gradient reaches {name} (d loss / d {name} is not None)",
                )
                if found is not None:
                    return found
    check = contract.gradient
    if check is None:
        return None
    target = named[check.argument]
    params = list(target.parameters()) if isinstance(target, torch.nn.Module) else [target]
    if not tensors or not tensors[0].requires_grad:
        return contract_diagnosis(
            "no_gradient", f"the result does not require grad w.r.t. {check.argument}"
        )
    grads = torch.autograd.grad(tensors[0].sum(), params, allow_unused=True)
    if all(g is None for g in grads):
        return contract_diagnosis("no_gradient", f"no gradient reaches {check.argument}")
    got = [
        np.zeros(tuple(p.shape)) if g is None else g.detach().cpu().double().numpy()
        for g, p in zip(grads, params, strict=True)
    ]
    expected = check.expected(case)
    if not within(check.tolerance, case, dtype, expected, got, 1.0):
        return contract_diagnosis(
            "wrong_gradient",
            f"d result / d {check.argument}: expected {format_outputs(expected)}, "
            f"got {format_outputs(got)}",
        )
    return None


def critic_probe(equation: Equation, case: Case, named: dict[str, Any]) -> list[Diagnosis]:
    """``wrong_action`` where the recording critic that ``critic_at`` names was never called at
    the states and the actor's actions there."""
    critic_at = equation.contract.critic_at
    if critic_at is None:
        return []
    critic_name, actor_name, states_name = critic_at
    calls = named[critic_name].calls
    states = np.asarray(case[states_name], dtype=np.float64)
    actions = case[actor_name].numpy_actor()(states)
    if not calls:
        return [contract_diagnosis("wrong_action", f"{critic_name} was never called")]
    for s, a in calls:
        if (
            s is not None
            and a is not None
            and s.shape == states.shape
            and a.shape == actions.shape
            and np.allclose(s, states, rtol=1e-3, atol=1e-3)
            and np.allclose(a, actions, rtol=1e-3, atol=1e-3)
        ):
            return []
    s, a = calls[0]
    return [
        contract_diagnosis(
            "wrong_action",
            f"{critic_name} was called with states of shape {np.shape(s)} and actions "
            f"{format_value(a)}; expected {states_name} and {actor_name}({states_name}) = "
            f"{format_value(actions)}",
        )
    ]


def checks_done(equation: Equation, backend: Backend) -> tuple[str, ...]:
    checks = ["values against the reference", "result shapes"]
    checks.append(
        "only the target changes" if equation.in_place is not None else "inputs left unmodified"
    )
    if backend == "numpy":
        checks.append("results that share no memory with the inputs")
    if "rng" in equation.keyword:
        checks.append("random numbers drawn from rng alone (the global generators untouched)")
    contract = equation.contract
    if critic_arguments(equation):
        checks.append("critics returning [B] and [B, 1]")
    if backend == "torch":
        if contract.result_without_gradient:
            checks.append("result computed without gradient")
        if contract.no_gradient_into:
            checks.append(f"no gradient into {', '.join(contract.no_gradient_into)}")
        if contract.gradient is not None:
            checks.append(f"gradient w.r.t. {contract.gradient.argument}")
        if contract.grad_untouched:
            checks.append(f".grad of {', '.join(contract.grad_untouched)} untouched")
    return tuple(checks)


def equation_inputs(equation: Equation) -> st.SearchStrategy[tuple[Case, Layout | None]]:
    """The equation's cases, each with the layout its critics return (``None`` without critics)."""
    layouts: st.SearchStrategy[Layout | None] = (
        st.sampled_from(("[B, 1]", "[B]")) if critic_arguments(equation) else st.none()
    )
    return st.tuples(equation.cases(), layouts)


def critic_arguments(equation: Equation) -> tuple[str, ...]:
    """The arguments that hold critics (or sequences of them), which the kit feeds in both layouts:
    :attr:`~rlverify.registry.Contract.critics`, else the critic that ``critic_at`` names."""
    contract = equation.contract
    if contract.critics:
        return contract.critics
    return (contract.critic_at[0],) if contract.critic_at is not None else ()
