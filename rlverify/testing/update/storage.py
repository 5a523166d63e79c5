"""End to end: a user's update step, run on the batch their loop stored from a
:class:`~rlverify.testing.ScriptedEnv`, judged against the reference on the true transitions."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from rlverify.errors import ConfigError
from rlverify.registry.steps.cases import (
    ALGORITHMS,
    CONTINUOUS,
    GRID,
    Algorithm,
    BatchArrays,
    StepCase,
    seeded_mlp,
)
from rlverify.testing.update.check import UpdateMismatch, UpdateReport, check_on_case

__all__ = ["run_on_stored"]

GAMMA = 0.9
TAU = 0.37
"""γ and τ for the end-to-end run: values no library uses as a default, so that a step reading its
own default instead of the argument shows."""
WIDTH = 4
NOISE_CLIP = 0.3
"""TD3's noise bound for the end-to-end run (the noise is drawn in [-1, 1], so some of it is
clipped); its policy delay is 2, so that the second of the two calls updates the actor."""


def _case(algorithm: Algorithm, truths: Sequence[Any], continuous: bool) -> StepCase:
    observations = np.stack([np.asarray(t.observation, dtype=np.float64) for t in truths])
    if continuous:
        actions: Any = np.stack(
            [np.asarray(t.action, dtype=np.float64).reshape(-1) for t in truths]
        )
    else:
        actions = np.array([int(t.action) for t in truths], dtype=np.int64)
    arrays = BatchArrays(
        observations=observations,
        actions=actions,
        rewards=np.array([t.reward for t in truths], dtype=np.float64),
        next_observations=np.stack(
            [np.asarray(t.next_observation, dtype=np.float64) for t in truths]
        ),
        terminated=np.array([t.terminated for t in truths], dtype=np.bool_),
        truncated=np.array([t.truncated for t in truths], dtype=np.bool_),
    )
    F = observations.shape[1]
    if algorithm == "td3":
        A = actions.shape[1]
        actor, critic = [F, WIDTH, A], [F + A, WIDTH, 1]
        networks = {
            "actor": seeded_mlp(1, actor, output_activation="tanh"),
            "critic_1": seeded_mlp(2, critic, state_features=F),
            "critic_2": seeded_mlp(3, critic, state_features=F),
            "actor_target": seeded_mlp(4, actor, output_activation="tanh"),
            "critic_1_target": seeded_mlp(5, critic, state_features=F),
            "critic_2_target": seeded_mlp(6, critic, state_features=F),
        }
        rng = np.random.default_rng(7)
        noise = np.round(rng.uniform(-1.0, 1.0, (len(truths), A)) * GRID) / GRID
        return StepCase(
            algorithm,
            (arrays, arrays),
            networks,
            GAMMA,
            TAU,
            noises=(noise, noise),
            noise_clip=NOISE_CLIP,
            policy_delay=2,
        )
    if algorithm == "ddpg":
        A = actions.shape[1]
        networks = {
            "actor": seeded_mlp(1, [F, WIDTH, A], output_activation="tanh"),
            "critic": seeded_mlp(2, [F + A, WIDTH, 1], state_features=F),
            "actor_target": seeded_mlp(3, [F, WIDTH, A], output_activation="tanh"),
            "critic_target": seeded_mlp(4, [F + A, WIDTH, 1], state_features=F),
        }
        return StepCase(algorithm, (arrays, arrays), networks, GAMMA, TAU)
    networks = {
        "q_network": seeded_mlp(1, [F, WIDTH, 2]),
        "target_network": seeded_mlp(2, [F, WIDTH, 2]),
    }
    return StepCase(algorithm, (arrays, arrays), networks, GAMMA, None)


def run_on_stored(
    algorithm: str,
    step: Callable[..., Any],
    batch: Any,
    truths: Sequence[Any] | None,
    envs: Sequence[Any],
    options: Mapping[str, Any],
) -> tuple[UpdateReport | None, UpdateMismatch | None]:
    """Run ``step`` twice on ``batch`` (as stored) and judge it against the true transitions
    ``truths`` (one per stored row); ``(None, None)`` when some rows match no transition."""
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"algorithm must be one of {', '.join(ALGORITHMS)}; got {algorithm!r}")
    if truths is None:
        return None, None
    continuous = any(getattr(env, "continuous", False) for env in envs)
    if continuous != (algorithm in CONTINUOUS):
        raise ConfigError(
            f"a {algorithm} step needs ScriptedEnv(continuous={algorithm in CONTINUOUS})"
        )
    case = _case(algorithm, truths, continuous)
    return check_on_case(algorithm, step, case, [batch, batch], **options)
