"""Soft actor-critic's four equations, one module each, with its input strategy, bugs, tolerance,
benchmark inputs and record: the squashed Gaussian (:mod:`.squashed_gaussian`), the critic target
(:mod:`.critic_target`), the actor loss (:mod:`.actor_loss`) and the temperature loss
(:mod:`.temperature_loss`); what they share is in ``_common``."""

from __future__ import annotations

from rlverify.registry.equations.sac.actor_loss import SAC_ACTOR_LOSS, sac_actor_loss_cases
from rlverify.registry.equations.sac.critic_target import SAC_CRITIC_TARGET, sac_target_cases
from rlverify.registry.equations.sac.squashed_gaussian import (
    SQUASHED_GAUSSIAN,
    squashed_gaussian_cases,
)
from rlverify.registry.equations.sac.temperature_loss import (
    SAC_TEMPERATURE_LOSS,
    sac_temperature_cases,
)
from rlverify.registry.record import Equation

__all__ = [
    "sac_actor_loss_cases",
    "sac_target_cases",
    "sac_temperature_cases",
    "squashed_gaussian_cases",
]

EQUATIONS: tuple[Equation, ...] = (
    SQUASHED_GAUSSIAN,
    SAC_CRITIC_TARGET,
    SAC_ACTOR_LOSS,
    SAC_TEMPERATURE_LOSS,
)
