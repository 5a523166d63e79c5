"""ε-greedy and its linear schedule (handout §2.1.7): one section per equation, with its input
strategy, bugs, tolerance, benchmark inputs and record."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case, as_outputs, bench_normal
from rlverify.registry.record import Backend, Benchmark, Equation, RepeatedCalls, Symbol
from rlverify.registry.strategies import (
    action_counts,
    batch_sizes,
    float_arrays,
    floats,
    unit_interval,
)
from rlverify.registry.tolerance import BinomialTolerance, Outputs, UlpTolerance

__all__ = ["epsilon_greedy_cases", "linear_schedule_cases"]


# --- epsilon_greedy ------------------------------------------------------------------------------


@st.composite
def epsilon_greedy_cases(draw: st.DrawFn) -> Case:
    B, A = draw(batch_sizes(4)), draw(action_counts(5))
    return {
        "q_values": draw(float_arrays((B, A), ties=True)),
        "epsilon": draw(unit_interval()),
        "seed": draw(st.integers(0, 2**32 - 1)),
    }


def _greedy_mix(case: Case, *, explore: float, greedy: NDArray[np.float64]) -> Outputs:
    """With probability ``explore`` a uniform action, otherwise one drawn from ``greedy`` [B, A]."""
    A = np.shape(case["q_values"])[1]
    return [explore / A + (1.0 - explore) * greedy]


def _onehot(index: NDArray[np.int64], A: int) -> NDArray[np.float64]:
    out = np.zeros((len(index), A))
    out[np.arange(len(index)), index] = 1.0
    return out


def _argmax(case: Case) -> NDArray[np.float64]:
    q = np.asarray(case["q_values"])
    return _onehot(q.argmax(axis=1), q.shape[1])


def _exclusive(case: Case) -> Outputs:
    q = np.asarray(case["q_values"])
    A = q.shape[1]
    eps = case["epsilon"]
    greedy = _onehot(q.argmax(axis=1), A)
    if A == 1:
        return [greedy]
    return [(1.0 - eps) * greedy + eps * (1.0 - greedy) / (A - 1)]


def _random_ties(case: Case) -> NDArray[np.float64]:
    q = np.asarray(case["q_values"])
    best = (q == q.max(axis=1, keepdims=True)).astype(np.float64)
    return np.asarray(best / best.sum(axis=1, keepdims=True), dtype=np.float64)


EPSILON_GREEDY_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "inverted_epsilon",
        "explores with probability 1 − ε and exploits with probability ε",
        "explore when rand() < epsilon",
        lambda c: _greedy_mix(c, explore=1.0 - c["epsilon"], greedy=_argmax(c)),
    ),
    BugHypothesis(
        "argmin",
        "exploits the action of lowest value (argmin) instead of the highest",
        "argmax over the actions",
        lambda c: _greedy_mix(
            c,
            explore=c["epsilon"],
            greedy=_onehot(np.asarray(c["q_values"]).argmin(axis=1), np.shape(c["q_values"])[1]),
        ),
    ),
    BugHypothesis(
        "ignored_epsilon",
        "never explores: always greedy",
        "draw a uniform action with probability ε",
        lambda c: [_argmax(c)],
    ),
    BugHypothesis(
        "always_explores",
        "always picks a uniform random action",
        "take the greedy action with probability 1 − ε",
        lambda c: _greedy_mix(c, explore=1.0, greedy=_argmax(c)),
    ),
    BugHypothesis(
        "excludes_greedy_when_exploring",
        "explores among the non-greedy actions only; the contract draws uniformly over all actions",
        "draw the random action from all A actions",
        _exclusive,
    ),
    BugHypothesis(
        "random_tie_break",
        "breaks ties between maximal actions at random; the contract takes the lowest index",
        "argmax (the first maximal index), or document the different convention",
        lambda c: _greedy_mix(c, explore=c["epsilon"], greedy=_random_ties(c)),
    ),
)


def _bench_epsilon_greedy(B: int) -> Case:
    # One draw per row (the cross-check draws EPSILON_GREEDY_DRAWS of each).
    rng = np.random.default_rng(0)
    return {"q_values": bench_normal(rng, (B, 4)), "epsilon": 0.1, "seed": 0, "draws": 1}


EPSILON_GREEDY_DRAWS = 2000
"""How many times the ε-greedy cross-check samples each row."""


def _draws(case: Case) -> int:
    """How many times each row is sampled: :data:`EPSILON_GREEDY_DRAWS`, unless the case says."""
    return int(case.get("draws", EPSILON_GREEDY_DRAWS))


def _epsilon_greedy_prepare(case: Case, backend: Backend, dtype: Any) -> Case:  # noqa: ARG001
    tiled = dict(case)
    tiled["q_values"] = np.repeat(case["q_values"], _draws(case), axis=0)
    if backend == "torch":
        import torch

        tiled["rng"] = torch.Generator().manual_seed(int(case["seed"]))
    else:
        tiled["rng"] = np.random.default_rng(int(case["seed"]))
    return tiled


def _epsilon_greedy_collect(case: Case, result: Any) -> Outputs:
    (actions,) = as_outputs(result)
    B, A = np.shape(case["q_values"])
    draws = _draws(case)
    if actions.shape != (B * draws,):
        raise ValueError(f"epsilon_greedy returned shape {actions.shape} for {B * draws} rows")
    if not np.all((actions >= 0) & (actions < A) & (actions == np.round(actions))):
        raise ValueError(f"epsilon_greedy returned actions outside 0..{A - 1}")
    counts = np.zeros((B, A))
    for row, chosen in enumerate(actions.astype(np.int64).reshape(B, draws)):
        counts[row] = np.bincount(chosen, minlength=A)
    return [counts / draws]


def _one_call(case: Case) -> Case:
    """The case of one call over calls: each row once."""
    return {**case, "draws": 1}


def _over_calls(case: Case, results: Sequence[Any]) -> Outputs:
    """The action frequencies of each row over the calls: the results ``[B]`` stacked as the tiled
    call would hold them (each row's draws together)."""
    B = np.shape(case["q_values"])[0]
    actions = [as_outputs(result)[0] for result in results]
    if any(a.shape != (B,) for a in actions):
        raise ValueError(f"epsilon_greedy returned shapes other than ({B},) over calls")
    tiled = np.stack(actions, axis=1).reshape(-1)
    return _epsilon_greedy_collect({**case, "draws": len(actions)}, tiled)


def _epsilon_greedy_distribution(case: Case) -> Outputs:
    """The exact action distribution: ε/A everywhere, plus 1 − ε on the first maximal action."""
    q = case["q_values"]
    B, A = q.shape
    p = np.full((B, A), case["epsilon"] / A)
    p[np.arange(B), np.argmax(q, axis=1)] += 1.0 - case["epsilon"]
    return [p]


EPSILON_GREEDY = Equation(
    name="epsilon_greedy",
    title="ε-greedy action selection",
    section="2.1.7",
    formula=r"a = \begin{cases} \arg\max_{a'} Q(s, a') & \text{w.p. } 1 - \epsilon \\"
    r" \mathrm{Uniform}\{0, \dots, A - 1\} & \text{w.p. } \epsilon \end{cases}",
    symbols=(
        Symbol("Q(s, ·)", "q_values", "action values, [B, A]"),
        Symbol(r"\epsilon", "epsilon", "exploration rate, in [0, 1]"),
        Symbol("—", "rng", "NumPy Generator (reference) or torch.Generator (torch)"),
    ),
    citation="Sutton & Barto (2018), §2.2; Mnih et al. (2015)",
    cases=epsilon_greedy_cases,
    positional=("q_values",),
    keyword=("epsilon", "rng"),
    tolerance=BinomialTolerance(
        EPSILON_GREEDY_DRAWS,
        6.0,
        "a sampler cannot match another sampler draw for draw; each row is sampled 2000 times "
        "and every action's frequency must lie within 6 standard errors of its exact probability "
        "(a false alarm about once in 10⁹ frequencies).",
    ),
    oracle=_epsilon_greedy_distribution,
    prepare=_epsilon_greedy_prepare,
    collect=_epsilon_greedy_collect,
    repeated_calls=RepeatedCalls(EPSILON_GREEDY_DRAWS, _one_call, _over_calls),
    notes=(
        "The greedy action is taken with probability 1 − ε + ε/A; ties go to the lowest index.",
    ),
    bugs=EPSILON_GREEDY_BUGS,
    benchmark=Benchmark(_bench_epsilon_greedy),
)


# --- linear_schedule -----------------------------------------------------------------------------


@st.composite
def linear_schedule_cases(draw: st.DrawFn) -> Case:
    return {
        "start": draw(floats(-10.0, 10.0)),
        "end": draw(floats(-10.0, 10.0)),
        "duration": draw(st.integers(1, 10_000)),
        "step": draw(st.integers(0, 20_000)),
    }


def _schedule(case: Case, how: str) -> Outputs:
    start, end, T, t = case["start"], case["end"], case["duration"], case["step"]
    if how in ("one_ahead", "one_behind"):
        shifted = t + 1 if how == "one_ahead" else max(t - 1, 0)
        return [np.array(start + (end - start) * min(shifted / T, 1.0))]
    if how == "no_clip":
        return [np.array(start + (end - start) * t / T)]
    if how == "integer_division":
        return [np.array(start + (end - start) * min(t // T, 1))]
    return [np.array(end + (start - end) * min(t / T, 1.0))]  # swapped ends


def _shifted(how: str) -> Callable[[Case], Outputs]:
    return lambda case: _schedule(case, how)


LINEAR_SCHEDULE_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "no_clip",
        "keeps going past the end of the ramp: the fraction t/T is not clipped at 1",
        "fraction = min(step / duration, 1)",
        lambda c: _schedule(c, "no_clip"),
    ),
    BugHypothesis(
        "integer_division",
        "divides with // : the fraction is 0 until the end of the ramp, then 1",
        "use true division, step / duration",
        lambda c: _schedule(c, "integer_division"),
    ),
    *(
        BugHypothesis(
            "off_by_one_step",
            "is one step off: the value of step + 1 or step − 1 (a counter incremented before "
            "the schedule is read, or steps counted from 1)",
            "read the schedule at the step the action is taken in, counting from 0 (ε₀ at step 0)",
            _shifted(how),
        )
        for how in ("one_ahead", "one_behind")
    ),
    BugHypothesis(
        "start_end_swapped",
        "runs from end to start: the two ends are swapped",
        "start + fraction · (end − start)",
        lambda c: _schedule(c, "swapped"),
    ),
)


def _bench_linear_schedule(B: int) -> Case:
    return {"start": 1.0, "end": 0.05, "duration": 10_000, "step": B}


SCHEDULE_ULPS = 9.0
"""The linear schedule's tolerance in ulps of ``max(|start|, |end|)``: the 5.5 of a rearranged
form plus the reference's 3.5 (the record's reason derives them)."""


def _schedule_scale(case: Case) -> float:
    """``max(|start|, |end|)``: what the ramp's roundings are relative to."""
    return max(abs(float(case["start"])), abs(float(case["end"])))


LINEAR_SCHEDULE = Equation(
    name="linear_schedule",
    title="Linear ε schedule",
    section="2.1.7",
    formula=r"\epsilon_t = \epsilon_0 + \min\!\left(\tfrac{t}{T}, 1\right) (\epsilon_{end} -"
    r" \epsilon_0)",
    symbols=(
        Symbol(r"\epsilon_0", "start", "value at step 0"),
        Symbol(r"\epsilon_{end}", "end", "value from step T on"),
        Symbol("T", "duration", "steps of the ramp, ≥ 1"),
        Symbol("t", "step", "current step, ≥ 0"),
    ),
    citation="Mnih et al. (2015), Methods: ε annealed linearly from 1 to 0.1",
    cases=linear_schedule_cases,
    positional=("start", "end", "duration", "step"),
    keyword=(),
    dtypes=("float64",),
    tolerance=UlpTolerance(
        SCHEDULE_ULPS,
        _schedule_scale,
        "float64 arithmetic, conditioned by the ends, not by the result: with "
        "M = max(|ε₀|, |ε_end|), every value a form of the ramp computes (t/T ≤ 1, 1 − t/T, "
        "ε_end − ε₀, the fraction times it, (1 − t/T)·ε₀, the sum) is at most 2M, and each "
        "later operation carries an earlier error forward by a factor of at most 1; so each "
        "rounding adds at most ½ ulp of 2M. The longest correct forms (1 − (1 − t/T) as "
        "Stable-Baselines3's get_linear_fn writes it, or (1 − f)·ε₀ + f·ε_end) round 5.5 times, "
        "at most 5.5 ulps of M from the exact value, the reference's ε₀ + f·(ε_end − ε₀) 3.5: "
        "any two differ by at most 9 ulps of M. Relative to M, not to max(1, M): ends near "
        "zero are judged at their own scale.",
    ),
    notes=(
        "For a decaying schedule this is max(ε_end, ε_0 + t(ε_end − ε_0)/T); the clipped "
        "fraction also serves a rising one.",
    ),
    bugs=LINEAR_SCHEDULE_BUGS,
    benchmark=Benchmark(_bench_linear_schedule),
)


EQUATIONS: tuple[Equation, ...] = (EPSILON_GREEDY, LINEAR_SCHEDULE)
