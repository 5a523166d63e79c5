"""The bugs a diagnosis can name: bug hypotheses (wrong formulas) and contract bugs.

When an implementation disagrees with the reference, :func:`rlverify.testing.check_equation`
evaluates every bug hypothesis of the equation on the failing cases (and on a few dozen more) and
names the bug whose formula reproduces the implementation's outputs everywhere. Each equation's
hypotheses are part of its record, :attr:`rlverify.registry.Equation.bugs`; the types and the
contract bugs (:data:`CONTRACT_BUGS`, found by the kit's checks rather than by a formula) are
defined in ``rlverify.registry.bugs``.

The per-equation tuples this module used to hold (``DQN_TD_TARGET``, ...) are kept under their old
names for the equations of the handout; for any equation, ``get_equation(name).bugs`` is the list.
"""

from __future__ import annotations

from rlverify.registry import get_equation
from rlverify.registry.bugs import CONTRACT_BUGS, BugHypothesis, ContractBug

__all__ = [
    "ACTOR_LOSS",
    "CONTRACT_BUGS",
    "CRITIC_LOSS",
    "DDPG_CRITIC_TARGET",
    "DETERMINISTIC_POLICY_GRADIENT",
    "DOUBLE_DQN_TD_TARGET",
    "DQN_LOSS",
    "DQN_TD_TARGET",
    "EPSILON_GREEDY",
    "HARD_UPDATE",
    "LINEAR_SCHEDULE",
    "Q_LEARNING_UPDATE",
    "SOFT_UPDATE",
    "BugHypothesis",
    "ContractBug",
]

ACTOR_LOSS = get_equation("actor_loss").bugs
"""The bug hypotheses of ``actor_loss``."""
CRITIC_LOSS = get_equation("critic_loss").bugs
"""The bug hypotheses of ``critic_loss``."""
DDPG_CRITIC_TARGET = get_equation("ddpg_critic_target").bugs
"""The bug hypotheses of ``ddpg_critic_target``."""
DETERMINISTIC_POLICY_GRADIENT = get_equation("deterministic_policy_gradient").bugs
"""The bug hypotheses of ``deterministic_policy_gradient``."""
DOUBLE_DQN_TD_TARGET = get_equation("double_dqn_td_target").bugs
"""The bug hypotheses of ``double_dqn_td_target``."""
DQN_LOSS = get_equation("dqn_loss").bugs
"""The bug hypotheses of ``dqn_loss``."""
DQN_TD_TARGET = get_equation("dqn_td_target").bugs
"""The bug hypotheses of ``dqn_td_target``."""
EPSILON_GREEDY = get_equation("epsilon_greedy").bugs
"""The bug hypotheses of ``epsilon_greedy``."""
HARD_UPDATE = get_equation("hard_update").bugs
"""The bug hypotheses of ``hard_update``."""
LINEAR_SCHEDULE = get_equation("linear_schedule").bugs
"""The bug hypotheses of ``linear_schedule``."""
Q_LEARNING_UPDATE = get_equation("q_learning_update").bugs
"""The bug hypotheses of ``q_learning_update``."""
SOFT_UPDATE = get_equation("soft_update").bugs
"""The bug hypotheses of ``soft_update``."""
