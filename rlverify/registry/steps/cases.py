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

import functools
import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import NDArray

from rlverify.registry.cases import MLPParams
from rlverify.registry.strategies import float_arrays, floats, index_arrays

Algorithm = Literal["dqn", "double_dqn", "ddpg", "td3"]
ALGORITHMS: tuple[Algorithm, ...] = ("dqn", "double_dqn", "ddpg", "td3")
CONTINUOUS: tuple[Algorithm, ...] = ("ddpg", "td3")
"""The algorithms whose actions are ``[B, A]`` floats, with an actor and critics."""

Arrays = list[NDArray[np.float64]]
"""The parameters of one network, in ``module.parameters()`` order."""

__all__ = [
    "ALGORITHMS",
    "CONTINUOUS",
    "TD3_CRITIC_OPTIMIZERS",
    "Algorithm",
    "BatchArrays",
    "StepCase",
    "actor_updates",
    "critic_optimizer_of",
    "optimizers_of",
    "owned_networks",
    "seeded_mlp",
    "step_cases",
    "with_parameters",
]

NETWORKS: dict[Algorithm, tuple[str, ...]] = {
    "dqn": ("q_network", "target_network"),
    "double_dqn": ("q_network", "target_network"),
    "ddpg": ("actor", "critic", "actor_target", "critic_target"),
    "td3": (
        "actor",
        "critic_1",
        "critic_2",
        "actor_target",
        "critic_1_target",
        "critic_2_target",
    ),
}
"""The networks each algorithm's step receives, by the keyword it receives them under."""

TARGET_OF: dict[str, str] = {
    "q_network": "target_network",
    "actor": "actor_target",
    "critic": "critic_target",
    "critic_1": "critic_1_target",
    "critic_2": "critic_2_target",
}
"""Each online network's target network."""

OPTIMIZERS: dict[Algorithm, dict[str, tuple[str, ...]]] = {
    "dqn": {"optimizer": ("q_network",)},
    "double_dqn": {"optimizer": ("q_network",)},
    "ddpg": {"critic_optimizer": ("critic",), "actor_optimizer": ("actor",)},
    "td3": {"critic_optimizer": ("critic_1", "critic_2"), "actor_optimizer": ("actor",)},
}
"""Each optimiser the step receives, and the networks whose parameters it owns, in order (TD3's
critic optimiser owns both critics, ``critic_1``'s parameters first, as Stable-Baselines3's and
CleanRL's single critic optimiser does)."""

TD3_CRITIC_OPTIMIZERS: dict[str, tuple[str, ...]] = {
    "critic_1_optimizer": ("critic_1",),
    "critic_2_optimizer": ("critic_2",),
    "actor_optimizer": ("actor",),
}
"""TD3's other form: one optimiser per critic (Tianshou's ``critic_optim`` and ``critic2_optim``),
for a step that declares ``critic_1_optimizer`` and ``critic_2_optimizer``."""


def optimizers_of(case: StepCase) -> dict[str, tuple[str, ...]]:
    """The optimisers ``case``'s step receives, and the networks each owns: :data:`OPTIMIZERS`, or
    for a TD3 case with ``critic_optimizers = 2``, :data:`TD3_CRITIC_OPTIMIZERS`."""
    if case.critic_optimizers == 2:
        return TD3_CRITIC_OPTIMIZERS
    return OPTIMIZERS[case.algorithm]


def critic_optimizer_of(case: StepCase, critic: str) -> str:
    """The optimiser that owns ``critic`` in ``case``."""
    return next(name for name, owned in optimizers_of(case).items() if critic in owned)


def owned_networks(algorithm: Algorithm) -> tuple[str, ...]:
    """Every online network of ``algorithm``, in the order of its optimisers."""
    return tuple(n for networks in OPTIMIZERS[algorithm].values() for n in networks)


