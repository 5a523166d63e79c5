"""Soft actor-critic's four equations: the squashed Gaussian, the critic target, the actor loss and
the temperature loss, one section each, with its input strategy, bugs, tolerance, benchmark inputs
and record."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.bugs import BugHypothesis, bootstrap, target_bugs
from rlverify.registry.cases import Case, MLPParams, bench_mlp, bench_normal
from rlverify.registry.equations._shared import (
    DONE,
    GAMMA,
    REWARD,
    critic_values,
    state_action_sizes,
)
from rlverify.registry.record import Benchmark, Contract, Equation, GradientCheck, Symbol
from rlverify.registry.strategies import (
    batch_sizes,
    bool_arrays,
    float_arrays,
    floats,
    gaussian_actor_params,
    mlp_params,
    unit_interval,
)
from rlverify.registry.tolerance import DType, Outputs, UlpTolerance, scale_of

__all__ = [
    "sac_actor_loss_cases",
    "sac_target_cases",
    "sac_temperature_cases",
    "squashed_gaussian_cases",
]

Array = NDArray[np.float64]
LogDet = Literal["exact", "missing", "epsilon", "added", "softplus_threshold"]
"""How a variant writes the tanh correction: exactly, not at all, as log(1 − tanh² u + 1e-6), with
the wrong sign (added to the log-density instead of subtracted), or with a softplus that turns
linear beyond 20 (torch's ``F.softplus``)."""

EPSILON = 1e-6
"""The constant most SAC code adds inside log(1 − tanh² u) to keep it finite."""


@dataclass(frozen=True)
class CancellationTolerance(UlpTolerance):
    """The equation's bound plus ``extra_ulps · eps(dtype)`` times a conditioning, per output
    entry: the tolerance of a bug formula whose cancellation the right formula avoids, so that the
    kit can name it in float32 code."""

    conditioning: Callable[[Case], Outputs]
    extra_ulps: float = 2.0

    def bound(self, case: Case, dtype: DType, expected: Outputs) -> list[Array]:
        eps = float(np.finfo(np.float32 if dtype == "float32" else np.float64).eps)
        base = super().bound(case, dtype, expected)
        extra = self.conditioning(case)
        return [
            b + self.extra_ulps * eps * np.broadcast_to(x, b.shape) for b, x in zip(base, extra)
        ]


def _f64(value: Any) -> Array:
    return np.asarray(value, dtype=np.float64)


def _squash(
    mean: Any,
    log_std: Any,
    noise: Any,
    *,
    log_det: LogDet = "exact",
    log_prob_reduce: Literal["sum", "mean"] = "sum",
    density_at_action: bool = False,
) -> tuple[Array, Array]:
    """The squashed Gaussian's action and log-density, vectorised, with one step of the recipe
    changed (the bug hypotheses' shared formula)."""
    mu, log_sigma, eps = _f64(mean), _f64(log_std), _f64(noise)
    u = mu + np.exp(log_sigma) * eps
    a = np.tanh(u)
    z = (a - mu) / np.exp(log_sigma) if density_at_action else eps
    log_normal = -0.5 * z**2 - 0.5 * np.log(2.0 * np.pi) - log_sigma
    correction = {
        "exact": 2.0 * (np.log(2.0) - u - np.logaddexp(0.0, -2.0 * u)),
        "missing": np.zeros_like(u),
        "epsilon": np.log(1.0 - a**2 + EPSILON),
        "added": -2.0 * (np.log(2.0) - u - np.logaddexp(0.0, -2.0 * u)),
        "softplus_threshold": 2.0
        * (np.log(2.0) - u - np.where(-2.0 * u > 20.0, -2.0 * u, np.logaddexp(0.0, -2.0 * u))),
    }[log_det]
    per_action = log_normal - correction
    log_prob = per_action.mean(axis=1) if log_prob_reduce == "mean" else per_action.sum(axis=1)
    return a, log_prob


def _epsilon_conditioning(mean: Any, log_std: Any, noise: Any) -> Array:
    """Σ_j 1 / (1 − tanh² u_j + 1e-6) per row: log(1 − a² + 1e-6) computes 1 − a² by a
    cancellation, off by an ulp of a² (and by all of 1 − a² where a rounds to ±1), divided by
    what the logarithm sees."""
    a = np.tanh(_f64(mean) + np.exp(_f64(log_std)) * _f64(noise))
    return _f64(np.sum(1.0 / (1.0 - a**2 + EPSILON), axis=1))


def _smallest(q: Array) -> Array:
    return _f64(q.min(axis=0))


def _mean_std_scale(case: Case, states_key: str) -> float:
    """How far the actor's rounding can move u = μ + σε: by the network's amplification of its
    inputs and rounding, once through μ and σ|ε| times through log σ (whose bound's slope is at
    most 3.5 for CleanRL's [−5, 2]), with σ and ε as the case has them."""
    actor: MLPParams = case["actor"]
    assert actor.log_std_bounds is not None
    low, high = actor.log_std_bounds
    _, log_std = actor.numpy_gaussian_actor()(_f64(case[states_key]))
    spread = float(np.max(np.exp(log_std) * np.abs(_f64(case["noise"])), initial=0.0))
    return actor.magnitude() * (1.0 + 0.5 * (high - low) * spread)


def _critic_magnitude(critics: list[MLPParams]) -> float:
    return max(critic.magnitude() for critic in critics)


def _bench_gaussian_actor(rng: np.random.Generator) -> MLPParams:
    """An actor 3 → 32 → 32 → (μ, log σ) for one action dimension."""
    return replace(bench_mlp(rng, [3, 32, 32, 2]), log_std_bounds=(-5.0, 2.0))


def _temperatures() -> st.SearchStrategy[float]:
    """α: 0 (no entropy term), SAC's usual 0.2, 1, or any float32 in [0, 2]."""
    return st.one_of(st.sampled_from([0.0, 0.2, 1.0]), floats(0.0, 2.0))


MEAN = Symbol(r"\mu", "mean", "the Gaussian's mean before the squash, [B, A]")
LOG_STD = Symbol(r"\log\sigma", "log_std", "its log standard deviation, [B, A]")
ACTOR = Symbol(
    r"\pi",
    "actor",
    "the current actor, states [B, F] → (mean [B, A], log_std [B, A])",
)
ALPHA = Symbol(r"\alpha", "alpha", "temperature, ≥ 0")
NOISE_WHY = (
    "The noise comes in as an argument, so every number is a deterministic function of the "
    "inputs; draw it as torch.randn_like(mean)."
)
EPSILON_TITLE = (
    "writes the tanh correction as log(1 − tanh² u + 1e-6), Stable-Baselines3's and CleanRL's "
    "form: finite, but biased where 1 − tanh² u is not large against 1e-6 (|u| beyond about 3); "
    "a deviation to declare, not rlverify's exact form"
)
EPSILON_FIX = (
    "use the exact, stable form 2 * (log(2) - u - softplus(-2 * u)), or declare the epsilon "
    "(torch.distributions' TanhTransform computes the same exact form)"
)


# --- squashed_gaussian ---------------------------------------------------------------------------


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


# --- sac_critic_target ---------------------------------------------------------------------------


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


# --- sac_actor_loss ------------------------------------------------------------------------------


@st.composite
def sac_actor_loss_cases(draw: st.DrawFn) -> Case:
    """A SAC actor-loss case: a Gaussian actor, one to three critics, α in [0, 2]."""
    B, F, A = draw(state_action_sizes())
    critics = draw(st.integers(1, 3))
    case = {
        "states": draw(float_arrays((B, F), -2.0, 2.0)),
        "noise": draw(float_arrays((B, A), -3.0, 3.0)),
        "actor": draw(gaussian_actor_params(F, A)),
        "critics": [draw(mlp_params(F + A, 1, state_features=F)) for _ in range(critics)],
        "alpha": draw(_temperatures()),
    }
    # Where two critics tie for the minimum, min has no gradient, only subgradients: torch.min
    # sends it to one critic, torch.minimum splits it between both, and either is right. The loss
    # is drawn where the minimum is unique (shrinking to all-zero critics makes ties common).
    q, _, _ = _soft_parts(case, "states", "critics")
    assume(_minimum_is_unique(q))
    return case


def _minimum_is_unique(q: Array) -> bool:
    """Whether every column of ``q`` ([K, B]) has one smallest entry, clear of the next."""
    if q.shape[0] < 2:
        return True
    lowest = np.sort(q, axis=0)[:2]
    return bool(np.all(lowest[1] - lowest[0] > 1e-6 * (1.0 + np.abs(lowest[0]))))


def _actor_loss(
    case: Case,
    *,
    reduce: Callable[[Array], Array] = _smallest,
    entropy_sign: float = 1.0,
    sign: float = 1.0,
    batch: Literal["mean", "sum"] = "mean",
    **variant: Any,
) -> Outputs:
    """1/N Σ (α log π − min_k Q_k) at the reparameterised actions, with one step changed."""
    q, log_prob, _ = _soft_parts(case, "states", "critics", **variant)
    per_row = sign * (entropy_sign * case["alpha"] * log_prob - reduce(q))
    return [np.array(float(per_row.mean() if batch == "mean" else per_row.sum()))]


SAC_ACTOR_LOSS_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "sign_flipped",
        "returns min Q − α log π: minimising it would lower the critics' value and the entropy",
        "the loss is (alpha * log_prob - torch.min(q1, q2)).mean()",
        lambda c: _actor_loss(c, sign=-1.0),
    ),
    BugHypothesis(
        "entropy_added",
        "subtracts α log π instead of adding it: the loss rewards a low entropy",
        "(alpha * log_prob - min_q).mean(): + α log π",
        lambda c: _actor_loss(c, entropy_sign=-1.0),
    ),
    BugHypothesis(
        "no_entropy_term",
        "leaves the entropy term out: −mean min Q, the DDPG actor loss at the sampled action",
        "add alpha * log_prob to every row",
        lambda c: _actor_loss(c, entropy_sign=0.0),
    ),
    BugHypothesis(
        "max_over_critics",
        "takes the largest of the critics' values instead of the smallest",
        "min over the critics: torch.min(q1, q2)",
        lambda c: _actor_loss(c, reduce=lambda q: q.max(axis=0)),
    ),
    BugHypothesis(
        "mean_over_critics",
        "averages the critics' values instead of taking the smallest",
        "min over the critics: torch.min(q1, q2)",
        lambda c: _actor_loss(c, reduce=lambda q: q.mean(axis=0)),
    ),
    BugHypothesis(
        "first_critic_only",
        "uses the first critic alone",
        "the smallest value over every critic",
        lambda c: _actor_loss(c, reduce=lambda q: q[0]),
    ),
    BugHypothesis(
        "sum_instead_of_mean",
        "sums over the batch instead of averaging",
        "use .mean(), not .sum()",
        lambda c: _actor_loss(c, batch="sum"),
    ),
    BugHypothesis(
        "no_tanh_correction",
        "computes log π without the tanh correction (the density of u, not of tanh u)",
        "take log π from squashed_gaussian: subtract 2(log 2 − u − softplus(−2u)) per dimension",
        lambda c: _actor_loss(c, log_det="missing"),
    ),
    BugHypothesis(
        "epsilon_in_log_det",
        EPSILON_TITLE,
        EPSILON_FIX,
        lambda c: _actor_loss(c, log_det="epsilon"),
        CancellationTolerance(
            16,
            lambda c: _sac_actor_loss_scale(c),
            "the equation's bound, and the cancellation in 1 − ã² + 1e-6 times α, averaged",
            lambda c: [np.array(c["alpha"] * np.mean(_policy_conditioning(c, "states")))],
        ),
    ),
    BugHypothesis(
        "log_prob_mean_over_actions",
        "averages log π over the action dimensions instead of summing it",
        "sum over the action dimension: log_prob.sum(dim=-1)",
        lambda c: _actor_loss(c, log_prob_reduce="mean"),
    ),
)


