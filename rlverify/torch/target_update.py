"""Target-network updates (handout §2.3 step 9 and §3.4.3), the torch implementation."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from rlverify.torch import _checks

__all__ = ["hard_update", "soft_update"]

Parameters = nn.Module | Sequence[Tensor]


def soft_update(target: Parameters, online: Parameters, *, tau: float) -> None:
    r"""Polyak averaging in place, :math:`\theta' \leftarrow \tau\theta + (1 - \tau)\theta'`; see
    :func:`rlverify.reference.soft_update`.

    Each floating-point tensor is moved by ``Tensor.lerp_`` (``θ' + τ(θ − θ')``, exact at ``τ = 0``
    and at ``τ = 1``); integer buffers such as BatchNorm's batch counter are copied. Only ``target``
    changes, and nothing is written unless every check passes: a target list that holds one tensor
    twice, whose tensors overlap each other or themselves (a stride of 0, as from ``expand``), or
    that shares memory with an online tensor is refused with a ``ValueError`` naming the
    positions, as in the reference.

    Args:
        target: ``θ'``, a module (its parameters and buffers) or a sequence of tensors; updated in place.
        online: ``θ``, the same structure.
        tau: ``τ`` in [0, 1].
    """
    tau = _checks.unit_interval("tau", tau)
    targets, onlines = check_pairs(target, online)
    with torch.no_grad():
        for t, o in zip(targets, onlines):
            if t.is_floating_point():
                t.lerp_(o, tau)
            else:
                t.copy_(o)


def hard_update(target: Parameters, online: Parameters) -> None:
    r"""Copy in place, :math:`\theta' \leftarrow \theta`; see :func:`rlverify.reference.hard_update`.

    The checks are those of :func:`soft_update`, all made before anything is written.

    Args:
        target: ``θ'``, a module (its parameters and buffers) or a sequence of tensors; updated in place.
        online: ``θ``, the same structure.
    """
    targets, onlines = check_pairs(target, online)
    with torch.no_grad():
        for t, o in zip(targets, onlines):
            t.copy_(o)


def check_pairs(
    target: Parameters, online: Parameters
) -> tuple[Sequence[Tensor], Sequence[Tensor]]:
    """``target`` and ``online`` as tuples of tensors (a module's parameters, then its buffers),
    checked as :func:`soft_update` and :func:`hard_update` check them, with the same errors.

    They must pair up in number, shape, dtype and device (a shape mismatch would broadcast and a
    dtype mismatch would cast, both silently), and no target tensor may share memory with another
    target tensor, with itself or with an online tensor.
    """
    targets, onlines = _tensors("target", target), _tensors("online", online)
    if len(targets) != len(onlines):
        raise ValueError(f"target has {len(targets)} tensors but online has {len(onlines)}")
    for index, (t, o) in enumerate(zip(targets, onlines)):
        if t.shape != o.shape or t.dtype != o.dtype:
            raise ValueError(
                f"tensor {index}: target {tuple(t.shape)} {t.dtype} does not match "
                f"online {tuple(o.shape)} {o.dtype}"
            )
        if t is o:
            raise ValueError(f"tensor {index} is the same tensor in target and online")
        if t.device != o.device:
            raise ValueError(f"tensor {index}: target is on {t.device} but online on {o.device}")
    _refuse_overlaps(targets, onlines)
    return targets, onlines


def _tensors(name: str, value: Parameters) -> tuple[Tensor, ...]:
    if isinstance(value, nn.Module):
        return (*value.parameters(), *value.buffers())
    if isinstance(value, Tensor) or not isinstance(value, Sequence):  # type: ignore[unreachable]
        raise TypeError(
            f"{name} must be a torch.nn.Module or a sequence of tensors, got {type(value).__name__}"
        )
    tensors = tuple(value)
    for index, t in enumerate(tensors):
        if not isinstance(t, Tensor):
            raise TypeError(f"{name}[{index}] must be a torch.Tensor, got {type(t).__name__}")
    return tensors


def _refuse_overlaps(targets: tuple[Tensor, ...], onlines: tuple[Tensor, ...]) -> None:
    """Refuse a target tensor that overlaps itself (its elements would be written more than once),
    another target tensor (written twice) or an online tensor (the update would read what it
    writes). Online tensors may share memory with each other, and views of one buffer that do not
    reach into each other, as in a flat parameter buffer, are accepted.

    Only tensors of one storage can overlap: where no two share one (a network's parameters), that
    is all; otherwise the tensors are grouped by storage and, within a group, the byte ranges they
    reach are compared.
    """
    for k, t in enumerate(targets):
        if _overlaps_itself(t):
            raise ValueError(
                f"target[{k}] overlaps itself (shape {tuple(t.shape)}, strides {t.stride()}): "
                "the update would write some of its elements more than once"
            )
    target_storages = [t.untyped_storage().data_ptr() for t in targets]
    online_storages = {o.untyped_storage().data_ptr() for o in onlines}
    if len(set(target_storages)) == len(targets) and online_storages.isdisjoint(target_storages):
        return  # every target tensor has a storage of its own, as in a network's parameters
    storages: dict[tuple[torch.device, int], list[tuple[str, int, Tensor]]] = {}
    for side, tensors in (("target", targets), ("online", onlines)):
        for k, t in enumerate(tensors):
            if t.numel() > 0 and t.data_ptr() != 0:  # the meta device holds no memory
                key = (t.device, t.untyped_storage().data_ptr())
                storages.setdefault(key, []).append((side, k, t))
    for group in storages.values():
        for i, (side, k, t) in enumerate(group):
            if side != "target":
                break  # targets come first in a group; two online tensors may overlap
            for other_side, j, other in group[i + 1 :]:
                if _reach_into_each_other(t, other):
                    raise ValueError(_overlap_message(k, t, other_side, j, other))


def _overlap_message(k: int, t: Tensor, side: str, j: int, other: Tensor) -> str:
    first, second = f"target[{k}]", f"{side}[{j}]"
    if side == "target":
        if other is t:
            return f"{first} and {second} are the same tensor: it would be updated twice"
        return f"{first} and {second} share memory: the update would write it twice"
    if other is t:
        return f"{first} is {second}: the target would be its own online tensor"
    return f"{first} shares memory with {second}: the update would read what it writes"


def _byte_range(t: Tensor) -> tuple[int, int]:
    """The first byte of ``t``'s elements and the byte after its last one."""
    last = sum((size - 1) * stride for size, stride in zip(t.shape, t.stride()))
    return t.data_ptr(), t.data_ptr() + (last + 1) * t.element_size()


def _reach_into_each_other(a: Tensor, b: Tensor) -> bool:
    a_first, a_end = _byte_range(a)
    b_first, b_end = _byte_range(b)
    return a_first < b_end and b_first < a_end


def _overlaps_itself(t: Tensor) -> bool:
    """Whether two of ``t``'s elements lie at one address (a stride of 0, as from ``expand``, or
    strides that fold a view onto itself)."""
    if t.numel() <= 1 or t.is_contiguous():
        return False
    # Taken from the smallest stride up, each dimension that steps past all the elements of the
    # ones before it cannot land on them: the usual layouts (transposes, slices) pass this at once.
    reach = 0
    for stride, size in sorted((s, n) for n, s in zip(t.shape, t.stride()) if n > 1):
        if stride <= reach:
            break
        reach += (size - 1) * stride
    else:
        return False
    # Interleaved strides: count the distinct offsets.
    offsets = torch.zeros((), dtype=torch.int64)
    for size, stride in zip(t.shape, t.stride()):
        offsets = offsets.unsqueeze(-1) + torch.arange(size) * stride
    return bool(offsets.unique().numel() < t.numel())
