"""Hypothesis strategies for the inputs of the equations: the building blocks the registry's case
strategies are made of, public for properties of your own.

Every float is drawn from float32 values (``width=32``) and handed over as float64, so a float32 run and
a float64 run of the same case see exactly the same numbers, and the reference sees them without
rounding. Floats are bounded, finite and never subnormal. Batch sizes start at 1, where broadcast bugs
hide, and Hypothesis shrinks toward it.

- numbers: :func:`floats`, :func:`unit_interval` (γ, α, τ, ε), :func:`batch_sizes`,
  :func:`action_counts`;
- arrays: :func:`float_arrays`, :func:`bool_arrays`, :func:`index_arrays`, :func:`q_value_batches`,
  :func:`gradient_lists`;
- RL data: :func:`transitions` (a replay-buffer batch, discrete or continuous actions);
- networks: :func:`mlp_params`, :func:`actor_critic_params` (an actor and a critic that fit each
  other), :func:`gaussian_actor_params` (SAC's actor), :func:`parameter_lists` (target and online
  parameters of matching shapes).

The strategy of each equation's cases lives with its record (:attr:`rlverify.registry.Equation.cases`);
:mod:`rlverify.testing.strategies` gathers them all.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any, Literal

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import NDArray

from rlverify.registry.cases import Case, MLPParams

__all__ = [
    "action_counts",
    "actor_critic_params",
    "batch_sizes",
    "bool_arrays",
    "float_arrays",
    "floats",
    "gaussian_actor_params",
    "gradient_lists",
    "index_arrays",
    "mlp_params",
    "parameter_lists",
    "q_value_batches",
    "transitions",
    "unit_interval",
]


def _float32_inside(bound: float, toward: float) -> float:
    """The float32 value nearest ``bound`` that lies on the side of ``toward`` (or on it)."""
    rounded = np.float32(bound)
    if (toward > bound and rounded < bound) or (toward < bound and rounded > bound):
        rounded = np.nextafter(rounded, np.float32(toward))
    return float(rounded)


def floats(low: float, high: float) -> st.SearchStrategy[float]:
    """Finite float32 values in ``[low, high]`` (bounds rounded inward to float32), without
    subnormals."""
    return st.floats(
        _float32_inside(low, high),
        _float32_inside(high, low),
        width=32,
        allow_nan=False,
        allow_infinity=False,
        allow_subnormal=False,
    )


def unit_interval() -> st.SearchStrategy[float]:
    """γ, α, τ or ε: any float32 value in [0, 1], the end points included and often drawn."""
    return st.one_of(st.sampled_from([0.0, 1.0]), floats(0.0, 1.0))


def batch_sizes(max_size: int = 32) -> st.SearchStrategy[int]:
    """Batch sizes from 1 to ``max_size``; 1 is drawn often."""
    return st.one_of(st.just(1), st.integers(1, max_size))


def action_counts(max_actions: int = 6) -> st.SearchStrategy[int]:
    """Numbers of discrete actions from 1 to ``max_actions``."""
    return st.integers(1, max_actions)


def float_arrays(
    shape: int | tuple[int, ...], low: float = -100.0, high: float = 100.0, *, ties: bool = False
) -> st.SearchStrategy[NDArray[np.float64]]:
    """float64 arrays of float32 values in ``[low, high]``. With ``ties``, values are often drawn from
    a handful of round numbers, so that equal entries (ties in an argmax) are common."""
    elements = floats(low, high)
    if ties:
        elements = st.one_of(st.sampled_from([0.0, 1.0, -1.0, high]), elements)
    return hnp.arrays(np.float64, shape, elements=elements)


def bool_arrays(shape: int | tuple[int, ...]) -> st.SearchStrategy[NDArray[np.bool_]]:
    """Boolean arrays of the given shape, such as ``terminated`` flags."""
    return hnp.arrays(np.bool_, shape, elements=st.booleans())


def index_arrays(shape: int | tuple[int, ...], upper: int) -> st.SearchStrategy[NDArray[np.int64]]:
    """int64 arrays of indices in ``[0, upper)``: actions, or states of a table."""
    return hnp.arrays(np.int64, shape, elements=st.integers(0, upper - 1))


@st.composite
def mlp_params(
    draw: st.DrawFn,
    in_features: int,
    out_features: int,
    *,
    max_hidden_layers: int = 2,
    max_width: int = 8,
    output_activation: Literal["tanh", "identity"] = "identity",
    state_features: int | None = None,
) -> MLPParams:
    """An MLP ``in_features → … → out_features`` with tanh hidden layers and weights in [-1, 1].

    tanh, not ReLU: at a ReLU kink a float32 and a float64 pre-activation can fall on either side of 0
    and take different derivatives, which would make the cross-check flaky for no bug at all.
    """
    hidden = draw(st.lists(st.integers(1, max_width), min_size=0, max_size=max_hidden_layers))
    sizes = [in_features, *hidden, out_features]
    weights, biases = [], []
    for fan_in, fan_out in itertools.pairwise(sizes):
        weights.append(draw(float_arrays((fan_out, fan_in), -1.0, 1.0)))
        biases.append(draw(float_arrays(fan_out, -1.0, 1.0)))
    return MLPParams(tuple(weights), tuple(biases), "tanh", output_activation, state_features)


@st.composite
def parameter_lists(
    draw: st.DrawFn, *, max_tensors: int = 4, low: float = -10.0, high: float = 10.0
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """Two parameter lists (target, online) of matching shapes: 1 to ``max_tensors`` arrays of rank
    0 to 2."""
    shapes = draw(
        st.lists(
            hnp.array_shapes(min_dims=0, max_dims=2, max_side=5), min_size=1, max_size=max_tensors
        )
    )
    target = [draw(float_arrays(shape, low, high)) for shape in shapes]
    online = [draw(float_arrays(shape, low, high)) for shape in shapes]
    return target, online


@st.composite
def q_value_batches(
    draw: st.DrawFn,
    batch_size: int | None = None,
    actions: int | None = None,
    *,
    low: float = -100.0,
    high: float = 100.0,
    ties: bool = True,
) -> NDArray[np.float64]:
    """Q-values ``[B, A]`` of a batch of states: ``B`` and ``A`` drawn unless given; with ``ties``,
    equal maxima (where an argmax must pick the lowest index) are common."""
    B = batch_size if batch_size is not None else draw(batch_sizes())
    A = actions if actions is not None else draw(action_counts())
    return draw(float_arrays((B, A), low, high, ties=ties))


@st.composite
def transitions(
    draw: st.DrawFn,
    *,
    batch_size: int | None = None,
    state_features: int | None = None,
    actions: int | None = None,
    action_dim: int | None = None,
    max_batch: int = 32,
) -> Case:
    """A batch of transitions as a replay buffer returns it.

    Keys: ``state`` and ``next_state`` ``[B, F]`` in [-10, 10]; ``action``, ``[B]`` integers in
    ``[0, actions)`` (discrete, the default) or ``[B, action_dim]`` floats in [-1, 1] (continuous, when
    ``action_dim`` is given); ``reward`` ``[B]`` in [-10, 10]; ``terminated`` and ``truncated``, ``[B]``
    booleans, drawn independently (Gymnasium allows both). Sizes are drawn unless given.
    """
    if actions is not None and action_dim is not None:
        raise ValueError("give actions (discrete) or action_dim (continuous), not both")
    B = batch_size if batch_size is not None else draw(batch_sizes(max_batch))
    F = state_features if state_features is not None else draw(st.integers(1, 4))
    action: NDArray[np.float64] | NDArray[np.int64]
    if action_dim is not None:
        action = draw(float_arrays((B, action_dim), -1.0, 1.0))
    else:
        action = draw(index_arrays(B, actions if actions is not None else draw(action_counts())))
    return {
        "state": draw(float_arrays((B, F), -10.0, 10.0)),
        "action": action,
        "reward": draw(float_arrays(B, -10.0, 10.0)),
        "next_state": draw(float_arrays((B, F), -10.0, 10.0)),
        "terminated": draw(bool_arrays(B)),
        "truncated": draw(bool_arrays(B)),
    }


@st.composite
def actor_critic_params(
    draw: st.DrawFn, /, state_features: int, action_dim: int, **mlp: Any
) -> tuple[MLPParams, MLPParams]:
    """An actor ``F → A`` with a tanh output and a critic ``[s, a] → 1`` that fits it, as DDPG's
    (target) networks; ``mlp`` goes to :func:`mlp_params` for both (``max_width``, ...)."""
    actor = draw(mlp_params(state_features, action_dim, output_activation="tanh", **mlp))
    critic = draw(mlp_params(state_features + action_dim, 1, state_features=state_features, **mlp))
    return actor, critic


def gaussian_actor_params(
    state_features: int, action_dim: int, *, log_std_bounds: tuple[float, float] = (-5.0, 2.0)
) -> st.SearchStrategy[MLPParams]:
    """SAC's actor ``F → (μ, log σ)``: an MLP with ``2A`` linear outputs, the last ``A`` squashed
    into ``log_std_bounds`` (CleanRL's −5 and 2 by default), as
    :class:`~rlverify.reference.networks.GaussianActor` reads them."""
    return mlp_params(state_features, 2 * action_dim).map(
        lambda params: replace(params, log_std_bounds=log_std_bounds)
    )


@st.composite
def gradient_lists(draw: st.DrawFn, *, max_tensors: int = 4) -> list[NDArray[np.float64]]:
    """1 to ``max_tensors`` arrays of rank 0 to 2, all of one magnitude drawn from 1e-6 (where the
    clipping's ε shows) to 1000, so that total norms fall on both sides of a cap."""
    shapes = draw(
        st.lists(
            hnp.array_shapes(min_dims=0, max_dims=2, max_side=5), min_size=1, max_size=max_tensors
        )
    )
    magnitude = draw(st.sampled_from([1e-6, 1e-2, 1.0, 10.0, 1000.0]))
    return [draw(float_arrays(shape, -magnitude, magnitude)) for shape in shapes]
