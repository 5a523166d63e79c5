"""SAC's critic target, the smaller target critic minus α log π at the next state: its input
strategy, bugs, tolerance, benchmark inputs and record."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from hypothesis import strategies as st

from rlverify.registry.bugs import BugHypothesis, bootstrap, target_bugs
from rlverify.registry.cases import Case, bench_mlp, bench_normal
from rlverify.registry.equations._shared import (
    DONE,
    GAMMA,
    REWARD,
    critic_values,
    state_action_sizes,
)
from rlverify.registry.equations.sac._common import (
    ACTOR,
    ALPHA,
    EPSILON_FIX,
    EPSILON_TITLE,
    NOISE_WHY,
    Array,
    CancellationTolerance,
    _bench_gaussian_actor,
    _critic_magnitude,
    _f64,
    _mean_std_scale,
    _smallest,
    _squash,
    _temperatures,
)
from rlverify.registry.equations.sac.squashed_gaussian import (
    _policy_conditioning,
    _policy_log_prob_scale,
)
from rlverify.registry.record import Benchmark, Contract, Equation, Symbol
from rlverify.registry.strategies import (
    bool_arrays,
    float_arrays,
    gaussian_actor_params,
    mlp_params,
    unit_interval,
)
from rlverify.registry.tolerance import Outputs, UlpTolerance, scale_of


@st.composite
def sac_target_cases(draw: st.DrawFn) -> Case:
    """A SAC target case: a Gaussian actor, one to three target critics, α in [0, 2]."""
    B, F, A = draw(state_action_sizes())
    critics = draw(st.integers(1, 3))
    return {
        "reward": draw(float_arrays(B, -10.0, 10.0)),
        "next_state": draw(float_arrays((B, F), -2.0, 2.0)),
        "terminated": draw(bool_arrays(B)),
        "noise": draw(float_arrays((B, A), -3.0, 3.0)),
        "actor": draw(gaussian_actor_params(F, A)),
        "target_critics": [draw(mlp_params(F + A, 1, state_features=F)) for _ in range(critics)],
        "gamma": draw(unit_interval()),
        "alpha": draw(_temperatures()),
    }


def _soft_parts(
    case: Case, states_key: str, critics_key: str, **variant: Any
) -> tuple[Array, Array, Array]:
    """The critics' values at the sampled actions, [K, B], and the log-densities, [B]."""
    states = _f64(case[states_key])
    mean, log_std = case["actor"].numpy_gaussian_actor()(states)
    actions, log_prob = _squash(mean, log_std, case["noise"], **variant)
    q = np.stack([critic_values(critic, states, actions) for critic in case[critics_key]])
    return q, log_prob, actions


def _soft_values(
    case: Case,
    *,
    reduce: Callable[[Array], Array] = _smallest,
    entropy_sign: float = -1.0,
    **variant: Any,
) -> Array:
    """min_k Q′_k(s′, a′) − α log π(a′ | s′), with one step of the recipe changed."""
    q, log_prob, _ = _soft_parts(case, "next_state", "target_critics", **variant)
    return _f64(reduce(q) + entropy_sign * case["alpha"] * log_prob)


def _entropy_outside(case: Case) -> Outputs:
    """r + γ(1 − d) min Q′ − α log π: the entropy term not discounted, nor masked."""
    q, log_prob, _ = _soft_parts(case, "next_state", "target_critics")
    (y,) = bootstrap(case, _smallest(q))
    return [y - case["alpha"] * log_prob]


