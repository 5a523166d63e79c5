"""The NumPy reference: every equation in float64, written to read like its formula.

This is the executable specification that the torch backend and user code are checked against. It never
imports torch, and it shares no code with :mod:`rlverify.torch`.

The package exports what its topic modules export (each module's ``__all__``): a new function is
exported by naming it in its module's ``__all__``.
"""

from rlverify.reference import (
    ddpg,
    dqn,
    exploration,
    gradients,
    networks,
    q_learning,
    sac,
    target_update,
)
from rlverify.reference.ddpg import *  # noqa: F403
from rlverify.reference.dqn import *  # noqa: F403
from rlverify.reference.exploration import *  # noqa: F403
from rlverify.reference.gradients import *  # noqa: F403
from rlverify.reference.networks import *  # noqa: F403
from rlverify.reference.q_learning import *  # noqa: F403
from rlverify.reference.sac import *  # noqa: F403
from rlverify.reference.target_update import *  # noqa: F403

TOPICS = (q_learning, dqn, ddpg, sac, target_update, exploration, gradients, networks)
"""The modules whose ``__all__`` this package exports."""

__all__ = sorted(name for topic in TOPICS for name in topic.__all__)
