"""The registry of equations: one record per equation of the handout.

A record holds everything known about an equation: its formula (as it should read, and as the handout
prints it where the two differ), what each symbol is called in the code, the citation, the NumPy
reference, the name of the torch implementation, the Hypothesis strategy of its inputs, how a case
becomes the arguments of each backend, and the tolerance of the cross-check with the reason for it.

The cross-check tests, ``rlverify verify``, :mod:`rlverify.testing` and the documentation are all
driven from :data:`EQUATIONS`: adding an equation is adding one record.

This module does not import torch; the torch implementation and torch arguments are built on demand.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify import reference
from rlverify.testing import bugs
from rlverify.testing import strategies as cases
from rlverify.testing.bugs import BugHypothesis
from rlverify.testing.strategies import Case, MLPParams, scale_of

__all__ = [
    "EQUATIONS",
    "Backend",
    "BinomialTolerance",
    "Comparison",
    "Contract",
    "DType",
    "Equation",
    "GradientCheck",
    "Outputs",
    "Symbol",
    "Tolerance",
    "UlpTolerance",
    "as_outputs",
    "equation_names",
    "get_equation",
]

if TYPE_CHECKING:
    import torch

Backend = Literal["numpy", "torch"]
"""Which library an implementation works in: ``"numpy"`` (the reference's) or ``"torch"``."""
DType = Literal["float32", "float64"]
"""The floating dtype a torch implementation is run in (the reference always works in float64)."""
Outputs = list[NDArray[np.float64]]
"""An implementation's results, normalised: a list of float64 arrays (one per returned value or
updated tensor)."""

_EPS: dict[str, float] = {
    "float32": float(np.finfo(np.float32).eps),
    "float64": float(np.finfo(np.float64).eps),
}


# --- tolerances ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class UlpTolerance:
    """``|got − expected| ≤ ulps · eps(dtype) · scale(case)``, elementwise.

    The bound is absolute, scaled by the magnitude of the inputs: a TD error can cancel to nearly zero,
    where any relative tolerance would fail on rounding alone.
    """

    ulps: float
    scale: Callable[[Case], float]
    why: str

    def bound(self, case: Case, dtype: DType, expected: Outputs) -> list[NDArray[np.float64]]:
        atol = self.ulps * _EPS[dtype] * self.scale(case)
        return [np.full(np.shape(e), atol) for e in expected]

    def describe(self) -> str:
        return f"{self.ulps:g} · eps(dtype) · scale" if self.ulps else "exact"


@dataclass(frozen=True)
class BinomialTolerance:
    """For a sampler: each empirical frequency over ``draws`` samples lies within ``z`` standard errors
    of its exact probability, ``|f − p| ≤ z·sqrt(p(1 − p)/draws) + 1/draws``."""

    draws: int
    z: float
    why: str

    def bound(
        self,
        case: Case,  # noqa: ARG002 (every tolerance takes the same arguments)
        dtype: DType,  # noqa: ARG002
        expected: Outputs,
    ) -> list[NDArray[np.float64]]:
        return [self.z * np.sqrt(p * (1.0 - p) / self.draws) + 1.0 / self.draws for p in expected]

    def describe(self) -> str:
        return f"{self.z:g} standard errors over {self.draws} draws"


Tolerance = UlpTolerance | BinomialTolerance
"""How close an implementation must come to the expected outputs: in ulps for a formula, in standard
errors for a sampler."""


@dataclass(frozen=True)
class Comparison:
    """How far one implementation's outputs are from the expected ones on one case."""

    max_abs_error: float
    max_rel_error: float
    within_tolerance: bool
    worst_excess: float
    """The largest ``|error| − bound``: positive when the tolerance is broken."""


# --- what an implementation must do besides returning the right values ------------------------


@dataclass(frozen=True)
class GradientCheck:
    """The gradient of a scalar result with respect to one argument: a tensor, or the parameters
    of a network (in ``parameters()`` order)."""

    argument: str
    expected: Callable[[Case], Outputs]
    tolerance: Tolerance


@dataclass(frozen=True)
class Contract:
    """The torch contract beyond values, checked by :func:`rlverify.testing.check_equation`.

    Two rules hold for every equation and need no field: arguments other than
    :attr:`Equation.in_place` are not modified, and the in-place argument is written in place (its
    tensors, not a new list).
    """

    result_without_gradient: bool = False
    """The result is a regression target: computed without gradient, so it does not require grad."""
    no_gradient_into: tuple[str, ...] = ()
    """Arguments that no gradient may flow into from the result (the loss's target)."""
    gradient: GradientCheck | None = None
    """The gradient the result must carry, where it is what an optimiser follows."""
    grad_untouched: tuple[str, ...] = ()
    """Network arguments whose ``.grad`` the call leaves as it was."""
    critic_at: tuple[str, str, str] | None = None
    """``(critic, actor, states)``: the critic must be evaluated at ``(states, actor(states))``."""


# --- the record ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Symbol:
    """One symbol of a formula and the argument that carries it in the code."""

    latex: str
    argument: str
    meaning: str


def _to_numpy(value: Any) -> Any:
    if isinstance(value, MLPParams):
        return value.numpy_critic() if value.is_critic else value.numpy_actor()
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, list):
        return [_to_numpy(item) for item in value]
    return value