def sac_actor_loss_gradient(case: Case) -> Outputs:
    r"""∇_θ of the actor loss by the chain rule on the reference's Jacobians, one array per actor
    parameter.

    With u = μ + σε, a = tanh u and k* the smallest critic at (s_i, a_i):

    - ∂ log π / ∂μ_j = 2 a_j and ∂ log π / ∂ log σ_j = −1 + 2 a_j σ_j ε_j (the log-determinant's
      slope is −2 tanh u; log N(ε) does not move, ε is given);
    - ∂a_j / ∂μ_j = 1 − a_j² and ∂a_j / ∂ log σ_j = (1 − a_j²) σ_j ε_j;
    - so ∂L/∂μ_j = (α · 2a_j − g_j (1 − a_j²)) / N and
      ∂L/∂ log σ_j = (α(−1 + 2a_j σ_j ε_j) − g_j (1 − a_j²) σ_j ε_j) / N, with g = ∇_a Q_{k*};
    - and ∇_θ L = Σ_i Σ_j ∂L/∂μ_ij ∇_θ μ_j(s_i) + ∂L/∂ log σ_ij ∇_θ log σ_j(s_i).
    """
    actor = case["actor"].numpy_gaussian_actor()
    critics = [params.numpy_critic() for params in case["critics"]]
    states, noise, alpha = _f64(case["states"]), _f64(case["noise"]), case["alpha"]
    N = states.shape[0]
    mean, log_std = actor(states)
    sigma = np.exp(log_std)
    a = np.tanh(mean + sigma * noise)
    q = np.stack([critic(states, a) for critic in critics])
    gradient = [np.zeros_like(theta) for theta in actor.parameters()]
    for i in range(N):
        g = critics[int(np.argmin(q[:, i]))].action_gradient(states[i], a[i])  # ∇_a Q_{k*}
        squash = 1.0 - a[i] ** 2  # ∂a/∂u
        d_mean = (alpha * 2.0 * a[i] - g * squash) / N
        d_log_std = (
            alpha * (-1.0 + 2.0 * a[i] * sigma[i] * noise[i]) - g * squash * sigma[i] * noise[i]
        ) / N
        jac_mean, jac_log_std = actor.parameter_jacobian(states[i])
        for j in range(len(gradient)):
            gradient[j] += np.tensordot(d_mean, jac_mean[j], axes=(0, 0))
            gradient[j] += np.tensordot(d_log_std, jac_log_std[j], axes=(0, 0))
    return gradient


