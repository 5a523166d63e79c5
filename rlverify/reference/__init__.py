"""The NumPy reference: every equation of the handout in float64, written to read like its formula.

This is the executable specification that the torch backend and user code are checked against. It never
imports torch, and it shares no code with :mod:`rlverify.torch`.
"""

from rlverify.reference.ddpg import (
    actor_loss,
    critic_loss,
    ddpg_critic_target,
    deterministic_policy_gradient,
)
from rlverify.reference.dqn import double_dqn_td_target, dqn_loss, dqn_td_target, huber_td_loss
from rlverify.reference.exploration import epsilon_greedy, linear_schedule
from rlverify.reference.gradients import clip_grad_norm
from rlverify.reference.networks import (
    MLP,
    DifferentiableActor,
    DifferentiableCritic,
    MLPActor,
    MLPCritic,
)
from rlverify.reference.q_learning import q_learning_update
from rlverify.reference.target_update import hard_update, soft_update

__all__ = [
    "MLP",
    "DifferentiableActor",
    "DifferentiableCritic",
    "MLPActor",
    "MLPCritic",
    "actor_loss",
    "clip_grad_norm",
    "critic_loss",
    "ddpg_critic_target",
    "deterministic_policy_gradient",
    "double_dqn_td_target",
    "dqn_loss",
    "dqn_td_target",
    "epsilon_greedy",
    "hard_update",
    "huber_td_loss",
    "linear_schedule",
    "q_learning_update",
    "soft_update",
]
