"""Every bug hypothesis of every registered equation is one the kit can tell apart: planted in an
implementation, it is caught and named first.

This is the catalogue's coverage, derived from the registry: a new equation's bugs are checked
without a line here. An implementation *plants* a hypothesis by returning its formula's outputs on
the case the kit drew (for a sampler, by sampling from its distribution). A hypothesis that the
reference itself satisfies, or that another hypothesis always reproduces, fails here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from rlverify.reference.networks import GaussianActor, MLPActor, MLPCritic
from rlverify.registry import EQUATIONS, BinomialTolerance, BugHypothesis, Equation, MLPParams
from rlverify.testing import EquationMismatch, check_equation

# A catalogue: every planted bug of every equation (nox -s slow).
pytestmark = pytest.mark.slow

HYPOTHESES = [
    pytest.param(equation, bug, id=f"{equation.name}-{bug.bug}-{index}")
    for equation in EQUATIONS
    for index, bug in enumerate(equation.bugs)
]


def _as_case_value(value: Any) -> Any:
    """What the NumPy backend was given, back in the form of a case (networks as MLPParams)."""
    value = getattr(value, "critic", value)  # the kit's recording wrapper around a critic
    if isinstance(value, GaussianActor):
        network = value.network
        return MLPParams(
            tuple(network.weights),
            tuple(network.biases),
            network.hidden_activation,
            network.output_activation,
            log_std_bounds=(value.log_std_min, value.log_std_max),
        )
    if isinstance(value, (MLPActor, MLPCritic)):
        network = value.network
        return MLPParams(
            tuple(network.weights),
            tuple(network.biases),
            network.hidden_activation,
            network.output_activation,
            value.state_features if isinstance(value, MLPCritic) else None,
        )
    if isinstance(value, list):
        return [_as_case_value(item) for item in value]
    return value


def planted(equation: Equation, bug: BugHypothesis) -> Callable[..., Any]:
    """A NumPy implementation of ``equation`` with ``bug``: its formula's outputs on every call."""
    sampler = isinstance(equation.tolerance, BinomialTolerance)

    def implementation(*args: Any, **kwargs: Any) -> Any:
        named = dict(zip(equation.positional, args)) | kwargs
        case = {name: _as_case_value(value) for name, value in named.items()}
        outputs = bug.outputs(case)
        if sampler:  # one action per row, drawn from the bug's distribution over the actions
            (p,) = outputs
            u = kwargs["rng"].random(p.shape[0])
            return np.minimum((np.cumsum(p, axis=1) < u[:, None]).sum(axis=1), p.shape[1] - 1)
        many = equation.in_place is not None or len(outputs) > 1
        return outputs if many else outputs[0]

    return implementation


@pytest.mark.parametrize(("equation", "bug"), HYPOTHESES)
def test_every_bug_hypothesis_is_named_when_planted(equation: Equation, bug: BugHypothesis) -> None:
    """Planted, the hypothesis is caught and is the first bug the kit names."""
    with pytest.raises(EquationMismatch) as caught:
        check_equation(
            equation.name, planted(equation, bug), backend="numpy", max_examples=100, shrink=False
        )
    assert caught.value.bugs[:1] == (bug.bug,), caught.value.report()
