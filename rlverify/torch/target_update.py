"""Target-network updates (handout §2.3 step 9 and §3.4.3), the torch implementation."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from rlverify.torch import _checks

Parameters = nn.Module | Sequence[Tensor]

# Grad mode is thread-local; the updates switch it off around the in-place ops and restore it.
_set_grad_enabled = torch._C._set_grad_enabled


def _module_tensors(module: nn.Module) -> list[Tensor]:
    """``[*module.parameters(), *module.buffers()]`` in the same order, in one walk of the modules.

    This runs on every target update, and on a small network the Python overhead costs as much as
    the arithmetic: one recursive walk that skips shared modules and tensors (as ``parameters()``
    does) takes about a third of the time of ``module.modules()``'s generator, which builds a name
    for every submodule, and half that of walking twice.
    """
    parameters: list[Tensor] = []
    buffers: list[Tensor] = []
    seen: set[object] = set()  # modules and tensors, both hashed by identity

    def visit(submodule: nn.Module) -> None:
        seen.add(submodule)
        for t in submodule._parameters.values():
            if t is not None and t not in seen:
                seen.add(t)
                parameters.append(t)
        for b in submodule._buffers.values():
            if b is not None and b not in seen:
                seen.add(b)
                buffers.append(b)
        for child in submodule._modules.values():
            if child is not None and child not in seen:
                visit(child)

    visit(module)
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


def _write_without_grad(
    write: Callable[[], None], target: list[Tensor], online: list[Tensor]
) -> None:
    """Run ``write`` (the in-place foreach ops) with grad mode off, as ``torch.no_grad()`` would but
    without its ~2 µs of Python per call, restoring the caller's grad mode; a device mismatch gets
    a clear error."""
    grad_enabled = torch.is_grad_enabled()
    _set_grad_enabled(False)
    try:
        write()
    except RuntimeError as error:
        raise _on_other_devices(target, online, error) from error
    finally:
        _set_grad_enabled(grad_enabled)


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

    def write() -> None:
        if floating_target:
            torch._foreach_lerp_(floating_target, floating_online, tau)
        if exact_target:
            torch._foreach_copy_(exact_target, exact_online)

    _write_without_grad(write, target_tensors, online_tensors)


def hard_update(target: Parameters, online: Parameters) -> None:
    r"""Copy in place, :math:`\theta' \leftarrow \theta`; see :func:`rlverify.reference.hard_update`.

    Args:
        target: ``θ'``, a module (its parameters and buffers) or a sequence of tensors; updated in place.
        online: ``θ``, the same structure.
    """
    target_tensors, online_tensors = _pairs(target, online)
    _write_without_grad(
        lambda: torch._foreach_copy_(target_tensors, online_tensors), target_tensors, online_tensors
    )
