"""The torch backend: the same functions as :mod:`rlverify.reference`, with the same names and
arguments, vectorised on tensors of any floating dtype and device.

Targets are computed without gradient, shapes are checked without waiting for the device, and the
target-network updates work in place on a module or a sequence of tensors.
"""

try:
    import torch as _torch  # noqa: F401  (every module below needs it)
except ModuleNotFoundError as _error:  # `pip install rlverify` alone is the torch-free tier
    raise ModuleNotFoundError(
        "rlverify.torch needs torch, which is not installed: pip install 'rlverify[torch]'",
        name=_error.name,
    ) from None

from rlverify.torch.ddpg import (
    actor_loss,
    critic_loss,
    ddpg_critic_target,
    deterministic_policy_gradient,
)
from rlverify.torch.dqn import double_dqn_td_target, dqn_loss, dqn_td_target, huber_td_loss
from rlverify.torch.exploration import epsilon_greedy, linear_schedule
from rlverify.torch.gradients import clip_grad_norm
from rlverify.torch.q_learning import q_learning_update
from rlverify.torch.target_update import hard_update, soft_update

__all__ = [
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