SAC_CRITIC_TARGET_BUGS: tuple[BugHypothesis, ...] = (
    *target_bugs(_soft_values),
    BugHypothesis(
        "no_entropy_term",
        "leaves the entropy term out of the target: r + γ(1 − d) min Q′ (TD3's target at the "
        "sampled action)",
        "subtract α · log π(a′ | s′) inside the bootstrap term",
        lambda c: bootstrap(c, _soft_values(c, entropy_sign=0.0)),
    ),
    BugHypothesis(
        "entropy_added",
        "adds α log π(a′ | s′) to the target instead of subtracting it",
        "min Q′(s′, a′) − α · log π(a′ | s′): the entropy −log π is what is rewarded",
        lambda c: bootstrap(c, _soft_values(c, entropy_sign=1.0)),
    ),
    BugHypothesis(
        "entropy_outside_bootstrap",
        "subtracts α log π outside the bootstrap term: r + γ(1 − d) min Q′ − α log π",
        "the entropy term belongs to the next state's soft value: r + γ(1 − d)(min Q′ − α log π)",
        _entropy_outside,
    ),
    BugHypothesis(
        "max_over_critics",
        "takes the largest of the target critics' values instead of the smallest",
        "min over the critics: torch.min(q1, q2)",
        lambda c: bootstrap(c, _soft_values(c, reduce=lambda q: q.max(axis=0))),
    ),
    BugHypothesis(
        "mean_over_critics",
        "averages the target critics' values instead of taking the smallest",
        "min over the critics: torch.min(q1, q2)",
        lambda c: bootstrap(c, _soft_values(c, reduce=lambda q: q.mean(axis=0))),
    ),
    BugHypothesis(
        "first_critic_only",
        "uses the first target critic alone: no clipped double Q",
        "the smallest value over every target critic",
        lambda c: bootstrap(c, _soft_values(c, reduce=lambda q: q[0])),
    ),
    BugHypothesis(
        "no_tanh_correction",
        "computes log π(a′ | s′) without the tanh correction (the density of u, not of tanh u)",
        "take log π from squashed_gaussian: subtract 2(log 2 − u − softplus(−2u)) per dimension",
        lambda c: bootstrap(c, _soft_values(c, log_det="missing")),
    ),
    BugHypothesis(
        "epsilon_in_log_det",
        EPSILON_TITLE,
        EPSILON_FIX,
        lambda c: bootstrap(c, _soft_values(c, log_det="epsilon")),
        CancellationTolerance(
            16,
            lambda c: _sac_target_scale(c),
            "the equation's bound, and the cancellation in 1 − a′² + 1e-6 times αγ(1 − d)",
            lambda c: [
                c["alpha"]
                * c["gamma"]
                * (1.0 - _f64(c["terminated"]))
                * _policy_conditioning(c, "next_state")
            ],
        ),
    ),
    BugHypothesis(
        "log_prob_mean_over_actions",
        "averages log π over the action dimensions instead of summing it",
        "sum over the action dimension: log_prob.sum(dim=-1)",
        lambda c: bootstrap(c, _soft_values(c, log_prob_reduce="mean")),
    ),
)


def _sac_target_scale(case: Case) -> float:
    A = int(np.shape(case["noise"])[1])
    critics = _critic_magnitude(case["target_critics"])
    alpha = float(case["alpha"])
    return (
        scale_of([case["reward"]])
        + (critics + alpha * A) * _mean_std_scale(case, "next_state")
        + alpha * _policy_log_prob_scale(case, "next_state")
    )


def _bench_sac_critic_target(B: int) -> Case:
    rng = np.random.default_rng(0)
    actor = _bench_gaussian_actor(rng)
    critics = [bench_mlp(rng, [4, 32, 32, 1], critic_state=3) for _ in range(2)]
    return {
        "reward": bench_normal(rng, B),
        "next_state": bench_normal(rng, (B, 3)),
        "terminated": rng.random(B) < 0.1,
        "noise": bench_normal(rng, (B, 1)),
        "actor": actor,
        "target_critics": critics,
        "gamma": 0.99,
        "alpha": 0.2,
    }


SAC_CRITIC_TARGET = Equation(
    name="sac_critic_target",
    title="SAC critic target (soft clipped double Q)",
    section=None,
    formula=r"y_i = r_i + \gamma (1 - d_i) \bigl(\min_k Q'_k(s'_i, a'_i)"
    r" - \alpha \log \pi(a'_i \mid s'_i)\bigr), \quad"
    r" (a'_i, \log\pi(a'_i \mid s'_i)) = \operatorname{squashed\_gaussian}(\pi(s'_i),"
    r" \varepsilon'_i)",
    symbols=(
        REWARD,
        Symbol("s'", "next_state", "next states, [B, F]"),
        DONE,
        Symbol(r"\varepsilon'", "noise", "standard normal noise of the next action, [B, A]"),
        ACTOR,
        Symbol(
            "Q'_k",
            "target_critics",
            "one or more target critics, each (states, actions) → [B] or [B, 1]",
        ),
        GAMMA,
        ALPHA,
    ),
    citation="Haarnoja et al. (2018), Soft actor-critic algorithms and applications, eq. 3, with "
    "the clipped double Q of Fujimoto et al. (2018)",
    cases=sac_target_cases,
    positional=("reward", "next_state", "terminated", "noise"),
    columns=("reward", "terminated"),
    keyword=("actor", "target_critics", "gamma", "alpha"),
    tolerance=UlpTolerance(
        16,
        _sac_target_scale,
        "an actor and up to three critics in float32: the actor's rounding, amplified by "
        "1 + 3.5σ|ε| through u = μ + σε, reaches the critics and, times αA, the log-density, "
        "plus α times squashed_gaussian's own rounding at the actor's μ and σ; the min adds no "
        "error (it is 1-Lipschitz).",
    ),
    notes=(
        "The next action comes from the current actor: SAC keeps no target actor. The target "
        "critics evaluate it. The online critics cannot enter the target through this signature "
        "(it takes the target critics only), so a target from the online critics is a step's bug, "
        "found by check_update.",
        "With α = 0 this is the clipped double-Q target at the squashed action.",
        NOISE_WHY,
    ),
    related=("squashed_gaussian", "td3_critic_target"),
    contract=Contract(
        result_without_gradient=True,
        grad_untouched=("actor", "target_critics"),
        critics=("target_critics",),
    ),
    bugs=SAC_CRITIC_TARGET_BUGS,
    benchmark=Benchmark(_bench_sac_critic_target),
)
