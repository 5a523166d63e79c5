"""The replay batch a user's update step receives, and the layouts it can come in."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    import torch
    from torch import Tensor

    from rlverify.registry.steps.cases import BatchArrays

__all__ = ["Batch", "Conventions"]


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


@dataclass(frozen=True)
class Conventions:
    """The batch layout a step expects, for steps written to another library's conventions.

    The default is :class:`Batch`'s own layout. The kit converts its batches to the layout asked
    for, and judges the step by the same reference either way.
    """

    columns: bool = False
    """``rewards``, ``terminated`` and ``truncated`` (and DQN's ``actions``) as ``[B, 1]`` columns,
    as Stable-Baselines3's replay buffer returns them."""
    flags: Literal["bool", "float", "int"] = "bool"
    """The dtype of ``terminated`` and ``truncated``: bool, float32 (0.0 or 1.0) or int64."""
    done_mask: bool = False
    """``terminated`` holds the continuation mask ``1 − terminated`` (1 where the episode goes on),
    as buffers that store a ``done_mask`` do; ``truncated`` is unchanged."""

    def __post_init__(self) -> None:
        if self.flags not in ("bool", "float", "int"):
            raise ValueError(f"flags must be 'bool', 'float' or 'int', got {self.flags!r}")

    def describe(self) -> str:
        parts = []
        if self.columns:
            parts.append("[B, 1] columns")
        if self.flags != "bool":
            parts.append(f"{self.flags} flags")
        if self.done_mask:
            parts.append("terminated as a done mask (1 − d)")
        return ", ".join(parts) or "rlverify's layout ([B] columns, bool flags)"

    def batch(self, arrays: BatchArrays, dtype: torch.dtype | None = None) -> Batch:
        """``arrays`` as torch tensors in this layout (floats in ``dtype``, float32 by default)."""
        import torch

        floats = torch.float32 if dtype is None else dtype
        terminated = ~arrays.terminated if self.done_mask else arrays.terminated
        flag_dtype = {"bool": torch.bool, "float": torch.float32, "int": torch.int64}[self.flags]

        def column(values: npt.NDArray[Any], kind: torch.dtype) -> Tensor:
            tensor = torch.as_tensor(np.array(values), dtype=kind)
            return tensor.unsqueeze(1) if self.columns else tensor

        discrete = arrays.actions.ndim == 1
        actions = (
            column(arrays.actions, torch.int64)
            if discrete
            else torch.as_tensor(np.array(arrays.actions), dtype=floats)
        )
        return Batch(
            observations=torch.as_tensor(np.array(arrays.observations), dtype=floats),
            actions=actions,
            rewards=column(arrays.rewards, floats),
            next_observations=torch.as_tensor(np.array(arrays.next_observations), dtype=floats),
            terminated=column(terminated, flag_dtype),
            truncated=column(arrays.truncated, flag_dtype),
        )
