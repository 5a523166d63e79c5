"""What one check of a whole update step is run on: a *step case*, and the Hypothesis strategies that
draw them.

A step case holds, in NumPy float64 (of float32-exact values), everything the kit hands a user's
update step: two replay batches (the step is called twice, the second time on the second batch, so
that gradients carried over from the first call show), the parameters of every network, and γ (and
τ for DDPG). The online and the target networks are drawn independently, so that a target computed
with the wrong network gives a different number; every batch row is one of the four combinations of
``terminated`` and ``truncated``, so that rows truncated by a time limit (which bootstrap) and rows
terminated at the time limit (which do not) both occur.

This module uses NumPy only: the diagnosis' bug formulas read these cases without torch.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
from collections.abc import Iterator, Mapping
from contextvars import ContextVar
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import NDArray

from rlverify.registry.cases import MLPParams
from rlverify.registry.strategies import float_arrays, floats, index_arrays

Arrays = list[NDArray[np.float64]]
"""The parameters of one network, in ``module.parameters()`` order."""

__all__ = [
    "GRID",
    "STORED_GAMMA",
    "STORED_TAU",
    "STORED_WIDTH",
    "Arrays",
    "BatchArrays",
    "Shape",
    "StepCase",
    "actor_updates",
    "batches",
    "calls_per_case",
    "coefficients",
    "distinct_seeds",
    "no_near_ties",
    "seeded_mlp",
    "step_cases",
    "stored_networks",
    "with_parameters",
]

STORED_GAMMA = 0.9
STORED_TAU = 0.37
"""γ and τ of the case a stored batch is judged on (see ``StepAlgorithm.stored_case``): values no
library uses as a default, so that a step reading its own default instead of the argument shows."""
STORED_WIDTH = 4
"""The hidden width of the networks of a stored batch's case."""


def actor_updates(case: StepCase, call: int) -> bool:
    """Whether the step's ``call``-th call (from 0) updates the actor and the targets: every
    call, unless the case has a ``policy_delay``; then the calls whose update count
    ``n_updates = call + 1`` is a multiple of it (Stable-Baselines3's
    ``_n_updates % policy_delay == 0``)."""
    if case.policy_delay is None:
        return True
    return (call + 1) % case.policy_delay == 0


@dataclass(frozen=True)
class BatchArrays:
    """One replay batch, as NumPy arrays: the fields of :class:`rlverify.testing.Batch`."""

    observations: NDArray[np.float64]
    """``[B, F]``."""
    actions: NDArray[np.float64] | NDArray[np.int64]
    """``[B]`` int64 indices (DQN) or ``[B, A]`` floats in [-1, 1] (DDPG)."""
    rewards: NDArray[np.float64]
    """``[B]``."""
    next_observations: NDArray[np.float64]
    """``[B, F]``."""
    terminated: NDArray[np.bool_]
    """``[B]``: the episode ended in a terminal state; the target does not bootstrap."""
    truncated: NDArray[np.bool_]
    """``[B]``: a time limit cut the episode; unless also terminated, the target bootstraps."""

    @property
    def size(self) -> int:
        return int(self.rewards.shape[0])


@dataclass(frozen=True)
class StepCase:
    """Everything one run of a user's update step is given (see the module docstring)."""

    algorithm: str
    """The name of its :class:`~rlverify.registry.steps.record.StepAlgorithm`."""
    batches: tuple[BatchArrays, ...]
    """One batch per call of the step."""
    networks: Mapping[str, MLPParams] = field(hash=False)
    """Initial parameters of every network, by the step's keyword for it."""
    gamma: float
    tau: float | None = None
    """The soft-update coefficient; ``None`` for a step that does not update its targets."""
    noises: tuple[NDArray[np.float64], ...] | None = field(default=None, hash=False)
    """The target policy smoothing noise ``ε`` of each call, ``[B, A]``, before clipping."""
    noise_clip: float | None = None
    """The bound ``c`` of the smoothing noise."""
    policy_delay: int | None = None
    """The actor and the targets update on every ``policy_delay``-th call."""
    form: int = 0
    """Which of the algorithm's optimiser layouts (``StepAlgorithm.forms``) the step declares."""
    next_noises: tuple[NDArray[np.float64], ...] | None = field(default=None, hash=False)
    """SAC: the reparameterisation noise ``ε'`` of the next action of each call, ``[B, A]`` (the
    step's ``next_noise``; its ``noise``, at the batch's observations, is :attr:`noises`)."""
    temperature_noises: tuple[NDArray[np.float64], ...] | None = field(default=None, hash=False)
    """SAC: the fresh noise of each call for a temperature loss taken after the actor's step
    (CleanRL's), ``[B, A]``; handed in as ``temperature_noise`` to a step that declares it."""
    scalars: Mapping[str, float] = field(default_factory=dict, hash=False)
    """Parameters a step is handed as a bare 0-d tensor rather than a module (SAC's
    ``log_alpha``), by keyword, with their starting values."""
    alpha: float | None = None
    """SAC: the fixed temperature of a step that declares ``alpha``."""
    target_entropy: float | None = None
    """SAC: the target entropy ``H̄`` of the temperature's loss."""

    @property
    def batch_size(self) -> int:
        return self.batches[0].size


