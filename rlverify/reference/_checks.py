"""Input contracts of the NumPy reference.

The reference is the oracle, so it is strict: it accepts only finite numbers, exact shapes and boolean
termination flags, and it says which argument broke the contract and how. These helpers belong to the
reference alone; the torch backend has its own (a shared checker would make a cross-check partly a check
of code against itself).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


def unit_interval(name: str, value: object) -> float:
    """Return ``value`` as a float after checking that it is a real number in [0, 1]."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number in [0, 1], got {value!r}")
    result = float(value)
    if not 0.0 <= result <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return result


def finite_real(name: str, value: object) -> float:
    """Return ``value`` as a float after checking that it is a finite real number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    result = float(value)
    if not np.isfinite(result):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return result


def positive(name: str, value: object, *, allow_infinity: bool = False) -> float:
    """Return ``value`` as a float after checking that it is a real number above 0 (finite unless
    ``allow_infinity``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a positive real number, got {value!r}")
    result = float(value)
    if not result > 0.0:  # also rejects NaN
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if not allow_infinity and not np.isfinite(result):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return result


def floats(name: str, value: Any, ndim: int) -> FloatArray:
    """``value`` as a float64 array of rank ``ndim`` with only finite entries."""
    try:
        array = np.asarray(value)
    except Exception as error:  # ragged nested lists and the like
        raise ValueError(f"{name} must be an array of numbers: {error}") from None
    if array.dtype == np.bool_ or not (
        np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
    ):
        raise ValueError(f"{name} must hold real numbers, got dtype {array.dtype}")
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {tuple(array.shape)}")
    result = array.astype(np.float64)
    if not np.all(np.isfinite(result)):
        raise ValueError(f"{name} must be finite; it holds NaN or inf")
    return result


def flags(name: str, value: Any, ndim: int) -> BoolArray:
    """``value`` as a boolean array of rank ``ndim`` (0/1 floats are refused, not guessed at)."""
    array = np.asarray(value)
    if array.dtype != np.bool_:
        raise ValueError(f"{name} must be boolean, got dtype {array.dtype}")
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {tuple(array.shape)}")
    return array


def indices(name: str, value: Any, ndim: int, upper: int, what: str) -> IntArray:
    """``value`` as an int64 array of rank ``ndim`` whose entries lie in ``[0, upper)``."""
    array = np.asarray(value)
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"{name} must hold integers, got dtype {array.dtype}")
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {tuple(array.shape)}")
    outside = (array < 0) | (array >= upper)
    if np.any(outside):
        bad = array[outside].flat[0]
        raise IndexError(f"{name} holds {bad}, outside the {upper} {what} (valid: 0..{upper - 1})")
    return array.astype(np.int64)


def same_length(**arrays: np.ndarray[Any, Any]) -> int:
    """Check that every array has the same leading dimension and return it."""
    lengths = {name: array.shape[0] for name, array in arrays.items()}
    if len(set(lengths.values())) > 1:
        shapes = ", ".join(f"{name} {tuple(arrays[name].shape)}" for name in arrays)
        raise ValueError(f"batch sizes differ: {shapes}")
    return int(next(iter(lengths.values())))


def nonempty_batch(name: str, batch: int) -> None:
    if batch == 0:
        raise ValueError(f"{name} is an empty batch; the mean over zero transitions is undefined")


def parameter_lists(
    target: Sequence[Any], online: Sequence[Any]
) -> tuple[list[FloatArray], list[FloatArray]]:
    """Both parameter sequences as float64 arrays, checked to pair up one to one in shape."""
    if len(target) != len(online):
        raise ValueError(f"target has {len(target)} parameter arrays but online has {len(online)}")
    _no_shared_memory(target, online)
    target_arrays: list[FloatArray] = []
    online_arrays: list[FloatArray] = []
    for index, (theta_target, theta_online) in enumerate(zip(target, online)):
        t = np.asarray(theta_target)
        o = np.asarray(theta_online)
        if t.shape != o.shape:
            raise ValueError(
                f"parameter {index}: target shape {tuple(t.shape)} != online shape {tuple(o.shape)}"
            )
        target_arrays.append(floats(f"target[{index}]", t, t.ndim))
        online_arrays.append(floats(f"online[{index}]", o, o.ndim))
    return target_arrays, online_arrays


def _no_shared_memory(target: Sequence[Any], online: Sequence[Any]) -> None:
    """Refuse a target array that shares memory with another target array or with an online one,
    as the torch backend does: there the update is written in place, and would update the same
    tensor twice, or read what it writes. Online arrays may share memory. ``np.may_share_memory``
    compares memory ranges; arrays made from lists never share."""
    arrays = [np.asarray(t) for t in target]
    onlines = [np.asarray(o) for o in online]
    for i, a in enumerate(arrays):
        if a.size == 0:
            continue
        for j in range(i + 1, len(arrays)):
            if arrays[j].size and np.may_share_memory(a, arrays[j]):
                if target[j] is target[i]:
                    raise ValueError(
                        f"target[{i}] and target[{j}] are the same array: it would be updated twice"
                    )
                raise ValueError(
                    f"target[{i}] and target[{j}] share memory: the update would write it twice"
                )
        for j, o in enumerate(onlines):
            if o.size and np.may_share_memory(a, o):
                if online[j] is target[i]:
                    if i == j:
                        raise ValueError(f"array {i} is the same array in target and online")
                    raise ValueError(
                        f"target[{i}] is online[{j}]: the target would be its own online tensor"
                    )
                raise ValueError(
                    f"target[{i}] shares memory with online[{j}]: the update would read what "
                    f"it writes"
                )
