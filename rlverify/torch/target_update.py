"""Target-network updates (handout §2.3 step 9 and §3.4.3), the torch implementation."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from rlverify.torch import _checks

Parameters = nn.Module | Sequence[Tensor]


def _tensors(name: str, value: Parameters) -> list[Tensor]:
    """A module's parameters, then its buffers; or the given tensors."""
    if isinstance(value, nn.Module):
        return [*value.parameters(), *value.buffers()]
    if isinstance(value, Tensor) or not isinstance(value, Sequence):  # type: ignore[unreachable]
        raise TypeError(
            f"{name} must be a torch.nn.Module or a sequence of tensors, got {type(value).__name__}"
        )
    for index, t in enumerate(value):
        if not isinstance(t, Tensor):
            raise TypeError(f"{name}[{index}] must be a torch.Tensor, got {type(t).__name__}")
    return list(value)


def _pairs(target: Parameters, online: Parameters) -> tuple[list[Tensor], list[Tensor]]:
    target_tensors = _tensors("target", target)
    online_tensors = _tensors("online", online)
    if len(target_tensors) != len(online_tensors):
        raise ValueError(
            f"target has {len(target_tensors)} tensors but online has {len(online_tensors)}"
        )
    for index, (t, o) in enumerate(zip(target_tensors, online_tensors)):
        if t.shape != o.shape or t.dtype != o.dtype or t.device != o.device:
            raise ValueError(
                f"tensor {index}: target {tuple(t.shape)} {t.dtype} on {t.device} does not match "
                f"online {tuple(o.shape)} {o.dtype} on {o.device}"
            )
        if t is o:
            raise ValueError(f"tensor {index} is the same tensor in target and online")
    return target_tensors, online_tensors


def soft_update(target: Parameters, online: Parameters, *, tau: float) -> None:
    r"""Polyak averaging in place, :math:`\theta' \leftarrow \tau\theta + (1 - \tau)\theta'`; see
    :func:`rlverify.reference.soft_update`.

    One fused ``lerp`` over all floating-point tensors (``θ' + τ(θ − θ')``, exact at ``τ = 0`` and at
    ``τ = 1``); integer buffers such as BatchNorm's batch counter are copied. Only ``target`` changes.

    Args:
        target: ``θ'``, a module (its parameters and buffers) or a sequence of tensors; updated in place.
        online: ``θ``, the same structure.
        tau: ``τ`` in [0, 1].
    """
    tau = _checks.unit_interval("tau", tau)
    target_tensors, online_tensors = _pairs(target, online)
    floating = [i for i, t in enumerate(target_tensors) if t.is_floating_point()]
    exact = [i for i, t in enumerate(target_tensors) if not t.is_floating_point()]
    with torch.no_grad():
        if floating:
            torch._foreach_lerp_(
                [target_tensors[i] for i in floating], [online_tensors[i] for i in floating], tau
            )
        if exact:
            torch._foreach_copy_(
                [target_tensors[i] for i in exact], [online_tensors[i] for i in exact]
            )


def hard_update(target: Parameters, online: Parameters) -> None:
    r"""Copy in place, :math:`\theta' \leftarrow \theta`; see :func:`rlverify.reference.hard_update`.

    Args:
        target: ``θ'``, a module (its parameters and buffers) or a sequence of tensors; updated in place.
        online: ``θ``, the same structure.
    """
    target_tensors, online_tensors = _pairs(target, online)
    with torch.no_grad():
        torch._foreach_copy_(target_tensors, online_tensors)