def with_parameters(params: MLPParams, arrays: Arrays) -> MLPParams:
    """The network ``params`` with its parameters replaced by ``arrays`` (``[W1, b1, W2, …]``)."""
    if len(arrays) != 2 * len(params.weights):
        raise ValueError(
            f"the network has {2 * len(params.weights)} parameter tensors, got {len(arrays)}"
        )
    weights = tuple(np.asarray(a, dtype=np.float64) for a in arrays[0::2])
    biases = tuple(np.asarray(a, dtype=np.float64) for a in arrays[1::2])
    return replace(params, weights=weights, biases=biases)


_FLAGS = [(False, False), (True, False), (False, True), (True, True)]
"""(terminated, truncated): running on, terminal, cut by the time limit, terminal at the limit."""


@functools.lru_cache(maxsize=256)
def batches(
    B: int, F: int, *, actions: int | None, action_dim: int | None
) -> st.SearchStrategy[BatchArrays]:
    """Batches of one shape (built once per shape: a strategy validates itself on first use, which
    costs more than drawing from it)."""
    action: st.SearchStrategy[NDArray[np.float64]] | st.SearchStrategy[NDArray[np.int64]]
    if action_dim is not None:
        action = float_arrays((B, action_dim), -1.0, 1.0)
    else:
        action = index_arrays(B, actions or 1)

    def build(
        flags: list[tuple[bool, bool]],
        observations: NDArray[np.float64],
        actions: NDArray[np.float64] | NDArray[np.int64],
        rewards: NDArray[np.float64],
        moves: NDArray[np.float64],
    ) -> BatchArrays:
        # s' = s + a move of 1/4 to 1 in each feature, rounded to float32: a transition goes
        # somewhere, so a bug that reads s where s' belongs always changes something.
        next_observations = (observations + moves).astype(np.float32).astype(np.float64)
        return BatchArrays(
            observations=observations,
            actions=actions,
            rewards=rewards,
            next_observations=next_observations,
            terminated=np.array([t for t, _ in flags], dtype=np.bool_),
            truncated=np.array([c for _, c in flags], dtype=np.bool_),
        )

    return st.builds(
        build,
        st.lists(st.sampled_from(_FLAGS), min_size=B, max_size=B),
        float_arrays((B, F), -2.0, 2.0),
        action,
        float_arrays(B, -5.0, 5.0),
        hnp.arrays(
            np.float64,
            (B, F),
            elements=st.one_of(floats(0.25, 1.0), floats(-1.0, -0.25)),
        ),
    )


def coefficients() -> st.SearchStrategy[float]:
    """γ or τ: float32 values in (0, 1], 1 included. 0 is left out: at γ = 0 or τ = 0 most wiring
    bugs change nothing, so a counterexample needs a nonzero one anyway."""
    return st.one_of(st.just(1.0), floats(0.05, 1.0))


GRID = 64.0
"""Network weights are multiples of 1/64 in [-1, 1]: float32-exact, and short in a report."""