def _to_torch(value: Any, dtype: torch.dtype) -> Any:
    import torch

    from rlverify.testing.torch_networks import torch_actor, torch_critic

    if isinstance(value, MLPParams):
        return torch_critic(value, dtype) if value.is_critic else torch_actor(value, dtype)
    if isinstance(value, np.ndarray):
        if value.dtype == np.bool_:
            return torch.from_numpy(value.copy())
        if np.issubdtype(value.dtype, np.integer):
            return torch.from_numpy(value.astype(np.int64))
        return torch.from_numpy(value.copy()).to(dtype)
    if isinstance(value, list):
        return [_to_torch(item, dtype) for item in value]
    return value


def as_outputs(result: Any) -> Outputs:
    """An implementation's result as a list of float64 arrays (a scalar or tensor becomes one entry,
    a sequence of arrays or tensors one entry each)."""
    if isinstance(result, (list, tuple)):
        return [entry for item in result for entry in as_outputs(item)]
    if hasattr(result, "detach"):  # a torch tensor, without importing torch here
        result = result.detach().cpu().double().numpy()
    return [np.array(result, dtype=np.float64)]


@dataclass(frozen=True)
class Equation:
    """One equation of the handout, with both implementations and its cross-check."""

    name: str
    """The function's name in :mod:`rlverify.reference` and :mod:`rlverify.torch`."""
    title: str
    section: str | None
    """Where the handout gives it; ``None`` for an equation added beyond the handout."""
    formula: str
    """LaTeX of the formula as implemented."""
    symbols: tuple[Symbol, ...]
    citation: str
    cases: Callable[[], st.SearchStrategy[Case]]
    """The Hypothesis strategy of inputs (see :mod:`rlverify.testing.strategies`)."""
    positional: tuple[str, ...]
    """Arguments passed by position, in order."""
    keyword: tuple[str, ...]
    """Keyword-only arguments."""
    tolerance: Tolerance
    handout_formula: str | None = None
    """LaTeX of the formula as the handout prints it, where that differs from :attr:`formula`."""
    erratum: str | None = None
    """Why the implemented formula differs from the printed one."""
    in_place: str | None = None
    """The argument that the torch implementation updates in place (its output), if any."""
    dtypes: tuple[DType, ...] = ("float32", "float64")
    notes: tuple[str, ...] = ()
    oracle: Callable[[Case], Outputs] | None = None
    """The expected outputs of a case; by default, the reference's outputs."""
    prepare: Callable[[Case, Backend, Any], Case] | None = None
    """Turns a case into backend-specific values before conversion (for example a seed into an RNG)."""
    collect: Callable[[Case, Any], Outputs] | None = None
    """Turns an implementation's result into outputs, where :func:`as_outputs` is not enough."""
    related: tuple[str, ...] = field(default=())
    """Names of other records this one builds on."""
    contract: Contract = field(default_factory=Contract)
    """What the torch implementation must do besides returning the right values."""
    bugs: tuple[BugHypothesis, ...] = ()
    """Plausible wrong versions of the formula, by which :mod:`rlverify.testing` names a bug."""

    @property
    def reference(self) -> Callable[..., Any]:
        """The NumPy reference, ``rlverify.reference.<name>``."""
        fn: Callable[..., Any] = getattr(reference, self.name)
        return fn

    @property
    def torch(self) -> Callable[..., Any]:
        """The torch implementation, ``rlverify.torch.<name>`` (imports torch)."""
        fn: Callable[..., Any] = getattr(importlib.import_module("rlverify.torch"), self.name)
        return fn

    def implementation(self, backend: Backend) -> Callable[..., Any]:
        return self.reference if backend == "numpy" else self.torch

    def arguments(
        self, case: Case, backend: Backend, dtype: DType = "float64"
    ) -> tuple[list[Any], dict[str, Any]]:
        """The positional and keyword arguments of ``case`` for ``backend``, freshly built (an
        implementation may modify them without touching the case)."""
        if backend == "torch":
            import torch

            torch_dtype = getattr(torch, dtype)
            prepared = self.prepare(case, backend, torch_dtype) if self.prepare else case
            convert: Callable[[Any], Any] = lambda value: _to_torch(value, torch_dtype)  # noqa: E731
        else:
            prepared = self.prepare(case, backend, np.float64) if self.prepare else case
            convert = _to_numpy
        args = [convert(prepared[name]) for name in self.positional]
        kwargs = {name: convert(prepared[name]) for name in self.keyword}
        return args, kwargs

    def outputs(
        self,
        case: Case,
        result: Any,
        args: Sequence[Any],
        kwargs: dict[str, Any],  # noqa: ARG002 (in-place outputs are positional so far)
        backend: Backend = "numpy",
    ) -> Outputs:
        """The outputs of one call: the in-place argument where the call returned nothing, or
        always on torch, where that argument is the output (whatever else the call returns)."""
        if self.in_place is not None and (result is None or backend == "torch"):
            where = self.positional.index(self.in_place)
            result = args[where]
        if self.collect is not None:
            return self.collect(case, result)
        return as_outputs(result)

    def run(
        self,
        implementation: Callable[..., Any],
        case: Case,
        backend: Backend,
        dtype: DType = "float64",
    ) -> Outputs:
        """Call ``implementation`` on ``case`` the way ``backend`` expects and return its outputs."""
        args, kwargs = self.arguments(case, backend, dtype)
        result = implementation(*args, **kwargs)
        return self.outputs(case, result, args, kwargs, backend)

    def expected(self, case: Case) -> Outputs:
        """What a correct implementation returns on ``case`` (within :attr:`tolerance`)."""
        if self.oracle is not None:
            return self.oracle(case)
        return self.run(self.reference, case, "numpy")

    def compare(self, case: Case, dtype: DType, expected: Outputs, got: Outputs) -> Comparison:
        """Compare outputs with the expected ones under this equation's tolerance."""
        if len(got) != len(expected) or any(
            np.shape(g) != np.shape(e) for g, e in zip(got, expected)
        ):
            raise ValueError(
                f"{self.name}: expected outputs of shapes {[np.shape(e) for e in expected]}, "
                f"got {[np.shape(g) for g in got]}"
            )
        bounds = self.tolerance.bound(case, dtype, expected)
        max_abs = max_rel = 0.0
        excess = -math.inf
        for e, g, b in zip(expected, got, bounds):
            if e.size == 0:
                continue
            error = np.abs(g - e)
            error = np.where(np.isnan(error), np.inf, error)
            max_abs = max(max_abs, float(np.max(error)))
            with np.errstate(over="ignore", invalid="ignore"):  # a large error over e = 0 is inf
                rel = error / np.maximum(np.abs(e), np.finfo(np.float64).tiny)
            max_rel = max(max_rel, float(np.max(np.where(error == 0, 0.0, rel))))
            excess = max(excess, float(np.max(error - b)))
        return Comparison(max_abs, max_rel, excess <= 0.0, excess)


