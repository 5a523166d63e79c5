"""The torch backend: the same functions as :mod:`rlverify.reference`, with the same names and
arguments, vectorised on tensors of any floating dtype and device.

Targets are computed without gradient, shapes are checked without waiting for the device, and the
in-place updates (target networks, gradient clipping) work on the caller's tensors.

The package exports what its topic modules export (each module's ``__all__``).
"""

try:
    import torch as _torch  # noqa: F401  (every module below needs it)
except ModuleNotFoundError as _error:  # `pip install rlverify` alone is the torch-free tier
    raise ModuleNotFoundError(
        "rlverify.torch needs torch, which is not installed: pip install 'rlverify[torch]'",
        name=_error.name,
    ) from None

from rlverify.torch import ddpg, dqn, exploration, gradients, q_learning, sac, target_update
from rlverify.torch.ddpg import *  # noqa: F403
from rlverify.torch.dqn import *  # noqa: F403
from rlverify.torch.exploration import *  # noqa: F403
from rlverify.torch.gradients import *  # noqa: F403
from rlverify.torch.q_learning import *  # noqa: F403
from rlverify.torch.sac import *  # noqa: F403
from rlverify.torch.target_update import *  # noqa: F403

TOPICS = (q_learning, dqn, ddpg, sac, target_update, exploration, gradients)
"""The modules whose ``__all__`` this package exports."""

__all__ = sorted(name for topic in TOPICS for name in topic.__all__)
