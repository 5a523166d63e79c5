"""The squashed Gaussian (SAC's policy): the action tanh(μ + σε) and its log-density, with its
input strategy, bugs, tolerance, benchmark inputs and record."""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import strategies as st

from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case, bench_normal
from rlverify.registry.equations.sac._common import (
    EPSILON_FIX,
    EPSILON_TITLE,
    LOG_STD,
    MEAN,
    NOISE_WHY,
    Array,
    CancellationTolerance,
    _epsilon_conditioning,
    _f64,
    _squash,
)
from rlverify.registry.record import Benchmark, Equation, Symbol
from rlverify.registry.strategies import (
    batch_sizes,
    float_arrays,
)
from rlverify.registry.tolerance import Outputs, UlpTolerance


@st.composite
def squashed_gaussian_cases(draw: st.DrawFn) -> Case:
    """A squashed Gaussian case: means in [−3, 3], or in [−30, 30] where tanh saturates; log σ in
    [−5, 2] (CleanRL's bounds); standard normal noise within ±3."""
    B, A = draw(batch_sizes(16)), draw(st.integers(1, 3))
    bound = draw(st.sampled_from([3.0, 30.0]))
    return {
        "mean": draw(float_arrays((B, A), -bound, bound)),
        "log_std": draw(float_arrays((B, A), -5.0, 2.0)),
        "noise": draw(float_arrays((B, A), -3.0, 3.0)),
    }


def _gaussian(case: Case, **variant: Any) -> Outputs:
    return list(_squash(case["mean"], case["log_std"], case["noise"], **variant))


SQUASHED_GAUSSIAN_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "no_tanh_correction",
        "leaves out the tanh correction: log π is the Gaussian's log-density of u, not of "
        "a = tanh u",
        "subtract log(1 − tanh² u) = 2(log 2 − u − softplus(−2u)) for every action dimension",
        lambda c: _gaussian(c, log_det="missing"),
    ),
    BugHypothesis(
        "epsilon_in_log_det",
        EPSILON_TITLE,
        EPSILON_FIX,
        lambda c: _gaussian(c, log_det="epsilon"),
        CancellationTolerance(
            16,
            lambda c: _squashed_gaussian_scale(c),
            "the equation's bound, and the cancellation in 1 − a² + 1e-6",
            lambda c: [
                np.zeros(np.shape(c["mean"])),
                _epsilon_conditioning(c["mean"], c["log_std"], c["noise"]),
            ],
        ),
    ),
    BugHypothesis(
        "tanh_correction_sign_flipped",
        "adds the tanh correction log(1 − tanh² u) to the log-density instead of subtracting it",
        "log π = log N(u; μ, σ) − Σ_j log(1 − tanh² u_j)",
        lambda c: _gaussian(c, log_det="added"),
    ),
    BugHypothesis(
        "log_prob_mean_over_actions",
        "averages the per-dimension log-densities over the action dimensions instead of summing "
        "them (the density of a vector is the product over its dimensions)",
        "sum over the action dimension: log_prob.sum(dim=-1), not .mean(dim=-1)",
        lambda c: _gaussian(c, log_prob_reduce="mean"),
    ),
    BugHypothesis(
        "softplus_threshold",
        "computes the tanh correction with torch's F.softplus, which is linear beyond its default "
        "threshold 20: off by up to 2e^{−20} ≈ 4e-9 per dimension where u < −10, seen in float64 "
        "only (torch.distributions' TanhTransform writes it so); a deviation, harmless in training",
        "take the softplus as torch.logaddexp(torch.zeros_like(x), x), exact for every x, or "
        "accept the deviation",
        lambda c: _gaussian(c, log_det="softplus_threshold"),
    ),
    BugHypothesis(
        "density_at_the_squashed_action",
        "evaluates the Gaussian's density at the squashed action a = tanh u instead of at u",
        "evaluate Normal(μ, σ).log_prob(u) at the pre-squash sample u, then subtract the tanh "
        "correction",
        lambda c: _gaussian(c, density_at_action=True),
    ),
)