# --- tolerance scales ---------------------------------------------------------------------------


def _q_learning_scale(case: Case) -> float:
    # Each transition adds at most |r| + |max Q| to a value; errors of N sequential steps add up.
    N = max(1, np.size(case["state"]))
    return N * (scale_of([case["q_table"]]) + N * scale_of([case["reward"]]))


def _td_scale(*names: str) -> Callable[[Case], float]:
    return lambda case: sum(scale_of([case[name]]) for name in names)


def _mse_scale(*names: str) -> Callable[[Case], float]:
    # Summing B squares loses about B ulps of the largest square.
    return lambda case: (
        (np.shape(case[names[0]])[0] + 4) * sum(scale_of([case[name]]) for name in names) ** 2
    )


def _network_scale(*names: str) -> Callable[[Case], float]:
    def scale(case: Case) -> float:
        bound = 1.0
        for name in names:
            value = case[name]
            bound *= value.magnitude() if isinstance(value, MLPParams) else scale_of([value])
        return bound

    return scale


def _critic_target_scale(case: Case) -> float:
    return scale_of([case["reward"]]) + _network_scale("target_critic", "target_actor")(case)


def _update_scale(case: Case) -> float:
    return scale_of(case["target"]) + scale_of(case["online"])


# --- expected gradients ------------------------------------------------------------------------