def actor_updates(case: StepCase, call: int) -> bool:
    """Whether the step's ``call``-th call (from 0) updates the actor and the targets: every
    call, except for TD3, where it is the calls whose update count ``n_updates = call + 1`` is a
    multiple of ``policy_delay`` (Stable-Baselines3's ``_n_updates % policy_delay == 0``)."""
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

    algorithm: Algorithm
    batches: tuple[BatchArrays, ...]
    """One batch per call of the step."""
    networks: Mapping[str, MLPParams] = field(hash=False)
    """Initial parameters of every network, by the step's keyword for it."""
    gamma: float
    tau: float | None = None
    """DDPG's soft-update coefficient; ``None`` for DQN, whose step does not update the target."""
    noises: tuple[NDArray[np.float64], ...] | None = field(default=None, hash=False)
    """TD3: the target policy smoothing noise ``ε`` of each call, ``[B, A]``, before clipping."""
    noise_clip: float | None = None
    """TD3: the bound ``c`` of the smoothing noise."""
    policy_delay: int | None = None
    """TD3: the actor and the targets update on every ``policy_delay``-th call."""
    critic_optimizers: int = 1
    """TD3: one optimiser over both critics (``critic_optimizer``), or 2, one per critic
    (``critic_1_optimizer``, ``critic_2_optimizer``): the form the step declares."""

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
def _batch(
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


def _coefficient() -> st.SearchStrategy[float]:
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


def _seeds(count: int) -> st.SearchStrategy[list[int]]:
    """Distinct seeds, so that an online network and its target never share their weights."""
    return st.lists(st.integers(0, 2**32 - 1), min_size=count, max_size=count, unique=True)


@st.composite
def step_cases(
    draw: st.DrawFn,
    algorithm: Algorithm,
    *,
    max_batch: int = 6,
    max_features: int = 3,
    max_width: int = 4,
    calls: int = 2,
    critic_optimizers: int = 1,
) -> StepCase:
    """Step cases for ``algorithm``: batches of 1 to ``max_batch`` rows (1 is drawn often: broadcast
    bugs hide there; and 3, since Hypothesis shrinks toward 1), 1 to ``max_features`` observation
    features, networks with no or one hidden tanh layer of up to ``max_width`` units.

    The batches' numbers are drawn by Hypothesis (and shrink); each network's weights come from a
    drawn seed (multiples of 1/64 in [-1, 1]), so that every network is generic and online and
    target weights always differ: a shrunk all-zero network would hide most wiring bugs, and drawing
    every weight would cost most of the time of a check.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
    if critic_optimizers not in (1, 2) or (critic_optimizers == 2 and algorithm != "td3"):
        raise ValueError(
            f"critic_optimizers must be 1, or 2 for td3; got {critic_optimizers!r} for {algorithm!r}"
        )
    B = draw(st.one_of(st.sampled_from([1, 3]), st.integers(1, max_batch)))
    F = draw(st.integers(1, max_features))
    width = draw(st.integers(0, max_width))
    hidden = [width] if width else []
    networks: dict[str, MLPParams]
    if algorithm == "td3":
        return replace(_td3_case(draw, B, F, hidden), critic_optimizers=critic_optimizers)
    if algorithm == "ddpg":
        A = draw(st.integers(1, 2))
        seeds = draw(_seeds(4))
        actors = [seeded_mlp(s, [F, *hidden, A], output_activation="tanh") for s in seeds[:2]]
        critics = [seeded_mlp(s, [F + A, *hidden, 1], state_features=F) for s in seeds[2:]]
        networks = {
            "actor": actors[0],
            "critic": critics[0],
            "actor_target": actors[1],
            "critic_target": critics[1],
        }
        batches = tuple(draw(_batch(B, F, actions=None, action_dim=A)) for _ in range(calls))
        tau: float | None = draw(_coefficient())
    else:
        n = draw(st.integers(2, 4))  # one action makes every max and argmax trivial
        seeds = draw(_seeds(2))
        q, target = (seeded_mlp(s, [F, *hidden, n]) for s in seeds)
        networks = {"q_network": q, "target_network": target}
        batches = tuple(draw(_batch(B, F, actions=n, action_dim=None)) for _ in range(calls))
        tau = None
        if algorithm == "double_dqn":
            # A near tie in the online network's next values could be broken one way in float32 and
            # the other in float64: the picked action, and the target, would differ by no bug.
            for batch in batches:
                assume(_no_near_ties(q.numpy_network().forward(batch.next_observations)))
    return StepCase(algorithm, batches, networks, draw(_coefficient()), tau)


def _td3_case(draw: st.DrawFn, B: int, F: int, hidden: list[int]) -> StepCase:
    """A TD3 case: policy delay 2 (SB3's and CleanRL's default), 1 or 3, and twice that many calls,
    so that the actor and the targets update twice and stay put in between; smoothing noise in
    [-2, 2] against a bound ``c`` in (0, 1], so that noise beyond the bound and smoothed actions
    beyond [-1, 1] both occur."""
    A = draw(st.integers(1, 2))
    delay = draw(st.sampled_from([2, 1, 3]))
    calls = 2 * delay
    seeds = draw(_seeds(6))
    actors = [seeded_mlp(s, [F, *hidden, A], output_activation="tanh") for s in seeds[:2]]
    critics = [seeded_mlp(s, [F + A, *hidden, 1], state_features=F) for s in seeds[2:]]
    networks = {
        "actor": actors[0],
        "critic_1": critics[0],
        "critic_2": critics[1],
        "actor_target": actors[1],
        "critic_1_target": critics[2],
        "critic_2_target": critics[3],
    }
    batches = tuple(draw(_batch(B, F, actions=None, action_dim=A)) for _ in range(calls))
    noises = tuple(draw(float_arrays((B, A), -2.0, 2.0)) for _ in range(calls))
    tau = draw(_coefficient())
    noise_clip = draw(st.one_of(st.just(0.5), floats(0.05, 1.0)))
    return StepCase(
        "td3",
        batches,
        networks,
        draw(_coefficient()),
        tau,
        noises=noises,
        noise_clip=noise_clip,
        policy_delay=delay,
    )


def _no_near_ties(values: NDArray[np.float64]) -> bool:
    if values.shape[1] < 2:
        return True
    top = np.sort(values, axis=1)[:, -2:]
    return bool(np.all(top[:, 1] - top[:, 0] > 1e-4 * (1.0 + np.abs(top[:, 1]))))
