"""The registry of update-step algorithms: every :class:`~rlverify.registry.steps.record.StepAlgorithm`
by the name :func:`~rlverify.testing.check_update` takes.

Adding an algorithm is its record module (``rlverify/registry/steps/<name>.py``) and its line in
:data:`STEP_ALGORITHMS`; the kit, the storage check and the docs read it from here.
"""

from __future__ import annotations

from rlverify.errors import ConfigError
from rlverify.registry.steps.ddpg import DDPG
from rlverify.registry.steps.double_dqn import DOUBLE_DQN
from rlverify.registry.steps.dqn import DQN
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.sac import SAC
from rlverify.registry.steps.td3 import TD3

__all__ = ["STEP_ALGORITHMS", "register", "step_algorithm"]

STEP_ALGORITHMS: dict[str, StepAlgorithm] = {a.name: a for a in (DQN, DOUBLE_DQN, DDPG, TD3, SAC)}
"""Every step algorithm the kit checks, by name, in the order the docs list them."""


def step_algorithm(name: str) -> StepAlgorithm:
    """The record of ``name``; a :class:`~rlverify.errors.ConfigError` naming the known ones
    otherwise."""
    try:
        return STEP_ALGORITHMS[name]
    except (KeyError, TypeError):
        raise ConfigError(
            f"algorithm must be one of {', '.join(STEP_ALGORITHMS)}; got {name!r}"
        ) from None


def register(algorithm: StepAlgorithm) -> StepAlgorithm:
    """Add ``algorithm`` to :data:`STEP_ALGORITHMS` (a record made elsewhere, e.g. in a test)."""
    if algorithm.name in STEP_ALGORITHMS and STEP_ALGORITHMS[algorithm.name] is not algorithm:
        raise ValueError(f"a step algorithm named {algorithm.name!r} is registered already")
    STEP_ALGORITHMS[algorithm.name] = algorithm
    return algorithm