def _dqn_loss_gradient(case: Case) -> Outputs:
    """∂L/∂Q(s_i, a) = 2/B (Q(s_i, a_i) − y_i) where a = a_i, zero elsewhere."""
    q, a, y = case["q_values"], case["action"], case["target"]
    B = q.shape[0]
    grad = np.zeros_like(q, dtype=np.float64)
    rows = np.arange(B)
    grad[rows, a] = 2.0 / B * (q[rows, a] - y)
    return [grad]


def _critic_loss_gradient(case: Case) -> Outputs:
    """∂L/∂Q_i = 2/B (Q_i − y_i)."""
    q, y = case["q_values"], case["target"]
    return [2.0 / q.shape[0] * (q - y)]


def _actor_loss_gradient(case: Case) -> Outputs:
    """∇θ L_actor = −Δθ, the negated deterministic policy gradient of the reference."""
    dpg = reference.deterministic_policy_gradient(
        case["states"], actor=case["actor"].numpy_actor(), critic=case["critic"].numpy_critic()
    )
    return [-g for g in dpg]


_LOSS_GRADIENT_WHY = "one subtraction and one scaling per entry: a few ulps of |Q| + |y|."


def _huber_scale(case: Case) -> float:
    # Each term h_δ(x) is at most min(δ, |x|)·|x| and its slope at most δ, so rounding x and the
    # term costs a few ulps of min(δ, s)·s with s = |Q| + |y|; the sum over B adds B of those.
    s = _td_scale("q_values", "target")(case)
    return float((np.shape(case["q_values"])[0] + 4) * min(case["delta"], s) * s)


def _huber_loss_gradient(case: Case) -> Outputs:
    """∂L/∂Q(s_i, a) = clip(Q(s_i, a_i) − y_i, −δ, δ) / B where a = a_i, zero elsewhere."""
    q, a, y = case["q_values"], case["action"], case["target"]
    B = q.shape[0]
    grad = np.zeros_like(q, dtype=np.float64)
    rows = np.arange(B)
    grad[rows, a] = np.clip(q[rows, a] - y, -case["delta"], case["delta"]) / B
    return [grad]


def _clip_scale(case: Case) -> float:
    # The norm sums n squares: its relative error, and the coefficient's, is at most about n ulps;
    # the coefficient is at most 1, so each clipped entry is off by n ulps of the largest gradient.
    entries = sum(np.size(g) for g in case["gradients"])
    return (entries + 4) * scale_of(case["gradients"])


# --- ε-greedy: a sampler, checked by its distribution --------------------------------------------

EPSILON_GREEDY_DRAWS = 2000
"""How many times the ε-greedy cross-check samples each row."""


def _epsilon_greedy_prepare(case: Case, backend: Backend, dtype: Any) -> Case:  # noqa: ARG001
    tiled = dict(case)
    tiled["q_values"] = np.repeat(case["q_values"], EPSILON_GREEDY_DRAWS, axis=0)
    if backend == "torch":
        import torch

        tiled["rng"] = torch.Generator().manual_seed(int(case["seed"]))
    else:
        tiled["rng"] = np.random.default_rng(int(case["seed"]))
    return tiled


