"""Checkpoint files: a ``torch.save`` archive of tensors, numbers, strings, lists and dicts only.

They are read with ``torch.load(weights_only=True)``, which refuses to build any other object, so
loading a checkpoint never runs code from the file. NumPy arrays travel as tensors and come back as
arrays. Every file carries a format name and version; anything else gets a one-line
:class:`~rlverify.errors.CheckpointError`.
"""

from __future__ import annotations

import math
import numbers
import os
import pickle
import re
import warnings
import zipfile
from collections.abc import Collection
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import torch

from rlverify.agents.runfolder import replacing
from rlverify.errors import CheckpointError, SaveError

FORMAT = "rlverify-agent-checkpoint"
"""The value of the ``format`` key every checkpoint carries."""

FORMAT_VERSION = 1
"""Bumped whenever the layout changes; a file of another version is refused, not misread."""

_NUMPY = "__numpy__"


def encode(value: Any) -> Any:
    """Turn NumPy arrays (at any depth of dicts, lists and tuples) into tagged tensors."""
    if isinstance(value, np.ndarray):
        return {_NUMPY: torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {key: encode(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [encode(item) for item in value]
    return value


def decode(value: Any) -> Any:
    """Undo :func:`encode`: tagged tensors become NumPy arrays again."""
    if isinstance(value, dict):
        if set(value) == {_NUMPY} and isinstance(value[_NUMPY], torch.Tensor):
            return value[_NUMPY].numpy().copy()
        return {key: decode(item) for key, item in value.items()}
    if isinstance(value, list):
        return [decode(item) for item in value]
    return value


def write(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    """Write ``payload`` atomically: to a temporary file first, then renamed over ``path``.

    A run killed while saving leaves the previous checkpoint intact.

    Raises:
        SaveError: the file could not be written (a full disk, a read-only folder), in one line.
    """
    target = Path(path)
    document = {"format": FORMAT, "format_version": FORMAT_VERSION, **encode(payload)}
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with replacing(target) as handle:  # a new file beside it: never written through a link
            torch.save(document, handle)
    except OSError as error:
        reason = error.strerror or str(error) or type(error).__name__
        kept = "the previous checkpoint is kept" if target.exists() else "none was written"
        raise SaveError(
            f"could not save the checkpoint {str(target)!r}: {reason}; {kept}"
        ) from None
    return target


def read(path: str | os.PathLike[str], *, algo: str | None) -> dict[str, Any]:
    """Read a checkpoint written by :func:`write` for ``algo``: ``"dqn"``, ``"ddpg"``, ``"sac"`` or
    ``None`` (any).

    Raises:
        CheckpointError: the file is missing, truncated, not a checkpoint, of another format
            version, or made by the other algorithm.
    """
    source = Path(path)
    if not source.is_file():
        raise CheckpointError(f"no checkpoint file at {str(source)!r}")
    try:
        with warnings.catch_warnings():
            # torch warns about pickle protocols it did not write itself; a file it refuses gets
            # its own one-line message below, and one it reads is checked field by field.
            warnings.simplefilter("ignore")
            document = torch.load(source, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        if not zipfile.is_zipfile(source):
            raise CheckpointError(
                f"{str(source)!r} is not a readable checkpoint (not a torch archive)"
            ) from None
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(error))
        what = f": {found.group(1)}" if found else ""
        raise CheckpointError(
            f"{str(source)!r} holds objects a checkpoint never contains and was not loaded{what}"
        ) from None
    except Exception as error:  # torch.load on arbitrary bytes can raise almost anything
        raise CheckpointError(
            f"{str(source)!r} is not a readable checkpoint (truncated or not a torch archive: "
            f"{type(error).__name__})"
        ) from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise CheckpointError(f"{str(source)!r} is not an rlverify agent checkpoint")
    version = document.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{str(source)!r} has checkpoint format version {version!r}; this rlverify reads "
            f"version {FORMAT_VERSION}"
        )
    found = document.get("algo")
    if found not in ("dqn", "ddpg", "sac"):
        raise CheckpointError(f"{str(source)!r} names an unknown algorithm {found!r}")
    if algo is not None and found != algo:
        raise CheckpointError(
            f"{str(source)!r} is a {str(found).upper()} checkpoint, not a {algo.upper()} one"
        )
    decoded: dict[str, Any] = decode(document)
    return decoded


def _short(value: Any) -> str:
    text = (
        repr(value) if not isinstance(value, torch.Tensor) else f"a tensor of shape {value.shape}"
    )
    if isinstance(value, np.ndarray):
        text = f"an array of shape {value.shape} and dtype {value.dtype}"
    return text if len(text) <= 60 else text[:57] + "..."


class FieldReader:
    """Reads a decoded checkpoint field by field: each value must have the type and range the
    agent needs, or a one-line :class:`~rlverify.errors.CheckpointError` names the field.

    Args:
        where: the file, as the messages name it.
    """

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, name: str, problem: str) -> NoReturn:
        raise CheckpointError(f"{self.where!r} is malformed: {name} {problem}")

    def expect(self, name: str, expected: str, value: Any) -> NoReturn:
        self.fail(name, f"must be {expected}, got {_short(value)}")

    def mapping(
        self,
        value: Any,
        name: str,
        keys: Collection[Any] | None = None,
        optional: Collection[Any] = (),
    ) -> dict[Any, Any]:
        """A dict; with ``keys``, holding exactly those keys (and any of ``optional``)."""
        if not isinstance(value, dict):
            self.expect(name, "a dict", value)
        if keys is not None:
            missing = [key for key in keys if key not in value]
            extra = [key for key in value if key not in keys and key not in optional]
            if missing:
                self.fail(name, f"lacks {', '.join(map(repr, missing))}")
            if extra:
                self.fail(name, f"has unexpected {', '.join(map(repr, extra))[:80]}")
        return value

    def sequence(self, value: Any, name: str, length: int | None = None) -> list[Any]:
        if not isinstance(value, list):
            self.expect(name, "a list", value)
        if length is not None and len(value) != length:
            self.fail(name, f"must hold {length} values, got {len(value)}")
        return value

    def integer(self, value: Any, name: str, *, low: int = 0, high: int | None = None) -> int:
        """An int (not a bool) in ``[low, high]``."""
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            self.expect(name, "an integer", value)
        number = int(value)
        if number < low or (high is not None and number > high):
            span = f">= {low}" if high is None else f"in [{low}, {high}]"
            self.expect(name, f"an integer {span}", value)
        return number

    def real(
        self, value: Any, name: str, *, low: float | None = None, allow_nan: bool = False
    ) -> float:
        """A finite int or float (NaN too if ``allow_nan``), at least ``low``."""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            self.expect(name, "a number", value)
        number = float(value)
        if math.isnan(number) and allow_nan:
            return number
        if not math.isfinite(number):
            self.expect(name, "finite", value)
        if low is not None and number < low:
            self.expect(name, f">= {low}", value)
        return number

    def text(self, value: Any, name: str) -> str:
        if not isinstance(value, str) or not value:
            self.expect(name, "a non-empty string", value)
        return value

    def array(
        self,
        value: Any,
        name: str,
        *,
        shape: tuple[int | None, ...],
        kind: str,
        finite: bool = False,
    ) -> np.ndarray[Any, Any]:
        """A NumPy array of ``shape`` (``None`` matches any length) and dtype kind ``kind``
        (``"f"`` float, ``"i"`` signed integer, ``"b"`` bool; several letters allow several)."""
        if not isinstance(value, np.ndarray):
            self.expect(name, "an array", value)
        if value.dtype.kind not in kind:
            self.fail(name, f"has dtype {value.dtype}")
        if len(value.shape) != len(shape) or any(
            want is not None and got != want for got, want in zip(value.shape, shape)
        ):
            wanted = tuple("N" if n is None else n for n in shape)
            self.fail(name, f"has shape {value.shape}, expected {wanted}")
        if finite and value.dtype.kind == "f" and not np.isfinite(value).all():
            self.fail(name, "holds values that are not finite")
        return value

    def tensor(self, value: Any, name: str, like: torch.Tensor) -> torch.Tensor:
        """A tensor of ``like``'s dtype and shape; a floating one must be finite."""
        if not isinstance(value, torch.Tensor):
            self.expect(name, f"a tensor of shape {tuple(like.shape)}", value)
        if value.dtype != like.dtype or value.shape != like.shape:
            self.fail(
                name,
                f"is a {value.dtype} tensor of shape {tuple(value.shape)}, expected "
                f"{like.dtype} of shape {tuple(like.shape)}",
            )
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            self.fail(name, "holds values that are not finite (NaN or infinite weights)")
        return value
