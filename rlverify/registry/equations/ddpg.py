"""The DDPG and TD3 critic targets and the critic loss (handout §3.4.1): one section per
equation, with its input strategy, bugs, tolerance, benchmark inputs and record."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.bugs import BugHypothesis, bootstrap, loss_bugs, target_bugs
from rlverify.registry.cases import Case, bench_mlp, bench_normal
from rlverify.registry.equations._shared import (
    DONE,
    GAMMA,
    LOSS_GRADIENT_WHY,
    MISPLACED_SQUARE,
    NO_TERMINAL,
    REWARD,
    bench_actor_critic,
    critic_values,
    mse_loss_tolerance,
    state_action_sizes,
)
from rlverify.registry.record import Benchmark, Contract, Equation, GradientCheck, Symbol
from rlverify.registry.strategies import (
    batch_sizes,
    bool_arrays,
    float_arrays,
    floats,
    mlp_params,
    unit_interval,
)
from rlverify.registry.tolerance import Outputs, UlpTolerance, network_scale, scale_of, sum_scale

__all__ = ["critic_loss_cases", "ddpg_target_cases", "td3_target_cases"]


# --- ddpg_critic_target --------------------------------------------------------------------------


@st.composite
def ddpg_target_cases(draw: st.DrawFn) -> Case:
    B, F, A = draw(state_action_sizes())
    return {
        "reward": draw(float_arrays(B, -10.0, 10.0)),
        "next_state": draw(float_arrays((B, F), -2.0, 2.0)),
        "terminated": draw(bool_arrays(B)),
        "target_actor": draw(mlp_params(F, A, output_activation="tanh")),
        "target_critic": draw(mlp_params(F + A, 1, state_features=F)),
        "gamma": draw(unit_interval()),
    }


def _ddpg_values(
    case: Case, *, swapped: bool = False, zero_action: bool = False
) -> NDArray[np.float64]:
    s2 = case["next_state"]
    actions = case["target_actor"].numpy_actor()(s2)
    if zero_action:
        actions = np.zeros_like(actions)
    return critic_values(case["target_critic"], s2, actions, swapped=swapped)


DDPG_CRITIC_TARGET_BUGS: tuple[BugHypothesis, ...] = (
    *target_bugs(_ddpg_values),
    BugHypothesis(
        "critic_arguments_swapped",
        "calls the target critic as Q′(π′(s′), s′): the state and action arguments are swapped "
        "(a wrong action)",
        "target_critic(next_state, target_actor(next_state))",
        lambda c: bootstrap(c, _ddpg_values(c, swapped=True)),
    ),
    BugHypothesis(
        "zero_action",
        "evaluates the target critic at a zero action instead of π′(s′) (a wrong action)",
        "target_critic(next_state, target_actor(next_state))",
        lambda c: bootstrap(c, _ddpg_values(c, zero_action=True)),
    ),
)


def _bench_ddpg_critic_target(B: int) -> Case:
    rng = np.random.default_rng(0)
    actor, critic = bench_actor_critic(rng)
    return {
        "reward": bench_normal(rng, B),
        "next_state": bench_normal(rng, (B, 3)),
        "terminated": rng.random(B) < 0.1,
        "target_actor": actor,
        "target_critic": critic,
        "gamma": 0.99,
    }


def _critic_target_scale(case: Case) -> float:
    return scale_of([case["reward"]]) + network_scale("target_critic", "target_actor")(case)


DDPG_CRITIC_TARGET = Equation(
    name="ddpg_critic_target",
    title="DDPG critic target",
    section="3.4.1",
    formula=r"y_i = r_i + \gamma (1 - d_i)\, Q'\bigl(s'_i, \pi'(s'_i; \theta^{\pi'});"
    r" \theta^{Q'}\bigr)",
    handout_formula=r"r + \gamma Q(s', \pi(s'; \theta^{\pi'}); \theta^{Q'})",
    erratum=NO_TERMINAL,
    symbols=(
        REWARD,
        Symbol("s'", "next_state", "next states, [B, F]"),
        DONE,
        Symbol(r"\pi'", "target_actor", "target actor, states [B, F] → actions [B, A]"),
        Symbol("Q'", "target_critic", "target critic, (states, actions) → [B] or [B, 1]"),
        GAMMA,
    ),
    citation="Lillicrap et al. (2016), Continuous control with deep RL, Algorithm 1",
    cases=ddpg_target_cases,
    positional=("reward", "next_state", "terminated"),
    columns=("reward", "terminated"),
    keyword=("target_actor", "target_critic", "gamma"),
    tolerance=UlpTolerance(
        16,
        _critic_target_scale,
        "two small networks in float32: each layer's rounding is amplified by at most "
        "1 + Σ|W| + |b| of every later layer.",
    ),
    contract=Contract(
        result_without_gradient=True,
        grad_untouched=("target_actor", "target_critic"),
        critic_at=("target_critic", "target_actor", "next_state"),
    ),
    bugs=DDPG_CRITIC_TARGET_BUGS,
    benchmark=Benchmark(_bench_ddpg_critic_target),
)


# --- td3_critic_target ---------------------------------------------------------------------------


@st.composite
def td3_target_cases(draw: st.DrawFn) -> Case:
    """A TD3 target case: one to three target critics, noise up to twice the clip (so both the noise
    clip and the action clip are reached), ``noise_clip`` 0, ½ or any float32 in [0, 1]."""
    B, F, A = draw(state_action_sizes())
    critics = draw(st.integers(1, 3))
    return {
        "reward": draw(float_arrays(B, -10.0, 10.0)),
        "next_state": draw(float_arrays((B, F), -2.0, 2.0)),
        "terminated": draw(bool_arrays(B)),
        "noise": draw(float_arrays((B, A), -2.0, 2.0)),
        "target_actor": draw(mlp_params(F, A, output_activation="tanh")),
        "target_critics": [draw(mlp_params(F + A, 1, state_features=F)) for _ in range(critics)],
        "gamma": draw(unit_interval()),
        "noise_clip": draw(st.one_of(st.sampled_from([0.0, 0.5]), floats(0.0, 1.0))),
    }


def _td3_values(
    case: Case,
    *,
    smooth: bool = True,
    clip_noise: bool = True,
    clip_action: bool = True,
    reduce: Callable[[NDArray[np.float64]], NDArray[np.float64]] = lambda q: q.min(axis=0),
    bound: float = 1.0,
) -> NDArray[np.float64]:
    """The critics' values at the smoothed next action, reduced over the critics, with one step of
    the recipe changed."""
    s2 = np.asarray(case["next_state"], dtype=np.float64)
    c = case["noise_clip"]
    action = case["target_actor"].numpy_actor()(s2)
    if smooth:
        noise = np.asarray(case["noise"], dtype=np.float64)
        action = action + (np.clip(noise, -c, c) if clip_noise else noise)
    if clip_action:
        action = np.clip(action, -bound, bound)
    q = np.stack([critic_values(critic, s2, action) for critic in case["target_critics"]])
    return np.asarray(reduce(q), dtype=np.float64)


TD3_CRITIC_TARGET_BUGS: tuple[BugHypothesis, ...] = (
    *target_bugs(_td3_values),
    BugHypothesis(
        "no_target_smoothing",
        "evaluates the critics at π′(s′) without the noise: no target policy smoothing (DDPG's "
        "target with clipped double Q)",
        "add the clipped noise to the target action: clip(π′(s′) + clip(ε, −c, c), −1, 1)",
        lambda c: bootstrap(c, _td3_values(c, smooth=False)),
    ),
    BugHypothesis(
        "noise_not_clipped",
        "adds the noise without clipping it to [−c, c]",
        "clip the noise first: noise.clamp(-noise_clip, noise_clip)",
        lambda c: bootstrap(c, _td3_values(c, clip_noise=False)),
    ),
    BugHypothesis(
        "action_not_clipped",
        "leaves the smoothed action outside [−1, 1]: the sum is not clipped to the action bounds",
        "clip the smoothed action: (π′(s′) + clipped noise).clamp(-1, 1)",
        lambda c: bootstrap(c, _td3_values(c, clip_action=False)),
    ),
    BugHypothesis(
        "action_clipped_to_noise_clip",
        "clips the smoothed action to [−c, c] (the noise bound) instead of the action bounds [−1, 1]",
        "clip the noise to [−c, c] and the action to [−1, 1]",
        lambda c: bootstrap(c, _td3_values(c, bound=c["noise_clip"])),
    ),
    BugHypothesis(
        "max_over_critics",
        "takes the largest of the target critics' values instead of the smallest",
        "min over the critics: torch.min(q1, q2)",
        lambda c: bootstrap(c, _td3_values(c, reduce=lambda q: q.max(axis=0))),
    ),
    BugHypothesis(
        "mean_over_critics",
        "averages the target critics' values instead of taking the smallest",
        "min over the critics: torch.min(q1, q2)",
        lambda c: bootstrap(c, _td3_values(c, reduce=lambda q: q.mean(axis=0))),
    ),
    BugHypothesis(
        "first_critic_only",
        "uses the first target critic alone: no clipped double Q",
        "the smallest value over every target critic",
        lambda c: bootstrap(c, _td3_values(c, reduce=lambda q: q[0])),
    ),
)


def _td3_target_scale(case: Case) -> float:
    return scale_of([case["reward"]]) + network_scale("target_critics", "target_actor")(case)


def _bench_td3_critic_target(B: int) -> Case:
    rng = np.random.default_rng(0)
    actor, critic = bench_actor_critic(rng)
    second = bench_mlp(rng, [4, 32, 32, 1], critic_state=3)
    return {
        "reward": bench_normal(rng, B),
        "next_state": bench_normal(rng, (B, 3)),
        "terminated": rng.random(B) < 0.1,
        "noise": 0.2 * bench_normal(rng, (B, 1)),
        "target_actor": actor,
        "target_critics": [critic, second],
        "gamma": 0.99,
        "noise_clip": 0.5,
    }


TD3_CRITIC_TARGET = Equation(
    name="td3_critic_target",
    title="TD3 critic target (clipped double Q, target policy smoothing)",
    section=None,
    formula=r"y_i = r_i + \gamma (1 - d_i) \min_k Q'_k\bigl(s'_i, \tilde a_i\bigr), \quad"
    r" \tilde a_i = \operatorname{clip}\bigl(\pi'(s'_i) + \operatorname{clip}(\varepsilon_i, -c, c),"
    r" -1, 1\bigr)",
    symbols=(
        REWARD,
        Symbol("s'", "next_state", "next states, [B, F]"),
        DONE,
        Symbol(r"\varepsilon", "noise", "target policy noise before clipping, [B, A]"),
        Symbol(r"\pi'", "target_actor", "target actor, states [B, F] → actions [B, A] in [−1, 1]"),
        Symbol(
            "Q'_k",
            "target_critics",
            "one or more target critics, each (states, actions) → [B] or [B, 1]",
        ),
        GAMMA,
        Symbol("c", "noise_clip", "bound of the noise, ≥ 0"),
    ),
    citation="Fujimoto, van Hoof & Meger (2018), Addressing function approximation error in "
    "actor-critic methods, Algorithm 1; Stable-Baselines3's TD3 (actions in [−1, 1])",
    cases=td3_target_cases,
    positional=("reward", "next_state", "terminated", "noise"),
    columns=("reward", "terminated"),
    keyword=("target_actor", "target_critics", "gamma", "noise_clip"),
    tolerance=UlpTolerance(
        16,
        _td3_target_scale,
        "an actor and up to three critics in float32: each layer's rounding is amplified by at "
        "most 1 + Σ|W| + |b| of every later layer; the two clips and the min add no error "
        "(they are 1-Lipschitz).",
    ),
    notes=(
        "The noise comes in as an argument, unclipped, so the target is deterministic and "
        "checkable; the agent draws it (Fujimoto et al. use σ = 0.2, c = 0.5).",
        "With one critic and a noise clip of 0 this is the DDPG target with actions clipped "
        "to [−1, 1].",
    ),
    related=("ddpg_critic_target",),
    contract=Contract(
        result_without_gradient=True,
        grad_untouched=("target_actor", "target_critics"),
        critics=("target_critics",),
    ),
    bugs=TD3_CRITIC_TARGET_BUGS,
    benchmark=Benchmark(_bench_td3_critic_target),
)


# --- critic_loss ---------------------------------------------------------------------------------


@st.composite
def critic_loss_cases(draw: st.DrawFn) -> Case:
    B = draw(batch_sizes())
    return {"q_values": draw(float_arrays(B)), "target": draw(float_arrays(B))}


CRITIC_LOSS_BUGS: tuple[BugHypothesis, ...] = tuple(
    loss_bugs(lambda c: np.asarray(c["q_values"], dtype=np.float64), all_actions=False)
)


def _bench_critic_loss(B: int) -> Case:
    rng = np.random.default_rng(0)
    return {"q_values": bench_normal(rng, B), "target": bench_normal(rng, B)}


def _critic_loss_gradient(case: Case) -> Outputs:
    """∂L/∂Q_i = 2/B (Q_i − y_i)."""
    q, y = case["q_values"], case["target"]
    return [2.0 / q.shape[0] * (q - y)]


CRITIC_LOSS = Equation(
    name="critic_loss",
    title="DDPG critic loss (mean squared Bellman error)",
    section="3.4.1",
    formula=r"\mathcal{L}_{critic}(\theta^Q) = \frac{1}{N} \sum_i \bigl(Q(s_i, a_i; \theta^Q) -"
    r" y_i\bigr)^2",
    handout_formula=r"\mathcal{L}_{critic}(\theta^Q) = \frac{1}{N} \sum_{i} \left(Q(s, a; "
    r"\theta^Q) - (r + \gamma Q(s', \pi(s'; \theta^{\pi'}); \theta^{Q'}))^2 \right)",
    erratum=MISPLACED_SQUARE.format(printed="(Q − (r + γ Q')²)"),
    symbols=(
        Symbol(r"Q(s, a; \theta^Q)", "q_values", "critic values of the taken actions, [B]"),
        Symbol("y", "target", "regression targets, [B]; no gradient flows into them"),
    ),
    citation="Lillicrap et al. (2016), Algorithm 1",
    cases=critic_loss_cases,
    positional=("q_values", "target"),
    columns=("q_values", "target"),
    keyword=(),
    tolerance=mse_loss_tolerance(),
    related=("ddpg_critic_target",),
    contract=Contract(
        no_gradient_into=("target",),
        gradient=GradientCheck(
            "q_values",
            _critic_loss_gradient,
            UlpTolerance(8, sum_scale("q_values", "target"), LOSS_GRADIENT_WHY),
        ),
    ),
    bugs=CRITIC_LOSS_BUGS,
    benchmark=Benchmark(_bench_critic_loss),
)


EQUATIONS: tuple[Equation, ...] = (DDPG_CRITIC_TARGET, TD3_CRITIC_TARGET, CRITIC_LOSS)