def _epsilon_greedy_collect(case: Case, result: Any) -> Outputs:
    (actions,) = as_outputs(result)
    B, A = np.shape(case["q_values"])
    if actions.shape != (B * EPSILON_GREEDY_DRAWS,):
        raise ValueError(
            f"epsilon_greedy returned shape {actions.shape} for {B * EPSILON_GREEDY_DRAWS} rows"
        )
    if not np.all((actions >= 0) & (actions < A) & (actions == np.round(actions))):
        raise ValueError(f"epsilon_greedy returned actions outside 0..{A - 1}")
    counts = np.zeros((B, A))
    for row, chosen in enumerate(actions.astype(np.int64).reshape(B, EPSILON_GREEDY_DRAWS)):
        counts[row] = np.bincount(chosen, minlength=A)
    return [counts / EPSILON_GREEDY_DRAWS]


def _epsilon_greedy_distribution(case: Case) -> Outputs:
    """The exact action distribution: ε/A everywhere, plus 1 − ε on the first maximal action."""
    q = case["q_values"]
    B, A = q.shape
    p = np.full((B, A), case["epsilon"] / A)
    p[np.arange(B), np.argmax(q, axis=1)] += 1.0 - case["epsilon"]
    return [p]


# --- the records --------------------------------------------------------------------------------

_GAMMA = Symbol(r"\gamma", "gamma", "discount factor, in [0, 1]")
_REWARD = Symbol("r", "reward", "immediate reward, [B]")
_DONE = Symbol(
    "d", "terminated", "Gymnasium's terminated flag, boolean [B]; truncated transitions bootstrap"
)
_MISPLACED_SQUARE = (
    "The handout prints the square on the target alone, {printed}. That is a misplaced parenthesis: "
    "the text calls it the mean squared error between predicted and target Q-values, so the square "
    "belongs to the whole difference. rlverify implements the mean squared TD error (without rlax's "
    "factor ½)."
)
_NO_TERMINAL = (
    "The handout writes the target without the factor (1 − d). At a terminal state there is no next "
    "state to bootstrap from, so rlverify multiplies the bootstrap term by (1 − d), where d is "
    "Gymnasium's terminated flag (not truncated)."
)