def seeded_mlp(
    seed: int,
    sizes: list[int],
    *,
    output_activation: Literal["tanh", "identity"] = "identity",
    state_features: int | None = None,
) -> MLPParams:
    """An MLP of the given layer sizes, weights drawn from ``seed`` on the :data:`GRID`."""
    rng = np.random.default_rng(seed)
    weights, biases = [], []
    for fan_in, fan_out in itertools.pairwise(sizes):
        weights.append(np.round(rng.uniform(-1.0, 1.0, (fan_out, fan_in)) * GRID) / GRID)
        biases.append(np.round(rng.uniform(-1.0, 1.0, fan_out) * GRID) / GRID)
    return MLPParams(tuple(weights), tuple(biases), "tanh", output_activation, state_features)


def distinct_seeds(count: int) -> st.SearchStrategy[list[int]]:
    """Distinct seeds, so that an online network and its target never share their weights."""
    return st.lists(st.integers(0, 2**32 - 1), min_size=count, max_size=count, unique=True)


@dataclass(frozen=True)
class Shape:
    """The drawn shape of a step case, which an algorithm's ``draw_case`` fills in."""

    batch: int
    """``B``, the rows of each batch."""
    features: int
    """``F``, the observation features."""
    hidden: list[int]
    """The hidden layer widths of every network (none or one)."""
    calls: int
    """How many times the step is called (an algorithm may call it more often)."""
    form: int = 0
    """The optimiser layout (``StepAlgorithm.forms``) the step declares."""


_CALLS: ContextVar[int] = ContextVar("rlverify_step_calls", default=0)


@contextlib.contextmanager
def calls_per_case(calls: int) -> Iterator[None]:
    """The step cases drawn inside the block call the step at least ``calls`` times (a step that
    updates its target every N calls is called a multiple of N times, so that a step that counts
    its own calls across cases updates on the calls the kit predicts)."""
    token = _CALLS.set(calls)
    try:
        yield
    finally:
        _CALLS.reset(token)


@st.composite
def step_cases(
    draw: st.DrawFn,
    algorithm: str,
    *,
    max_batch: int = 6,
    max_features: int = 3,
    max_width: int = 4,
    calls: int = 2,
    form: int = 0,
) -> StepCase:
    """Step cases for ``algorithm``: batches of 1 to ``max_batch`` rows (1 is drawn often: broadcast
    bugs hide there; and 3, since Hypothesis shrinks toward 1), 1 to ``max_features`` observation
    features, networks with no or one hidden tanh layer of up to ``max_width`` units, for a step
    that declares optimiser layout ``form``.

    The batches' numbers are drawn by Hypothesis (and shrink); each network's weights come from a
    drawn seed (multiples of 1/64 in [-1, 1]), so that every network is generic and online and
    target weights always differ: a shrunk all-zero network would hide most wiring bugs, and drawing
    every weight would cost most of the time of a check.
    """
    from rlverify.registry.steps.algorithms import step_algorithm

    record = step_algorithm(algorithm)
    if not 0 <= form < len(record.forms):
        raise ValueError(
            f"form must be one of 0 to {len(record.forms) - 1} for {algorithm!r}, got {form!r}"
        )
    B = draw(st.one_of(st.sampled_from([1, 3]), st.integers(1, max_batch)))
    F = draw(st.integers(1, max_features))
    width = draw(st.integers(0, max_width))
    calls = max(calls, _CALLS.get())
    case = record.draw_case(draw, Shape(B, F, [width] if width else [], calls, form))
    return replace(case, form=form) if form else case


def stored_networks(
    layers: Mapping[str, list[int]], *, actors: tuple[str, ...], features: int
) -> dict[str, MLPParams]:
    """The networks of a stored batch's case: the ``k``-th of ``layers`` (from 1) seeded ``k``,
    with its layer sizes; ``actors`` are tanh policies, a network whose input is wider than the
    ``features`` of a state a critic, any other a Q-network."""
    networks = {}
    for seed, (name, sizes) in enumerate(layers.items(), start=1):
        if name in actors:
            networks[name] = seeded_mlp(seed, sizes, output_activation="tanh")
        elif sizes[0] > features:
            networks[name] = seeded_mlp(seed, sizes, state_features=features)
        else:
            networks[name] = seeded_mlp(seed, sizes)
    return networks


def no_near_ties(values: NDArray[np.float64]) -> bool:
    if values.shape[1] < 2:
        return True
    top = np.sort(values, axis=1)[:, -2:]
    return bool(np.all(top[:, 1] - top[:, 0] > 1e-4 * (1.0 + np.abs(top[:, 1]))))
