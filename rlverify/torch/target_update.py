"""Target-network updates (handout §2.3 step 9 and §3.4.3), the torch implementation."""

from __future__ import annotations

import operator
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from rlverify.torch import _checks

Parameters = nn.Module | Sequence[Tensor]


def _module_tensors(module: nn.Module) -> list[Tensor]:
    """``[*module.parameters(), *module.buffers()]`` in the same order, in one walk of the modules.

    This runs on every target update; walking the module tree once instead of twice halves the
    Python overhead, which on a small network costs as much as the arithmetic.
    """
    parameters: list[Tensor] = []
    buffers: list[Tensor] = []
    seen: set[int] = set()
    for submodule in module.modules():
        for tensors, found in ((parameters, submodule._parameters), (buffers, submodule._buffers)):
            for t in found.values():
                if t is not None and id(t) not in seen:
                    seen.add(id(t))
                    tensors.append(t)
    return parameters + buffers


def _tensors(name: str, value: Parameters) -> list[Tensor]:
    """A module's parameters, then its buffers; or the given tensors."""
    if isinstance(value, nn.Module):
        return _module_tensors(value)
    if isinstance(value, Tensor) or not isinstance(value, Sequence):  # type: ignore[unreachable]
        raise TypeError(
            f"{name} must be a torch.nn.Module or a sequence of tensors, got {type(value).__name__}"
        )
    tensors = list(value)
    for index, t in enumerate(tensors):
        if not isinstance(t, Tensor):
            raise TypeError(f"{name}[{index}] must be a torch.Tensor, got {type(t).__name__}")
    return tensors


def _pairs(target: Parameters, online: Parameters) -> tuple[list[Tensor], list[Tensor]]:
    """Both structures as tensor lists, checked to pair up in shape and dtype (a shape mismatch
    would broadcast and a dtype mismatch would cast, both silently). Devices are left to torch."""
    target_tensors = _tensors("target", target)
    online_tensors = _tensors("online", online)
    if len(target_tensors) != len(online_tensors):
        raise ValueError(
            f"target has {len(target_tensors)} tensors but online has {len(online_tensors)}"
        )
    # One comparison of two lists on the common path; the loop below only runs to say what is wrong.
    layout = [(t.shape, t.dtype) for t in target_tensors]
    if layout != [(o.shape, o.dtype) for o in online_tensors] or any(
        map(operator.is_, target_tensors, online_tensors)
    ):
        for index, (t, o) in enumerate(zip(target_tensors, online_tensors)):
            if t.shape != o.shape or t.dtype != o.dtype:
                raise ValueError(
                    f"tensor {index}: target {tuple(t.shape)} {t.dtype} does not match "
                    f"online {tuple(o.shape)} {o.dtype}"
                )
            if t is o:
                raise ValueError(f"tensor {index} is the same tensor in target and online")
    return target_tensors, online_tensors


def _on_other_devices(target: list[Tensor], online: list[Tensor], error: RuntimeError) -> Exception:
    """A clear error for tensors on different devices, or the original error."""
    for index, (t, o) in enumerate(zip(target, online)):
        if t.device != o.device:
            return ValueError(f"tensor {index}: target is on {t.device} but online on {o.device}")
    return error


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
    if all(t.dtype.is_floating_point for t in target_tensors):
        floating_target, floating_online = target_tensors, online_tensors
        exact_target: list[Tensor] = []
        exact_online: list[Tensor] = []
    else:
        pairs = list(zip(target_tensors, online_tensors))
        floating_target = [t for t, _ in pairs if t.is_floating_point()]
        floating_online = [o for t, o in pairs if t.is_floating_point()]
        exact_target = [t for t, _ in pairs if not t.is_floating_point()]
        exact_online = [o for t, o in pairs if not t.is_floating_point()]
    try:
        with torch.no_grad():
            if floating_target:
                torch._foreach_lerp_(floating_target, floating_online, tau)
            if exact_target:
                torch._foreach_copy_(exact_target, exact_online)
    except RuntimeError as error:
        raise _on_other_devices(target_tensors, online_tensors, error) from error


def hard_update(target: Parameters, online: Parameters) -> None:
    r"""Copy in place, :math:`\theta' \leftarrow \theta`; see :func:`rlverify.reference.hard_update`.

    Args:
        target: ``θ'``, a module (its parameters and buffers) or a sequence of tensors; updated in place.
        online: ``θ``, the same structure.
    """
    target_tensors, online_tensors = _pairs(target, online)
    try:
        with torch.no_grad():
            torch._foreach_copy_(target_tensors, online_tensors)
    except RuntimeError as error:
        raise _on_other_devices(target_tensors, online_tensors, error) from error