EQUATIONS: tuple[Equation, ...] = (
    Equation(
        name="q_learning_update",
        title="Tabular Q-learning update",
        section="2.4.1",
        formula=r"Q(s, a) \leftarrow Q(s, a) + \alpha \bigl(r + \gamma (1 - d) \max_{a'} Q(s', a')"
        r" - Q(s, a)\bigr)",
        handout_formula=r"Q(s, a) \leftarrow Q(s, a) + \alpha \left(r + \gamma \max_{a'} Q(s', a')"
        r" - Q(s, a)\right)",
        erratum=_NO_TERMINAL,
        symbols=(
            Symbol("Q", "q_table", "table of action values, [S, A]"),
            Symbol("s", "state", "state index, scalar or [N]"),
            Symbol("a", "action", "action index, scalar or [N]"),
            _REWARD,
            Symbol("s'", "next_state", "next-state index, scalar or [N]"),
            _DONE,
            Symbol(r"\alpha", "alpha", "learning rate, in [0, 1]"),
            _GAMMA,
        ),
        citation="Watkins & Dayan (1992), Q-learning; Sutton & Barto (2018), eq. 6.8",
        cases=cases.q_learning_cases,
        positional=("q_table", "state", "action", "reward", "next_state", "terminated"),
        keyword=("alpha", "gamma"),
        tolerance=UlpTolerance(
            8,
            _q_learning_scale,
            "N sequential updates each round once per operation on values of size up to "
            "|Q| + N|r|; the errors of the N steps add up.",
        ),
        notes=(
            "Transitions are applied in order: a later one sees the values an earlier one wrote.",
        ),
        bugs=bugs.Q_LEARNING_UPDATE,
    ),
    Equation(
        name="dqn_td_target",
        title="DQN target with a target network",
        section="2.4.2",
        formula=r"y_i = r_i + \gamma (1 - d_i) \max_{a'} Q(s'_i, a'; \theta^-)",
        handout_formula=r"r + \gamma \max_{a'} Q(s', a'; \theta^{-})",
        erratum=_NO_TERMINAL,
        symbols=(
            _REWARD,
            Symbol(r"Q(s', \cdot; \theta^-)", "next_q_values", "target-network values, [B, A]"),
            _DONE,
            _GAMMA,
        ),
        citation="Mnih et al. (2015), Human-level control through deep RL, Algorithm 1",
        cases=cases.dqn_target_cases,
        positional=("reward", "next_q_values", "terminated"),
        keyword=("gamma",),
        tolerance=UlpTolerance(
            4,
            _td_scale("reward", "next_q_values"),
            "one multiply and one add, each rounded once (γ itself rounds to float32): a few ulps "
            "of |r| + |max Q|.",
        ),
        contract=Contract(result_without_gradient=True),
        bugs=bugs.DQN_TD_TARGET,
    ),
    Equation(
        name="double_dqn_td_target",
        title="Double DQN target",
        section="2.2 (variants)",
        formula=r"y_i = r_i + \gamma (1 - d_i)\, Q\bigl(s'_i, \arg\max_{a'} Q(s'_i, a'; \theta);"
        r" \theta^-\bigr)",
        symbols=(
            _REWARD,
            Symbol(r"Q(s', \cdot; \theta)", "next_q_online", "online-network values, [B, A]"),
            Symbol(r"Q(s', \cdot; \theta^-)", "next_q_target", "target-network values, [B, A]"),
            _DONE,
            _GAMMA,
        ),
        citation="van Hasselt, Guez & Silver (2016), Deep RL with Double Q-learning, eq. 4",
        cases=cases.double_dqn_target_cases,
        positional=("reward", "next_q_online", "next_q_target", "terminated"),
        keyword=("gamma",),
        tolerance=UlpTolerance(
            4,
            _td_scale("reward", "next_q_target"),
            "the argmax is exact (float32 inputs are exact in float64, ties go to the lowest index); "
            "then one multiply and one add.",
        ),
        notes=("The handout names Double DQN among the variants of DQN (§2.2, item 8).",),
        related=("dqn_td_target",),
        contract=Contract(result_without_gradient=True),
        bugs=bugs.DOUBLE_DQN_TD_TARGET,
    ),
    Equation(
        name="dqn_loss",
        title="DQN loss (mean squared TD error)",
        section="2.4.2",
        formula=r"\mathcal{L}(\theta) = \frac{1}{N} \sum_i \bigl(Q(s_i, a_i; \theta) - y_i\bigr)^2",
        handout_formula=r"\mathcal{L}(\theta) = \frac{1}{N} \sum_{i} \left(Q(s, a; \theta) - (r + "
        r"\gamma \max_{a'} Q(s', a'; \theta^{-}))^2 \right)",
        erratum=_MISPLACED_SQUARE.format(printed="(Q − (r + γ max Q')²)"),
        symbols=(
            Symbol(r"Q(s, \cdot; \theta)", "q_values", "online-network values, [B, A]"),
            Symbol("a", "action", "actions taken, integers [B]"),
            Symbol("y", "target", "regression targets, [B]; no gradient flows into them"),
        ),
        citation="Mnih et al. (2015), eq. 2",
        cases=cases.dqn_loss_cases,
        positional=("q_values", "action", "target"),
        keyword=(),
        tolerance=UlpTolerance(
            4,
            _mse_scale("q_values", "target"),
            "B squared differences summed: the rounding error grows with B times the largest square.",
        ),
        related=("dqn_td_target",),
        contract=Contract(
            no_gradient_into=("target",),
            gradient=GradientCheck(
                "q_values",
                _dqn_loss_gradient,
                UlpTolerance(8, _td_scale("q_values", "target"), _LOSS_GRADIENT_WHY),
            ),
        ),
        bugs=bugs.DQN_LOSS,
    ),
    Equation(
        name="ddpg_critic_target",
        title="DDPG critic target",
        section="3.4.1",
        formula=r"y_i = r_i + \gamma (1 - d_i)\, Q'\bigl(s'_i, \pi'(s'_i; \theta^{\pi'});"
        r" \theta^{Q'}\bigr)",
        handout_formula=r"r + \gamma Q(s', \pi(s'; \theta^{\pi'}); \theta^{Q'})",
        erratum=_NO_TERMINAL,
        symbols=(
            _REWARD,
            Symbol("s'", "next_state", "next states, [B, F]"),
            _DONE,
            Symbol(r"\pi'", "target_actor", "target actor, states [B, F] → actions [B, A]"),
            Symbol("Q'", "target_critic", "target critic, (states, actions) → [B] or [B, 1]"),
            _GAMMA,
        ),
        citation="Lillicrap et al. (2016), Continuous control with deep RL, Algorithm 1",
        cases=cases.ddpg_target_cases,
        positional=("reward", "next_state", "terminated"),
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
        bugs=bugs.DDPG_CRITIC_TARGET,
    ),
    Equation(
        name="critic_loss",
        title="DDPG critic loss (mean squared Bellman error)",
        section="3.4.1",
        formula=r"\mathcal{L}_{critic}(\theta^Q) = \frac{1}{N} \sum_i \bigl(Q(s_i, a_i; \theta^Q) -"
        r" y_i\bigr)^2",
        handout_formula=r"\mathcal{L}_{critic}(\theta^Q) = \frac{1}{N} \sum_{i} \left(Q(s, a; "
        r"\theta^Q) - (r + \gamma Q(s', \pi(s'; \theta^{\pi'}); \theta^{Q'}))^2 \right)",
        erratum=_MISPLACED_SQUARE.format(printed="(Q − (r + γ Q')²)"),
        symbols=(
            Symbol(r"Q(s, a; \theta^Q)", "q_values", "critic values of the taken actions, [B]"),
            Symbol("y", "target", "regression targets, [B]; no gradient flows into them"),
        ),
        citation="Lillicrap et al. (2016), Algorithm 1",
        cases=cases.critic_loss_cases,
        positional=("q_values", "target"),
        keyword=(),
        tolerance=UlpTolerance(
            4,
            _mse_scale("q_values", "target"),
            "B squared differences summed: the rounding error grows with B times the largest square.",
        ),
        related=("ddpg_critic_target",),
        contract=Contract(
            no_gradient_into=("target",),
            gradient=GradientCheck(
                "q_values",
                _critic_loss_gradient,
                UlpTolerance(8, _td_scale("q_values", "target"), _LOSS_GRADIENT_WHY),
            ),
        ),
        bugs=bugs.CRITIC_LOSS,
    ),
    Equation(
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
        cases=cases.actor_loss_cases,
        positional=("states",),
        keyword=("actor", "critic"),
        tolerance=UlpTolerance(
            16,
            _network_scale("critic", "actor"),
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
                    _network_scale("critic", "actor", "states"),
                    "float32 backpropagation against the reference's explicit chain rule.",
                ),
            ),
            grad_untouched=("actor", "critic"),
            critic_at=("critic", "actor", "states"),
        ),
        bugs=bugs.ACTOR_LOSS,
    ),
    Equation(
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
        cases=cases.dpg_cases,
        positional=("states",),
        keyword=("actor", "critic"),
        tolerance=UlpTolerance(
            64,
            _network_scale("critic", "actor", "states"),
            "float32 backpropagation through both networks against an explicit float64 chain rule: "
            "each factor of the chain rounds, amplified by the networks' magnitudes.",
        ),
        notes=(
            "The reference multiplies explicit Jacobians (∇_a Q from the critic, ∇_θ π from the "
            "actor); the torch implementation differentiates actor_loss with autograd.",
        ),
        related=("actor_loss",),
        contract=Contract(grad_untouched=("critic",), critic_at=("critic", "actor", "states")),
        bugs=bugs.DETERMINISTIC_POLICY_GRADIENT,
    ),
    Equation(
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
        cases=cases.target_update_cases,
        positional=("target", "online"),
        keyword=("tau",),
        in_place="target",
        tolerance=UlpTolerance(
            2,
            _update_scale,
            "an interpolation θ' + τ(θ − θ'), rounded a couple of times in float32.",
        ),
        bugs=bugs.SOFT_UPDATE,
    ),
    Equation(
        name="hard_update",
        title="Hard target update (copy)",
        section="2.3, step 9",
        formula=r"\theta^- \leftarrow \theta",
        symbols=(
            Symbol(r"\theta^-", "target", "target parameters; torch updates them in place"),
            Symbol(r"\theta", "online", "online parameters, same shapes"),
        ),
        citation="Mnih et al. (2015), Algorithm 1: every C steps reset the target network",
        cases=lambda: cases.target_update_cases(with_tau=False),
        positional=("target", "online"),
        keyword=(),
        in_place="target",
        tolerance=UlpTolerance(0, _update_scale, "a copy is exact."),
        related=("soft_update",),
        bugs=bugs.HARD_UPDATE,
    ),
    Equation(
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
        cases=cases.epsilon_greedy_cases,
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
        notes=(
            "The greedy action is taken with probability 1 − ε + ε/A; ties go to the lowest index.",
        ),
        bugs=bugs.EPSILON_GREEDY,
    ),
    Equation(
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
        cases=cases.linear_schedule_cases,
        positional=("start", "end", "duration", "step"),
        keyword=(),
        dtypes=("float64",),
        tolerance=UlpTolerance(
            4, lambda case: scale_of([case["start"], case["end"]]), "Python floats: a few ulps."
        ),
        notes=(
            "For a decaying schedule this is max(ε_end, ε_0 + t(ε_end − ε_0)/T); the clipped "
            "fraction also serves a rising one.",
        ),
        bugs=bugs.LINEAR_SCHEDULE,
    ),
    # --- beyond the handout: what the agents and the wider ecosystem use --------------------
    Equation(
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
        cases=cases.huber_loss_cases,
        positional=("q_values", "action", "target"),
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
                UlpTolerance(8, _td_scale("q_values", "target"), _LOSS_GRADIENT_WHY),
            ),
        ),
        bugs=bugs.HUBER_TD_LOSS,
    ),
    Equation(
        name="clip_grad_norm",
        title="Gradient clipping by global norm",
        section=None,
        formula=r"g_k \leftarrow g_k \min\Bigl(1, \frac{c}{\lVert g \rVert_2 + \varepsilon}\Bigr),"
        r" \quad \lVert g \rVert_2 = \sqrt{\textstyle\sum_k \lVert g_k \rVert_2^2}",
        symbols=(
            Symbol(
                "g_k",
                "gradients",
                "the gradients, arrays of any shapes; torch scales them in place",
            ),
            Symbol("c", "max_norm", "the largest global norm let through, > 0 (inf: no clipping)"),
            Symbol(r"\varepsilon", "(constant)", "10⁻⁶, torch's, keeps the coefficient finite"),
        ),
        citation="Pascanu, Mikolov & Bengio (2013), On the difficulty of training recurrent neural "
        "networks, Algorithm 1; torch.nn.utils.clip_grad_norm_",
        cases=cases.clip_grad_norm_cases,
        positional=("gradients",),
        keyword=("max_norm",),
        in_place="gradients",
        tolerance=UlpTolerance(
            4,
            _clip_scale,
            "the norm sums the squares of every entry, so it and the coefficient round by up to "
            "about n ulps for n entries; the coefficient is at most 1.",
        ),
        notes=(
            "The reference returns new arrays; the torch implementation scales the tensors in place "
            "and returns the total norm before clipping, as torch.nn.utils.clip_grad_norm_ does, "
            "with the same gradients bit for bit.",
            "One coefficient scales every gradient, so the direction of the whole gradient is kept; "
            "gradients within the cap are left as they are.",
        ),
        bugs=bugs.CLIP_GRAD_NORM,
    ),
)
"""Every equation: the handout's, in its order, then those added beyond it."""

_BY_NAME = {equation.name: equation for equation in EQUATIONS}


def get_equation(name: str) -> Equation:
    """The record called ``name``; a clear error lists the known names otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        known = ", ".join(sorted(_BY_NAME))
        raise KeyError(f"no equation named {name!r}; known: {known}") from None


def equation_names() -> list[str]:
    """The names of every registered equation, in the order of :data:`EQUATIONS`."""
    return [equation.name for equation in EQUATIONS]
