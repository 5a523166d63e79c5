"""The DDPG actor loss and the deterministic policy gradient (handout §3.4.2): one section per
equation, with its input strategy, bugs, tolerance, benchmark inputs and record."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify import reference
from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case, bench_normal
from rlverify.registry.equations._shared import (
    bench_actor_critic,
    critic_values,
    state_action_sizes,
)
from rlverify.registry.record import Benchmark, Contract, Equation, GradientCheck, Symbol
from rlverify.registry.strategies import (
    float_arrays,
    mlp_params,
)
from rlverify.registry.tolerance import Outputs, UlpTolerance, network_scale

__all__ = ["actor_loss_cases", "dpg_cases"]


# --- actor_loss ----------------------------------------------------------------------------------


@st.composite
def actor_loss_cases(draw: st.DrawFn) -> Case:
    B, F, A = draw(state_action_sizes())
    return {
        "states": draw(float_arrays((B, F), -2.0, 2.0)),
        "actor": draw(mlp_params(F, A, output_activation="tanh")),
        "critic": draw(mlp_params(F + A, 1, state_features=F)),
    }


def _actor_values(case: Case, *, swapped: bool = False) -> NDArray[np.float64]:
    states = case["states"]
    return critic_values(
        case["critic"], states, case["actor"].numpy_actor()(states), swapped=swapped
    )


ACTOR_LOSS_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "sign_flipped",
        "returns +mean Q instead of −mean Q: minimising it would make the policy worse",
        "the actor loss is -critic(states, actor(states)).mean()",
        lambda c: [np.array(float(np.mean(_actor_values(c))))],
    ),
    BugHypothesis(
        "sum_instead_of_mean",
        "sums over the batch instead of averaging",
        "use .mean(), not .sum()",
        lambda c: [np.array(-float(np.sum(_actor_values(c))))],
    ),
    BugHypothesis(
        "critic_arguments_swapped",
        "calls the critic as Q(π(s), s): the state and action arguments are swapped "
        "(a wrong action)",
        "critic(states, actor(states))",
        lambda c: [np.array(-float(np.mean(_actor_values(c, swapped=True))))],
    ),
)


def _bench_actor_loss(B: int) -> Case:
    rng = np.random.default_rng(0)
    actor, critic = bench_actor_critic(rng)
    return {"states": bench_normal(rng, (B, 3)), "actor": actor, "critic": critic}


def _actor_loss_gradient(case: Case) -> Outputs:
    """∇θ L_actor = −Δθ, the negated deterministic policy gradient of the reference."""
    dpg = reference.deterministic_policy_gradient(
        case["states"], actor=case["actor"].numpy_actor(), critic=case["critic"].numpy_critic()
    )
    return [-g for g in dpg]


ACTOR_LOSS = Equation(
    name="actor_loss",
    title="DDPG actor loss",
    section="3.4.2",
    formula=r"\mathcal{L}_{actor}(\theta^\pi) = -\frac{1}{N} \sum_i Q\bigl(s_i, \pi(s_i;"
    r" \theta^\pi); \theta^Q\bigr)",
    symbols=(
        Symbol("s", "states", "states, [B, F]"),
        Symbol(r"\pi", "actor", "actor, states [B, F] → actions [B, A]"),
        Symbol("Q", "critic", "critic, (states, actions) → [B] or [B, 1]"),
    ),
    citation="Silver et al. (2014), Deterministic policy gradient algorithms, Theorem 1",
    cases=actor_loss_cases,
    positional=("states",),
    keyword=("actor", "critic"),
    tolerance=UlpTolerance(
        16,
        network_scale("critic", "actor"),
        "actor and critic in float32, then a mean: rounding amplified by both networks.",
    ),
    notes=(
        "The handout gives the actor update as a gradient (§3.4.2); this is the loss whose "
        "negative gradient it is. Minimising it with an optimiser over the actor's parameters "
        "performs the update.",
    ),
    related=("deterministic_policy_gradient",),
    contract=Contract(
        gradient=GradientCheck(
            "actor",
            _actor_loss_gradient,
            UlpTolerance(
                64,
                network_scale("critic", "actor", "states"),
                "float32 backpropagation against the reference's explicit chain rule.",
            ),
        ),
        grad_untouched=("actor", "critic"),
        critic_at=("critic", "actor", "states"),
    ),
    bugs=ACTOR_LOSS_BUGS,
    benchmark=Benchmark(_bench_actor_loss),
)


# --- deterministic_policy_gradient ---------------------------------------------------------------

dpg_cases = actor_loss_cases
"""The deterministic policy gradient takes the same inputs as the actor loss."""


def _dpg(case: Case) -> Outputs:
    return list(
        reference.deterministic_policy_gradient(
            case["states"], actor=case["actor"].numpy_actor(), critic=case["critic"].numpy_critic()
        )
    )


DETERMINISTIC_POLICY_GRADIENT_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "sign_flipped",
        "returns the gradient of the actor loss, ∇θ(−mean Q), instead of the ascent direction "
        "∇θ mean Q: the sign is flipped",
        "negate it, or differentiate mean Q rather than the loss",
        lambda c: [-g for g in _dpg(c)],
    ),
    BugHypothesis(
        "sum_instead_of_mean",
        "sums the per-sample gradients instead of averaging them",
        "divide by the batch size (differentiate a mean, not a sum)",
        lambda c: [g * np.shape(c["states"])[0] for g in _dpg(c)],
    ),
    BugHypothesis(
        "no_gradient",
        "returns zeros: the action was detached before the critic, so no gradient reaches "
        "the actor",
        "do not detach actor(states) before passing it to the critic",
        lambda c: [np.zeros_like(g) for g in _dpg(c)],
    ),
)


def _bench_deterministic_policy_gradient(B: int) -> Case:
    return _bench_actor_loss(B)


DETERMINISTIC_POLICY_GRADIENT = Equation(
    name="deterministic_policy_gradient",
    title="Deterministic policy gradient",
    section="3.4.2",
    formula=r"\Delta \theta^{\pi} = \frac{1}{N} \sum_{i} \nabla_{a} Q(s_i, a; \theta^{Q})"
    r"\big|_{a = \pi(s_i; \theta^{\pi})} \nabla_{\theta^{\pi}} \pi(s_i; \theta^{\pi})",
    symbols=(
        Symbol("s", "states", "states, [B, F]"),
        Symbol(r"\pi", "actor", "actor; its parameters are θ^π"),
        Symbol("Q", "critic", "critic"),
        Symbol(r"\Delta\theta^\pi", "(result)", "one array per actor parameter"),
    ),
    citation="Silver et al. (2014), Theorem 1; Lillicrap et al. (2016), eq. 6",
    cases=dpg_cases,
    positional=("states",),
    keyword=("actor", "critic"),
    tolerance=UlpTolerance(
        64,
        network_scale("critic", "actor", "states"),
        "float32 backpropagation through both networks against an explicit float64 chain rule: "
        "each factor of the chain rounds, amplified by the networks' magnitudes.",
    ),
    notes=(
        "The reference multiplies explicit Jacobians (∇_a Q from the critic, ∇_θ π from the "
        "actor); the torch implementation differentiates actor_loss with autograd.",
    ),
    related=("actor_loss",),
    contract=Contract(grad_untouched=("critic",), critic_at=("critic", "actor", "states")),
    bugs=DETERMINISTIC_POLICY_GRADIENT_BUGS,
    benchmark=Benchmark(_bench_deterministic_policy_gradient),
)


EQUATIONS: tuple[Equation, ...] = (ACTOR_LOSS, DETERMINISTIC_POLICY_GRADIENT)