def _sac_actor_loss_scale(case: Case) -> float:
    A = int(np.shape(case["noise"])[1])
    critics = _critic_magnitude(case["critics"])
    alpha = float(case["alpha"])
    return (critics + alpha * A) * _mean_std_scale(case, "states") + alpha * _policy_log_prob_scale(
        case, "states"
    )


def _sac_actor_gradient_scale(case: Case) -> float:
    return (
        _sac_actor_loss_scale(case)
        * float(case["actor"].magnitude())
        * (1.0 + scale_of([case["states"]]))
    )


def _bench_sac_actor_loss(B: int) -> Case:
    rng = np.random.default_rng(0)
    actor = _bench_gaussian_actor(rng)
    critics = [bench_mlp(rng, [4, 32, 32, 1], critic_state=3) for _ in range(2)]
    return {
        "states": bench_normal(rng, (B, 3)),
        "noise": bench_normal(rng, (B, 1)),
        "actor": actor,
        "critics": critics,
        "alpha": 0.2,
    }


SAC_ACTOR_LOSS = Equation(
    name="sac_actor_loss",
    title="SAC actor loss (reparameterised)",
    section=None,
    formula=r"\mathcal{L}_\pi(\theta) = \frac{1}{N} \sum_i \bigl(\alpha \log \pi(a_i \mid s_i)"
    r" - \min_k Q_k(s_i, a_i)\bigr), \quad (a_i, \log\pi(a_i \mid s_i))"
    r" = \operatorname{squashed\_gaussian}(\pi(s_i; \theta), \varepsilon_i)",
    symbols=(
        Symbol("s", "states", "states, [B, F]"),
        Symbol(r"\varepsilon", "noise", "standard normal noise, [B, A]"),
        Symbol(r"\pi", "actor", "the actor, states [B, F] → (mean [B, A], log_std [B, A])"),
        Symbol(
            "Q_k", "critics", "one or more online critics, each (states, actions) → [B] or [B, 1]"
        ),
        ALPHA,
    ),
    citation="Haarnoja et al. (2018), Soft actor-critic algorithms and applications, eqs. 7–8",
    cases=sac_actor_loss_cases,
    positional=("states", "noise"),
    keyword=("actor", "critics", "alpha"),
    tolerance=UlpTolerance(
        16,
        _sac_actor_loss_scale,
        "an actor and up to three critics in float32, then a mean: the actor's rounding, "
        "amplified by 1 + 3.5σ|ε| through u = μ + σε, reaches the critics and, times αA, log π, "
        "plus α times squashed_gaussian's own rounding at the actor's μ and σ.",
    ),
    notes=(
        "The gradient reaches the actor twice: through the action the critics are evaluated at, "
        "and through log π (both via u = μ + σε, the reparameterisation trick). Detaching either "
        "keeps the value and breaks the gradient (the kit's wrong_gradient).",
        NOISE_WHY,
    ),
    related=("squashed_gaussian", "actor_loss"),
    contract=Contract(
        gradient=GradientCheck(
            "actor",
            sac_actor_loss_gradient,
            UlpTolerance(
                64,
                _sac_actor_gradient_scale,
                "float32 backpropagation through both networks and the squash against the "
                "float64 chain rule on the reference's Jacobians.",
            ),
        ),
        grad_untouched=("actor", "critics"),
        critics=("critics",),
    ),
    bugs=SAC_ACTOR_LOSS_BUGS,
    benchmark=Benchmark(_bench_sac_actor_loss),
)


# --- sac_temperature_loss ------------------------------------------------------------------------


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


EQUATIONS: tuple[Equation, ...] = (
    SQUASHED_GAUSSIAN,
    SAC_CRITIC_TARGET,
    SAC_ACTOR_LOSS,
    SAC_TEMPERATURE_LOSS,
)
