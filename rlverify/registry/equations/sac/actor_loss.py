"""SAC's actor loss, α log π minus the smaller critic at the reparameterised action: its input
strategy, bugs, tolerance, benchmark inputs and record."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case, bench_mlp, bench_normal
from rlverify.registry.equations._shared import (
    state_action_sizes,
)
from rlverify.registry.equations.sac._common import (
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
    _temperatures,
)
from rlverify.registry.equations.sac.critic_target import (
    _soft_parts,
)
from rlverify.registry.equations.sac.squashed_gaussian import (
    _policy_conditioning,
    _policy_log_prob_scale,
)
from rlverify.registry.record import Benchmark, Contract, Equation, GradientCheck, Symbol
from rlverify.registry.strategies import (
    float_arrays,
    gaussian_actor_params,
    mlp_params,
)
from rlverify.registry.tolerance import Outputs, UlpTolerance, scale_of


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
