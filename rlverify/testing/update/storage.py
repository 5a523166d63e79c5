"""End to end: a user's update step, run on the batch their loop stored from a
:class:`~rlverify.testing.ScriptedEnv`, judged against the reference on the true transitions."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from rlverify.errors import ConfigError
from rlverify.registry.steps.algorithms import step_algorithm
from rlverify.registry.steps.cases import BatchArrays
from rlverify.testing.update.check import check_on_case
from rlverify.testing.update.report import UpdateMismatch, UpdateReport

__all__ = ["run_on_stored"]


def _arrays(truths: Sequence[Any], continuous: bool) -> BatchArrays:
    """The true transitions as one batch, in the kit's layout."""
    observations = np.stack([np.asarray(t.observation, dtype=np.float64) for t in truths])
    if continuous:
        actions: Any = np.stack(
            [np.asarray(t.action, dtype=np.float64).reshape(-1) for t in truths]
        )
    else:
        actions = np.array([int(t.action) for t in truths], dtype=np.int64)
    return BatchArrays(
        observations=observations,
        actions=actions,
        rewards=np.array([t.reward for t in truths], dtype=np.float64),
        next_observations=np.stack(
            [np.asarray(t.next_observation, dtype=np.float64) for t in truths]
        ),
        terminated=np.array([t.terminated for t in truths], dtype=np.bool_),
        truncated=np.array([t.truncated for t in truths], dtype=np.bool_),
    )


def run_on_stored(
    algorithm: str,
    step: Callable[..., Any],
    batch: Any,
    truths: Sequence[Any] | None,
    envs: Sequence[Any],
    options: Mapping[str, Any],
) -> tuple[UpdateReport | None, UpdateMismatch | None]:
    """Run ``step`` twice on ``batch`` (as stored) and judge it against the true transitions
    ``truths`` (one per stored row), on the case the algorithm's record builds from them;
    ``(None, None)`` when some rows match no transition."""
    record = step_algorithm(algorithm)
    if truths is None:
        return None, None
    continuous = any(getattr(env, "continuous", False) for env in envs)
    if continuous != record.continuous:
        raise ConfigError(f"a {algorithm} step needs ScriptedEnv(continuous={record.continuous})")
    case = record.stored_case(_arrays(truths, continuous))
    return check_on_case(algorithm, step, case, [batch, batch], **options)
