"""The records, one module per topic as in :mod:`rlverify.reference` and :mod:`rlverify.torch`: each
holds its equations' records with their input strategies and bug hypotheses."""

from __future__ import annotations

from rlverify.registry.equations import (
    ddpg,
    dqn,
    exploration,
    gradients,
    policy_gradient,
    q_learning,
    sac,
    target_update,
)
from rlverify.registry.record import Equation

TOPICS = (q_learning, dqn, ddpg, policy_gradient, target_update, exploration, gradients, sac)
"""The topic modules, in the order of the handout (the equations added beyond it come with their
topic, or last)."""

EQUATIONS: tuple[Equation, ...] = tuple(
    equation for topic in TOPICS for equation in topic.EQUATIONS
)
"""Every equation, topic by topic."""
