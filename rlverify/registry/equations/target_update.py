"""The target-network updates (handout §2.3 step 9, §3.4.3): one section per equation, with its
input strategy, bugs, tolerance, benchmark inputs and record."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case, bench_normal
from rlverify.registry.record import Benchmark, Equation, Symbol
from rlverify.registry.strategies import parameter_lists, unit_interval
from rlverify.registry.tolerance import Outputs, UlpTolerance, scale_of

__all__ = ["target_update_cases"]


# --- soft_update ---------------------------------------------------------------------------------


@st.composite
def target_update_cases(draw: st.DrawFn, *, with_tau: bool = True) -> Case:
    target, online = draw(parameter_lists())
    case: Case = {"target": target, "online": online}
    if with_tau:
        case["tau"] = draw(unit_interval())
    return case


def _params(case: Case) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    return (
        [np.asarray(t, dtype=np.float64) for t in case["target"]],
        [np.asarray(o, dtype=np.float64) for o in case["online"]],
    )


def _soft(case: Case, how: str) -> Outputs:
    target, online = _params(case)
    tau = case.get("tau", 1.0)
    if how == "swapped":
        return [(1.0 - tau) * o + tau * t for t, o in zip(target, online, strict=True)]
    if how == "copy":
        return [o.copy() for o in online]
    if how == "no_decay":
        return [tau * o + t for t, o in zip(target, online, strict=True)]
    if how == "soft":
        return [tau * o + (1.0 - tau) * t for t, o in zip(target, online, strict=True)]
    # "first": only the first tensor is updated, the loop returned early
    updated = tau * online[0] + (1.0 - tau) * target[0]
    return [updated, *target[1:]]


def _fixed_tau(tau: float) -> Callable[[Case], Outputs]:
    return lambda c: _soft({**c, "tau": tau}, "soft")


FIXED_TAUS = (0.005, 0.001, 0.01, 0.02, 0.05, 0.1)
"""The τ a soft update hard-codes when it reads a default or an attribute (SB3, CleanRL and
Tianshou default to 0.005)."""


SOFT_UPDATE_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "tau_swapped",
        "swaps τ and 1 − τ: θ′ ← (1 − τ)θ + τθ′, so the target jumps almost onto the online "
        "network",
        "θ′ ← τθ + (1 − τ)θ′ (τ is small, e.g. 0.005); Spinning Up's ρ is 1 − τ",
        lambda c: _soft(c, "swapped"),
    ),
    BugHypothesis(
        "ignored_tau",
        "ignores τ and copies the online parameters (a hard update)",
        "θ′ ← τθ + (1 − τ)θ′",
        lambda c: _soft(c, "copy"),
    ),
    *(
        BugHypothesis(
            "tau_not_the_argument",
            f"blends with a fixed τ = {tau} (a default or an attribute such as self.tau) instead "
            "of the tau argument",
            "use the tau the function is given",
            _fixed_tau(tau),
        )
        for tau in FIXED_TAUS
    ),
    BugHypothesis(
        "missing_one_minus_tau",
        "adds τθ to the target without scaling it by (1 − τ): θ′ ← τθ + θ′",
        "θ′ ← τθ + (1 − τ)θ′",
        lambda c: _soft(c, "no_decay"),
    ),
    BugHypothesis(
        "partial_update",
        "updates only the first tensor (a return or break inside the loop?)",
        "update every pair of tensors",
        lambda c: _soft(c, "first"),
    ),
)


def _bench_soft_update(B: int) -> Case:
    return {**_bench_hard_update(B), "tau": 0.005}


def _bench_hard_update(B: int) -> Case:
    # B plays the part of the layer width: a [B, B] weight and a [B] bias.
    rng = np.random.default_rng(0)
    return {
        "target": [bench_normal(rng, (B, B)), bench_normal(rng, B)],
        "online": [bench_normal(rng, (B, B)), bench_normal(rng, B)],
    }


def _update_scale(case: Case) -> float:
    return scale_of(case["target"]) + scale_of(case["online"])


SOFT_UPDATE = Equation(
    name="soft_update",
    title="Soft (Polyak) target update",
    section="3.4.3",
    formula=r"\theta' \leftarrow \tau \theta + (1 - \tau)\, \theta'",
    symbols=(
        Symbol(r"\theta'", "target", "target parameters; torch updates them in place"),
        Symbol(r"\theta", "online", "online parameters, same shapes"),
        Symbol(r"\tau", "tau", "soft update rate, in [0, 1]; Spinning Up's ρ is 1 − τ"),
    ),
    citation="Lillicrap et al. (2016), Algorithm 1",
    cases=target_update_cases,
    positional=("target", "online"),
    keyword=("tau",),
    in_place="target",
    tolerance=UlpTolerance(
        2,
        _update_scale,
        "an interpolation θ' + τ(θ − θ'), rounded a couple of times in float32.",
    ),
    bugs=SOFT_UPDATE_BUGS,
    benchmark=Benchmark(_bench_soft_update),
)


# --- hard_update ---------------------------------------------------------------------------------

HARD_UPDATE_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "partial_update",
        "copies only the first tensor (a return or break inside the loop?)",
        "copy every pair of tensors",
        lambda c: _soft(c, "first"),
    ),
)


HARD_UPDATE = Equation(
    name="hard_update",
    title="Hard target update (copy)",
    section="2.3, step 9",
    formula=r"\theta^- \leftarrow \theta",
    symbols=(
        Symbol(r"\theta^-", "target", "target parameters; torch updates them in place"),
        Symbol(r"\theta", "online", "online parameters, same shapes"),
    ),
    citation="Mnih et al. (2015), Algorithm 1: every C steps reset the target network",
    cases=lambda: target_update_cases(with_tau=False),
    positional=("target", "online"),
    keyword=(),
    in_place="target",
    tolerance=UlpTolerance(0, _update_scale, "a copy is exact."),
    related=("soft_update",),
    bugs=HARD_UPDATE_BUGS,
    benchmark=Benchmark(_bench_hard_update),
)


EQUATIONS: tuple[Equation, ...] = (SOFT_UPDATE, HARD_UPDATE)