def _bench_squashed_gaussian(B: int) -> Case:
    rng = np.random.default_rng(0)
    return {
        "mean": bench_normal(rng, (B, 6)),
        "log_std": bench_normal(rng, (B, 6)) - 1.0,
        "noise": bench_normal(rng, (B, 6)),
    }


def _log_prob_scale(mean: Any, log_std: Any, noise: Any) -> float:
    """Σ_j over a row of |μ| + σ|ε| (u's size) + ε² + |log σ| + 2, and |ε|(|μ| + |u|)/σ, at its
    largest. The last term is the rounding of code that takes the Gaussian's density at u
    (``Normal(μ, σ).log_prob(u)``, as Stable-Baselines3 does): it recovers ε = (u − μ)/σ by a
    cancellation, amplified by 1/σ."""
    mu, log_sigma, eps = _f64(mean), _f64(log_std), _f64(noise)
    if mu.size == 0:
        return 1.0
    sigma = np.exp(log_sigma)
    u = mu + sigma * eps
    per_action = np.abs(mu) + sigma * np.abs(eps) + eps**2 + np.abs(log_sigma) + 2.0
    per_action += np.abs(eps) * (np.abs(mu) + np.abs(u)) / sigma
    return float(np.max(per_action.sum(axis=1)))


def _squashed_gaussian_scale(case: Case) -> float:
    return _log_prob_scale(case["mean"], case["log_std"], case["noise"])


def _policy_conditioning(case: Case, states_key: str) -> Array:
    """:func:`_epsilon_conditioning` at the case's actor's mean and log σ."""
    mean, log_std = case["actor"].numpy_gaussian_actor()(_f64(case[states_key]))
    return _epsilon_conditioning(mean, log_std, case["noise"])


def _policy_log_prob_scale(case: Case, states_key: str) -> float:
    """:func:`_log_prob_scale` at the case's actor's mean and log σ."""
    mean, log_std = case["actor"].numpy_gaussian_actor()(_f64(case[states_key]))
    return _log_prob_scale(mean, log_std, case["noise"])


SQUASHED_GAUSSIAN = Equation(
    name="squashed_gaussian",
    title="SAC's squashed Gaussian policy (reparameterised sample and log-density)",
    section=None,
    formula=r"u = \mu + e^{\log\sigma} \varepsilon, \quad a = \tanh u, \quad"
    r" \log \pi(a \mid s) = \sum_j \bigl[\log \mathcal{N}(\varepsilon_j) - \log\sigma_j"
    r" - 2\bigl(\log 2 - u_j - \operatorname{softplus}(-2 u_j)\bigr)\bigr]",
    symbols=(
        MEAN,
        LOG_STD,
        Symbol(r"\varepsilon", "noise", "standard normal noise, [B, A]"),
        Symbol("a", "(result)", "the actions tanh u, [B, A], and their log π, [B]"),
    ),
    citation="Haarnoja et al. (2018), Soft actor-critic, Appendix C (enforcing action bounds)",
    cases=squashed_gaussian_cases,
    positional=("mean", "log_std", "noise"),
    keyword=(),
    tolerance=UlpTolerance(
        16,
        _squashed_gaussian_scale,
        "u = μ + σε rounds to a few ulps of |μ| + σ|ε|, and the log-density's terms are 1-Lipschitz "
        "in u (tanh and the log-determinant's slope 2 tanh u); summed over the action dimensions. "
        "Code that evaluates the Gaussian at u recovers ε = (u − μ)/σ, off by ulps of (|μ| + |u|)/σ.",
    ),
    notes=(
        "2(log 2 − u − softplus(−2u)) equals log(1 − tanh² u) exactly; the common "
        "log(1 − tanh² u + 1e-6) is the bug epsilon_in_log_det (declarable), and "
        "log(1 − tanh² u) itself is −inf once tanh u rounds to ±1.",
        NOISE_WHY,
    ),
    bugs=SQUASHED_GAUSSIAN_BUGS,
    benchmark=Benchmark(_bench_squashed_gaussian),
)
