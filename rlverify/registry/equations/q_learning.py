"""The tabular Q-learning update (handout §2.4.1): its record, input strategy and bugs."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.bugs import BugHypothesis, flat
from rlverify.registry.cases import Case, bench_normal
from rlverify.registry.equations._shared import DONE, GAMMA, NO_TERMINAL, REWARD
from rlverify.registry.record import Benchmark, Equation, Symbol
from rlverify.registry.strategies import (
    action_counts,
    bool_arrays,
    float_arrays,
    index_arrays,
    unit_interval,
)
from rlverify.registry.tolerance import Outputs, UlpTolerance, scale_of

__all__ = ["q_learning_cases"]


# --- q_learning_update ---------------------------------------------------------------------------


@st.composite
def q_learning_cases(draw: st.DrawFn, max_states: int = 6, max_transitions: int = 16) -> Case:
    S = draw(st.integers(1, max_states))
    A = draw(action_counts(4))
    scalar = draw(st.booleans())
    N = 1 if scalar else draw(st.integers(1, max_transitions))
    shape: tuple[int, ...] = () if scalar else (N,)
    return {
        "q_table": draw(float_arrays((S, A), -10.0, 10.0, ties=True)),
        "state": draw(index_arrays(shape, S)),
        "action": draw(index_arrays(shape, A)),
        "reward": draw(float_arrays(shape, -5.0, 5.0)),
        "next_state": draw(index_arrays(shape, S)),
        "terminated": draw(bool_arrays(shape)),
        "alpha": draw(unit_interval()),
        "gamma": draw(unit_interval()),
    }


def _tabular(
    case: Case,
    *,
    mask: str = "1-d",
    use_alpha: bool = True,
    discount_reward: bool = False,
    bootstrap: str = "next",
    mode: str = "sequential",
) -> Outputs:
    Q = np.array(case["q_table"], dtype=np.float64)
    original = Q.copy()
    s, a = flat(case["state"]).astype(int), flat(case["action"]).astype(int)
    r, s2 = flat(case["reward"]), flat(case["next_state"]).astype(int)
    d = flat(case["terminated"])
    alpha, gamma = case["alpha"], case["gamma"]
    m = {"1-d": 1.0 - d, "none": np.ones_like(d), "d": d}[mask]

    def target(table: NDArray[np.float64], i: int) -> float:
        if bootstrap == "next":
            value = table[s2[i]].max()
        elif bootstrap == "current":
            value = table[s[i]].max()
        else:  # the whole table
            value = np.max(table)
        if discount_reward:
            return float(gamma * (r[i] + m[i] * value))
        return float(r[i] + gamma * m[i] * value)

    def step(table: NDArray[np.float64], i: int) -> float:
        t = target(table, i)
        return t if not use_alpha else table[s[i], a[i]] + alpha * (t - table[s[i], a[i]])

    if mode == "sequential":
        for i in range(len(s)):
            Q[s[i], a[i]] = step(Q, i)
    elif mode == "last_write":
        for i in range(len(s)):  # every step reads the original table; a later write wins
            Q[s[i], a[i]] = step(original, i)
    else:  # accumulate: np.add.at over increments computed from the original table
        for i in range(len(s)):
            Q[s[i], a[i]] += step(original, i) - original[s[i], a[i]]
    return [Q]


Q_LEARNING_UPDATE_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "no_terminal_mask",
        "bootstraps through terminal states: the target lacks the factor (1 − d)",
        "multiply γ·max Q(s′, ·) by (1 − terminated)",
        lambda c: _tabular(c, mask="none"),
    ),
    BugHypothesis(
        "inverted_terminal_mask",
        "multiplies the bootstrap term by d instead of (1 − d): bootstraps only at terminal states",
        "use (1 − terminated) (in torch: ~terminated or terminated.logical_not())",
        lambda c: _tabular(c, mask="d"),
    ),
    BugHypothesis(
        "ignored_alpha",
        "ignores α: Q(s, a) is replaced by the target instead of moving a fraction α towards it",
        "Q(s, a) += α·(target − Q(s, a))",
        lambda c: _tabular(c, use_alpha=False),
    ),
    BugHypothesis(
        "simultaneous_update",
        "applies the transitions simultaneously, all computed from the original table, instead of "
        "one after another",
        "loop over the transitions in order; a later one must see what an earlier one wrote",
        lambda c: _tabular(c, mode="last_write"),
    ),
    BugHypothesis(
        "simultaneous_update",
        "applies the transitions simultaneously (accumulated increments computed from the original "
        "table) instead of one after another",
        "loop over the transitions in order; a later one must see what an earlier one wrote",
        lambda c: _tabular(c, mode="accumulate"),
    ),
    BugHypothesis(
        "discounted_reward",
        "discounts the reward too: γ(r + max Q(s′, ·)) instead of r + γ max Q(s′, ·)",
        "only the bootstrap term is discounted",
        lambda c: _tabular(c, discount_reward=True),
    ),
    BugHypothesis(
        "bootstraps_from_current_state",
        "bootstraps from the current state's values max Q(s, ·) instead of the next state's",
        "use q_table[next_state]",
        lambda c: _tabular(c, bootstrap="current"),
    ),
    BugHypothesis(
        "max_wrong_axis",
        "takes the max over the whole table instead of over the next state's actions",
        "max over the actions of one row: q_table[next_state].max()",
        lambda c: _tabular(c, bootstrap="table"),
    ),
)


def _bench_q_learning_update(B: int) -> Case:
    rng, (S, A) = np.random.default_rng(0), (16, 4)
    return {
        "q_table": bench_normal(rng, (S, A)),
        "state": rng.integers(0, S, B),
        "action": rng.integers(0, A, B),
        "reward": bench_normal(rng, B),
        "next_state": rng.integers(0, S, B),
        "terminated": rng.random(B) < 0.1,
        "alpha": 0.1,
        "gamma": 0.99,
    }


def _q_learning_scale(case: Case) -> float:
    # Each transition adds at most |r| + |max Q| to a value; errors of N sequential steps add up.
    N = max(1, np.size(case["state"]))
    return N * (scale_of([case["q_table"]]) + N * scale_of([case["reward"]]))


Q_LEARNING_UPDATE = Equation(
    name="q_learning_update",
    title="Tabular Q-learning update",
    section="2.4.1",
    formula=r"Q(s, a) \leftarrow Q(s, a) + \alpha \bigl(r + \gamma (1 - d) \max_{a'} Q(s', a')"
    r" - Q(s, a)\bigr)",
    handout_formula=r"Q(s, a) \leftarrow Q(s, a) + \alpha \left(r + \gamma \max_{a'} Q(s', a')"
    r" - Q(s, a)\right)",
    erratum=NO_TERMINAL,
    symbols=(
        Symbol("Q", "q_table", "table of action values, [S, A]"),
        Symbol("s", "state", "state index, scalar or [N]"),
        Symbol("a", "action", "action index, scalar or [N]"),
        REWARD,
        Symbol("s'", "next_state", "next-state index, scalar or [N]"),
        DONE,
        Symbol(r"\alpha", "alpha", "learning rate, in [0, 1]"),
        GAMMA,
    ),
    citation="Watkins & Dayan (1992), Q-learning; Sutton & Barto (2018), eq. 6.8",
    cases=q_learning_cases,
    positional=("q_table", "state", "action", "reward", "next_state", "terminated"),
    keyword=("alpha", "gamma"),
    tolerance=UlpTolerance(
        8,
        _q_learning_scale,
        "N sequential updates each round once per operation on values of size up to "
        "|Q| + N|r|; the errors of the N steps add up.",
    ),
    notes=("Transitions are applied in order: a later one sees the values an earlier one wrote.",),
    bugs=Q_LEARNING_UPDATE_BUGS,
    benchmark=Benchmark(_bench_q_learning_update),
)


EQUATIONS: tuple[Equation, ...] = (Q_LEARNING_UPDATE,)
