"""Input contracts of the torch backend.

These checks read only metadata (shape, dtype, device) and Python scalars, so they never wait for an
accelerator. Index ranges are checked on CPU tensors, where it costs no synchronisation; on an
accelerator an out-of-range index is left to the device-side assertion. The reference has its own
checks; this module shares nothing with it on purpose.
"""

from __future__ import annotations

import math
import numbers

import torch
from torch import Tensor


def tensor(name: str, value: object, ndim: int, *, floating: bool = True) -> Tensor:
    if not isinstance(value, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
    if value.dim() != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {tuple(value.shape)}")
    if floating and not value.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got dtype {value.dtype}")
    return value


def flags(name: str, value: object, ndim: int) -> Tensor:
    t = tensor(name, value, ndim, floating=False)
    if t.dtype != torch.bool:
        raise ValueError(
            f"{name} must be a boolean tensor, got dtype {t.dtype}; a 0/1 mask converts with "
            f"{name}.bool()"
        )
    return t


def indices(name: str, value: object, ndim: int, upper: int, what: str) -> Tensor:
    t = tensor(name, value, ndim, floating=False)
    if t.dtype == torch.bool or t.is_floating_point() or t.is_complex():
        raise ValueError(f"{name} must be an integer tensor, got dtype {t.dtype}")
    if t.device.type == "cpu" and t.numel() > 0:
        low, high = torch.aminmax(t)  # one reduction; the index of a bad value only on failure
        if int(low) < 0 or int(high) >= upper:
            outside = (t < 0) | (t >= upper)
            bad = int(t[outside][0])
            raise IndexError(
                f"{name} holds {bad}, outside the {upper} {what} (valid: 0..{upper - 1})"
            )
    return t.long()


def unit_interval(name: str, value: object) -> float:
    if type(value) is float and 0.0 <= value <= 1.0:
        return value  # the common case, without the abstract-class check below
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number in [0, 1], got {value!r}")
    result = float(value)
    if not 0.0 <= result <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return result


def finite_real(name: str, value: object) -> float:
    if type(value) is float and math.isfinite(value):
        return value  # the common case, without the abstract-class check below
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    result = float(value)
    if not math.isfinite(result):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return result


def positive(name: str, value: object, *, allow_infinity: bool = False) -> float:
    if type(value) is float and value > 0.0 and (allow_infinity or math.isfinite(value)):
        return value  # the common case, without the abstract-class check below
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a positive real number, got {value!r}")
    result = float(value)
    if not result > 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if not allow_infinity and not math.isfinite(result):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return result


def batch(**tensors: Tensor) -> int:
    """Check that every tensor is on one device and has the same leading dimension; return it.

    Mixed devices would fail inside torch with a message that names no argument."""
    devices = {t.device for t in tensors.values()}
    if len(devices) > 1:
        places = ", ".join(f"{name} on {t.device}" for name, t in tensors.items())
        raise ValueError(f"tensors on different devices: {places}")
    sizes = {t.shape[0] for t in tensors.values()}
    if len(sizes) > 1:
        shapes = ", ".join(f"{name} {tuple(t.shape)}" for name, t in tensors.items())
        raise ValueError(f"batch sizes differ: {shapes}")
    return next(iter(sizes))


def nonempty(name: str, size: int) -> None:
    if size == 0:
        raise ValueError(f"{name} is an empty batch; the mean over zero transitions is undefined")


def _floating_output(name: str, output: Tensor) -> None:
    """A network's output must be real floating point: a bool mask or a complex tensor would be
    promoted into the target without a word."""
    if not output.is_floating_point():
        raise ValueError(f"{name} must return a floating-point tensor, got dtype {output.dtype}")


def values_of(name: str, values: object, B: int) -> Tensor:
    """A critic's output as ``[B]``: ``[B, 1]`` is squeezed, anything else is refused."""
    if not isinstance(values, Tensor):
        raise TypeError(f"{name} must return a torch.Tensor, got {type(values).__name__}")
    _floating_output(name, values)
    if values.shape == (B, 1):
        return values.squeeze(1)
    if values.shape != (B,):
        raise ValueError(
            f"{name} must return values of shape [B] or [B, 1] = ({B},) or ({B}, 1), "
            f"returned shape {tuple(values.shape)}"
        )
    return values


def actions_of(name: str, actions: object, B: int) -> Tensor:
    if not isinstance(actions, Tensor):
        raise TypeError(f"{name} must return a torch.Tensor, got {type(actions).__name__}")
    _floating_output(name, actions)
    if actions.dim() != 2 or actions.shape[0] != B:
        raise ValueError(
            f"{name} must map states [B, F] with B={B} to actions [B, A], "
            f"returned shape {tuple(actions.shape)}"
        )
    return actions
