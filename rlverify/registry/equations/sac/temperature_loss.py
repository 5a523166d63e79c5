"""SAC's temperature loss, −log α (log π + H̄): its input strategy, bugs, tolerance, benchmark
inputs and record."""

from __future__ import annotations

from typing import Literal

import numpy as np
from hypothesis import strategies as st

from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case, bench_normal
from rlverify.registry.equations.sac._common import (
    _f64,
)
from rlverify.registry.record import Benchmark, Contract, Equation, GradientCheck, Symbol
from rlverify.registry.strategies import (
    batch_sizes,
    float_arrays,
    floats,
)
from rlverify.registry.tolerance import Outputs, UlpTolerance, scale_of


@st.composite
def sac_temperature_cases(draw: st.DrawFn) -> Case:
    """A temperature case: log α in [−5, 2] (0 often), log-densities in [−20, 20], and a target
    entropy of −1, −2, −3 (the usual −A) or any float32 in [−10, 10]."""
    B = draw(batch_sizes())
    return {
        "log_alpha": np.array(draw(st.one_of(st.just(0.0), floats(-5.0, 2.0)))),
        "log_prob": draw(float_arrays(B, -20.0, 20.0)),
        "target_entropy": draw(st.one_of(st.sampled_from([-1.0, -2.0, -3.0]), floats(-10.0, 10.0))),
    }


def _temperature_loss(
    case: Case,
    *,
    weight: Literal["log_alpha", "alpha"] = "log_alpha",
    sign: float = 1.0,
    entropy_sign: float = 1.0,
    batch: Literal["mean", "sum"] = "mean",
) -> Outputs:
    log_alpha = float(case["log_alpha"])
    w = np.exp(log_alpha) if weight == "alpha" else log_alpha
    per_row = -sign * w * (_f64(case["log_prob"]) + entropy_sign * case["target_entropy"])
    return [np.array(float(per_row.mean() if batch == "mean" else per_row.sum()))]


SAC_TEMPERATURE_LOSS_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "alpha_form",
        "minimises −α (log π + H̄), CleanRL's form, instead of −log α (log π + H̄): the same sign "
        "of the gradient, scaled by α; a convention to declare, not rlverify's (Stable-Baselines3's "
        "and softlearning's) form",
        "multiply by log_alpha, not log_alpha.exp(), or declare CleanRL's α-form",
        lambda c: _temperature_loss(c, weight="alpha"),
    ),
    BugHypothesis(
        "sign_flipped",
        "returns +log α (log π + H̄): a descent step drives α the wrong way, up while the entropy "
        "is above its target",
        "the loss is -(log_alpha * (log_prob + target_entropy)).mean()",
        lambda c: _temperature_loss(c, sign=-1.0),
    ),
    BugHypothesis(
        "target_entropy_subtracted",
        "uses log π − H̄ instead of log π + H̄",
        "add the target entropy: log_prob + target_entropy",
        lambda c: _temperature_loss(c, entropy_sign=-1.0),
    ),
    BugHypothesis(
        "sum_instead_of_mean",
        "sums over the batch instead of averaging",
        "use .mean(), not .sum()",
        lambda c: _temperature_loss(c, batch="sum"),
    ),
)


def _temperature_gradient(case: Case) -> Outputs:
    """∂L/∂ log α = −mean(log π + H̄)."""
    return [np.array(-float(np.mean(_f64(case["log_prob"]) + case["target_entropy"])))]


def _temperature_scale(case: Case) -> float:
    return (1.0 + abs(float(case["log_alpha"]))) * (
        scale_of([case["log_prob"]]) + abs(float(case["target_entropy"]))
    )


def _temperature_gradient_scale(case: Case) -> float:
    return scale_of([case["log_prob"]]) + abs(float(case["target_entropy"]))


def _bench_sac_temperature_loss(B: int) -> Case:
    rng = np.random.default_rng(0)
    return {"log_alpha": np.array(-1.5), "log_prob": bench_normal(rng, B), "target_entropy": -1.0}


SAC_TEMPERATURE_LOSS = Equation(
    name="sac_temperature_loss",
    title="SAC temperature loss (automatic entropy tuning)",
    section=None,
    formula=r"\mathcal{L}(\log\alpha) = -\frac{1}{N} \sum_i \log\alpha"
    r" \,\bigl(\log\pi_i + \mathcal{H}_{target}\bigr)",
    symbols=(
        Symbol(r"\log\alpha", "log_alpha", "the log temperature, a 0-d tensor the optimiser steps"),
        Symbol(
            r"\log\pi_i",
            "log_prob",
            "log-densities of actions from the current policy, [B]; no gradient flows into them",
        ),
        Symbol(r"\mathcal{H}_{target}", "target_entropy", "the target entropy H̄, commonly −A"),
    ),
    citation="Haarnoja et al. (2018), Soft actor-critic algorithms and applications, eq. 18; "
    "Stable-Baselines3's SAC (the loss in log α)",
    cases=sac_temperature_cases,
    positional=("log_alpha", "log_prob"),
    keyword=("target_entropy",),
    tolerance=UlpTolerance(
        8,
        _temperature_scale,
        "one sum and one product per row, then a mean: a few ulps of |log α| (|log π| + |H̄|).",
    ),
    notes=(
        "CleanRL minimises −α (log π + H̄) instead (the bug alpha_form, a declarable convention): "
        "its gradient in log α is α times this one's, so both move α the same way.",
        "log π is data here: the loss must move log α only, never the actor that produced log π "
        "(the kit's gradient_into_target).",
    ),
    contract=Contract(
        no_gradient_into=("log_prob",),
        gradient=GradientCheck(
            "log_alpha",
            _temperature_gradient,
            UlpTolerance(8, _temperature_gradient_scale, "a sum over the batch, then a mean."),
        ),
    ),
    bugs=SAC_TEMPERATURE_LOSS_BUGS,
    benchmark=Benchmark(_bench_sac_temperature_loss),
)
