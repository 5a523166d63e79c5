"""The DQN targets and losses (handout §2.4.2, Double DQN, the Huber loss): one section per
equation, with its input strategy, bugs, tolerance, benchmark inputs and record."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.bugs import (
    BugHypothesis,
    bootstrap,
    huber,
    loss_bugs,
    taken,
    target_bugs,
    td_error,
)
from rlverify.registry.cases import Case, bench_normal
from rlverify.registry.equations._shared import (
    DONE,
    GAMMA,
    LOSS_GRADIENT_WHY,
    MISPLACED_SQUARE,
    NO_TERMINAL,
    REWARD,
    mse_loss_tolerance,
)
from rlverify.registry.record import Benchmark, Contract, Equation, GradientCheck, Symbol
from rlverify.registry.strategies import (
    action_counts,
    batch_sizes,
    bool_arrays,
    float_arrays,
    floats,
    index_arrays,
    unit_interval,
)
from rlverify.registry.tolerance import Outputs, UlpTolerance, sum_scale

__all__ = ["double_dqn_target_cases", "dqn_loss_cases", "dqn_target_cases", "huber_loss_cases"]


# --- dqn_td_target -------------------------------------------------------------------------------


@st.composite
def dqn_target_cases(draw: st.DrawFn) -> Case:
    B, A = draw(batch_sizes()), draw(action_counts())
    return {
        "reward": draw(float_arrays(B, -10.0, 10.0)),
        "next_q_values": draw(float_arrays((B, A), ties=True)),
        "terminated": draw(bool_arrays(B)),
        "gamma": draw(unit_interval()),
    }


def _q(case: Case, name: str) -> NDArray[np.float64]:
    return np.asarray(case[name], dtype=np.float64)


DQN_TD_TARGET_BUGS: tuple[BugHypothesis, ...] = (
    *target_bugs(lambda c: _q(c, "next_q_values").max(axis=1)),
    BugHypothesis(
        "max_wrong_axis",
        "takes the max over the batch axis (dim 0) instead of over the actions",
        "max over the actions: next_q_values.max(dim=1).values",
        lambda c: bootstrap(c, _q(c, "next_q_values").max(axis=0)),
    ),
    BugHypothesis(
        "argmax_as_max",
        "bootstraps from the index of the best next action (argmax) instead of its value (max)",
        "use .max(dim=1).values, not .argmax(dim=1)",
        lambda c: bootstrap(c, _q(c, "next_q_values").argmax(axis=1).astype(np.float64)),
    ),
    BugHypothesis(
        "min_instead_of_max",
        "takes the min over the actions instead of the max",
        "use the max over the actions",
        lambda c: bootstrap(c, _q(c, "next_q_values").min(axis=1)),
    ),
    BugHypothesis(
        "mean_instead_of_max",
        "averages the next-state values over the actions instead of taking their max (that is "
        "expected SARSA under a uniform policy, not Q-learning)",
        "use the max over the actions",
        lambda c: bootstrap(c, _q(c, "next_q_values").mean(axis=1)),
    ),
)


def _bench_dqn_td_target(B: int) -> Case:
    rng = np.random.default_rng(0)
    return {
        "reward": bench_normal(rng, B),
        "next_q_values": bench_normal(rng, (B, 4)),
        "terminated": rng.random(B) < 0.1,
        "gamma": 0.99,
    }


DQN_TD_TARGET = Equation(
    name="dqn_td_target",
    title="DQN target with a target network",
    section="2.4.2",
    formula=r"y_i = r_i + \gamma (1 - d_i) \max_{a'} Q(s'_i, a'; \theta^-)",
    handout_formula=r"r + \gamma \max_{a'} Q(s', a'; \theta^{-})",
    erratum=NO_TERMINAL,
    symbols=(
        REWARD,
        Symbol(r"Q(s', \cdot; \theta^-)", "next_q_values", "target-network values, [B, A]"),
        DONE,
        GAMMA,
    ),
    citation="Mnih et al. (2015), Human-level control through deep RL, Algorithm 1",
    cases=dqn_target_cases,
    positional=("reward", "next_q_values", "terminated"),
    columns=("reward", "terminated"),
    keyword=("gamma",),
    tolerance=UlpTolerance(
        4,
        sum_scale("reward", "next_q_values"),
        "one multiply and one add, each rounded once (γ itself rounds to float32): a few ulps "
        "of |r| + |max Q|.",
    ),
    contract=Contract(result_without_gradient=True),
    bugs=DQN_TD_TARGET_BUGS,
    benchmark=Benchmark(_bench_dqn_td_target),
)


# --- double_dqn_td_target ------------------------------------------------------------------------


@st.composite
def double_dqn_target_cases(draw: st.DrawFn) -> Case:
    B, A = draw(batch_sizes()), draw(action_counts())
    return {
        "reward": draw(float_arrays(B, -10.0, 10.0)),
        "next_q_online": draw(float_arrays((B, A), ties=True)),
        "next_q_target": draw(float_arrays((B, A))),
        "terminated": draw(bool_arrays(B)),
        "gamma": draw(unit_interval()),
    }


def _double(case: Case, select: str, evaluate: str) -> NDArray[np.float64]:
    chosen = _q(case, select).argmax(axis=1)
    values = _q(case, evaluate)
    return np.asarray(values[np.arange(values.shape[0]), chosen], dtype=np.float64)


DOUBLE_DQN_TD_TARGET_BUGS: tuple[BugHypothesis, ...] = (
    *target_bugs(lambda c: _double(c, "next_q_online", "next_q_target")),
    BugHypothesis(
        "selects_with_target_network",
        "selects the next action with the target network (max of Q(s′, ·; θ⁻)): that is the plain "
        "DQN target, not Double DQN",
        "select with the online values: next_q_online.argmax(dim=1), then evaluate with the target",
        lambda c: bootstrap(c, _q(c, "next_q_target").max(axis=1)),
    ),
    BugHypothesis(
        "evaluates_with_online_network",
        "evaluates the selected action with the online network (max of Q(s′, ·; θ)) instead of the "
        "target network",
        "evaluate with the target values: next_q_target.gather(1, greedy)",
        lambda c: bootstrap(c, _q(c, "next_q_online").max(axis=1)),
    ),
    BugHypothesis(
        "networks_swapped",
        "selects with the target network and evaluates with the online network: the two roles "
        "are swapped",
        "argmax of next_q_online, evaluated in next_q_target",
        lambda c: bootstrap(c, _double(c, "next_q_target", "next_q_online")),
    ),
)


def _bench_double_dqn_td_target(B: int) -> Case:
    rng = np.random.default_rng(0)
    return {
        "reward": bench_normal(rng, B),
        "next_q_online": bench_normal(rng, (B, 4)),
        "next_q_target": bench_normal(rng, (B, 4)),
        "terminated": rng.random(B) < 0.1,
        "gamma": 0.99,
    }


DOUBLE_DQN_TD_TARGET = Equation(
    name="double_dqn_td_target",
    title="Double DQN target",
    section="2.2 (variants)",
    formula=r"y_i = r_i + \gamma (1 - d_i)\, Q\bigl(s'_i, \arg\max_{a'} Q(s'_i, a'; \theta);"
    r" \theta^-\bigr)",
    symbols=(
        REWARD,
        Symbol(r"Q(s', \cdot; \theta)", "next_q_online", "online-network values, [B, A]"),
        Symbol(r"Q(s', \cdot; \theta^-)", "next_q_target", "target-network values, [B, A]"),
        DONE,
        GAMMA,
    ),
    citation="van Hasselt, Guez & Silver (2016), Deep RL with Double Q-learning, eq. 4",
    cases=double_dqn_target_cases,
    positional=("reward", "next_q_online", "next_q_target", "terminated"),
    columns=("reward", "terminated"),
    keyword=("gamma",),
    tolerance=UlpTolerance(
        4,
        sum_scale("reward", "next_q_target"),
        "the argmax is exact (float32 inputs are exact in float64, ties go to the lowest index); "
        "then one multiply and one add.",
    ),
    notes=("The handout names Double DQN among the variants of DQN (§2.2, item 8).",),
    related=("dqn_td_target",),
    contract=Contract(result_without_gradient=True),
    bugs=DOUBLE_DQN_TD_TARGET_BUGS,
    benchmark=Benchmark(_bench_double_dqn_td_target),
)


# --- dqn_loss ------------------------------------------------------------------------------------


@st.composite
def dqn_loss_cases(draw: st.DrawFn) -> Case:
    B, A = draw(batch_sizes()), draw(action_counts())
    return {
        "q_values": draw(float_arrays((B, A))),
        "action": draw(index_arrays(B, A)),
        "target": draw(float_arrays(B)),
    }


DQN_LOSS_BUGS: tuple[BugHypothesis, ...] = tuple(loss_bugs(taken, all_actions=True))


def _bench_dqn_loss(B: int) -> Case:
    rng = np.random.default_rng(0)
    return {
        "q_values": bench_normal(rng, (B, 4)),
        "action": rng.integers(0, 4, B),
        "target": bench_normal(rng, B),
    }


def _dqn_loss_gradient(case: Case) -> Outputs:
    """∂L/∂Q(s_i, a) = 2/B (Q(s_i, a_i) − y_i) where a = a_i, zero elsewhere."""
    q, a, y = case["q_values"], case["action"], case["target"]
    B = q.shape[0]
    grad = np.zeros_like(q, dtype=np.float64)
    rows = np.arange(B)
    grad[rows, a] = 2.0 / B * (q[rows, a] - y)
    return [grad]


DQN_LOSS = Equation(
    name="dqn_loss",
    title="DQN loss (mean squared TD error)",
    section="2.4.2",
    formula=r"\mathcal{L}(\theta) = \frac{1}{N} \sum_i \bigl(Q(s_i, a_i; \theta) - y_i\bigr)^2",
    handout_formula=r"\mathcal{L}(\theta) = \frac{1}{N} \sum_{i} \left(Q(s, a; \theta) - (r + "
    r"\gamma \max_{a'} Q(s', a'; \theta^{-}))^2 \right)",
    erratum=MISPLACED_SQUARE.format(printed="(Q − (r + γ max Q')²)"),
    symbols=(
        Symbol(r"Q(s, \cdot; \theta)", "q_values", "online-network values, [B, A]"),
        Symbol("a", "action", "actions taken, integers [B]"),
        Symbol("y", "target", "regression targets, [B]; no gradient flows into them"),
    ),
    citation="Mnih et al. (2015), eq. 2",
    cases=dqn_loss_cases,
    positional=("q_values", "action", "target"),
    columns=("action", "target"),
    keyword=(),
    tolerance=mse_loss_tolerance(),
    related=("dqn_td_target",),
    contract=Contract(
        no_gradient_into=("target",),
        gradient=GradientCheck(
            "q_values",
            _dqn_loss_gradient,
            UlpTolerance(8, sum_scale("q_values", "target"), LOSS_GRADIENT_WHY),
        ),
    ),
    bugs=DQN_LOSS_BUGS,
    benchmark=Benchmark(_bench_dqn_loss),
)


# --- huber_td_loss -------------------------------------------------------------------------------


@st.composite
def huber_loss_cases(draw: st.DrawFn) -> Case:
    """A DQN loss case and a ``delta``: 1 (torch's ``smooth_l1_loss``) or any float32 value in
    [0.01, 100], so TD errors (up to 200) fall on both sides of it."""
    return {**draw(dqn_loss_cases()), "delta": draw(st.one_of(st.just(1.0), floats(0.01, 100.0)))}


def _huber_mean(case: Case, *, delta: float | None = None, how: str = "huber") -> Outputs:
    d = case["delta"] if delta is None else delta
    x = td_error(case, taken(case))
    a = np.abs(x)
    per_entry = {
        "huber": huber(x, d),
        "smooth_l1": huber(x, d) / d,  # torch's smooth_l1_loss(beta=δ): h_δ / δ
        "full_square": np.where(a <= d, x**2, d * (a - 0.5 * d)),
        "no_offset": np.where(a <= d, 0.5 * x**2, d * a),
    }[how]
    return [np.array(float(np.mean(per_entry)))]


HUBER_TD_LOSS_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "squared_error",
        "uses the squared TD error (the handout's loss) instead of the Huber loss",
        "quadratic only for |x| ≤ δ, linear beyond: torch.nn.functional.huber_loss(q, y, delta=δ)",
        lambda c: [np.array(float(np.mean(td_error(c, taken(c)) ** 2)))],
    ),
    BugHypothesis(
        "sum_instead_of_mean",
        "sums the Huber losses over the batch instead of averaging them",
        "use .mean(), not .sum()",
        lambda c: [np.array(float(np.sum(huber(td_error(c, taken(c)), c["delta"]))))],
    ),
    BugHypothesis(
        "ignored_delta",
        "ignores δ: the loss turns linear at |x| = 1 whatever δ is",
        "pass delta on: huber_loss(q, y, delta=delta)",
        lambda c: _huber_mean(c, delta=1.0),
    ),
    BugHypothesis(
        "smooth_l1_with_beta",
        "uses smooth_l1_loss(beta=δ), which is the Huber loss divided by δ",
        "use huber_loss(q, y, delta=δ), or multiply smooth_l1_loss(..., beta=δ) by δ",
        lambda c: _huber_mean(c, how="smooth_l1"),
    ),
    BugHypothesis(
        "quadratic_without_half",
        "uses x² instead of ½x² on the quadratic branch (the loss jumps at |x| = δ)",
        "h_δ(x) = ½x² for |x| ≤ δ",
        lambda c: _huber_mean(c, how="full_square"),
    ),
    BugHypothesis(
        "linear_without_offset",
        "uses δ|x| instead of δ(|x| − ½δ) on the linear branch (the loss jumps at |x| = δ)",
        "h_δ(x) = δ(|x| − ½δ) for |x| > δ",
        lambda c: _huber_mean(c, how="no_offset"),
    ),
    BugHypothesis(
        "broadcast",
        "subtracts a [B] target from [B, 1] values: the mean runs over all B×B pairs",
        "squeeze the [B, 1] values (.squeeze(1)) before subtracting the target",
        lambda c: [
            np.array(
                float(
                    np.mean(
                        huber(
                            taken(c)[:, None] - np.asarray(c["target"], dtype=np.float64)[None, :],
                            c["delta"],
                        )
                    )
                )
            )
        ],
    ),
    BugHypothesis(
        "all_actions",
        "regresses every action's value on the target, not only the taken action's",
        "select Q(s, a) of the taken action first: q_values.gather(1, action[:, None])",
        lambda c: [
            np.array(
                float(
                    np.mean(
                        huber(
                            np.asarray(c["q_values"], dtype=np.float64)
                            - np.asarray(c["target"], dtype=np.float64)[:, None],
                            c["delta"],
                        )
                    )
                )
            )
        ],
    ),
)


def _bench_huber_td_loss(B: int) -> Case:
    return {**_bench_dqn_loss(B), "delta": 1.0}


def _huber_scale(case: Case) -> float:
    # Each term h_δ(x) is at most min(δ, |x|)·|x| and its slope at most δ, so rounding x and the
    # term costs a few ulps of min(δ, s)·s with s = |Q| + |y|; the sum over B adds B of those.
    s = sum_scale("q_values", "target")(case)
    return float((np.shape(case["q_values"])[0] + 4) * min(case["delta"], s) * s)


def _huber_loss_gradient(case: Case) -> Outputs:
    """∂L/∂Q(s_i, a) = clip(Q(s_i, a_i) − y_i, −δ, δ) / B where a = a_i, zero elsewhere."""
    q, a, y = case["q_values"], case["action"], case["target"]
    B = q.shape[0]
    grad = np.zeros_like(q, dtype=np.float64)
    rows = np.arange(B)
    grad[rows, a] = np.clip(q[rows, a] - y, -case["delta"], case["delta"]) / B
    return [grad]


HUBER_TD_LOSS = Equation(
    name="huber_td_loss",
    title="Huber TD loss",
    section=None,
    formula=r"\mathcal{L}(\theta) = \frac{1}{N} \sum_i h_\delta\bigl(Q(s_i, a_i; \theta) - y_i\bigr),"
    r" \quad h_\delta(x) = \begin{cases} \tfrac12 x^2 & |x| \le \delta \\"
    r" \delta\,(|x| - \tfrac12 \delta) & \text{otherwise} \end{cases}",
    symbols=(
        Symbol(r"Q(s, \cdot; \theta)", "q_values", "online-network values, [B, A]"),
        Symbol("a", "action", "actions taken, integers [B]"),
        Symbol("y", "target", "regression targets, [B]; no gradient flows into them"),
        Symbol(r"\delta", "delta", "where the loss turns from quadratic to linear, > 0"),
    ),
    citation="Huber (1964), Robust estimation of a location parameter; the loss of "
    "Stable-Baselines3's and Tianshou's DQN (Mnih et al. (2015) clip the error's derivative "
    "to [−1, 1], which is its gradient at δ = 1)",
    cases=huber_loss_cases,
    positional=("q_values", "action", "target"),
    columns=("action", "target"),
    keyword=("delta",),
    tolerance=UlpTolerance(
        4,
        _huber_scale,
        "B terms summed, each at most min(δ, |x|)·|x| with a slope of at most δ: the rounding "
        "grows with B times min(δ, s)·s, s = |Q| + |y|.",
    ),
    notes=(
        "δ = 1 is torch's smooth_l1_loss; for another δ, smooth_l1_loss(beta=δ) is this loss "
        "divided by δ.",
        "Its gradient is the TD error clipped to [−δ, δ], divided by B: a large error pulls no "
        "harder than δ.",
    ),
    related=("dqn_loss",),
    contract=Contract(
        no_gradient_into=("target",),
        gradient=GradientCheck(
            "q_values",
            _huber_loss_gradient,
            UlpTolerance(8, sum_scale("q_values", "target"), LOSS_GRADIENT_WHY),
        ),
    ),
    bugs=HUBER_TD_LOSS_BUGS,
    benchmark=Benchmark(_bench_huber_td_loss),
)


EQUATIONS: tuple[Equation, ...] = (DQN_TD_TARGET, DOUBLE_DQN_TD_TARGET, DQN_LOSS, HUBER_TD_LOSS)
