"""The replay batch a user's update step receives (its layouts: :class:`~rlverify.testing.Conventions`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from torch import Tensor

__all__ = ["Batch"]


@dataclass(frozen=True)
class Batch:
    """One replay batch of ``B`` transitions, as torch tensors.

    In the default layout (see :class:`Conventions` for the others): ``observations`` and
    ``next_observations`` ``[B, F]`` float32; ``actions`` ``[B]`` int64 (DQN) or ``[B, A]`` float32
    in [-1, 1] (DDPG); ``rewards`` ``[B]`` float32; ``terminated`` and ``truncated`` ``[B]`` bool,
    Gymnasium's two flags: a transition cut by a time limit (``truncated`` and not ``terminated``)
    still bootstraps, one that reached a terminal state does not, even at the time limit.
    """

    observations: Tensor
    actions: Tensor
    rewards: Tensor
    next_observations: Tensor
    terminated: Tensor
    truncated: Tensor

    def __len__(self) -> int:
        return int(self.rewards.shape[0])
